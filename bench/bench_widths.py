"""Network speed by width multiplier, stem and arithmetic: frames per second of the fruit probability map (network and
upsampling, no blobs) for 1280x960 frames at several inference sizes. Speed does not depend on the
weights, so untrained networks are timed; accuracy per width is in ``python -m bench segment``.

    python -m bench widths [--widths 0.125 0.25 0.5] [--stems vgg strided] [--precision float32 bfloat16]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from bench.common import per_call_ms
from fruitapp.core.config import SegmentConfig
from fruitapp.segment.infer import Segmenter
from fruitapp.segment.model import FCN8s, parameter_count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--widths", type=float, nargs="+", default=[0.125, 0.25, 0.5])
    parser.add_argument("--max-side", type=int, nargs="+", default=[1280, 960, 640])
    parser.add_argument("--stems", nargs="+", default=["vgg", "strided"])
    parser.add_argument("--precision", nargs="+", default=["float32", "bfloat16"])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    frame = np.random.default_rng(0).integers(0, 256, (960, 1280, 3), dtype=np.uint8)
    print(f"torch {torch.__version__}, 2 threads\n")
    print("| width | stem | precision | params | size on disk | " + " | ".join(f"{m} px: frames/s" for m in args.max_side) + " |")
    print("| ---: | --- | --- | ---: | ---: |" + " ---: |" * len(args.max_side))
    for width, stem, precision in [(w, s, p) for w in args.widths for s in args.stems for p in args.precision]:
        torch.manual_seed(0)
        model = FCN8s(width=width, stem=stem)
        cells = []
        for max_side in args.max_side:
            segmenter = Segmenter(model, SegmentConfig(max_side=max_side, threads=2, precision=precision))
            ms = per_call_ms(lambda segmenter=segmenter: segmenter.probability(frame), args.repeats, reduce=np.mean)
            cells.append(f"{1000 / ms:.1f}")
        params = parameter_count(model)
        print(f"| {width} | {stem} | {precision} | {params / 1e6:.2f} M | {params * 4 / 1e6:.1f} MB | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
