"""Throughput in trees per minute on a Dask LocalCluster with 1 and 2 workers (torch threads split
between them), and the per-tree cost by stage.

    python -m bench batch [--trees 6] [--frames 30] [--size 800x600]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from bench.common import size, stage_seconds, stopwatch
from fruitapp.core.config import PipelineConfig, SegmentConfig
from fruitapp.run.batch import count_dataset_distributed
from fruitapp.synth import preset, render_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trees", type=int, default=6)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--size", default="800x600")
    args = parser.parse_args()
    width, height = size(args.size)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "orchard"
        render_dataset(data, preset("day", width=width, height=height), trees=args.trees, frames=args.frames, seed=21)
        print(f"{args.trees} day trees x {args.frames} frames at {args.size}\n")
        print("| workers | torch threads per worker | seconds | trees per minute |")
        print("| ---: | ---: | ---: | ---: |")
        for workers, threads in ((1, 2), (2, 1)):
            config = PipelineConfig(segment=SegmentConfig(threads=threads))
            with stopwatch() as watch:
                count_dataset_distributed(data, Path(tmp) / f"run{workers}", config, workers=workers)
            print(f"| {workers} | {threads} | {watch.seconds:.0f} | {60 * args.trees / watch.seconds:.2f} |", flush=True)
        print("\nPer tree, one worker with 2 threads (seconds, mean over trees):\n")
        print("| stage | seconds per tree | seconds per frame |")
        print("| --- | ---: | ---: |")
        for stage, mean in stage_seconds(Path(tmp) / "run1", reduce=statistics.mean).items():
            print(f"| {stage} | {mean:.1f} | {mean / args.frames:.3f} |")


if __name__ == "__main__":
    main()
