"""Blobs against centres: each model's fruit read three ways from one network pass, side by side on
held-out apple trees (or, with ``--on validation``, the trees its training held back, where the
choice between them is made).

* blobs: the fruit probability thresholded, touching blobs split by the distance transform (the paper's);
* centres: the centre map's peaks with their radii (``segment.centres``);
* centres + blobs: the peaks, and the blobs no peak's circle covers (``segment.centre_blobs``, the default).

For each: precision / recall / F1 at a 1280x960 frame's fruit size (0.45) and at the automatic scale;
the misses at 0.45 by cause (``bench misses``: merged into a neighbour's detection, covered by a blob
centred elsewhere, glimpsed, weak, unseen); the false positives by radius (network pixels at 0.45);
and frames/s on 1280x960 frames.

    python -m bench fruit_by [MODEL.pt ...] [--on test|validation]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

import cv2
import numpy as np

from bench.bench_misses import CAUSES, miss_causes
from bench.bench_models import frames_per_second
from bench.common import APPLES, DEMO, FAST_MODEL, apple_sets_split
from fruitapp.core.config import SegmentConfig
from fruitapp.metrics.detection import DetectionMetrics, detection_matches, match_detections
from fruitapp.segment.infer import Segmenter, load_model
from fruitapp.segment.samples import load_samples, scaled_bgr, split_by_group
from fruitapp.segment.validate import evaluate_samples

WAYS = {"blobs": {"fruit_by": "blobs"},
        "centres": {"fruit_by": "centres", "centre_blobs": False},
        "centres + blobs": {"fruit_by": "centres", "centre_blobs": True}}
FRAME_SCALE = 0.45
FP_RADII = (6.0, 10.0)
"""False positives by radius at the frame scale: under 6 px (specks, the row behind), 6-10, above 10."""


def held_back_trees(seed: int = 0) -> dict[str, list]:
    """The red-apple trees the fast model's training held back for validation (``train``'s own split of
    its training tiles): where a way of reading fruit is chosen, never on the test trees."""
    train_items, _, _ = apple_sets_split(seed)
    red = [i for i in train_items if APPLES.name in i.image_path.parts]
    _, held = split_by_group(load_samples(red), 0.2, seed)
    return {"red": held}


def at_frame_scale(segmenter: Segmenter, samples, threshold: float):
    """Per sample: its detections at 0.45, its probability map there, its boxes there."""
    out = []
    for s in samples:
        image = scaled_bgr(s, FRAME_SCALE)
        small = segmenter._resized(image, 1.0)
        probability, heads = segmenter.network.maps(small, small.shape[:2])
        found = segmenter.fruit_in(probability, heads).rescaled(image.shape[1] / small.shape[1],
                                                                image.shape[0] / small.shape[0])
        out.append((found, cv2.resize(probability, image.shape[1::-1]), s.boxes * FRAME_SCALE))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", type=Path, nargs="*", default=[FAST_MODEL])
    parser.add_argument("--on", choices=["test", "validation"], default="test")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--no-speed", action="store_true", help="leave out frames/s")
    args = parser.parse_args()
    if args.on == "test":
        _, items, _ = apple_sets_split()
        sets = {kind: load_samples(found) for kind, found in items.items()}
    else:
        sets = held_back_trees()
    demo = sorted((DEMO / "day" / "tree_01" / "frames").iterdir())[:8]
    frames = [cv2.resize(cv2.imread(str(p)), (1280, 960), interpolation=cv2.INTER_LINEAR) for p in demo]
    print(f"{args.on} trees: " + ", ".join(f"{k} {len(v)} tiles ({sum(len(s.boxes) for s in v)} fruit)"
                                          for k, v in sets.items()) + "\n")
    print("| model | fruit by | apples | P / R / F1 at 0.45 | P / R / F1 auto | missed at 0.45: "
          + " / ".join(CAUSES) + " | false positives at 0.45 by radius: <6 / 6-10 / >10 px | frames/s 1280x960 |")
    print("| --- | --- | --- | --- | --- | --- | --- | ---: |")
    for path in args.models:
        loaded = load_model(path)
        card = loaded.card
        threshold = float(card.get("threshold", 0.5))
        ways = WAYS if loaded.model.centres else {"blobs": WAYS["blobs"]}
        for way, changes in ways.items():
            config = dataclasses.replace(SegmentConfig(threads=args.threads), **changes)
            speed = "-"
            if not args.no_speed:
                segmenter = Segmenter(loaded.model, config, model_threshold=threshold,
                                      model_fruit_radius=card.get("fruit_radius_px"),
                                      model_centre_threshold=card.get("centre_threshold"))
                speed = f"{frames_per_second(segmenter, frames, 1.0):.1f}"
            fixed = dataclasses.replace(config, max_side=0, min_side=0, fruit_radius_px=0)
            segmenter = Segmenter(loaded.model, fixed, model_threshold=threshold,
                                  model_centre_threshold=card.get("centre_threshold"))
            for kind, samples in sets.items():
                found = at_frame_scale(segmenter, samples, threshold)
                total, causes, fp = DetectionMetrics(0, 0, 0), [], np.zeros(3, int)
                for det, probability, boxes in found:
                    total = total + match_detections(det.centers, det.boxes, det.scores, boxes)
                    causes += [cause for _, cause in miss_causes(probability, boxes, threshold, det)]
                    unmatched = detection_matches(det.centers, det.boxes, det.scores, boxes) < 0
                    fp += np.bincount(np.digitize(det.radii[unmatched], FP_RADII), minlength=3)
                auto = evaluate_samples(loaded.model, samples, None, config, threshold=threshold,
                                        fruit_radius=card.get("fruit_radius_px"),
                                        centre_threshold=card.get("centre_threshold"))
                print(f"| {path.name} | {way} | {kind} | {total.precision:.3f} / {total.recall:.3f} / **{total.f1:.3f}** "
                      f"| {auto.precision:.3f} / {auto.recall:.3f} / **{auto.f1:.3f}** | "
                      + " / ".join(str(causes.count(c)) for c in CAUSES) + f" | {' / '.join(map(str, fp))} | {speed} |",
                      flush=True)


if __name__ == "__main__":
    main()
