"""Detection accuracy: blob precision / recall / F1 against truth boxes, and a mask's pixel IoU."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.boxes import box_iou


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
