"""Labelled images as training samples: decoded, masked, grouped by tree, split by tree."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..inputs.frames import read_image
from .labels import LabelledImage

TREE_CODE = re.compile(r"^DSC_\d+_(?P<tree>.+)_\d+$")
"""The shared tiles' names: ``DSC_<photo>_<tree>_<tile>``."""
LABEL_NAME = re.compile(r"^(?P<tree>.+)__frame(?P<numbered>-)?(?P<index>\d{5,})$")
"""A frame labelled in the dashboard: ``<tree>__frame-<n>`` with the page's frame number n (from 1),
or ``<tree>__frame<index>`` (from 0), as labels were named before (``labelstore``)."""

FRAME_LONG_SIDE = 1000
"""Labelled images this large (long side, px) are whole orchard frames, not the shared 640 px tiles."""


def group_of(image_path: Path) -> str:
    """The tree an image shows (labels are split by tree, never by tile or frame): from the shared
    tiles' ``DSC_<photo>_<tree>_<tile>`` or the dashboard's ``<tree>__frame-<n>``; else the file stem."""
    for pattern in (TREE_CODE, LABEL_NAME):
        match = pattern.match(image_path.stem)
        if match:
            return match.group("tree")
    return image_path.stem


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


def rescaled(sample: Sample, scale: float) -> Sample:
    """The sample resized by ``scale`` (image, mask and boxes together)."""
    if abs(scale - 1.0) < 1e-3:
        return sample
    height, width = sample.mask.shape
    size = (max(1, round(width * scale)), max(1, round(height * scale)))
    image = cv2.resize(sample.image, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    mask = cv2.resize(sample.mask, size, interpolation=cv2.INTER_NEAREST)
    return Sample(image=image, mask=mask, boxes=sample.boxes * scale, group=sample.group, name=sample.name)


def at_fruit_radius(samples: Sequence[Sample], radius: float, max_side: int,
                    limits: tuple[float, float] = (0.5, 4.0)) -> list[Sample]:
    """Each tree's samples resized so that its labelled fruit have a median radius of ``radius`` px,
    the long side kept within ``max_side``: the size the count shows the network (its automatic scale
    aims at the model's fruit radius and enlarges a frame up to ``segment.max_side``), so a fine-tune
    on small frames learns the fruit it will see, not 4-pixel dots, and never at a size the count
    does not reach."""
    out = []
    for group in sorted({s.group for s in samples}):
        members = [s for s in samples if s.group == group]
        boxes = np.concatenate([s.boxes for s in members]) if members else np.zeros((0, 4))
        if len(boxes) == 0:
            out += members
            continue
        median = float(np.median(((boxes[:, 2] - boxes[:, 0]) + (boxes[:, 3] - boxes[:, 1])) / 4))
        scale = float(np.clip(radius / max(median, 1e-3), *limits))
        out += [rescaled(s, min(scale, max_side / max(s.mask.shape)) if max_side else scale) for s in members]
    return out
