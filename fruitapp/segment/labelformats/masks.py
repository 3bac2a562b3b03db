"""Mask PNG: ``labels/NAME.png``, non-zero pixels are fruit (its size checked from its header first)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ...core.errors import InputError
from ...inputs.frames import image_size, read_image
from .shapes import FruitLabels


def read_mask(path: str | Path, width: int | None = None, height: int | None = None) -> FruitLabels:
    """A mask PNG (non-zero = fruit); boxes are those of its connected components."""
    path = Path(path)
    declared = image_size(path, what="mask image")  # a mask of another size is refused before it is decoded
    if (width and declared[0] != width) or (height and declared[1] != height):
        raise InputError(f"mask is {declared[0]}x{declared[1]} but its image is {width}x{height}", path)
    image = read_image(path, cv2.IMREAD_GRAYSCALE, what="mask image")
    if (width and image.shape[1] != width) or (height and image.shape[0] != height):
        raise InputError(f"mask is {image.shape[1]}x{image.shape[0]} but its image is {width}x{height}", path)
    mask = (image > 0).astype(np.uint8)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    boxes = np.array([[x, y, x + w, y + h] for x, y, w, h, _ in stats[1:]], dtype=np.float64).reshape(-1, 4)
    return FruitLabels(width=mask.shape[1], height=mask.shape[0], boxes=boxes, mask=mask)
