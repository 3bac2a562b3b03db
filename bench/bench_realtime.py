"""Frames per second of a whole count on this machine, per preset and frames per tree, with the
stage breakdown, for SfM settings from every frame to keyframes on smaller images; how far the
counts and the fruit positions move against every-frame SfM, and how far the fruit lie from the
renderer's truth.

    python -m bench realtime [--presets day night] [--size 1280x960] [--trees 3] [--frames 30 60]
                             [--settings every again serial keys keys800 fallback] [--seeds 52]

Every setting counts the rendered orchard from scratch (a fresh run folder, in this process: the
first count also pays the imports and the model load), so frames/s is the count's wall time, with
the overlap of one tree's SfM and the next tree's segmentation. ``again`` repeats ``every``: how far
two identical counts differ is the floor any comparison stands on (COLMAP's threads do not give the
same model twice). ``fallback`` forces the whole-image retry on every tree, to show what it costs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as `fruitapp count` sets it for an overlapped count
from bench.common import fit_similarity, label_tracks, rendered_orchard, stage_seconds, stopwatch  # noqa: E402
from fruitapp.core.atomic import load_npz  # noqa: E402
from fruitapp.core.config import PipelineConfig  # noqa: E402
from fruitapp.core.config import preset as config_preset  # noqa: E402
from fruitapp.core.types import Landmarks, SequenceTracks  # noqa: E402
from fruitapp.metrics.mot import read_mot  # noqa: E402
from fruitapp.run.pipeline import count_dataset  # noqa: E402
from fruitapp.synth import preset  # noqa: E402


def sfm_setting(config: PipelineConfig, **changes) -> PipelineConfig:
    return dataclasses.replace(config, sfm=dataclasses.replace(config.sfm, **changes))


def setting_config(changes: dict) -> PipelineConfig:
    """A setting's config: ``changes`` to the default SfM section, or to a preset's (``"preset"``),
    with optional segment section changes (``"segment"``)."""
    changes = dict(changes)
    config = config_preset(changes.pop("preset", "default"))
    config = dataclasses.replace(config, segment=dataclasses.replace(config.segment, **changes.pop("segment", {})))
    return sfm_setting(config, **changes)


SETTINGS = {
    "every": ("every frame", {}, True),
    "again": ("every frame, again", {}, True),
    "serial": ("every frame, no overlap", {}, False),
    "keys": ("keyframes 0.03", {"keyframe_parallax": 0.03}, True),
    "keys02": ("keyframes 0.02", {"keyframe_parallax": 0.02}, True),
    "keys04": ("keyframes 0.04", {"keyframe_parallax": 0.04}, True),
    "keys05": ("keyframes 0.05", {"keyframe_parallax": 0.05}, True),
    "realtime": ("--preset realtime", {"preset": "realtime"}, True),
    "realtime_area": ("--preset realtime, shrunk by pixel areas", {"preset": "realtime", "segment": {"linear_shrink": False}},
                      True),
    "realtime_float32": ("--preset realtime, network in float32", {"preset": "realtime", "segment": {"precision": "float32"}},
                         True),
    "realtime_full_search": ("--preset realtime, the scale searched on every probe", {"preset": "realtime", "segment": {
        "scale_search_frames": 0}}, True),
    "realtime_bfloat16": ("--preset realtime, network in bfloat16", {"preset": "realtime", "segment": {
        "precision": "bfloat16"}}, True),
    "realtime_bfloat16_area": ("--preset realtime, network in bfloat16, shrunk by pixel areas", {
        "preset": "realtime", "segment": {"precision": "bfloat16", "linear_shrink": False}}, True),
    "realtime_no_end_retry": ("--preset realtime, no whole-image retry (the ends registered by KLT alone)", {
        "preset": "realtime", "min_registered_fraction": 0.0}, True),
    "realtime_every": ("--preset realtime's segmentation, every-frame SfM", {"preset": "realtime", "keyframe_parallax": 0.0},
                       True),
    "realtime_keys07": ("--preset realtime, keyframes at 7%", {"preset": "realtime", "keyframe_parallax": 0.07}, True),
    "realtime_overlap4": ("--preset realtime, keyframes matched with the next 4", {"preset": "realtime",
                                                                                   "sequential_overlap": 4}, True),
    "realtime_klt": ("--preset realtime, keyframes matched on KLT points", {"preset": "realtime", "features": "klt"}, True),
    "klt_every": ("every frame, matched on KLT points", {"features": "klt"}, True),
    "realtime1": ("--preset realtime, segmentation on 1 thread", {"preset": "realtime", "segment": {"threads": 1}}, True),
    "keys800": ("keyframes 0.03, SIFT at 800 px", {"keyframe_parallax": 0.03, "max_image_side": 800}, True),
    "fallback": ("every frame, whole-image retry forced", {"min_fruit_features": 10**9}, True),
    "fallback4096": ("every frame, whole-image retry forced, 4096 features",
                     {"min_fruit_features": 10**9, "whole_image_features": 4096}, True),
}
"""name -> (label, sfm changes or a preset (``setting_config``), overlap)."""


def fruit_positions(run: Path, data: Path, tree: str) -> dict[int, np.ndarray]:
    """truth fruit id -> the 3D position of the track on it (the longest one), in the model's frame."""
    tracks = SequenceTracks.from_arrays(load_npz(run / "trees" / tree / "tracks.npz")).tracks
    marks = Landmarks.from_arrays(load_npz(run / "trees" / tree / "landmarks.npz"))
    labels = label_tracks(tracks, read_mot(data / tree / "gt" / "mot_gt.txt"))
    where = {int(t): i for i, t in enumerate(marks.track_ids)}
    best: dict[int, tuple[int, np.ndarray]] = {}
    for track in tracks:
        fruit, i = labels[track.track_id], where.get(track.track_id)
        if not fruit or i is None or not np.isfinite(marks.positions_world[i]).all():
            continue
        if fruit not in best or len(track.frames) > best[fruit][0]:
            best[fruit] = (len(track.frames), marks.positions_world[i])
    return {fruit: xyz for fruit, (_, xyz) in best.items()}


