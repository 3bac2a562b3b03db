"""Each fruit counted once? The count of rendered orchards judged fruit by fruit against the
renderer's truth: true fruit counted, extra counts of a fruit already counted (seen beside it: cut in
two by a leaf; or later: lost and found again), counted things that are no fruit of the truth, and
the true fruit missed, by cause (only in tracks too short to count, rejected by a rule, joined into
a neighbouring fruit's count: a wrong join, never tracked).

    python -m bench fruit_errors [--work DIR] [--presets day night] [--seeds 21 22] [--trees 4]
        [--frames 40] [--size 800x600] [--kind trees|hard|row|dense] [--rules default|paper] [--set NAME=VALUE ...]
        [--try "NAME=VALUE ..." ...] [--model PATH] [--segment NAME=VALUE ...]

``--try`` (repeatable) adds a row per preset for each set of changed rules, beside the rules as
they are: how the settings were chosen, with the mistakes of each (extra counts, true fruit missed,
counted things that are no fruit of the truth or of another tree) summed in the last column.

``--kind hard`` renders denser foliage of smaller leaves (more fruit cut in two and hidden for
longer) passed at a faster walk (fewer frames for the same pass); ``--kind row`` one pass past
``--trees`` trees with trees.csv, each tree judged against its own fruit; ``--kind dense`` heavy trees
of 330-400 fruit in clusters of touching neighbours (190-280 of them in view), at 1280x960. The renders and their
stages are kept under ``--work``: a second call only re-counts. ``--model`` counts with another
segmentation model, ``--segment`` with segmentation settings changed (their runs kept apart, named
after the model's file and the settings). The settings were chosen on seeds 11-12
(validation, ``--try``); the results below are of seed 21.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from bench.common import changed, size
from fruitapp.core.config import PRESETS, CorrectConfig, PipelineConfig, SegmentConfig
from fruitapp.count.counting import fruit_tracks, track_fates
from fruitapp.metrics.fruits import SEEN_CLASSES, FruitErrors, fruit_errors, match_observations, peak_visibility
from fruitapp.metrics.mot import read_mot
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.session import LoadedRun
from fruitapp.synth import preset as synth_preset
from fruitapp.synth import render_dataset, render_row_dataset
from fruitapp.synth.dataset import read_truth

WORK = Path("/tmp/fruitapp-bench/fruit_errors")


def hard(p):
    """Denser foliage of smaller leaves: more fruit cut in two by a leaf, and hidden for longer."""
    return p.replace(clumps=int(p.clumps * 1.8), clump_size=tuple(0.75 * s for s in p.clump_size))


def dense(p):
    """A heavy tree: 330-400 fruit (190-280 in view) in clusters of touching neighbours (the orchards the
    project is judged on: denser trees than the sparse presets, at 1280x960)."""
    return p.replace(fruit_count=(330, 400), fruit_clusters=45)


def render(work: Path, preset: str, kind: str, seed: int, trees: int, frames: int, frame_size: str) -> Path:
    width, height = size(frame_size)
    p = synth_preset(preset, width=width, height=height)
    if kind == "hard":
        p, frames = hard(p), max(12, int(frames * 0.7))
    if kind == "dense":
        p = dense(p)
    data = work / f"{preset}_{kind}_{frame_size}_{frames}_{trees}_s{seed}"
    if kind == "row":
        render_row_dataset(data, p, trees=trees, frames=frames, seed=seed)
    else:
        render_dataset(data, p, trees=trees, frames=frames, seed=seed)
    return data


def judge(data: Path, run: Path, correct: CorrectConfig) -> tuple[FruitErrors, list[float]]:
    return judge_loaded(data, LoadedRun(run), correct)


def judge_loaded(data: Path, loaded: LoadedRun, correct: CorrectConfig) -> tuple[FruitErrors, list[float]]:
    """A loaded run of the renders in ``data`` counted with ``correct``, fruit by fruit: the breakdown
    summed over its trees, and each tree's error (% of its truth)."""
    views = loaded.count(correct)
    total, errors_pct = FruitErrors(), []
    for tree, view in views.items():
        unit = loaded.unit_of[tree]
        sequence = data / unit
        tracks = fruit_tracks(loaded.outputs[tree]).tracks
        mot = read_mot(sequence / "gt" / "mot_gt.txt")
        observations = match_observations(tracks, mot, loaded.config.input.frame_step)
        fates = track_fates(tracks, view)
        found = fruit_errors(tracks, fates, observations, read_truth(sequence),
                             tree=tree if unit != tree else None, visibility=peak_visibility(mot))
        total = total + found
        truth = view.result.ground_truth
        if truth:
            errors_pct.append(100.0 * (view.result.corrected - truth) / truth)
    return total, errors_pct


