"""How the landmark-aided pass's settings were chosen: each setting tried on the validation orchards
(sparse and dense trees), the pass re-run in memory over the cached stages, each count judged fruit
by fruit as ``bench fruit_errors`` judges it (the first row of each preset: the 2D tracks, no pass).

    python -m bench aided [--work DIR] [--presets day night] [--seeds 11] [--trees 4] [--dense-trees 3]
        [--try "FRUIT_SETTINGS | RULES" ...]

A try is ``fruit`` settings, then after ``|`` counting rules, each ``NAME=VALUE`` separated by commas
(``"reach=0.8 | separate_distance=1.0"``); ``2D`` instead of fruit settings counts without the pass.
The defaults were chosen on these tables: the fewest mistakes over the sparse and dense trees, day
and night together, to within 1% (a change that saves fewer is not taken).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from bench.bench_fruit_errors import WORK, _row, judge_loaded, render
from bench.common import changed
from fruitapp.core.config import FruitConfig
from fruitapp.core.types import CameraIntrinsics
from fruitapp.inputs.datasets import open_dataset
from fruitapp.metrics.fruits import FruitErrors
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.session import LoadedRun
from fruitapp.run.stages import DEFAULT_STAGES, FRUIT, Pipeline
from fruitapp.sfm.aided import aided_tracks

DEFAULT_TRIES = ["2D |", "|", "reach=0.6 |", "reach=1.0 |", "min_seen=2 |", "min_seen=6 |", "gap=3 |", "gap=15 |",
                 "max_error=0.3 |", "max_error=1.0 |", "count_bridged=True |", "outside=0 |", "outside=1.5 |",
                 "outside=2.0 |", "outside=2.5 |", "| separate_distance=1.0", "| separate_distance=1.5"]


def judge(data: Path, run: Path, fruit: FruitConfig | None, rules: list[str]) -> tuple[FruitErrors, list[float], float]:
    """One run counted with the pass at ``fruit`` (None: without it) and the rules changed by ``rules``."""
    loaded = LoadedRun(run, Pipeline(tuple(s for s in DEFAULT_STAGES if s.name != FRUIT)))
    dataset = open_dataset(data)
    seconds = 0.0
    for tree, outputs in loaded.outputs.items():
        if fruit is not None:
            detections = outputs["detections"]
            camera = dataset.sequence(tree).camera or CameraIntrinsics.guess(*detections.image_size)
            started = time.perf_counter()
            outputs.set(FRUIT, aided_tracks(outputs["tracks"], outputs["landmarks"], detections, outputs["sfm"].full(),
                                            camera, fruit))
            seconds += time.perf_counter() - started
    total, errors_pct = judge_loaded(data, loaded, changed(loaded.config.correct, rules))
    return total, errors_pct, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=WORK)
    parser.add_argument("--presets", nargs="+", default=["day", "night"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[11])
    parser.add_argument("--trees", type=int, default=4)
    parser.add_argument("--dense-trees", type=int, default=3)
    parser.add_argument("--try", dest="tries", action="append", default=[], metavar='"FRUIT | RULES"')
    args = parser.parse_args()
    tries = args.tries or DEFAULT_TRIES
    print(f"Rendered orchards: {args.trees} sparse trees (40 frames at 800x600) and {args.dense_trees} dense "
          f"trees (40 frames at 1280x960) per preset, seeds {' '.join(map(str, args.seeds))}; the shipped model and "
          "the counting rules as they are. Settings: `fruit` settings | counting rules changed (fruit.* defaults: "
          f"{', '.join(f'{k}={v}' for k, v in dataclasses.asdict(FruitConfig()).items())}). Seconds: the pass alone, "
          "summed over the trees.\n")
    print("| preset, settings | truth | counted | error | per-tree error mean / std | distinct | extra (cut in two / "
          "lost and found) | not in truth / no fruit / other tree | missed (too short / rules / joined into a "
          "neighbour / never tracked) | mistakes |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for preset in args.presets:
        runs = []
        for seed in args.seeds:
            for kind, trees, size in (("trees", args.trees, "800x600"), ("dense", args.dense_trees, "1280x960")):
                data = render(args.work, preset, kind, seed, trees, 40, size)
                run = args.work / "runs" / data.name
                count_dataset(data, run)
                runs.append((data, run))
        for text in tries:
            settings, _, rules = (part.strip() for part in text.partition("|"))
            fruit = None if settings == "2D" else changed(FruitConfig(), [s.strip() for s in settings.split(",") if s.strip()])
            rule_list = [s.strip() for s in rules.split(",") if s.strip()]
            total, per_tree, seconds = FruitErrors(), [], 0.0
            for data, run in runs:
                found, errors, spent = judge(data, run, fruit, rule_list)
                total, seconds = total + found, seconds + spent
                per_tree.extend(errors)
            label = "no pass (2D tracks)" if fruit is None else (settings or "as they are")
            print(_row(f"{preset}, {label}{' | ' + rules if rules else ''} ({seconds:.1f} s)", total, per_tree),
                  flush=True)


if __name__ == "__main__":
    main()
