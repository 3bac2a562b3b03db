"""Throughput in trees per minute on a Dask LocalCluster with 1 and 2 workers (this machine has 2 cores),
and the per-tree cost by stage, for docs/SCALING.md.

    python bench/bench_batch.py [--trees 6] [--frames 30] [--size 800x600]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from fruitapp.run.batch import count_dataset_distributed
from fruitapp.core.config import PipelineConfig, SegmentConfig
from fruitapp.synth import preset, render_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trees", type=int, default=6)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--size", default="800x600")
    args = parser.parse_args()
    width, height = (int(x) for x in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "orchard"
        render_dataset(data, preset("day", width=width, height=height), trees=args.trees, frames=args.frames, seed=21)
        print(f"{args.trees} day trees x {args.frames} frames at {args.size}\n")
        print("| workers | torch threads per worker | seconds | trees per minute |")
        print("| ---: | ---: | ---: | ---: |")
        stage_seconds: dict[str, list[float]] = {}
        for workers, threads in ((1, 2), (2, 1)):
            config = PipelineConfig(segment=SegmentConfig(threads=threads))
            start = time.perf_counter()
            count_dataset_distributed(data, Path(tmp) / f"run{workers}", config, workers=workers)
            seconds = time.perf_counter() - start
            print(f"| {workers} | {threads} | {seconds:.0f} | {60 * args.trees / seconds:.2f} |", flush=True)
            if workers == 1:
                for marker in (Path(tmp) / "run1" / "trees").glob("*/*.done.json"):
                    stage_seconds.setdefault(marker.name.split(".")[0], []).append(json.loads(marker.read_text())["seconds"])
        print("\nPer tree, one worker with 2 threads (seconds, mean over trees):\n")
        print("| stage | seconds per tree | seconds per frame |")
        print("| --- | ---: | ---: |")
        for stage, values in stage_seconds.items():
            mean = sum(values) / len(values)
            print(f"| {stage} | {mean:.1f} | {mean / args.frames:.3f} |")


if __name__ == "__main__":
    main()
