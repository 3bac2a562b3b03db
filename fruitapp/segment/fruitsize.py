"""A set of images' fruit size, the measure the automatic inference scale aims (``Segmenter.choose_scale``):
the upper quartile of the detections' radii, pooled over the images, those whose fruit are far larger
than the rest's left out."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..core.types import Detections

AUTO_SCALE_MIN_BLOBS = 3
"""The fewest detections a fruit-size measure is made from."""

OUTLIER_IMAGE_RATIO = 1.6
"""An image whose own blobs' upper-quartile radius runs this far above the median image's is left out
of the fruit-size measure (a tag, a sign, a branch close to the lens). Measured at the chosen scale,
the images of the bundled demo trees and 16 real apple photos of applebbch81 ran at most 1.22x the
median one; the three probe frames a red tag covered in rendered trees ran 1.63-2.59x and pulled the
pooled measure, so the scale, 8% down (bench/bench_scale_outliers.py, tests/test_scale_decoys.py)."""
OUTLIER_MIN_BLOBS = 3
"""Blobs an image needs to have a size of its own in the outlier test."""


def _upper_quartile(radii: np.ndarray) -> float:
    return float(np.percentile(radii, 75))


def image_fruit_radius(detections: Detections) -> float | None:
    """One image's own upper-quartile fruit radius; None under ``OUTLIER_MIN_BLOBS`` detections."""
    return _upper_quartile(detections.radii) if len(detections) >= OUTLIER_MIN_BLOBS else None


def _sized_images(detections: Sequence[Detections]) -> list[Detections]:
    """``detections`` without the images whose blobs are outliers in size (``OUTLIER_IMAGE_RATIO``);
    all of them where fewer than three images have a size of their own, or where the outliers would
    be half of those that do (then the odd one out is the median, not they)."""
    sizes = [image_fruit_radius(d) for d in detections]
    known = [size for size in sizes if size is not None]
    if len(known) < 3:
        return list(detections)
    limit = OUTLIER_IMAGE_RATIO * float(np.median(known))
    odd = [size is not None and size > limit for size in sizes]
    if 2 * sum(odd) >= len(known):
        return list(detections)
    return [d for d, out in zip(detections, odd) if not out]


def upper_quartile_radius(detections: Sequence[Detections], min_blobs: int = AUTO_SCALE_MIN_BLOBS) -> float | None:
    """The 75th percentile of the detections' radii (``Detections.radii``: a blob's equivalent radius, a
    centre-map fruit's own), pooled over images, the images whose own fruit are far larger than the
    others' left out (``OUTLIER_IMAGE_RATIO``).

    The upper quartile follows the image scale nearly linearly (within 12% over a 3x range of scales
    on validation tiles, docs/BENCHMARKS.md): the median is pulled down by the small blobs of the row
    behind, which appear only at large scales, and by leaf-cut fragments."""
    kept = _sized_images(detections)
    radii = np.concatenate([d.radii for d in kept]) if kept else np.zeros(0)
    if len(radii) < max(1, min_blobs):
        return None
    return _upper_quartile(radii)


