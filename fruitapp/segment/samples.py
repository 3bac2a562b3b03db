"""Labelled images as training samples: decoded, masked, grouped by tree, split by tree."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..io import read_image
from .labels import LabelledImage

TREE_CODE = re.compile(r"^DSC_\d+_(?P<tree>.+)_\d+$")


def group_of(image_path: Path) -> str:
    """The tree an image shows, from ``DSC_<photo>_<tree>_<tile>``; otherwise the file stem."""
    match = TREE_CODE.match(image_path.stem)
    return match.group("tree") if match else image_path.stem


@dataclass
class Sample:
    image: np.ndarray  # (H, W, 3) uint8 RGB
    mask: np.ndarray   # (H, W) uint8 0/1
    boxes: np.ndarray  # (n, 4) truth boxes
    group: str
    name: str


def load_samples(items: Sequence[LabelledImage], max_side: int = 1600, separate: bool = True) -> list[Sample]:
    """Decode images and draw their masks; very large images are downscaled to ``max_side``."""
    samples = []
    for item in items:
        bgr = read_image(item.image_path)
        mask = item.labels.to_mask(separate=separate)
        boxes = item.labels.boxes.copy()
        scale = min(1.0, max_side / max(bgr.shape[:2]))
        if scale < 1.0:
            size = (round(bgr.shape[1] * scale), round(bgr.shape[0] * scale))
            bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
            mask = cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)
            boxes = boxes * scale
        samples.append(Sample(image=np.ascontiguousarray(bgr[:, :, ::-1]), mask=mask, boxes=boxes,
                              group=group_of(item.image_path), name=item.image_path.name))
    return samples


def split_by_group(samples: Sequence[Sample], fraction: float, seed: int) -> tuple[list[Sample], list[Sample]]:
    """Hold out whole trees (groups); at least one group each way when there are two or more."""
    groups = sorted({s.group for s in samples})
    if fraction <= 0 or len(groups) < 2:
        return list(samples), []
    rng = np.random.default_rng(seed)
    rng.shuffle(groups)
    held = set(groups[:max(1, round(fraction * len(groups)))])
    return [s for s in samples if s.group not in held], [s for s in samples if s.group in held]


def scaled_bgr(sample: Sample, scale: float) -> np.ndarray:
    """The sample's image as OpenCV BGR, resized by ``scale``."""
    bgr = np.ascontiguousarray(sample.image[:, :, ::-1])
    if scale == 1.0:
        return bgr
    return cv2.resize(bgr, (round(bgr.shape[1] * scale), round(bgr.shape[0] * scale)), interpolation=cv2.INTER_AREA)
