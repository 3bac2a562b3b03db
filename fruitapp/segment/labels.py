"""Fruit labels in the formats users have, turned into one form: the one reader that pairs images with
their labels, each format read by its own module (segment.labelformats).

Formats, paired with images by file stem (``labels/NAME.*`` for ``images/NAME.jpg|png``):

* YOLO txt (labelformats.yolo), label.ag-style SVG circles (labelformats.svg), mask PNG
  (labelformats.masks): one file per image, found by its suffix (:data:`PER_IMAGE`);
* COCO JSON (labelformats.coco): one file for a folder.

Every parse error is an :class:`~fruitapp.core.errors.InputError` naming the file and, where there is
one, the line.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..inputs.frames import image_files, image_size
from .labelformats.coco import read_coco
from .labelformats.masks import read_mask
from .labelformats.shapes import FruitLabels
from .labelformats.svg import read_svg_circles
from .labelformats.yolo import read_yolo

PER_IMAGE: dict[str, Callable[[Path, int, int, set[int] | None], FruitLabels]] = {
    ".txt": lambda path, width, height, classes: read_yolo(path, width, height, classes),
    ".svg": lambda path, width, height, classes: read_svg_circles(path, width, height),
    ".png": lambda path, width, height, classes: read_mask(path, width, height),
}
"""A per-image label file's suffix -> its format's reader (path, the image's width and height, the
YOLO classes kept); the first suffix present for an image wins."""
LABEL_SUFFIXES = tuple(PER_IMAGE)

__all__ = ["LABEL_SUFFIXES", "PER_IMAGE", "FruitLabels", "LabelledImage", "load_labelled_images", "read_coco",
           "read_mask", "read_svg_circles", "read_yolo"]


@dataclass(frozen=True)
class LabelledImage:
    image_path: Path
    labels: FruitLabels


def load_labelled_images(images: str | Path, labels: str | Path, classes: set[int] | None = None) -> list[LabelledImage]:
    """Pair ``images/NAME.jpg|png`` with ``labels/NAME.txt|.svg|.png`` (or one COCO ``.json``).

    An image without a label file has no labelled fruit (as in the shared tile sets); a label file
    without an image is an error, since it usually means a misnamed image.
    """
    images, labels = Path(images), Path(labels)
    if not images.is_dir():
        raise InputError("images folder not found", images)
    if not labels.exists():
        raise InputError("labels folder or COCO file not found", labels)
    found_images = image_files(images)
    if not found_images:
        raise InputError("no images in the folder", images)
    # Sizes from the headers: an image or a label is checked against them before anything is decoded.
    sizes = {p: image_size(p) for p in found_images}
    coco_files = [labels] if labels.is_file() else sorted(labels.glob("*.json"))
    coco: dict[str, FruitLabels] = {}
    for f in coco_files:
        coco.update(read_coco(f, {p.stem: size for p, size in sizes.items()}))
    stems = {p.stem for p in found_images}
    if labels.is_dir():
        for f in labels.iterdir():
            if f.suffix.lower() in LABEL_SUFFIXES and f.stem not in stems:
                raise InputError(f"label file has no image named {f.stem}.* in {images}", f)
    out = []
    for image_path in found_images:
        width, height = sizes[image_path]
        found = None
        if image_path.stem in coco:
            found = coco[image_path.stem]
        elif labels.is_dir():
            for suffix, reader in PER_IMAGE.items():
                candidate = labels / f"{image_path.stem}{suffix}"
                if candidate.is_file():
                    found = reader(candidate, width, height, classes)
                    break
        if found is None:
            found = FruitLabels(width=width, height=height, boxes=np.zeros((0, 4)))
        elif (found.width, found.height) != (width, height):
            raise InputError(f"labels are for a {found.width}x{found.height} image, the image is {width}x{height}",
                             image_path)
        out.append(LabelledImage(image_path=image_path, labels=found))
    return out
