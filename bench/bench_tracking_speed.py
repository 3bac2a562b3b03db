"""Tracking alone (detections given): frames per second of the paper's tracker with 50 fruit per frame,
KLT included, on a textured scene sliding sideways at 1280x960.

    python -m bench tracking_speed [--fruit 50] [--frames 200]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from fruitapp.core.config import TrackConfig
from fruitapp.core.types import Detections, SequenceDetections
from fruitapp.track.tracker import track_sequence


def scene(fruit: int, frames: int, width: int = 1280, height: int = 960, shift: float = 20.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    world_w = width + int(shift * frames) + 100
    world = cv2.GaussianBlur(rng.integers(0, 255, (height, world_w), dtype=np.uint8), (0, 0), 2)
    density = fruit / width  # fruit per world column, so about `fruit` are in view
    n = int(density * world_w)
    xs, ys = rng.uniform(20, world_w - 20, n), rng.uniform(20, height - 20, n)
    for x, y in zip(xs, ys):
        cv2.circle(world, (int(x), int(y)), 12, 230, -1)
    grays, dets = [], []
    for k in range(frames):
        x0 = int(k * shift)
        grays.append(np.ascontiguousarray(world[:, x0:x0 + width]))
        inside = (xs - x0 > 14) & (xs - x0 < width - 14)
        u, v = xs[inside] - x0, ys[inside]
        dets.append(Detections.from_boxes(np.stack([u - 12, v - 12, u + 12, v + 12], axis=1)))
    return grays, SequenceDetections(tuple(f"{k}" for k in range(frames)), (width, height), tuple(dets))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fruit", type=int, default=50)
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()
    grays, detections = scene(args.fruit, args.frames)
    per_frame = np.mean([len(d) for d in detections.frames])
    print("| tracker setting | fruit per frame | frames | seconds | frames/s |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for label, config in (("paper (max_missed 0)", TrackConfig()), ("with coasting (max_missed 2)", TrackConfig(max_missed=2))):
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            track_sequence(grays, detections, config)
            best = min(best, time.perf_counter() - start)
        print(f"| {label} | {per_frame:.0f} | {args.frames} | {best:.2f} | {args.frames / best:.0f} |")


if __name__ == "__main__":
    main()
