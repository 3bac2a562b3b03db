"""Rendered sequences whose first frames would mislead the automatic inference scale.

A red tag held up to the camera, the camera tilted up at the sky, or the camera still in the gap
before the tree (grass over most of the frame): each disturbs the first frames of a sequence that is
otherwise the same, so a count of the two sequences shows what the start alone did.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from fruitapp.synth.scene import tag_texture

START_FRAMES = 6
"""Frames at the start of a sequence that :func:`copy_with_start` disturbs."""


def tag_start(index: int, image: np.ndarray) -> np.ndarray:
    """A red plastic tag a quarter of the frame across (a label held up to the camera), drifting with it."""
    height, width = image.shape[:2]
    tag = cv2.resize(tag_texture(np.random.default_rng(0))[..., :3], (width // 4, height // 3))
    x, y = width // 2 - index * width // 40, height // 3
    image[y:y + tag.shape[0], x:x + tag.shape[1]] = tag
    return image


def sky_start(index: int, image: np.ndarray) -> np.ndarray:
    """The camera tilted up: pale blue sky and sensor noise, nothing else."""
    sky = np.array([215, 175, 130], np.float32)
    return np.clip(sky + np.random.default_rng(index).normal(0, 3, image.shape), 0, 255).astype(np.uint8)


def sparse_start(index: int, image: np.ndarray) -> np.ndarray:
    """Only the frame's right edge shows the canopy (the camera still in the gap before the tree)."""
    cut = int(image.shape[1] * 0.85)
    grass = np.array([60, 110, 80], np.float32)
    noise = np.random.default_rng(index).normal(0, 6, (image.shape[0], cut, 3))
    image[:, :cut] = np.clip(grass + noise, 0, 255).astype(np.uint8)
    return image


STARTS: dict[str, Callable[[int, np.ndarray], np.ndarray]] = {
    "tag": tag_start, "sky": sky_start, "sparse": sparse_start}


def copy_with_start(source: Path, out: Path, edit: Callable[[int, np.ndarray], np.ndarray] | None,
                    frames: int = START_FRAMES) -> None:
    """Copy the sequence folder ``source`` to ``out`` (without its truth) with ``edit(index, image)``
    applied to its first ``frames`` frames; ``None`` copies it as it is."""
    shutil.copytree(source, out, ignore=shutil.ignore_patterns("gt"))
    if edit is None:
        return
    for index, path in enumerate(sorted((out / "frames").iterdir())[:frames]):
        cv2.imwrite(str(path), edit(index, cv2.imread(str(path))))
