"""Scoring a model on labelled samples, and calibrating what its card records: the probability
threshold and the automatic scale's fruit radius, each the best on the validation trees."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..core.config import SegmentConfig
from ..core.types import Detections
from ..metrics.detection import DetectionMetrics, match_detections
from .infer import Segmenter, spread_sample
from .model import SegmentationNet
from .samples import Sample, scaled_bgr


def evaluate_samples(model: SegmentationNet, samples: Sequence[Sample], scale: float | None,
                     segment: SegmentConfig = SegmentConfig(), threshold: float = 0.5,
                     fruit_radius: float | None = None, centre_threshold: float | None = None) -> DetectionMetrics:
    """Detection precision / recall / F1 (centre-in-box) on samples resized by ``scale``; ``None`` = the
    automatic scale for ``fruit_radius`` (the model card's ``fruit_radius_px``; ``segment``'s wins when
    set), one per image size chosen from up to 16 of them, as ``fruitapp detect`` runs a folder. The
    fruit are found as ``segment.fruit_by`` says: a model with heads by its centres (at
    ``centre_threshold``, the card's), else by blobs (at ``threshold``)."""
    was_training = model.training
    if scale is None:
        segmenter = Segmenter(model, segment, model_threshold=threshold, model_fruit_radius=fruit_radius,
                              model_centre_threshold=centre_threshold)
        found = _found_at_automatic_scale(segmenter, samples, [scaled_bgr(s, 1.0) for s in samples])
    else:
        fixed = dataclasses.replace(segment, max_side=0, min_side=0, fruit_radius_px=0)
        segmenter = Segmenter(model, fixed, model_threshold=threshold, model_centre_threshold=centre_threshold)
        found = [(segmenter.detect(scaled_bgr(s, scale)), s.boxes * scale) for s in samples]
    model.train(was_training)
    return _scored(found)


def _scored(found: Sequence[tuple[Detections, np.ndarray]]) -> DetectionMetrics:
    total = DetectionMetrics(0, 0, 0)
    for det, boxes in found:
        total = total + match_detections(det.centers, det.boxes, det.scores, boxes)
    return total


def _found_at_automatic_scale(segmenter: Segmenter, samples: Sequence[Sample],
                              images: Sequence[np.ndarray]) -> list[tuple[Detections, np.ndarray]]:
    """Each sample's detections and boxes, its image (``images``, BGR as given) run at the scale its
    size's images choose together, as ``fruitapp detect`` runs a folder."""
    by_size: dict[tuple[int, ...], list[int]] = {}
    for i, image in enumerate(images):
        by_size.setdefault(image.shape, []).append(i)
    scales = {shape: segmenter.choose_scale([images[i] for i in spread_sample(group)])[0]
              for shape, group in by_size.items()}
    return [(segmenter.detect(image, scale=scales[image.shape]), s.boxes) for s, image in zip(samples, images)]


class _RememberingSegmenter(Segmenter):
    """A Segmenter that keeps each image's detections at each network input (:meth:`input_plan`).
    Calibrating the fruit radius runs one scale search per candidate on the same images: the searches
    share their first looks (they start at one scale and double), and nearby radii land on one input
    size, so most of those runs would repeat."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._seen: dict[tuple, tuple[np.ndarray, Detections]] = {}

    def _detect_at(self, image_bgr: np.ndarray, scale: float, int8: bool = False) -> Detections:
        key = (id(image_bgr), self.input_plan(*image_bgr.shape[:2], scale), int8)
        if key not in self._seen:
            # The image is kept with its detections, so its id names it for as long as the cache lives.
            self._seen[key] = (image_bgr, super()._detect_at(image_bgr, scale, int8))
        return self._seen[key][1]


CALIBRATION_MIN_FRUIT = 100
FRUIT_RADIUS_CANDIDATES = (10.0, 12.0, 14.0, 17.0, 20.0, 24.0, 29.0, 35.0, 42.0)
"""Up to the size of fruit on the shared 640 px tiles and beyond: a model fine-tuned on such tiles may
detect best at their own size (pears fine-tuned on 10 tiles: F1 0.645 as they are, 0.519 at 0.45)."""


def calibrate_fruit_radius(model: SegmentationNet, samples: Sequence[Sample], threshold: float,
                           centre_threshold: float | None = None) -> tuple[float, dict[float, DetectionMetrics]]:
    """The automatic scale's target radius with the best F1 on ``samples`` (their own size as given,
    the scale chosen as ``fruitapp detect`` does): the fruit size this model detects best; and the
    metrics of every candidate radius."""
    was_training = model.training
    segmenter = _RememberingSegmenter(model, SegmentConfig(), model_threshold=threshold,
                                      model_centre_threshold=centre_threshold)
    images = [scaled_bgr(s, 1.0) for s in samples]
    metrics = {}
    for radius in FRUIT_RADIUS_CANDIDATES:
        segmenter.target_radius = radius
        metrics[radius] = _scored(_found_at_automatic_scale(segmenter, samples, images))
    model.train(was_training)
    return max(FRUIT_RADIUS_CANDIDATES, key=lambda r: metrics[r].f1), metrics


CALIBRATION_THRESHOLDS = (0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8)


def calibrate_threshold(model: SegmentationNet, samples: Sequence[Sample], scales: Sequence[float],
                        segment: SegmentConfig = SegmentConfig()) -> tuple[float, dict[str, float]]:
    """The probability threshold with the best mean F1 over ``scales`` on ``samples``."""
    from .blobs import blobs_from_probability  # lazy: scipy is slow to import

    was_training = model.training
    fixed = dataclasses.replace(segment, max_side=0, min_side=0, fruit_radius_px=0)
    segmenter = Segmenter(model, fixed)
    maps = [(segmenter.probability(scaled_bgr(s, scale)), s.boxes * scale) for scale in scales for s in samples]
    model.train(was_training)
    scores: dict[str, float] = {}
    for threshold in CALIBRATION_THRESHOLDS:
        per_scale = []
        for k in range(len(scales)):
            total = DetectionMetrics(0, 0, 0)
            for prob, boxes in maps[k * len(samples):(k + 1) * len(samples)]:
                det = blobs_from_probability(prob, threshold=threshold, min_area_px=segment.min_area_px,
                                             split_touching=segment.split_touching, min_radius_px=segment.min_radius_px)
                total = total + match_detections(det.centers, det.boxes, det.scores, boxes)
            per_scale.append(total.f1)
        scores[str(threshold)] = round(float(np.mean(per_scale)), 4)
    best = max(CALIBRATION_THRESHOLDS, key=lambda t: scores[str(t)])
    return best, scores


CENTRE_THRESHOLDS = (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6)


def calibrate_centre_threshold(model: SegmentationNet, samples: Sequence[Sample], scales: Sequence[float],
                               threshold: float, segment: SegmentConfig = SegmentConfig()) -> tuple[float, dict[str, float]]:
    """For a model with centre heads: the centre-peak threshold with the best mean F1 over ``scales``
    on ``samples``, fruit read as ``segment`` reads them (with or without the uncovered blobs, at the
    mask ``threshold``). The network runs once per image; each threshold only reads its maps again."""
    was_training = model.training
    fixed = dataclasses.replace(segment, max_side=0, min_side=0, fruit_radius_px=0, fruit_by="centres")
    segmenter = Segmenter(model, fixed, model_threshold=threshold)
    maps = []
    for scale in scales:
        for s in samples:
            image = scaled_bgr(s, scale)
            small = segmenter._resized(image, 1.0)
            factor = (image.shape[1] / small.shape[1], image.shape[0] / small.shape[0])
            maps.append((*segmenter.network.maps(small, small.shape[:2]), factor, s.boxes * scale))
    model.train(was_training)
    scores: dict[str, float] = {}
    for centre_threshold in CENTRE_THRESHOLDS:
        segmenter.centre_threshold = centre_threshold
        per_scale = []
        for k in range(len(scales)):
            total = DetectionMetrics(0, 0, 0)
            for probability, heads, factor, boxes in maps[k * len(samples):(k + 1) * len(samples)]:
                det = segmenter.fruit_in(probability, heads).rescaled(*factor)
                total = total + match_detections(det.centers, det.boxes, det.scores, boxes)
            per_scale.append(total.f1)
        scores[str(centre_threshold)] = round(float(np.mean(per_scale)), 4)
    best = max(CENTRE_THRESHOLDS, key=lambda t: scores[str(t)])
    return best, scores
