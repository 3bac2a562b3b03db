"""YOLO txt: ``class x_center y_center width height`` per line, normalised to 0..1; a box becomes the
ellipse inscribed in it (the fruit is round; the box corners are leaves)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ...core.errors import InputError
from ...core.files import read_text
from .shapes import FruitLabels, ellipses_from_boxes, number

log = logging.getLogger(__name__)


def read_yolo(path: str | Path, width: int, height: int, classes: set[int] | None = None) -> FruitLabels:
    """A YOLO txt file for an image of ``width`` x ``height``; ``classes`` None keeps every class."""
    path = Path(path)
    text = read_text(path, lambda why: InputError(f"cannot read label file ({why})", path))
    boxes = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 5:
            raise InputError(f"expected 'class x_center y_center width height', got {len(fields)} fields", path, line_no)
        cls = number(fields[0], path, line_no, "class")
        if cls != int(cls) or cls < 0:
            raise InputError(f"class must be a whole number >= 0, got {fields[0]!r}", path, line_no)
        xc, yc, w, h = (number(f, path, line_no, name) for f, name in zip(fields[1:], ("x_center", "y_center", "width", "height")))
        for name, value in (("x_center", xc), ("y_center", yc), ("width", w), ("height", h)):
            if not 0.0 <= value <= 1.0:
                raise InputError(f"{name} must be normalised to 0..1, got {value}", path, line_no)
        if w <= 0 or h <= 0:
            # Annotation tools leave such slivers behind (the shared pear set has some): skip, say so.
            log.warning("%s, line %d: skipping a box of zero width or height", path, line_no)
            continue
        if classes is not None and int(cls) not in classes:
            continue
        boxes.append([(xc - w / 2) * width, (yc - h / 2) * height, (xc + w / 2) * width, (yc + h / 2) * height])
    array = np.clip(np.array(boxes, dtype=np.float64).reshape(-1, 4), 0, [width, height, width, height])
    return FruitLabels(width=width, height=height, boxes=array, ellipses=ellipses_from_boxes(array))
