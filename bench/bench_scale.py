"""The automatic inference scale on rendered orchards: the scale each tree chose and its corrected
count, against the same trees counted at one fixed scale chosen by hand.

    python -m bench scale DATASET [DATASET ...] [--fixed-scale 1.0] [--rule now|before] [--runs DIR]

Each dataset is counted twice with the default config (shipped model): once as it is (automatic
scale) and once with ``segment.fruit_radius_px = 0`` and the frames resized to ``--fixed-scale``
(1.0: the frames as filmed). Prints a markdown table per tree and the totals per dataset. ``--rule
before`` searches for the automatic scale with the looser rule of ``RULES``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import tempfile
from pathlib import Path

from fruitapp.core.config import PipelineConfig
from fruitapp.inputs.datasets import open_dataset
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.stages import detection_summary
from fruitapp.segment import infer

RULES = {"before": (1.05, float("inf")), "now": (infer.AUTO_SCALE_STEP, infer.OUTLIER_IMAGE_RATIO)}
"""The automatic scale's search rules: ``now`` (fruitapp's) stops within 3% of the scale the fruit ask
for, and a probe frame whose blobs run far larger than the others' is left out of the measure
(``AUTO_SCALE_STEP``, ``OUTLIER_IMAGE_RATIO``); ``before`` stops within 5% and measures every probe."""


def use_rule(name: str) -> None:
    infer.AUTO_SCALE_STEP, infer.OUTLIER_IMAGE_RATIO = RULES[name]


def corrected(run: Path) -> dict[str, int]:
    with open(run / "counts.csv", newline="") as f:
        return {row["tree"]: int(row["corrected"]) for row in csv.DictReader(f)}


def fixed_config(dataset: Path, scale: float) -> PipelineConfig:
    width, height = open_dataset(dataset).sequences[0].open().first_frame().image.shape[1::-1]
    side = int(round(max(width, height) * scale))
    base = PipelineConfig()
    return dataclasses.replace(base, segment=dataclasses.replace(base.segment, fruit_radius_px=0, min_side=side,
                                                                 max_side=side))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="+", type=Path)
    parser.add_argument("--fixed-scale", type=float, default=1.0)
    parser.add_argument("--runs", type=Path, default=None, help="run folders (default: a temporary folder)")
    parser.add_argument("--rule", choices=sorted(RULES), default="now", help="the automatic scale's search rule")
    args = parser.parse_args()
    use_rule(args.rule)
    runs = args.runs or Path(tempfile.mkdtemp(prefix="bench-scale-"))
    print(f"| dataset | tree | truth | auto scale | auto count | count at {args.fixed_scale:g} |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    totals = []
    for dataset in args.datasets:
        truth = open_dataset(dataset).ground_truth
        auto_run, fixed_run = runs / f"{dataset.name}-auto-{args.rule}", runs / f"{dataset.name}-fixed"
        count_dataset(dataset, auto_run)
        count_dataset(dataset, fixed_run, fixed_config(dataset, args.fixed_scale))
        auto, fixed = corrected(auto_run), corrected(fixed_run)
        for tree in auto:
            scale = detection_summary(auto_run / "trees" / tree / "detections.npz").inference_scale
            print(f"| {dataset.name} | {tree} | {truth.get(tree, '')} | {scale:.2f} | {auto[tree]} | {fixed[tree]} |")
        known = [t for t in auto if t in truth]
        totals.append((dataset.name, sum(truth[t] for t in known), sum(auto[t] for t in known),
                       sum(fixed[t] for t in known), sum(abs(auto[t] - truth[t]) for t in known),
                       sum(abs(fixed[t] - truth[t]) for t in known)))
    print()
    print(f"| dataset | truth | auto (total, L1) | at {args.fixed_scale:g} (total, L1) |")
    print("| --- | ---: | ---: | ---: |")
    for name, true, auto_total, fixed_total, auto_l1, fixed_l1 in totals:
        print(f"| {name} | {true} | {auto_total} ({auto_total / true - 1:+.1%}), {auto_l1} | "
              f"{fixed_total} ({fixed_total / true - 1:+.1%}), {fixed_l1} |")


if __name__ == "__main__":
    main()
