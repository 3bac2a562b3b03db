"""Which layers of the int8 network stay float32: its faithfulness to float32 on rendered frames and
its time. Each tree's int8 network is calibrated as a count calibrates it (the scale search's looks
at the chosen scale, ``Segmenter.set_sequence_scale``); it then runs on 8 frames that were not among
the probes, against float32 at the same scale: the share of float32's fruit pixels whose decision
flipped, and the blobs found. The time is the median of 3 passes over 12 frames, the variants
alternating (the machine drifts).

    python -m bench int8_layers TREE_FOLDER [TREE_FOLDER ...] [--variants none block1 ...]
                                [--row-steps 4 1]

A variant names the model's submodules kept float32, joined by "+" ("none": all int8; "model": the
model's own ``float_in_int8``). Each runs with every ``--row-steps``: the calibration's observers
reading every k-th row of an activation (``network.OBSERVED_ROW_STEP``; 1: all of them). On a CPU
with native bfloat16 the bfloat16 network is timed too: ``segment.precision = "fastest"`` runs it there.
Last, what a tree's segmentation costs in int8 (observers on every row, and on the kept share) and in
bfloat16 (float32 without it): its scale search on the probes, then a frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np

from fruitapp.core.config import preset
from fruitapp.run.stages import SCALE_PROBE_FRAMES
from fruitapp.segment import network
from fruitapp.segment.blobs import blobs_from_probability
from fruitapp.segment.infer import Segmenter, load_model, spread_sample
from fruitapp.segment.network import Network

SEGMENT = dataclasses.replace(preset("realtime").segment, precision="int8")  # the preset's, in int8 wherever it runs
KEPT_ROW_STEP = network.OBSERVED_ROW_STEP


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


def tree_costs(trees: list, precision: str) -> tuple[float, float, float]:
    """A tree's scale search (seconds, looks) and then a frame (ms), averaged over the trees, with
    the network in ``precision``: the search's looks are what calibrates int8. The first tree runs
    once untimed first, to warm the network up."""
    search = after = 0.0
    looks = 0
    for k, (probes, others) in enumerate([trees[0]] + trees):
        seg = Segmenter(load_model(SEGMENT.model).model, dataclasses.replace(SEGMENT, precision=precision))
        detect_at = seg._detect_at
        calls = []
        seg._detect_at = lambda *a, calls=calls, detect_at=detect_at, **kw: (calls.append(1), detect_at(*a, **kw))[1]
        started = time.perf_counter()
        seg.set_sequence_scale(probes, focal_px=None)
        searched = time.perf_counter() - started
        seg._detect_at = detect_at
        started = time.perf_counter()
        for image in others:
            seg.detect(image)
        if k:
            search, looks = search + searched, looks + len(calls)
            after += (time.perf_counter() - started) / len(others)
    n = len(trees)
    return search / n, looks / n, 1000 * after / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+", type=Path)
    parser.add_argument("--variants", nargs="+", default=["none", "block1", "block1+block2",
                                                         "score_fr+score_pool4+score_pool3"])
    parser.add_argument("--row-steps", nargs="+", type=int, default=[KEPT_ROW_STEP])
    args = parser.parse_args()
    print(f"{len(args.trees)} trees, {SEGMENT.threads} threads, torch {__import__('torch').__version__}\n")
    trees = [frames(tree) for tree in args.trees]
    rows: dict[str, tuple[float, int, int]] = {}
    timed: dict[str, Network] = {}  # each variant's network for the first tree, which the timing runs
    inputs: list[np.ndarray] = []
    named = [(f"{variant}, 1 row in {step}" if len(args.row_steps) > 1 else variant, variant, step)
             for variant in args.variants for step in args.row_steps]
    for name, variant, step in named:
        network.OBSERVED_ROW_STEP = step
        flipped = fruit = float_blobs = int8_blobs = 0
        for probes, others in trees:
            seg = segmenter(variant)
            scale, _ = seg.set_sequence_scale(probes, focal_px=None)
            timed.setdefault(name, seg.network)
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
        rows[name] = (100 * flipped / max(fruit, 1), float_blobs, int8_blobs)
    times: dict[str, list[float]] = {name: [] for name, _, _ in named}
    for _ in range(3):
        for name, _, _ in named:
            net = timed[name]
            started = time.perf_counter()
            for x in inputs:
                net.probability(x, x.shape[:2], int8=True)
            times[name].append(1000 * (time.perf_counter() - started) / len(inputs))
    height, width = inputs[0].shape[:2]
    print(f"| kept float32 | fruit pixels flipped % | blobs float32 | blobs int8 | int8 against float32 | "
          f"ms a {width}x{height} input |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name, (flip, fb, ib) in rows.items():
        print(f"| {name} | {flip:.2f} | {fb} | {ib} | {100 * (ib - fb) / max(fb, 1):+.2f}% | "
              f"{np.median(times[name]):.1f} |")
    net = timed[named[0][0]]  # what the scale search's looks cost: plain and observed float32
    passes = {"float32": (0, []), **{f"float32 with observers, 1 row in {step}": (step, []) for step in args.row_steps}}
    for _ in range(3):
        for step, spent in passes.values():
            network.OBSERVED_ROW_STEP = max(step, 1)
            started = time.perf_counter()
            for x in inputs:
                net.probability(x, x.shape[:2], observe=step > 0)
            spent.append(1000 * (time.perf_counter() - started) / len(inputs))
    print("\n" + ", ".join(f"{name}: {np.median(t):.1f} ms" for name, (_, t) in passes.items()) + " a look")
    network.OBSERVED_ROW_STEP = KEPT_ROW_STEP
    if network.native_bfloat16():  # what "fastest" picks here instead: a frame and a look cost the same
        bfloat16 = Network(load_model(SEGMENT.model).model, "bfloat16", SEGMENT.threads)
        bfloat16.probability(inputs[0], inputs[0].shape[:2])
        spent = []
        for _ in range(3):
            started = time.perf_counter()
            for x in inputs:
                bfloat16.probability(x, x.shape[:2])
            spent.append(1000 * (time.perf_counter() - started) / len(inputs))
        print(f"native bfloat16: {np.median(spent):.1f} ms a frame or a look")
    print("\nA tree (the model's own float32 layers):\n")
    print("| network | scale search s a tree | its looks | ms a frame after it | a tree of 60 frames s |")
    print("| --- | ---: | ---: | ---: | ---: |")
    steps = sorted({1, KEPT_ROW_STEP})
    other = "bfloat16" if network.native_bfloat16() else "float32"
    for label, precision, step in [(f"int8, observers on 1 row in {k}", "int8", k) for k in steps] + [(other, other, 1)]:
        network.OBSERVED_ROW_STEP = step
        search, looks, frame_ms = tree_costs(trees, precision)
        print(f"| {label} | {search:.2f} | {looks:.0f} | {frame_ms:.1f} | "
              f"{search + (60 - SCALE_PROBE_FRAMES) * frame_ms / 1000:.2f} |")
    network.OBSERVED_ROW_STEP = KEPT_ROW_STEP


if __name__ == "__main__":
    main()
