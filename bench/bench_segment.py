"""Segmentation benchmark: accuracy on held-out apple trees and speed on 1280x960 frames.

Frames: the held-out test tiles (trees never used in training, ``bench.common.apple_split``),
shrunk by 0.45 (the fruit size of a 1280x960 orchard frame, since the tiles are 640 px crops of
3008x2000 photos) and laid out 4 x 3 into 1280x960 mosaics with their boxes moved along. Speed is end
to end from a decoded frame to Detections (resize, network, blobs), on this machine's threads.

    python -m bench segment MODEL.pt [MODEL.pt ...] [--max-side 1280 960 640]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import apple_split
from fruitapp.core.config import SegmentConfig
from fruitapp.metrics.detection import DetectionMetrics, match_detections, matched_detections
from fruitapp.segment.infer import Segmenter, load_model
from fruitapp.segment.samples import load_samples
from fruitapp.segment.validate import evaluate_samples

FRAME_W, FRAME_H, FRUIT_SCALE = 1280, 960, 0.45


def mosaics(samples, cols: int = 4, rows: int = 3):
    """1280x960 BGR frames of shrunk tiles, with their truth boxes."""
    cell = round(640 * FRUIT_SCALE)
    frames = []
    for start in range(0, len(samples), cols * rows):
        frame = np.zeros((FRAME_H, FRAME_W, 3), np.uint8)
        boxes = []
        for k, s in enumerate(samples[start:start + cols * rows]):
            r, c = divmod(k, cols)
            x0, y0 = c * (FRAME_W // cols), r * (FRAME_H // rows)
            tile = cv2.resize(s.image[:, :, ::-1], (cell, cell), interpolation=cv2.INTER_AREA)
            h, w = min(cell, FRAME_H - y0), min(cell, FRAME_W - x0)
            frame[y0:y0 + h, x0:x0 + w] = tile[:h, :w]
            b = s.boxes * FRUIT_SCALE + [x0, y0, x0, y0]
            b = np.clip(b, [x0, y0, x0, y0], [x0 + w, y0 + h, x0 + w, y0 + h])
            boxes.append(b[(b[:, 2] - b[:, 0] > 2) & (b[:, 3] - b[:, 1] > 2)])
        frames.append((frame, np.concatenate(boxes) if boxes else np.zeros((0, 4))))
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", type=Path, nargs="+")
    parser.add_argument("--max-side", type=int, nargs="+", default=[1280, 960, 640],
                        help="fixed inference sizes to measure, besides the automatic scale (segment.fruit_radius_px)")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--precision", nargs="+", default=["float32", "bfloat16"],
                        help="network arithmetic to measure (segment.precision values)")
    parser.add_argument("--split-touching-off", action="store_true", help="measure without splitting touching fruit")
    args = parser.parse_args()
    _, items, held = apple_split()
    samples = load_samples(items)
    frames = mosaics(samples)
    print(f"{args.threads} torch threads; {len(samples)} test tiles of {len(held)} held-out trees, {len(frames)} mosaic "
          f"frames of {FRAME_W}x{FRAME_H}, split touching {'off' if args.split_touching_off else 'on'}\n")
    print("| model | width | params | tile F1 | precision | inference size | frame P | frame R "
          "| frame F1 | frame F1 (IoU>=0.5) | small FP | frames/s |")
    print("| --- | ---: | ---: | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for path in args.models:
        loaded = load_model(path)
        threshold = float(loaded.card.get("threshold", 0.5))
        params = sum(p.numel() for p in loaded.model.parameters())
        tile_f1 = evaluate_samples(loaded.model, samples, 1.0, threshold=threshold).f1
        runs = [(p, m) for m in [None, *args.max_side] for p in args.precision]
        for precision, max_side in runs:
            # None: the automatic scale, chosen once for the frames as the pipeline does for a sequence
            config = SegmentConfig(threads=args.threads, precision=precision, split_touching=not args.split_touching_off)
            if max_side is not None:
                config = dataclasses.replace(config, max_side=max_side, fruit_radius_px=0)
            segmenter = Segmenter(loaded.model, config, model_threshold=threshold,
                                  model_fruit_radius=loaded.card.get("fruit_radius_px"))
            if max_side is None:
                scale, _ = segmenter.set_sequence_scale([frame for frame, _ in frames[:8]])
                size = f"auto: {round(FRAME_W * scale)}x{round(FRAME_H * scale)}"
            else:
                size = f"{max_side}x{round(max_side * FRAME_H / FRAME_W)}"
            segmenter.detect(frames[0][0])  # warm-up
            total, by_iou, seconds = DetectionMetrics(0, 0, 0), DetectionMetrics(0, 0, 0), 0.0
            fp_areas, tp_areas = [], []
            for frame, boxes in frames:
                started = time.perf_counter()
                det = segmenter.detect(frame)
                seconds += time.perf_counter() - started
                total = total + match_detections(det.centers, det.boxes, det.scores, boxes)
                by_iou = by_iou + match_detections(det.centers, det.boxes, det.scores, boxes, rule="iou")
                hit = matched_detections(det.centers, det.boxes, det.scores, boxes)
                tp_areas += det.areas[hit].tolist()
                fp_areas += det.areas[~hit].tolist()
            # False positives under a third of the typical labelled-fruit blob: mostly fruit of the row
            # behind, which the labels leave out and the pipeline's depth rule is there to remove.
            small = float(np.mean(np.array(fp_areas) < np.median(tp_areas) / 3)) if fp_areas and tp_areas else 0.0
            print(f"| {path.name} | {loaded.model.width} | {params / 1e6:.2f} M | {tile_f1:.3f} | "
                  f"{precision} | {size} | {total.precision:.3f} | {total.recall:.3f} | {total.f1:.3f} | {by_iou.f1:.3f} | "
                  f"{small:.0%} | {len(frames) / seconds:.1f} |",
                  flush=True)


if __name__ == "__main__":
    main()
