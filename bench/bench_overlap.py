"""Overlapped counting against one tree after the other, with torch's OpenMP threads waiting
passively or spinning: the wall and CPU seconds of whole counts, each in a fresh process (the
OpenMP wait policy is read once, when torch loads).

    python -m bench overlap [--preset day] [--trees 3] [--frames 30] [--parallax 0.03] [--repeats 2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.common import child_json, rendered_orchard, with_omp_policy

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
    data = rendered_orchard(args.work, args.preset, args.size, args.trees, args.frames, args.seed)
    print(f"{args.trees} {args.preset} trees of {args.frames} frames at {args.size}, SfM keyframe parallax "
          f"{args.parallax:g}; each count a fresh process\n")
    print("| counting | wall s | CPU s | frames/s | corrected counts |")
    print("| --- | --- | --- | --- | --- |")
    for label, overlap, policy in MODES:
        env = with_omp_policy(policy)
        runs = []
        for _ in range(args.repeats):
            runs.append(child_json(CHILD, data, args.work / "run", args.parallax, "1" if overlap else "0", env=env))
        frames = args.trees * args.frames
        walls = ", ".join(f"{r['wall']:.1f}" for r in runs)
        cpus = ", ".join(f"{r['cpu']:.1f}" for r in runs)
        rates = ", ".join(f"{frames / r['wall']:.2f}" for r in runs)
        print(f"| {label} | {walls} | {cpus} | {rates} | {runs[0]['counts']} |", flush=True)


if __name__ == "__main__":
    main()
