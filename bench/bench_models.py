"""The segmentation models side by side: held-out apple trees (the test trees of
bench/train_apple_model.py, seed 0) at tile and frame scales and at the automatic scale, each with
its own calibrated threshold and fruit radius; and frames/s on 1280x960 frames, at the full frame
and at the scale the automatic rule picks for the bundled demo frames.

    python bench/bench_models.py MODEL.pt [MODEL.pt ...]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from train_apple_model import DATA, split_apple  # noqa: E402

from fruitapp.core.config import SegmentConfig  # noqa: E402
from fruitapp.segment.infer import Segmenter, load_model  # noqa: E402
from fruitapp.segment.network import resolve_precision  # noqa: E402
from fruitapp.segment.labels import load_labelled_images  # noqa: E402
from fruitapp.segment.samples import load_samples  # noqa: E402
from fruitapp.segment.validate import evaluate_samples  # noqa: E402

SCALES = (1.0, 0.7, 0.55, 0.45, None)


def frames_per_second(segmenter: Segmenter, frames: list[np.ndarray], scale: float | None, repeats: int = 2) -> float:
    segmenter.detect(frames[0], scale=scale)  # warm-up
    started = time.perf_counter()
    for _ in range(repeats):
        for frame in frames:
            segmenter.detect(frame, scale=scale)
    return repeats * len(frames) / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", type=Path, nargs="+")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    args = parser.parse_args()
    items = load_labelled_images(DATA / "images", DATA / "labels")
    _, test_items, test_trees = split_apple(items, 0)
    test = load_samples(test_items)
    demo = sorted((REPO / "data_samples" / "demo" / "day" / "tree_01" / "frames").iterdir())[:8]
    frames = [cv2.resize(cv2.imread(str(p)), (1280, 960), interpolation=cv2.INTER_LINEAR) for p in demo]
    print(f"Models side by side, {datetime.date.today()}, {platform.node()}: {os.cpu_count()} CPUs, "
          f"{args.threads} threads, {resolve_precision('auto')}; {len(test)} test tiles of {len(test_trees)} held-out "
          f"apple trees ({sum(len(s.boxes) for s in test)} fruit)")
    print(f"Command: python bench/bench_models.py {' '.join(sys.argv[1:])}\n")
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
