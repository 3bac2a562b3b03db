"""The segmentation models side by side: held-out apple trees of both sets (red, the shipped model's
test trees since the start; green, held out of training as well, ``bench.common.apple_sets_split``) at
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

from bench.common import DEMO, apple_sets_split, stopwatch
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
    _, test_items, test_trees = apple_sets_split()
    tests = {kind: load_samples(items) for kind, items in test_items.items()}
    demo = sorted((DEMO / "day" / "tree_01" / "frames").iterdir())[:8]
    frames = [cv2.resize(cv2.imread(str(p)), (1280, 960), interpolation=cv2.INTER_LINEAR) for p in demo]
    print(f"{args.threads} threads, {resolve_precision('auto')}; test tiles of {len(test_trees)} held-out apple trees: "
          + ", ".join(f"{kind} {len(t)} tiles ({sum(len(s.boxes) for s in t)} fruit)" for kind, t in tests.items()) + "\n")
    print("| model | apples | threshold | fruit radius | " + " | ".join(f"P / R / F1 at {s or 'auto'}" for s in SCALES)
          + " | frames/s 1280x960 full | auto scale on demo frames | frames/s there |")
    print("| --- | --- | ---: | ---: | " + " | ".join("---" for _ in SCALES) + " | ---: | ---: | ---: |")
    for path in args.models:
        loaded = load_model(path)
        threshold, radius = float(loaded.card.get("threshold", 0.5)), loaded.card.get("fruit_radius_px")
        rows = {}
        for kind, test in tests.items():
            cells = []
            for scale in SCALES:
                m = evaluate_samples(loaded.model, test, scale, threshold=threshold, fruit_radius=radius)
                cells.append(f"{m.precision:.3f} / {m.recall:.3f} / **{m.f1:.3f}**")
            rows[kind] = cells
        segmenter = Segmenter(loaded.model, SegmentConfig(threads=args.threads), model_threshold=threshold,
                              model_fruit_radius=radius)
        full = frames_per_second(segmenter, frames, 1.0)
        auto_scale, _ = segmenter.choose_scale(frames)
        auto = frames_per_second(segmenter, frames, auto_scale)
        for kind, cells in rows.items():
            print(f"| {path.name} | {kind} | {threshold} | {radius} | " + " | ".join(cells)
                  + f" | {full:.1f} | {auto_scale:.2f} | {auto:.1f} |", flush=True)


if __name__ == "__main__":
    main()
