"""A teacher's fruit maps for distilling it into another network (``TrainConfig.teacher``): each
training image read once by the teacher, its probability kept as uint8 and cropped with the image."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .infer import load_model, model_path
from .network import Network
from .samples import FRAME_LONG_SIDE, Sample, scaled_bgr

TEACHER_SCALE = 0.7
"""The shared tiles shrunk to this before the teacher reads them: the accurate model's best scale on
held-out tiles of both apple sets (F1 0.816 red, 0.800 green at 0.7 against 0.765 and 0.756 at 1.0,
docs/BENCHMARKS.md, bench models); its maps are resized back to the tile."""


def teacher_maps(samples: Sequence[Sample], teacher: str | Path, threads: int) -> list[np.ndarray]:
    """Each sample's fruit probability by the ``teacher`` model (a path or a shipped model's name), as
    ``(H, W)`` uint8 0-255 (a quarter of float32's memory for a thousand tiles): the soft targets of a
    distilled student, computed once, then cropped with each augmented crop."""
    network = Network(load_model(model_path(teacher)).model, precision="float32", threads=threads)
    maps = []
    for sample in samples:
        bgr = scaled_bgr(sample, TEACHER_SCALE if max(sample.mask.shape) < FRAME_LONG_SIDE else 1.0)
        prob = network.probability(bgr, sample.mask.shape)
        maps.append(np.round(prob * 255).astype(np.uint8))
    return maps
