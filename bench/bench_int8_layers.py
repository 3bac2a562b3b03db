"""Which layers of the int8 network stay float32: its faithfulness to float32 on rendered frames and
its time. Each tree's int8 network is calibrated as a count calibrates it (the scale search's looks
at the chosen scale, ``Segmenter.set_sequence_scale``); it then runs on 8 frames that were not among
the probes, against float32 at the same scale: the share of float32's fruit pixels whose decision
flipped, and the blobs found. The time is the median of 3 passes over 12 frames, the variants
alternating (the machine drifts).

    python bench/bench_int8_layers.py TREE_FOLDER [TREE_FOLDER ...] [--variants none block1 ...]

A variant names the model's submodules kept float32, joined by "+" ("none": all int8; "model": the
model's own ``float_in_int8``).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fruitapp.config import preset  # noqa: E402
from fruitapp.segment.blobs import blobs_from_probability  # noqa: E402
from fruitapp.segment.infer import Segmenter, load_model, spread_sample  # noqa: E402
from fruitapp.segment.network import Network  # noqa: E402
from fruitapp.stages import SCALE_PROBE_FRAMES  # noqa: E402

SEGMENT = preset("realtime").segment


def segmenter(variant: str) -> Segmenter:
    model = load_model(SEGMENT.model).model
    if variant != "model":
        kept = () if variant == "none" else tuple(variant.split("+"))
        model.float_in_int8 = kept
    return Segmenter(model, SEGMENT)


def frames(tree: Path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    files = sorted((tree / "frames").iterdir())
    picked = spread_sample(range(len(files)), SCALE_PROBE_FRAMES)
    others = [i for i in range(1, len(files), 6) if i not in picked][:8]
    return [cv2.imread(str(files[i])) for i in picked], [cv2.imread(str(files[i])) for i in others]


def blobs(prob: np.ndarray, threshold: float) -> int:
    return len(blobs_from_probability(prob, threshold=threshold, min_area_px=SEGMENT.min_area_px,
                                      split_touching=SEGMENT.split_touching, min_radius_px=SEGMENT.min_radius_px))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+", type=Path)
    parser.add_argument("--variants", nargs="+", default=["none", "block1", "block1+block2",
                                                         "score_fr+score_pool4+score_pool3"])
    args = parser.parse_args()
    print(f"int8 layers, {datetime.date.today()}, {platform.node()}: {os.cpu_count()} CPUs, {SEGMENT.threads} "
          f"threads, torch {__import__('torch').__version__}")
    print(f"Command: python bench/bench_int8_layers.py {' '.join(sys.argv[1:])}\n")
    trees = [frames(tree) for tree in args.trees]
    rows: dict[str, tuple[float, int, int]] = {}
    timed: dict[str, Network] = {}  # each variant's network for the first tree, which the timing runs
    inputs: list[np.ndarray] = []
    for variant in args.variants:
        flipped = fruit = float_blobs = int8_blobs = 0
        for probes, others in trees:
            seg = segmenter(variant)
            scale, _ = seg.set_sequence_scale(probes, focal_px=None)
            timed.setdefault(variant, seg.network)
            if not inputs:
                inputs = [seg._resized(image, scale) for image in probes]
            for image in others:
                small = seg._resized(image, scale)
                p_float = seg.network.probability(small, small.shape[:2])
                p_int8 = seg.network.probability(small, small.shape[:2], int8=True)
                flipped += int(((p_float > seg.threshold) != (p_int8 > seg.threshold)).sum())
                fruit += int((p_float > seg.threshold).sum())
                float_blobs += blobs(p_float, seg.threshold)
                int8_blobs += blobs(p_int8, seg.threshold)
        rows[variant] = (100 * flipped / max(fruit, 1), float_blobs, int8_blobs)
    times: dict[str, list[float]] = {v: [] for v in args.variants}
    for _ in range(3):
        for variant in args.variants:
            net = timed[variant]
            started = time.perf_counter()
            for x in inputs:
                net.probability(x, x.shape[:2], int8=True)
            times[variant].append(1000 * (time.perf_counter() - started) / len(inputs))
    height, width = inputs[0].shape[:2]
    print(f"| kept float32 | fruit pixels flipped % | blobs float32 | blobs int8 | int8 against float32 | "
          f"ms a {width}x{height} input |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for variant, (flip, fb, ib) in rows.items():
        print(f"| {variant} | {flip:.2f} | {fb} | {ib} | {100 * (ib - fb) / max(fb, 1):+.2f}% | "
              f"{np.median(times[variant]):.1f} |")
    net = timed[args.variants[0]]  # what the scale search's looks cost: plain and observed float32
    passes = {"float32": [], "float32 with observers": []}
    for _ in range(3):
        for name in passes:
            started = time.perf_counter()
            for x in inputs:
                net.probability(x, x.shape[:2], observe=name != "float32")
            passes[name].append(1000 * (time.perf_counter() - started) / len(inputs))
    print("\n" + ", ".join(f"{name}: {np.median(t):.1f} ms" for name, t in passes.items()) + " a look")


if __name__ == "__main__":
    main()
