"""Count accuracy as the paper reports it: L1 over trees, and the mean and standard deviation of the
per-tree relative error (positive = over-count).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass

import numpy as np

from ..core.types import TreeResult
from .yields import harvest_summary


@dataclass(frozen=True)
class CountMetrics:
    """Accuracy of one set of per-tree counts against the ground truth."""

    trees: int
    """Trees that have a ground truth (the others are not scored)."""
    total: int
    ground_truth_total: int
    l1: int
    """Sum over trees of |count - truth| (the paper's loss)."""
    error_mean_pct: float | None
    """Mean of 100 * (count - truth) / truth over trees with truth > 0."""
    error_std_pct: float | None
    """Sample standard deviation (ddof=1) of the same errors; None with fewer than two trees."""

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


def error_pct(count: int, truth: int | None) -> float | None:
    """A count's error in % of its ground truth, positive = over-count. The one rule every table, chart,
    CSV and spreadsheet uses: no error without a truth, and none for a truth of 0 (a count of 3 against 0
    is no percentage; L1 still counts it)."""
    return None if not truth else 100.0 * (count - truth) / truth


def count_metrics(estimates: Mapping[str, int], truth: Mapping[str, int]) -> CountMetrics:
    """Score ``estimates`` on the trees present in both mappings."""
    trees = [t for t in estimates if t in truth]
    est = np.array([estimates[t] for t in trees], dtype=np.int64)
    gt = np.array([truth[t] for t in trees], dtype=np.int64)
    errors = np.array([e for e in (error_pct(int(c), int(g)) for c, g in zip(est, gt)) if e is not None])
    return CountMetrics(
        trees=len(trees),
        total=int(est.sum()),
        ground_truth_total=int(gt.sum()),
        l1=int(np.abs(est - gt).sum()),
        error_mean_pct=float(errors.mean()) if len(errors) else None,
        error_std_pct=float(errors.std(ddof=1)) if len(errors) > 1 else None,
    )


def summarize(results: Iterable[TreeResult]) -> dict:
    """The content of ``summary.json``: metrics before and after correction, and per-tree notes."""
    results = list(results)
    truth = {r.tree: r.ground_truth for r in results if r.ground_truth is not None}
    warnings = {r.tree: r.warning for r in results if r.warning}
    return {**({"warnings": warnings} if warnings else {}),
        "trees": len(results),
        "trees_with_ground_truth": len(truth),
        # every tree's count, with or without truth (the metrics below total the scored trees only)
        "counted": {"uncorrected": sum(r.uncorrected for r in results), "corrected": sum(r.corrected for r in results)},
        "uncorrected": count_metrics({r.tree: r.uncorrected for r in results}, truth).to_dict(),
        "corrected": count_metrics({r.tree: r.corrected for r in results}, truth).to_dict(),
        "notes": {r.tree: r.note for r in results if r.note},
        **({"harvest": harvest_summary(results)} if any(r.kg is not None for r in results) else {}),
    }
