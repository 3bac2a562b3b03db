"""Peak memory against sequence length: one rendered pass looped into sequences of 200, 1,000 and 2,000
frames (hard links, no extra disk), each counted by `fruitapp count` in its own process; the peak
resident memory of that process is reported. Frames are streamed, so the peak must not grow with the
length beyond the per-frame detections and tracks.

    python -m bench memory [--lengths 200 1000 2000] [--size 480x360] [--with-sfm]

Without --with-sfm the SfM stage is switched off (sfm.enabled = false): COLMAP's incremental mapping
of 2,000 frames takes hours on 2 cores, and its memory is COLMAP's own.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from bench.common import child_json, size, stopwatch
from fruitapp.synth import preset, render_dataset

CHILD = """
import json, resource, sys
from fruitapp.core.config import PipelineConfig
from fruitapp.run.pipeline import count_dataset
config = PipelineConfig.from_json(sys.argv[3])
count_dataset(sys.argv[1], sys.argv[2], config)
print(json.dumps({"peak_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=int, nargs="+", default=[200, 1000, 2000])
    parser.add_argument("--size", default="480x360")
    parser.add_argument("--with-sfm", action="store_true")
    args = parser.parse_args()
    width, height = size(args.size)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        render_dataset(tmp / "pass", preset("day", width=width, height=height), trees=1, frames=40, seed=5)
        source = sorted((tmp / "pass" / "tree_01" / "frames").glob("*.jpg"))
        from fruitapp.core.config import PipelineConfig, SegmentConfig, SfmConfig

        config = PipelineConfig(segment=SegmentConfig(min_side=0), sfm=SfmConfig(enabled=args.with_sfm))
        config_path = tmp / "config.json"
        config.to_json(config_path)
        print(f"one {args.size} day pass of 40 frames, looped; SfM {'on' if args.with_sfm else 'off'}\n")
        print("| frames | seconds | peak resident memory (MiB) |")
        print("| ---: | ---: | ---: |")
        for n in args.lengths:
            seq = tmp / f"row{n}" / "long" / "frames"
            seq.mkdir(parents=True)
            for k in range(n):
                os.link(source[k % len(source)], seq / f"frame_{k:05d}.jpg")
            (seq.parent / "camera.json").write_bytes((tmp / "pass" / "tree_01" / "camera.json").read_bytes())
            with stopwatch() as watch:
                peak = child_json(CHILD, tmp / f"row{n}", tmp / f"run{n}", config_path)["peak_kib"] / 1024
            print(f"| {n} | {watch.seconds:.0f} | {peak:.0f} |", flush=True)


if __name__ == "__main__":
    main()
