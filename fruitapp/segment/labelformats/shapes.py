"""One image's labelled fruit in one form (boxes, ellipses, polygons or a mask) and the checks every
format's numbers share."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ...core.errors import InputError


@dataclass(frozen=True)
class FruitLabels:
    """The labelled fruit of one image, ``(width, height)`` pixels.

    Attributes:
        boxes: ``(n, 4)`` float64 ``[x1, y1, x2, y2]`` of every fruit (for circles and polygons, their
            bounding box); used for blob-level precision / recall.
        ellipses: ``(n, 4)`` float64 ``[cx, cy, rx, ry]`` drawn into the mask for box and circle labels.
        polygons: outlines ``(k, 2)`` float64 drawn into the mask as they are.
        mask: a ``(height, width)`` uint8 0/1 mask given directly (mask PNG), or None.
    """

    width: int
    height: int
    boxes: np.ndarray
    ellipses: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    polygons: tuple[np.ndarray, ...] = ()
    mask: np.ndarray | None = None

    def to_mask(self, separate: bool = False) -> np.ndarray:
        """``(height, width)`` uint8 training target: 1 = fruit.

        ``separate``: pixels within a pixel of two different labelled fruit become background, so
        touching fruit stay separate blobs (counting needs one blob per fruit; the network learns the
        gap). Sizes shrink by a pixel at most, and only where fruit touch.
        """
        if self.mask is not None:
            return self.mask.copy()
        target = self._draw()
        if separate and len(self.ellipses) + len(self.polygons) > 1:
            covered = np.zeros((self.height, self.width), np.uint8)
            for k in range(len(self.ellipses)):
                covered += grown(self, ellipse=k)
            for k in range(len(self.polygons)):
                covered += grown(self, polygon=k)
            target[covered >= 2] = 0
        return target

    def _draw(self, ellipses: np.ndarray | None = None, polygons: tuple[np.ndarray, ...] | None = None,
              grow: float = 0.0) -> np.ndarray:
        ellipses = self.ellipses if ellipses is None else ellipses
        polygons = self.polygons if polygons is None else polygons
        target = np.zeros((self.height, self.width), np.uint8)
        # Our coordinates put pixel corners on integers; cv2 rasterises around pixel centres and fills
        # the outline itself, so shift by half a pixel and draw half a pixel smaller to keep the area.
        # shift=4 keeps sub-pixel precision.
        for cx, cy, rx, ry in ellipses:
            cv2.ellipse(target, (int(round((cx - 0.5) * 16)), int(round((cy - 0.5) * 16))),
                        (int(round(max(rx - 0.5 + grow, 0.5) * 16)), int(round(max(ry - 0.5 + grow, 0.5) * 16))),
                        0, 0, 360, 1, -1, lineType=cv2.LINE_8, shift=4)
        for polygon in polygons:
            cv2.fillPoly(target, [np.round((polygon - 0.5) * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
            if grow:
                cv2.polylines(target, [np.round((polygon - 0.5) * 16).astype(np.int32)], True, 1,
                              thickness=int(2 * grow), lineType=cv2.LINE_8, shift=4)
        return target

    def __len__(self) -> int:
        return len(self.boxes)


def grown(labels: FruitLabels, ellipse: int | None = None, polygon: int | None = None) -> np.ndarray:
    """One labelled fruit drawn a pixel larger (to find where two fruit touch)."""
    if ellipse is not None:
        return labels._draw(ellipses=labels.ellipses[ellipse:ellipse + 1], polygons=(), grow=1.0)
    return labels._draw(ellipses=np.zeros((0, 4)), polygons=(labels.polygons[polygon],), grow=1.0)


def ellipses_from_boxes(boxes: np.ndarray) -> np.ndarray:
    return np.stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2,
                     (boxes[:, 2] - boxes[:, 0]) / 2, (boxes[:, 3] - boxes[:, 1]) / 2], axis=1).reshape(-1, 4)


def number(text: str, path: Path, line: int, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{what} must be a number, got {text!r}", path, line) from None
    if not math.isfinite(value):
        raise InputError(f"{what} must be finite, got {text!r}", path, line)
    return value
