"""Count accuracy as the paper reports it: L1 over trees, and the mean and standard deviation of the
per-tree relative error (positive = over-count).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass

import numpy as np

from ..core.types import TreeResult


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


def block_yield(results: Iterable[TreeResult]) -> dict | None:
    """The block's yield over the trees that have sizes (None where none has): trees, fruit, kg, the
    mean diameter weighted by the fruit sized, and the fruit per calibre class with each class's share.
    The one computation the summary, the Yield tab, the report and the spreadsheet show."""
    sized = [r for r in results if r.kg is not None]
    if not sized:
        return None
    classes: dict[str, int] = {}
    for r in sized:
        for name, n in r.calibres.items():
            classes[name] = classes.get(name, 0) + n
    classes = dict(sorted(classes.items(), key=lambda item: calibre_lower_mm(item[0])))
    measured = [(r.mean_diameter_mm, sum(r.calibres.values()) or r.corrected) for r in sized
                if r.mean_diameter_mm is not None]
    weight = sum(n for _, n in measured)
    total = sum(classes.values())
    return {"trees": len(sized), "fruit": sum(r.corrected for r in sized), "kg": round(sum(r.kg for r in sized), 2),
            "mean_diameter_mm": round(sum(d * n for d, n in measured) / weight, 1) if weight else None,
            "calibres": classes,
            "calibre_share_pct": {name: round(100 * n / total, 1) for name, n in classes.items()} if total else {}}


def calibre_lower_mm(name: str) -> float:
    """A calibre class's lower bound: "70-75" -> 70 (the classes' order)."""
    return float(name.split("-")[0])


def harvest_summary(results: list[TreeResult]) -> dict:
    """Sizes and yield of the trees that have them: the block's totals and each tree's."""
    sized = [r for r in results if r.kg is not None]
    return {**(block_yield(sized) or {}),
            "per_tree": {r.tree: {"kg": r.kg, "mean_diameter_mm": r.mean_diameter_mm, "calibres": r.calibres,
                                  "size_source": r.size_source} for r in sized}}


# --------------------------------------------------------------------------------------------------
# Detection accuracy


@dataclass(frozen=True)
class DetectionMetrics:
    """Blob-level precision / recall / F1 summed over images."""

    true_positives: int
    false_positives: int
    false_negatives: int

    @property
    def precision(self) -> float:
        found = self.true_positives + self.false_positives
        return self.true_positives / found if found else 0.0

    @property
    def recall(self) -> float:
        wanted = self.true_positives + self.false_negatives
        return self.true_positives / wanted if wanted else 0.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    def __add__(self, other: DetectionMetrics) -> DetectionMetrics:
        return DetectionMetrics(self.true_positives + other.true_positives,
                                self.false_positives + other.false_positives,
                                self.false_negatives + other.false_negatives)

    def to_dict(self) -> dict:
        return {"tp": self.true_positives, "fp": self.false_positives, "fn": self.false_negatives,
                "precision": round(self.precision, 4), "recall": round(self.recall, 4), "f1": round(self.f1, 4)}


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(n, m)`` IoU of boxes ``[x1, y1, x2, y2]``."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def match_detections(centers: np.ndarray, det_boxes: np.ndarray, scores: np.ndarray, truth_boxes: np.ndarray,
                     rule: str = "center") -> DetectionMetrics:
    """Match one image's detections to its labelled boxes (see :func:`matched_detections`)."""
    matched = matched_detections(centers, det_boxes, scores, truth_boxes, rule)
    tp = int(matched.sum())
    return DetectionMetrics(true_positives=tp, false_positives=len(matched) - tp,
                            false_negatives=len(np.asarray(truth_boxes).reshape(-1, 4)) - tp)


def matched_detections(centers: np.ndarray, det_boxes: np.ndarray, scores: np.ndarray, truth_boxes: np.ndarray,
                       rule: str = "center") -> np.ndarray:
    """``(n,)`` bool: which detections match a labelled box (see :func:`detection_matches`)."""
    return detection_matches(centers, det_boxes, scores, truth_boxes, rule) >= 0


def detection_matches(centers: np.ndarray, det_boxes: np.ndarray, scores: np.ndarray, truth_boxes: np.ndarray,
                      rule: str = "center") -> np.ndarray:
    """``(n,)`` int: the labelled box each detection matches, or -1; each box used at most once.

    ``rule="center"``: a detection matches a box when its centre lies inside the box (the nearest
    such box by centre distance); ``rule="iou"``: when their IoU is at least 0.5 (the largest).
    Detections are taken in order of decreasing score.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    truth_boxes = np.asarray(truth_boxes, dtype=np.float64).reshape(-1, 4)
    if rule == "center":
        inside = ((centers[:, None, 0] >= truth_boxes[None, :, 0]) & (centers[:, None, 0] <= truth_boxes[None, :, 2])
                  & (centers[:, None, 1] >= truth_boxes[None, :, 1]) & (centers[:, None, 1] <= truth_boxes[None, :, 3]))
        box_centers = np.stack([(truth_boxes[:, 0] + truth_boxes[:, 2]) / 2, (truth_boxes[:, 1] + truth_boxes[:, 3]) / 2], 1)
        distance = np.linalg.norm(centers[:, None, :] - box_centers[None, :, :], axis=2) if len(truth_boxes) else \
            np.zeros((len(centers), 0))
        affinity = np.where(inside, -distance, -np.inf)
    elif rule == "iou":
        iou = box_iou(det_boxes, truth_boxes)
        affinity = np.where(iou >= 0.5, iou, -np.inf)
    else:
        raise ValueError(f"rule must be 'center' or 'iou', got {rule!r}")
    used = np.zeros(len(truth_boxes), dtype=bool)
    matches = np.full(len(centers), -1, dtype=np.int64)
    for i in np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable"):
        if not len(truth_boxes):
            break
        row = np.where(used, -np.inf, affinity[i])
        j = int(np.argmax(row))
        if np.isfinite(row[j]):
            used[j] = True
            matches[i] = j
    return matches


def pixel_iou(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two fruit masks (non-zero = fruit); 1.0 when both are empty."""
    predicted, truth = np.asarray(predicted) > 0, np.asarray(truth) > 0
    if predicted.shape != truth.shape:
        raise ValueError(f"mask shapes differ: {predicted.shape} vs {truth.shape}")
    union = np.logical_or(predicted, truth).sum()
    return float(np.logical_and(predicted, truth).sum() / union) if union else 1.0
