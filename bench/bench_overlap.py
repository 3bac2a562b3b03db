"""Overlapped counting against one tree after the other, with torch's OpenMP threads waiting
passively or spinning: the wall and CPU seconds of whole counts, each in a fresh process (the
OpenMP wait policy is read once, when torch loads).

    python bench/bench_overlap.py [--preset day] [--trees 3] [--frames 30] [--parallax 0.03] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

CHILD = """
import dataclasses, json, shutil, sys, time
from pathlib import Path
from fruitapp.core.config import PipelineConfig
from fruitapp.run.pipeline import count_dataset
data, run, parallax, overlap = Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3]), sys.argv[4] == "1"
shutil.rmtree(run, ignore_errors=True)
config = PipelineConfig()
config = dataclasses.replace(config, sfm=dataclasses.replace(config.sfm, keyframe_parallax=parallax))
started, cpu = time.perf_counter(), time.process_time()
results = count_dataset(data, run, config, overlap=overlap)
print(json.dumps({"wall": time.perf_counter() - started, "cpu": time.process_time() - cpu,
                  "counts": [r.corrected for r in results]}))
"""

MODES = (("one tree after the other", False, None), ("the same, passive OpenMP waits", False, "PASSIVE"),
         ("overlapped, passive waits", True, "PASSIVE"), ("overlapped, torch's default waits", True, None))


def with_omp_policy(policy: str | None) -> dict[str, str]:
    """This process's environment with ``OMP_WAIT_POLICY`` set to ``policy`` (None: torch's default)."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if policy:
        env["OMP_WAIT_POLICY"] = policy
    return env


def rendered_orchard(args: argparse.Namespace) -> Path:
    """The benchmark's rendered trees (``--preset --size --trees --frames --seed``) under ``--work``."""
    from fruitapp.synth import preset, render_dataset

    width, height = (int(x) for x in args.size.split("x"))
    data = args.work / f"{args.preset}_{args.size}_{args.frames}_{args.seed}"
    render_dataset(data, preset(args.preset, width=width, height=height), trees=args.trees, frames=args.frames,
                   seed=args.seed)
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="day")
    parser.add_argument("--trees", type=int, default=3)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--size", default="1280x960")
    parser.add_argument("--parallax", type=float, default=0.03)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=52)
    parser.add_argument("--work", type=Path, default=Path("/tmp/fruitapp-bench-overlap"))
    args = parser.parse_args()
    data = rendered_orchard(args)
    print(f"{args.trees} {args.preset} trees of {args.frames} frames at {args.size}, SfM keyframe parallax "
          f"{args.parallax:g}; each count a fresh process\n")
    print("| counting | wall s | CPU s | frames/s | corrected counts |")
    print("| --- | --- | --- | --- | --- |")
    for label, overlap, policy in MODES:
        env = with_omp_policy(policy)
        runs = []
        for _ in range(args.repeats):
            out = subprocess.run([sys.executable, "-c", CHILD, str(data), str(args.work / "run"), str(args.parallax),
                                  "1" if overlap else "0"], env=env, capture_output=True, text=True, check=True)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        frames = args.trees * args.frames
        walls = ", ".join(f"{r['wall']:.1f}" for r in runs)
        cpus = ", ".join(f"{r['cpu']:.1f}" for r in runs)
        rates = ", ".join(f"{frames / r['wall']:.2f}" for r in runs)
        print(f"| {label} | {walls} | {cpus} | {rates} | {runs[0]['counts']} |", flush=True)


if __name__ == "__main__":
    main()
