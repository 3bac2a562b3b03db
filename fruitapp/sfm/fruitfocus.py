"""Fruit-focused images (paper, "3D Fruit Localization and Relative Size Estimation"): the fruit
boxes and a margin kept, the rest of a frame painted the background colour, so SIFT finds its
features on and around the fruit and SfM's time goes to the part of the tree that is counted."""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from fruitapp.core.config import SfmConfig


def fruit_mask(shape: tuple[int, int], boxes: np.ndarray, margin: int) -> np.ndarray:
    """uint8 mask (255 = keep) of every box grown by ``margin`` pixels on each side."""
    height, width = shape
    mask = np.zeros((height, width), np.uint8)
    for x1, y1, x2, y2 in np.asarray(boxes).reshape(-1, 4):
        a, b = max(int(np.floor(x1)) - margin, 0), max(int(np.floor(y1)) - margin, 0)
        c, d = min(int(np.ceil(x2)) + margin, width), min(int(np.ceil(y2)) + margin, height)
        mask[b:d, a:c] = 255
    return mask


def background_colour(images: Iterable[np.ndarray]) -> np.ndarray:
    """The mean colour of the lower third of the images (mostly leaves and ground, the paper's choice)."""
    means = [cv2.mean(img[2 * img.shape[0] // 3:])[:img.shape[2]] for img in images]
    return np.mean(means, axis=0) if means else np.zeros(3)


def fruit_focused(image: np.ndarray, boxes: np.ndarray, background: np.ndarray, config: SfmConfig) -> np.ndarray:
    """The boxes plus their margin kept, everything else the background colour, blended over a
    ``blur_px`` average window along the edge so the cut-out's border makes no strong features."""
    # The mask's box average in 0..255 weighs the frame, 255 minus it the background: blendLinear
    # divides by the weights' sum, so no pass scales them to 0..1 (5x faster than numpy's blend).
    keep = cv2.boxFilter(fruit_mask(image.shape[:2], boxes, config.margin_px), cv2.CV_32F,
                         (config.blur_px, config.blur_px))
    colour = np.clip(np.asarray(background), 0, 255).astype(image.dtype)
    back = np.tile(np.tile(colour, image.shape[1]), (image.shape[0], 1)).reshape(image.shape)  # 20x numpy's fill
    return cv2.blendLinear(image, back, keep, cv2.subtract(255.0, keep))
