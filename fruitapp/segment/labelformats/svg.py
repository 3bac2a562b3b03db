"""label.ag-style SVG (the paper's own format): ``<circle cx= cy= r=>`` in image pixels."""

from __future__ import annotations

import xml.parsers.expat
from pathlib import Path

import numpy as np

from ...core.errors import InputError
from ...core.files import read_bytes
from .shapes import FruitLabels, number

MAX_LABEL_SIDE = 20_000
"""The longest side of an image a label may describe (frames are at most 40 MP)."""


def read_svg_circles(path: str | Path, width: int | None = None, height: int | None = None) -> FruitLabels:
    """label.ag-style SVG: ``<circle cx cy r>`` per fruit; the image size from the ``<svg>`` when not given."""
    path = Path(path)
    data = read_bytes(path, lambda why: InputError(f"cannot read label file ({why})", path))
    circles: list[tuple[float, float, float]] = []
    lines: list[int] = []
    size: dict[str, float] = {}
    parser = xml.parsers.expat.ParserCreate()

    def start(tag: str, attrs: dict[str, str]) -> None:
        line = parser.CurrentLineNumber
        name = tag.rsplit(":", 1)[-1].rsplit("}", 1)[-1]
        if name == "svg":
            for key in ("width", "height"):
                if key in attrs:
                    size[key] = number(attrs[key].removesuffix("px"), path, line, f"svg {key}")
        elif name == "circle":
            try:
                values = [attrs[k] for k in ("cx", "cy", "r")]
            except KeyError as exc:
                raise InputError(f"circle without {exc.args[0]!r}", path, line) from None
            cx, cy, r = (number(v.removesuffix("px"), path, line, k) for v, k in zip(values, ("cx", "cy", "r")))
            if r <= 0:
                raise InputError(f"circle radius must be > 0, got {r}", path, line)
            circles.append((cx, cy, r))
            lines.append(line)

    parser.StartElementHandler = start
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise InputError(f"not valid SVG/XML ({xml.parsers.expat.ErrorString(exc.code)})", path, exc.lineno) from None
    declared = (size.get("width"), size.get("height"))
    if None not in declared:
        if not all(1 <= v <= MAX_LABEL_SIDE and v == int(v) for v in declared):
            raise InputError(f"the <svg>'s width and height must be whole pixels of 1 to {MAX_LABEL_SIDE:,}, got "
                             f"{declared[0]:g}x{declared[1]:g}", path)
        if width and height and (int(declared[0]), int(declared[1])) != (width, height):
            # The circles are in the SVG's pixels: on an image of another size they would be misplaced.
            raise InputError(f"the SVG is {int(declared[0])}x{int(declared[1])} but its image is {width}x{height}; "
                             "label the image at its own size", path)
    width = width or (int(declared[0]) if declared[0] is not None else None)
    height = height or (int(declared[1]) if declared[1] is not None else None)
    if not width or not height:
        raise InputError("image size unknown: the <svg> has no width/height and no image was paired", path)
    for (cx, cy, r), line in zip(circles, lines):
        if r > max(width, height) or not (-r < cx < width + r and -r < cy < height + r):
            raise InputError(f"circle at ({cx:g}, {cy:g}) of radius {r:g} is not on the {width}x{height} image", path, line)
    c = np.array(circles, dtype=np.float64).reshape(-1, 3)
    boxes = np.stack([c[:, 0] - c[:, 2], c[:, 1] - c[:, 2], c[:, 0] + c[:, 2], c[:, 1] + c[:, 2]], axis=1)
    boxes = np.clip(boxes.reshape(-1, 4), 0, [width, height, width, height])
    ellipses = np.stack([c[:, 0], c[:, 1], c[:, 2], c[:, 2]], axis=1).reshape(-1, 4)
    return FruitLabels(width=width, height=height, boxes=boxes, ellipses=ellipses)
