"""Network speed by width multiplier, stem and arithmetic: frames per second of the fruit probability map (network and
upsampling, no blobs) for 1280x960 frames at several inference sizes. Speed does not depend on the
weights, so untrained networks are timed; accuracy per width is in bench/bench_segment.py.

    python bench/bench_widths.py [--widths 0.125 0.25 0.5] [--stems vgg strided] [--precision float32 bfloat16]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fruitapp.core.config import SegmentConfig  # noqa: E402
from fruitapp.segment.infer import Segmenter  # noqa: E402
from fruitapp.segment.model import FCN8s, parameter_count  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--widths", type=float, nargs="+", default=[0.125, 0.25, 0.5])
    parser.add_argument("--max-side", type=int, nargs="+", default=[1280, 960, 640])
    parser.add_argument("--stems", nargs="+", default=["vgg", "strided"])
    parser.add_argument("--precision", nargs="+", default=["float32", "bfloat16"])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    frame = np.random.default_rng(0).integers(0, 256, (960, 1280, 3), dtype=np.uint8)
    print(f"Width benchmark, {datetime.date.today()}, {platform.node()}: {os.cpu_count()} CPUs, torch "
          f"{torch.__version__}, 2 threads. Command: python bench/bench_widths.py {' '.join(sys.argv[1:])}\n")
    print("| width | stem | precision | params | size on disk | " + " | ".join(f"{m} px: frames/s" for m in args.max_side) + " |")
    print("| ---: | --- | --- | ---: | ---: |" + " ---: |" * len(args.max_side))
    for width, stem, precision in [(w, s, p) for w in args.widths for s in args.stems for p in args.precision]:
        torch.manual_seed(0)
        model = FCN8s(width=width, stem=stem)
        cells = []
        for max_side in args.max_side:
            segmenter = Segmenter(model, SegmentConfig(max_side=max_side, threads=2, precision=precision))
            segmenter.probability(frame)
            started = time.perf_counter()
            for _ in range(args.repeats):
                segmenter.probability(frame)
            cells.append(f"{args.repeats / (time.perf_counter() - started):.1f}")
        params = parameter_count(model)
        print(f"| {width} | {stem} | {precision} | {params / 1e6:.2f} M | {params * 4 / 1e6:.1f} MB | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