def aligned_error(found: dict[int, np.ndarray], target: dict[int, np.ndarray]) -> np.ndarray:
    """Distances of the fruit in both, after the similarity that best lays ``found`` on ``target``."""
    common = sorted(set(found) & set(target))
    if len(common) < 4:
        return np.zeros(0)
    a, b = np.array([found[k] for k in common]), np.array([target[k] for k in common])
    s, r, t = fit_similarity(a, b)
    return np.linalg.norm(b - (s * a @ r.T + t), axis=1)


def truth_positions(data: Path, tree: str) -> dict[int, np.ndarray]:
    fruits = np.genfromtxt(data / tree / "gt" / "fruits.csv", delimiter=",", names=True, dtype=None, encoding=None)
    return {int(r["id"]): np.array([r["x"], r["y"], r["z"]], float) for r in np.atleast_1d(fruits)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["day", "night"])
    parser.add_argument("--size", default="1280x960")
    parser.add_argument("--trees", type=int, default=3)
    parser.add_argument("--frames", type=int, nargs="+", default=[30, 60], help="frames per tree (each value in turn)")
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[52], help="one orchard per preset, frames and seed")
    parser.add_argument("--work", type=Path, default=Path("/tmp/fruitapp-bench-realtime"))
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    print(f"{args.trees} rendered trees per preset, frames per tree and seed at {args.size}, seeds "
          f"{', '.join(map(str, args.seeds))}; each "
          "setting counted from scratch; frames/s = all frames / the count's wall time. Fruit error: median "
          "distance of each fruit's landmark from the renderer's after a similarity alignment, % of the canopy "
          "width; moved: the same against the first every-frame count. Count vs truth: the corrected total "
          "against the rendered ground truth, and the per-tree error's mean and std.\n")
    print("| orchard | SfM | frames/s | wall s | detections s | tracks s | sfm s | landmarks s | corrected counts | "
          "largest count change | total change | fruit error % | fruit moved % | count vs truth |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | --- |")
    for seed, name, per_tree in ((s, n, f) for s in args.seeds for n in args.presets for f in args.frames):
        data = rendered_orchard(args.work, name, args.size, args.trees, per_tree, seed)
        canopy = 2 * preset(name).canopy[0]
        base: dict[str, int] | None = None
        base_xyz: dict[str, dict[int, np.ndarray]] = {}
        for key in args.settings:
            label, changes, overlap = SETTINGS[key]
            run = args.work / f"run_{data.name}_{key}"
            shutil.rmtree(run, ignore_errors=True)
            with stopwatch() as watch:
                results = count_dataset(data, run, setting_config(changes), overlap=overlap)
            wall = watch.seconds
            counts = {r.tree: r.corrected for r in results}
            xyz = {tree: fruit_positions(run, data, tree) for tree in counts}
            if base is None:
                base, base_xyz = counts, xyz
            errors = np.concatenate([aligned_error(xyz[t], truth_positions(data, t)) for t in counts])
            moved = np.concatenate([aligned_error(xyz[t], base_xyz[t]) for t in counts])
            change = max(abs(counts[t] - base[t]) / max(base[t], 1) * 100 for t in counts)
            total = (sum(counts.values()) - sum(base.values())) / max(sum(base.values()), 1) * 100
            sec = stage_seconds(run)
            truth = [(r.corrected, r.ground_truth) for r in results if r.ground_truth]
            errors_pct = [100 * (c - g) / g for c, g in truth]
            versus = (f"{sum(c for c, _ in truth)} / {sum(g for _, g in truth)}, mean {np.mean(errors_pct):+.1f}% "
                      f"std {np.std(errors_pct, ddof=1) if len(truth) > 1 else 0:.1f}%" if truth else "-")
            print(f"| {name}, seed {seed}, {per_tree} frames a tree | {label} | {args.trees * per_tree / wall:.2f} | {wall:.1f} | "
                  f"{sec['detections']:.1f} | {sec['tracks']:.1f} | {sec['sfm']:.1f} | {sec['landmarks']:.1f} | "
                  f"{', '.join(str(counts[t]) for t in counts)} | {change:.1f}% | {total:+.1f}% | "
                  f"{100 * np.median(errors) / canopy:.2f} | {100 * np.median(moved) / canopy:.2f} | {versus} |", flush=True)


if __name__ == "__main__":
    main()
