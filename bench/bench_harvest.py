"""Fruit size in millimetres and yield in kg against rendered orchards with known fruit radii.

    python -m bench harvest RUN [RUN ...] [--sample 20] [--seed 0]

Each RUN is a finished run of a rendered dataset (its trees have gt/fruits.csv with every fruit's
radius and gt/mot_gt.txt with its box in every frame). Per scale source:
- calipers: the mean diameter of a random caliper sample of ``--sample`` fruit of the tree's own row
  (what a grower measures), given per tree;
- camera distance: the median depth of the tree's own fruit from the camera in the middle frame,
  rounded to 0.1 m (what a grower measures with a tape).
Each counted fruit is matched to the rendered fruit whose boxes its track follows (majority over
its frames). Reported: per-fruit diameter error (median of |error|, mean, spread), each tree's mean
diameter error, and kg per tree against the truth (the fruit the ground truth counts: own row, at
least 30% visible in a frame), both as counted and scaled to the true count ("where the count is
right").
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from fruitapp.core.config import HarvestConfig
from fruitapp.core.types import Reason
from fruitapp.count.counting import fruit_tracks
from fruitapp.count.harvest import SOURCE_CALIPER_TREE, harvest, sphere_grams
from fruitapp.run.session import LoadedRun


def truth_of(tree_dir: Path) -> tuple[dict[int, dict], dict[int, np.ndarray]]:
    fruits = {int(r["id"]): r for r in csv.DictReader((tree_dir / "gt" / "fruits.csv").open())}
    boxes: dict[int, list] = {}
    for line in (tree_dir / "gt" / "mot_gt.txt").read_text().splitlines():
        frame, fid, x, y, w, h, *_ = line.split(",")
        boxes.setdefault(int(frame) - 1, []).append((int(fid), float(x), float(y), float(w), float(h)))
    return fruits, {f: np.array(v) for f, v in boxes.items()}


def match_tracks(tracks, boxes: dict[int, np.ndarray]) -> dict[int, int]:
    """track id -> rendered fruit id (the box that holds its centre in most of its frames)."""
    out = {}
    for track in tracks.tracks:
        votes: dict[int, int] = {}
        for frame, (cx, cy) in zip(track.frames.tolist(), track.centers.tolist()):
            b = boxes.get(frame)
            if b is None:
                continue
            inside = (b[:, 1] <= cx) & (cx <= b[:, 1] + b[:, 3]) & (b[:, 2] <= cy) & (cy <= b[:, 2] + b[:, 4])
            if inside.any():
                centres = b[inside, 1:3] + b[inside, 3:5] / 2
                fid = int(b[inside][np.argmin(np.linalg.norm(centres - [cx, cy], axis=1)), 0])
                votes[fid] = votes.get(fid, 0) + 1
        if votes:
            out[int(track.track_id)] = max(votes, key=votes.get)
    return out


def camera_distance(tree_dir: Path, fruits: dict[int, dict]) -> float:
    """The median depth of the tree's own fruit in the middle frame's camera, rounded to 0.1 m."""
    from scipy.spatial.transform import Rotation

    poses = list(csv.DictReader((tree_dir / "gt" / "poses.csv").open()))
    pose = poses[len(poses) // 2]
    rotation = Rotation.from_quat([float(pose[k]) for k in ("qx", "qy", "qz", "qw")]).as_matrix()
    t = np.array([float(pose[k]) for k in ("tx", "ty", "tz")])
    own = np.array([[float(f["x"]), float(f["y"]), float(f["z"])] for f in fruits.values()
                    if f["row"] == "target" and f["kind"] == "fruit"])
    depth = (own @ rotation.T + t)[:, 2]
    return round(float(np.median(depth[depth > 0])), 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--sample", type=int, default=20, help="fruit in a tree's caliper sample")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    rows, per_fruit = [], {"calipers": [], "camera distance": []}
    for path in args.runs:
        run = LoadedRun(path)
        views = run.count()
        for tree, view in views.items():
            tree_dir = run.dataset / tree
            fruits, boxes = truth_of(tree_dir)
            own = [f for f in fruits.values() if f["row"] == "target" and f["kind"] == "fruit"]
            counted_truth = [f for f in own if float(f["max_visible"]) >= 0.3]
            truth_mm = np.array([2000 * float(f["radius"]) for f in counted_truth])
            truth_kg = float(sphere_grams(truth_mm, HarvestConfig().density_g_cm3).sum() / 1000)
            sample = rng.choice([2000 * float(f["radius"]) for f in own], size=min(args.sample, len(own)), replace=False)
            matched = match_tracks(fruit_tracks(run.outputs[tree]).tracks, boxes)
            correction = view.correction
            placed = (correction.kept & correction.landmarks.localized & np.isfinite(correction.landmarks.sizes)
                      & (correction.landmarks.sizes > 0) & (correction.reasons != Reason.UNLOCALIZED))
            ids = correction.track_ids[placed]
            sources = {"calipers": (HarvestConfig(), {tree: list(sample)}),
                       "camera distance": (HarvestConfig(camera_distance_m=camera_distance(tree_dir, fruits)), {})}
            for name, (config, calipers) in sources.items():
                h = harvest({tree: view}, config, run.focal_lengths(), calipers)[tree]
                assert name != "calipers" or h.source == SOURCE_CALIPER_TREE
                errors = [d - 2000 * float(fruits[matched[int(t)]]["radius"])
                          for t, d in zip(ids.tolist(), h.diameters_mm) if int(t) in matched]
                per_fruit[name] += errors
                count = view.result.corrected
                rows.append((path.name, tree, name, len(errors), h.mean_mm, float(truth_mm.mean()), h.kg, truth_kg,
                             h.kg * len(counted_truth) / count if count else math.nan, count, len(counted_truth)))
    print("| run | tree | scale source | fruit matched | mean diameter mm | truth mm | error | kg | truth kg | "
          "kg error | kg error at the true count |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for run, tree, name, n, mean, truth, kg, tkg, kg_true_count, _count, _true_count in rows:
        print(f"| {run} | {tree} | {name} | {n} | {mean:.1f} | {truth:.1f} | {100 * (mean - truth) / truth:+.1f}% | "
              f"{kg:.2f} | {tkg:.2f} | {100 * (kg - tkg) / tkg:+.1f}% | {100 * (kg_true_count - tkg) / tkg:+.1f}% |")
    print()
    print("| scale source | fruit | median abs error mm | mean error mm | error sd mm | tree mean diameter error (mean abs) | "
          "kg error at the true count (mean abs) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, errors in per_fruit.items():
        e = np.array(errors)
        mine = [r for r in rows if r[2] == name]
        tree_err = np.mean([abs(100 * (r[4] - r[5]) / r[5]) for r in mine])
        kg_err = np.mean([abs(100 * (r[8] - r[7]) / r[7]) for r in mine])
        print(f"| {name} | {len(e)} | {np.median(np.abs(e)):.1f} | {e.mean():+.1f} | {e.std():.1f} | {tree_err:.1f}% | "
              f"{kg_err:.1f}% |")


if __name__ == "__main__":
    main()
