"""Triangulating a fruit's blob centres: pycolmap's multi-view triangulation against a hand-written
DLT, on noisy pixel positions of known 3D points seen along a walk, for position error and time.

    python -m bench triangulation [--trials N] [--noise PX]

The points lie 2-4 m ahead of a camera moving 5 cm a frame (a walk at 10 Hz) with 1000 px focal length;
each is seen in 2-11 frames with Gaussian pixel noise, as blob centres are.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fruitapp.core.types import CameraIntrinsics
from fruitapp.sfm.landmarks import triangulate


def dlt(centres: np.ndarray, cam_from_world: np.ndarray, camera: CameraIntrinsics) -> np.ndarray | None:
    """The linear least-squares triangulation (the DLT on normalised rays)."""
    k_inv = np.linalg.inv(camera.matrix)
    rows = []
    for (u, v), projection in zip(centres, cam_from_world):
        x, y, _ = k_inv @ np.array([u, v, 1.0])
        rows.append(x * projection[2] - projection[0])
        rows.append(y * projection[2] - projection[1])
    _, s, vt = np.linalg.svd(np.array(rows))
    point = vt[-1]
    if abs(point[3]) < 1e-12 or s[-2] < 1e-9:
        return None
    return point[:3] / point[3]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3000)
    parser.add_argument("--noise", type=float, nargs="+", default=[0.5, 1.5, 3.0], help="pixel noise, px")
    args = parser.parse_args()
    camera = CameraIntrinsics(1280, 960, 1000.0, 1000.0, 640.0, 480.0)
    methods = {"pycolmap triangulate_multi_view_point (fruitapp)": triangulate, "hand-written DLT": dlt}
    print("| pixel noise | method | median error (mm) | 90th percentile (mm) | failed | time per point (µs) |")
    print("| ---: | --- | ---: | ---: | ---: | ---: |")
    for noise in args.noise:
        rng = np.random.default_rng(0)
        cases = []
        for _ in range(args.trials):
            point = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(2, 4)])
            views = int(rng.integers(2, 12))
            poses = np.array([np.hstack([np.eye(3), -np.array([[0.05 * i - 0.3], [rng.normal(0, 0.01)], [0.0]])])
                              for i in range(views)])
            pixels = []
            for pose in poses:
                x = camera.matrix @ (pose @ np.append(point, 1.0))
                pixels.append(x[:2] / x[2] + rng.normal(0, noise, 2))
            cases.append((np.array(pixels), poses, point))
        for name, method in methods.items():
            errors, failed = [], 0
            started = time.perf_counter()
            found = [method(pixels, poses, camera) for pixels, poses, _ in cases]
            seconds = time.perf_counter() - started
            for estimate, (_, _, point) in zip(found, cases):
                if estimate is None:
                    failed += 1
                else:
                    errors.append(1000 * np.linalg.norm(estimate - point))
            print(f"| {noise:g} | {name} | {np.median(errors):.1f} | {np.percentile(errors, 90):.1f} | {failed} | "
                  f"{1e6 * seconds / len(cases):.0f} |")


if __name__ == "__main__":
    main()
