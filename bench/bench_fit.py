"""Fit to ground truth: what leave-one-tree-out says the fitted counting rules do on unseen trees.

    python -m bench fit RUN [RUN ...]   (finished runs of datasets with ground truth)

For each run: L1 of the default rules, L1 of the rules fitted to all trees (optimistic), and the
held-out L1 (each tree counted by the rules fitted to the others), which is what the dashboard
shows before a user applies a fit; plus the time the search takes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.common import stopwatch
from fruitapp.core.config import CorrectConfig
from fruitapp.count.fit import fit_rules
from fruitapp.run.session import LoadedRun


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    args = parser.parse_args()
    print("| run | trees | L1 defaults | L1 fitted (in-sample) | L1 held-out | rule sets | seconds | fitted rules changed |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for path in args.runs:
        run = LoadedRun(path)
        truth = {t: run.ground_truth(t) for t in run.trees if run.ground_truth(t) is not None}
        with stopwatch() as watch:
            fit = fit_rules(run.count, CorrectConfig(), truth)
        changed = ", ".join(f"{k} {a}->{b}" for k, (a, b) in fit.changes(CorrectConfig()).items()) or "none"
        print(f"| {path.name} | {len(truth)} | {fit.current_l1} | {fit.fitted_l1} | {fit.held_out_l1} | "
              f"{fit.combinations} | {watch.seconds:.1f} | {changed} |")


if __name__ == "__main__":
    main()
