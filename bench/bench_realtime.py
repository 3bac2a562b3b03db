"""Frames per second of a whole count on this machine, per preset and frame size, with the stage
breakdown: every-frame SfM against SfM on keyframes (``sfm.keyframe_parallax``), and how far the
counts move.

    python bench/bench_realtime.py [--presets day night] [--sizes 1280x960 640x480] [--trees 3] [--frames 30]
                                   [--parallax 0.03 0.05 0.08] [--seed 51]

Each orchard is rendered once and counted once with every-frame SfM (a cold start: the process's
first count, model load included); each keyframe setting then re-uses the cached detections and
tracks and re-runs SfM and the landmarks only, and its frames/s adds its own SfM and landmark
seconds to the first count's detection and tracking seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import time
from pathlib import Path

from bench_rows import stage_seconds

from fruitapp.config import PipelineConfig
from fruitapp.pipeline import count_dataset
from fruitapp.synth import preset, render_dataset


def with_parallax(config: PipelineConfig, parallax: float) -> PipelineConfig:
    return dataclasses.replace(config, sfm=dataclasses.replace(config.sfm, keyframe_parallax=parallax))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["day", "night"])
    parser.add_argument("--sizes", nargs="+", default=["1280x960", "640x480"])
    parser.add_argument("--trees", type=int, default=3)
    parser.add_argument("--frames", type=int, nargs="+", default=[30], help="frames per tree (each value in turn)")
    parser.add_argument("--parallax", nargs="+", type=float, default=[0.03, 0.05, 0.08])
    parser.add_argument("--seed", type=int, default=51)
    parser.add_argument("--work", type=Path, default=Path("/tmp/fruitapp-bench-realtime"))
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    print(f"{args.trees} rendered trees per preset, size and frames per tree, seed {args.seed}; frames/s = "
          "all frames / the count's seconds (stages summed, plus start-up)\n")
    print("| orchard | SfM on | frames/s | detections s | tracks s | sfm s | landmarks s | start-up s | "
          "SfM share | corrected counts | largest change against every frame |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |")
    for name, size, per_tree in ((n, z, f) for n in args.presets for f in args.frames for z in args.sizes):
        width, height = (int(x) for x in size.split("x"))
        data = args.work / f"{name}_{size}_{per_tree}_{args.seed}"
        render_dataset(data, preset(name, width=width, height=height), trees=args.trees, frames=per_tree,
                       seed=args.seed)
        frames = args.trees * per_tree
        base_run = args.work / f"run_{data.name}_every"
        shutil.rmtree(base_run, ignore_errors=True)
        started = time.perf_counter()
        base = {r.tree: r.corrected for r in count_dataset(data, base_run, PipelineConfig())}
        wall = time.perf_counter() - started
        s = stage_seconds(base_run)
        startup = max(wall - sum(s.values()), 0.0)
        rows = [("every frame", s, base)]
        for parallax in args.parallax:
            run = args.work / f"run_{data.name}_{parallax:g}"
            shutil.rmtree(run, ignore_errors=True)
            shutil.copytree(base_run, run)
            counts = {r.tree: r.corrected for r in count_dataset(data, run, with_parallax(PipelineConfig(), parallax))}
            keyed = stage_seconds(run)
            rows.append((f"keyframes, parallax {parallax:g}", {**s, "sfm": keyed["sfm"],
                                                               "landmarks": keyed["landmarks"]}, counts))
        for label, sec, counts in rows:
            total = sum(sec.values()) + startup
            change = max(abs(counts[t] - base[t]) / max(base[t], 1) * 100 for t in base)
            print(f"| {name} {size}, {per_tree} frames a tree | {label} | {frames / total:.2f} | "
                  f"{sec['detections']:.1f} | {sec['tracks']:.1f} | "
                  f"{sec['sfm']:.1f} | {sec['landmarks']:.1f} | {startup:.1f} | {sec['sfm'] / total:.0%} | "
                  f"{', '.join(str(counts[t]) for t in base)} | {change:.1f}% |", flush=True)


if __name__ == "__main__":
    main()
