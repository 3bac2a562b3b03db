"""The automatic scale against misleading starts (a tag, sky, a sparse first stretch), rule by rule.

For each preset and seed, one rendered tree (480x360, 30 frames, as in ``tests/test_scale_decoys.py``)
is counted as rendered and with each misleading start (``fruitapp.synth.starts``), without SfM (the
tracker's count follows the scale). Each disturbed tree is also counted at the undisturbed tree's
scale, fixed: what its frames give when the start does not sway the scale. ``--rules`` picks the
search rules of ``bench.bench_scale.RULES`` (default: fruitapp's, ``now``).

    python -m bench scale_decoys [--presets day night] [--seeds 7 11 13] [--precision auto] [--rules now before]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import tempfile
from pathlib import Path

from bench.bench_scale import RULES, use_rule
from fruitapp.core.config import PipelineConfig
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.stages import detection_summary
from fruitapp.segment import network
from fruitapp.synth import preset, render_dataset
from fruitapp.synth.starts import STARTS, copy_with_start


def tracks(run: Path) -> dict[str, int]:
    with open(run / "counts.csv", newline="") as f:
        return {row["tree"]: int(row["uncorrected"]) for row in csv.DictReader(f)}


def scales(run: Path, trees) -> dict[str, float]:
    return {t: detection_summary(run / "trees" / t / "detections.npz").inference_scale for t in trees}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["day", "night"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[7, 11, 13])
    parser.add_argument("--precision", default="auto", choices=["auto", "float32", "bfloat16"])
    parser.add_argument("--rules", nargs="+", default=["now"], choices=sorted(RULES))
    args = parser.parse_args()
    base = PipelineConfig()
    config = dataclasses.replace(base, sfm=dataclasses.replace(base.sfm, enabled=False),
                                 segment=dataclasses.replace(base.segment, precision=args.precision))
    root = Path(tempfile.mkdtemp(prefix="bench-decoys-"))
    print(f"precision {network.resolve_precision(args.precision)}\n")
    print("| preset | seed | rule | start | scale | off the undisturbed scale | fruit tracks | "
          "at the undisturbed scale | count off |")
    print("| --- | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: |")
    worst: dict[str, list[float]] = {rule: [0.0, 0.0] for rule in args.rules}
    for name in args.presets:
        for seed in args.seeds:
            dataset = root / f"{name}{seed}"
            render_dataset(dataset / "rendered", preset(name, width=480, height=360), trees=1, frames=30, seed=seed)
            source = dataset / "rendered" / "tree_01"
            copy_with_start(source, dataset / "trees" / "clean", None)
            for start, edit in STARTS.items():
                copy_with_start(source, dataset / "trees" / start, edit)
            for rule in args.rules:
                use_rule(rule)
                auto = dataset / f"auto-{rule}"
                count_dataset(dataset / "trees", auto, config)
                chosen, counted = scales(auto, ["clean", *STARTS]), tracks(auto)
                side = int(round(480 * chosen["clean"]))
                fixed = dataclasses.replace(config, segment=dataclasses.replace(
                    config.segment, fruit_radius_px=0, min_side=side, max_side=side))
                count_dataset(dataset / "trees", dataset / f"fixed-{rule}", fixed, trees=list(STARTS))
                expected = tracks(dataset / f"fixed-{rule}")
                print(f"| {name} | {seed} | {rule} | clean | {chosen['clean']:.3f} | | {counted['clean']} | | |")
                for start in STARTS:
                    scale_off = 100 * (chosen[start] / chosen["clean"] - 1)
                    count_off = 100 * (counted[start] / expected[start] - 1)
                    worst[rule] = [max(worst[rule][0], abs(scale_off)), max(worst[rule][1], abs(count_off))]
                    print(f"| {name} | {seed} | {rule} | {start} | {chosen[start]:.3f} | {scale_off:+.1f}% | "
                          f"{counted[start]} | {expected[start]} | {count_off:+.1f}% |", flush=True)
    for rule, (scale_off, count_off) in worst.items():
        print(f"\n{rule}: largest scale off {scale_off:.1f}%, largest count off {count_off:.1f}%")


if __name__ == "__main__":
    main()