def _row(label: str, total: FruitErrors, per_tree: list[float]) -> str:
    t = max(total.truth, 1)

    def pct(n: int) -> str:
        return f"{100 * n / t:.1f}%"

    rules = sum(v for k, v in total.missed.items() if k not in ("too_short", "merged", "never_tracked"))
    std = statistics.stdev(per_tree) if len(per_tree) > 1 else float("nan")
    mistakes = total.extra + total.missed_total + total.not_in_truth + total.not_a_fruit + total.other_tree
    return (f"| {label} | {total.truth} | {total.counted} | {100 * (total.counted - total.truth) / t:+.1f}% | "
            f"{statistics.mean(per_tree):+.1f}% / {std:.1f}% | {pct(total.distinct)} | "
            f"{pct(total.extra)} ({total.extra_together} / {total.extra_apart}) | "
            f"{total.not_in_truth} / {total.not_a_fruit} / {total.other_tree} | {pct(total.missed_total)} "
            f"({total.missed.get('too_short', 0)} / {rules} / {total.missed.get('merged', 0)} / "
            f"{total.missed.get('never_tracked', 0)}) | {mistakes} |")


def _seen_row(label: str, total: FruitErrors) -> str:
    cells = []
    for name, _ in SEEN_CLASSES:
        truth, counted = total.seen_truth.get(name, 0), total.seen_counted.get(name, 0)
        cells.append(f"{counted} / {truth} ({100 * counted / truth:.0f}%)" if truth else "-")
    return f"| {label} | " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=WORK)
    parser.add_argument("--presets", nargs="+", default=["day", "night"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[21, 22])
    parser.add_argument("--trees", type=int, default=4)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--size", help="frame size (default 800x600; 1280x960 for --kind dense)")
    parser.add_argument("--kind", choices=["trees", "hard", "row", "dense"], default="trees")
    parser.add_argument("--rules", choices=sorted(PRESETS), default="default",
                        help="the preset whose counting rules judge (the stages are the default's)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a counting rule changed")
    parser.add_argument("--try", dest="tries", action="append", default=[], metavar='"NAME=VALUE ..."',
                        help="one more row per preset with these rules changed (repeatable)")
    parser.add_argument("--model", type=Path, help="count with this segmentation model (default: the shipped one)")
    parser.add_argument("--segment", action="append", default=[], metavar="NAME=VALUE",
                        help="a segmentation setting changed (its stages run apart from the default's)")
    args = parser.parse_args()
    args.size = args.size or ("1280x960" if args.kind == "dense" else "800x600")
    segment = changed(SegmentConfig(model=str(args.model.resolve())) if args.model else SegmentConfig(), args.segment)
    config = PipelineConfig(segment=segment) if segment != SegmentConfig() else None
    run_suffix = (f"_{args.model.stem}" if args.model else "") + "".join(
        "_" + item.replace("=", "-") for item in args.segment)
    correct = changed(PRESETS[args.rules].correct, args.set)
    tries = [("as they are", correct)] + [(text, changed(correct, text.split())) for text in args.tries]
    set_rules = ", ".join(args.set) or "none"
    print(f"Rendered {args.kind} ({args.trees} {'trees per row' if args.kind == 'row' else 'trees'}, "
          f"{args.frames} frames at {args.size}), seeds {' '.join(map(str, args.seeds))}; rules: {args.rules}, "
          f"changed: {set_rules}; model: {args.model.name if args.model else 'shipped'}"
          f"{'; segmentation: ' + ', '.join(args.segment) if args.segment else ''}. Shares are of the true count.\n")
    if args.tries:
        print("Each row below the first changes the rules as they are; mistakes (the last column) are the extra "
              "counts, the true fruit missed and the counted things not in the truth together. The defaults were "
              "chosen on these tables: the fewest mistakes over the validation trees and rows together, to within "
              "1% (a change that saves fewer is not taken).\n")
    first = "preset, rules changed" if args.tries else "preset"
    print(f"| {first} | truth | counted | error | per-tree error mean / std | distinct | extra (cut in two / lost and found) "
          "| not in truth / no fruit / other tree | missed (too short / rules / joined into a neighbour / never tracked) "
          "| mistakes |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    totals: list[tuple[str, FruitErrors]] = []
    for preset in args.presets:
        found: list[list[tuple[FruitErrors, list[float]]]] = [[] for _ in tries]
        for seed in args.seeds:
            data = render(args.work, preset, args.kind, seed, args.trees, args.frames, args.size)
            run = args.work / "runs" / (data.name + run_suffix)
            count_dataset(data, run, config)
            for k, (_, rules) in enumerate(tries):
                found[k].append(judge(data, run, rules))
        for (label, _), results in zip(tries, found):
            total = sum((f for f, _ in results), FruitErrors())
            name = f"{preset}, {label}" if args.tries else preset
            totals.append((name, total))
            print(_row(name, total, [e for _, errors in results for e in errors]))
    print("\nTrue fruit counted, by the most of each ever seen (the renderer's visible share at its best frame): "
          "the fruit always mostly hidden are where the detector, not the counting, loses them.\n")
    print(f"| {first} | " + " | ".join(f"seen {name}" for name, _ in SEEN_CLASSES) + " |")
    print("| --- |" + " ---: |" * len(SEEN_CLASSES))
    for name, total in totals:
        print(_seen_row(name, total))


if __name__ == "__main__":
    main()
