"""How right is each correction rule? Counted tracks of a finished run, labelled with the rendered truth.

A counted track is labelled with the truth fruit its centres fall on most often (MOT boxes of gt/):
``target`` (a fruit of the counted tree), ``duplicate`` (a target fruit another counted track already
holds), or ``other`` (the row behind, a decoy, a false blob). For each rule, how many it removed of each
label; then counts and L1 for the paper's depth rule and the near-cluster rule, over a grid of factors.

    python -m bench correction RUN [RUN ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections import Counter
from pathlib import Path

import numpy as np

from bench.common import label_tracks
from fruitapp.core.atomic import load_npz
from fruitapp.core.config import CorrectConfig, PipelineConfig
from fruitapp.core.types import Landmarks, Reason, SequenceTracks
from fruitapp.count.correct import correct
from fruitapp.metrics.counts import count_metrics
from fruitapp.metrics.mot import read_mot


def load(run: Path):
    info = json.loads((run / "run.json").read_text())
    dataset = Path(info["dataset"])
    trees = []
    for tree in info["trees"]:
        folder = run / "trees" / tree
        tracks = SequenceTracks.from_arrays(load_npz(folder / "tracks.npz"))
        landmarks = Landmarks.from_arrays(load_npz(folder / "landmarks.npz"))
        labels = label_tracks(tracks.tracks, read_mot(dataset / tree / "gt" / "mot_gt.txt"))
        trees.append((f"{run.name}/{tree}", tracks, landmarks, labels, info["ground_truth"].get(tree)))
    return trees, PipelineConfig.from_json(run / "config.json").correct


def evaluate(trees, config: CorrectConfig):
    estimates, truth = {}, {}
    removed = {r: Counter() for r in Reason}
    for key, tracks, landmarks, labels, gt in trees:
        counted = tracks.counted(config.min_age(tracks))
        row_of = {int(t): i for i, t in enumerate(landmarks.track_ids)}
        subset = correct(landmarks[np.array([row_of[t.track_id] for t in counted], dtype=np.int64)], config)
        seen = set()
        for tid, reason in zip(subset.track_ids.tolist(), subset.reasons.tolist()):
            fruit = labels[tid]
            label = "other" if fruit == 0 else ("duplicate" if fruit in seen else "target")
            if fruit:
                seen.add(fruit)
            removed[Reason(reason)][label] += 1
        estimates[key] = int(subset.kept.sum())
        truth[key] = gt
    return estimates, truth, removed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    args = parser.parse_args()
    trees, base = [], None
    for run in args.runs:
        t, base = load(run)
        trees += t
    _, truth, removed = evaluate(trees, base)
    print("| reason | landmarks | target fruit | duplicate of a counted fruit | other (row behind, decoy, false blob) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for reason, c in removed.items():
        if sum(c.values()):
            print(f"| {reason.label} | {sum(c.values())} | {c['target']} | {c['duplicate']} | {c['other']} |")
    print("\n| duplicate_reprojection (blob radii) | corrected / truth | L1 | error mean % | error std % | "
          "doubles removed | target fruit removed as duplicates |")
    print("| ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    for reprojection in (0.0, 0.25, 0.35, 0.5):
        config = dataclasses.replace(base, duplicate_reprojection=reprojection)
        est, truth, by_reason = evaluate(trees, config)
        m = count_metrics(est, truth)
        dup = by_reason[Reason.DUPLICATE]
        print(f"| {reprojection} | {sum(est.values())} / {sum(truth.values())} | {m.l1} | {m.error_mean_pct:.1f} | "
              f"{m.error_std_pct:.1f} | {dup['duplicate']} | {dup['target']} |")
    print("\n| depth rule | depth factor | corrected / truth | L1 | error mean % | error std % |")
    print("| --- | ---: | --- | ---: | ---: | ---: |")
    uncorrected = {k: len(tr.counted(base.min_age(tr))) for k, tr, *_ in trees}
    m = count_metrics(uncorrected, truth)
    print(f"| (uncorrected) | | {sum(uncorrected.values())} / {sum(truth.values())} | {m.l1} | "
          f"{m.error_mean_pct:.1f} | {m.error_std_pct:.1f} |")
    for rule in ("paper", "near_cluster"):
        for factor in (1.3, 1.5, 1.8, 2.0):
            config = dataclasses.replace(base, depth_rule=rule, depth_factor=factor)
            est, truth, _ = evaluate(trees, config)
            m = count_metrics(est, truth)
            print(f"| {rule} | {factor} | {sum(est.values())} / {sum(truth.values())} | {m.l1} | "
                  f"{m.error_mean_pct:.1f} | {m.error_std_pct:.1f} |")


if __name__ == "__main__":
    main()
