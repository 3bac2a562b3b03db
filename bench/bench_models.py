"""The segmentation models side by side: held-out apple trees (the shipped model's test trees) at
tile and frame scales and at the automatic scale, each with its own calibrated threshold and fruit
radius; and frames/s on 1280x960 frames, at the full frame and at the scale the automatic rule
picks for the bundled demo frames.

    python -m bench models MODEL.pt [MODEL.pt ...]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import cv2
import numpy as np

from bench.common import DEMO, apple_split, stopwatch
from fruitapp.core.config import SegmentConfig
from fruitapp.segment.infer import Segmenter, load_model
from fruitapp.segment.network import resolve_precision
from fruitapp.segment.samples import load_samples
from fruitapp.segment.validate import evaluate_samples

SCALES = (1.0, 0.7, 0.55, 0.45, None)


def frames_per_second(segmenter: Segmenter, frames: list[np.ndarray], scale: float | None, repeats: int = 2) -> float:
    segmenter.detect(frames[0], scale=scale)  # warm-up
    with stopwatch() as watch:
        for _ in range(repeats):
            for frame in frames:
                segmenter.detect(frame, scale=scale)
    return repeats * len(frames) / watch.seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", type=Path, nargs="+")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    args = parser.parse_args()
    _, test_items, test_trees = apple_split()
    test = load_samples(test_items)
    demo = sorted((DEMO / "day" / "tree_01" / "frames").iterdir())[:8]
    frames = [cv2.resize(cv2.imread(str(p)), (1280, 960), interpolation=cv2.INTER_LINEAR) for p in demo]
    print(f"{args.threads} threads, {resolve_precision('auto')}; {len(test)} test tiles of {len(test_trees)} held-out "
          f"apple trees ({sum(len(s.boxes) for s in test)} fruit)\n")
    print("| model | threshold | fruit radius | " + " | ".join(f"P / R / F1 at {s or 'auto'}" for s in SCALES)
          + " | frames/s 1280x960 full | auto scale on demo frames | frames/s there |")
    print("| --- | ---: | ---: | " + " | ".join("---" for _ in SCALES) + " | ---: | ---: | ---: |")
    for path in args.models:
        loaded = load_model(path)
        threshold, radius = float(loaded.card.get("threshold", 0.5)), loaded.card.get("fruit_radius_px")
        cells = []
        for scale in SCALES:
            m = evaluate_samples(loaded.model, test, scale, threshold=threshold, fruit_radius=radius)
            cells.append(f"{m.precision:.3f} / {m.recall:.3f} / **{m.f1:.3f}**")
        segmenter = Segmenter(loaded.model, SegmentConfig(threads=args.threads), model_threshold=threshold,
                              model_fruit_radius=radius)
        full = frames_per_second(segmenter, frames, 1.0)
        auto_scale, _ = segmenter.choose_scale(frames)
        auto = frames_per_second(segmenter, frames, auto_scale)
        print(f"| {path.name} | {threshold} | {radius} | " + " | ".join(cells)
              + f" | {full:.1f} | {auto_scale:.2f} | {auto:.1f} |", flush=True)


if __name__ == "__main__":
    main()
