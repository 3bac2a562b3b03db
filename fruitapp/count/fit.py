"""Fit the counting rules to the trees counted by hand, honestly: leave one tree out.

For every combination of :data:`FIT_GRID`, every tree is re-counted from memory (milliseconds per
combination). The held-out error of a tree is its error under the combination that fits the *other*
trees best, so the number shown next to the current rules' L1 says what the fit would do on a tree
it has not seen, not how well it memorises these. The rules proposed are the ones that fit all the
trees; the dashboard applies them only when the user confirms.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ..core.config import CorrectConfig
from ..core.errors import FruitappError
from ..core.progress import ProgressCallback, ProgressEvent, no_progress
from ..core.rules import FIT_GRID
from .counting import TreeView

MIN_TREES = 3
"""Leave-one-out needs trees to fit on: with fewer than 3 trees counted by hand there is nothing honest to say."""


@dataclass(frozen=True)
class FitResult:
    best: CorrectConfig
    """The rules that fit every tree counted by hand (what "Apply" sets)."""
    held_out_l1: int
    """L1 over the trees, each counted with the rules fitted to the others."""
    current_l1: int
    """L1 of the rules in use when the fit started (not fitted to these trees)."""
    fitted_l1: int
    """L1 of ``best`` on the trees it was fitted to (optimistic by construction)."""
    held_out: dict[str, tuple[int, int]]
    """tree -> (its held-out count, its ground truth)."""
    combinations: int

    def changes(self, current: CorrectConfig) -> dict[str, tuple]:
        """field -> (now, proposed) for the rules the fit would change."""
        return {f: (getattr(current, f), getattr(self.best, f)) for f in FIT_GRID
                if getattr(current, f) != getattr(self.best, f)} | (
            {"track_age": (current.track_age, None)} if current.track_age is not None else {})


def fit_rules(count: Callable[[CorrectConfig], Mapping[str, TreeView]], current: CorrectConfig,
              truth: Mapping[str, int], grid: Mapping[str, tuple] = FIT_GRID,
              report: ProgressCallback = no_progress) -> FitResult:
    """Search ``grid`` (``count(rules)`` re-counts every tree) against ``truth`` (tree -> fruit)."""
    trees = [t for t, n in truth.items() if n is not None]
    if len(trees) < MIN_TREES:
        raise FruitappError(f"fitting needs at least {MIN_TREES} trees with ground truth; this dataset has "
                            f"{len(trees)} (add them to ground_truth.csv)")
    fields = list(grid)
    combos = list(itertools.product(*(grid[f] for f in fields)))
    base = dataclasses.replace(current, track_age=None)
    counts = np.zeros((len(combos), len(trees)), dtype=np.int64)
    for k, values in enumerate(combos):
        try:
            rules = dataclasses.replace(base, **dict(zip(fields, values)))
        except FruitappError:  # e.g. size_max below size_min: not a candidate
            counts[k] = -10 ** 9
            continue
        views = count(rules)
        counts[k] = [views[t].result.corrected for t in trees]
        if k % 20 == 0 or k == len(combos) - 1:
            report(ProgressEvent("fit", k + 1, len(combos), unit="rule sets"))
    target = np.array([truth[t] for t in trees], dtype=np.int64)
    errors = np.abs(counts - target)
    # ties go to the combination nearest the rules in use, so the fit changes nothing without a reason
    distance = np.array([sum(abs(v - getattr(current, f)) / (max(grid[f]) - min(grid[f]) or 1)
                             for f, v in zip(fields, values)) for values in combos])
    order = np.lexsort((distance,))  # stable tie-break: nearest first

    def best_on(columns: np.ndarray) -> int:
        totals = errors[:, columns].sum(axis=1)
        return int(order[np.argmin(totals[order])])

    held_out = {}
    for j, tree in enumerate(trees):
        k = best_on(np.array([i for i in range(len(trees)) if i != j]))
        held_out[tree] = (int(counts[k, j]), int(target[j]))
    k_all = best_on(np.arange(len(trees)))
    current_views = count(current)
    current_l1 = int(sum(abs(current_views[t].result.corrected - truth[t]) for t in trees))
    return FitResult(best=dataclasses.replace(base, **dict(zip(fields, combos[k_all]))),
                     held_out_l1=int(sum(abs(c - n) for c, n in held_out.values())), current_l1=current_l1,
                     fitted_l1=int(errors[k_all].sum()), held_out=held_out, combinations=len(combos))
