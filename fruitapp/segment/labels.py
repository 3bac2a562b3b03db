"""Fruit labels in the formats users have, turned into one form: shapes on an image, or a mask.

Formats, paired with images by file stem (``labels/NAME.*`` for ``images/NAME.jpg|png``):

* YOLO txt: ``class x_center y_center width height`` per line, normalised to 0..1;
* COCO JSON: one file for a folder, ``images`` (``file_name``, ``width``, ``height``) and
  ``annotations`` (``bbox [x, y, w, h]``, optional ``segmentation`` polygons);
* label.ag-style SVG (the paper's own format): ``<circle cx= cy= r=>`` in image pixels;
* mask PNG: ``labels/NAME.png``, non-zero pixels are fruit.

A box becomes the ellipse inscribed in it (the fruit is round; the box corners are leaves). Every
parse error is an :class:`~fruitapp.core.errors.InputError` naming the file and, where there is one, the line.
"""

from __future__ import annotations

import json
import logging
import math
import xml.parsers.expat
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core.errors import InputError
from ..core.files import read_bytes, read_text
from ..inputs.frames import MAX_FRAME_PIXELS, image_files, image_size, read_image

LABEL_SUFFIXES = (".txt", ".svg", ".png")

log = logging.getLogger(__name__)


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
                covered += _grown(self, ellipse=k)
            for k in range(len(self.polygons)):
                covered += _grown(self, polygon=k)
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


def _grown(labels: FruitLabels, ellipse: int | None = None, polygon: int | None = None) -> np.ndarray:
    """One labelled fruit drawn a pixel larger (to find where two fruit touch)."""
    if ellipse is not None:
        return labels._draw(ellipses=labels.ellipses[ellipse:ellipse + 1], polygons=(), grow=1.0)
    return labels._draw(ellipses=np.zeros((0, 4)), polygons=(labels.polygons[polygon],), grow=1.0)


def _ellipses_from_boxes(boxes: np.ndarray) -> np.ndarray:
    return np.stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2,
                     (boxes[:, 2] - boxes[:, 0]) / 2, (boxes[:, 3] - boxes[:, 1]) / 2], axis=1).reshape(-1, 4)


def _number(text: str, path: Path, line: int, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{what} must be a number, got {text!r}", path, line) from None
    if not math.isfinite(value):
        raise InputError(f"{what} must be finite, got {text!r}", path, line)
    return value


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
        cls = _number(fields[0], path, line_no, "class")
        if cls != int(cls) or cls < 0:
            raise InputError(f"class must be a whole number >= 0, got {fields[0]!r}", path, line_no)
        xc, yc, w, h = (_number(f, path, line_no, name) for f, name in zip(fields[1:], ("x_center", "y_center", "width", "height")))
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
    return FruitLabels(width=width, height=height, boxes=array, ellipses=_ellipses_from_boxes(array))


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
                    size[key] = _number(attrs[key].removesuffix("px"), path, line, f"svg {key}")
        elif name == "circle":
            try:
                values = [attrs[k] for k in ("cx", "cy", "r")]
            except KeyError as exc:
                raise InputError(f"circle without {exc.args[0]!r}", path, line) from None
            cx, cy, r = (_number(v.removesuffix("px"), path, line, k) for v, k in zip(values, ("cx", "cy", "r")))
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


def _rle_polygons(segmentation: dict, height: int, width: int, where: str, path: Path) -> list[np.ndarray]:
    """A COCO run-length encoded mask (compressed or not) as the outlines of its pieces, decoded with
    pycocotools (the COCO API's own codec)."""
    from pycocotools import mask as coco_mask

    try:
        size = [int(v) for v in segmentation["size"]]
    except (KeyError, TypeError, ValueError, OverflowError):
        raise InputError(f"{where}: a COCO RLE mask needs 'size': [height, width]", path) from None
    if size != [height, width]:
        raise InputError(f"{where}: RLE mask is {size[1]}x{size[0]} but its image is {width}x{height}", path)
    if height * width > MAX_FRAME_PIXELS:  # decoded, it would take a byte a pixel; no image this large is read
        raise InputError(f"{where}: RLE mask is {width}x{height} ({width * height / 1e6:.0f} MP), above the "
                         f"{MAX_FRAME_PIXELS // 1_000_000} MP of any image fruitapp reads", path)
    try:
        counts = segmentation["counts"]
        rle = coco_mask.frPyObjects(segmentation, *size) if isinstance(counts, list) else \
            {"size": size, "counts": counts.encode() if isinstance(counts, str) else counts}
        decoded = coco_mask.decode(rle)
    except (KeyError, TypeError, ValueError, OverflowError, IndexError) as exc:
        raise InputError(f"{where}: not a COCO RLE mask ({type(exc).__name__}: {exc})", path) from None
    contours, _ = cv2.findContours(np.ascontiguousarray(decoded.astype(np.uint8)), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    polygons = [c.reshape(-1, 2).astype(np.float64) for c in contours if len(c) >= 3]
    if not polygons:
        raise InputError(f"{where}: RLE mask is empty", path)
    return polygons


def read_coco(path: str | Path, image_sizes: Mapping[str, tuple[int, int]] | None = None) -> dict[str, FruitLabels]:
    """A COCO JSON file: labels keyed by image file stem. Polygons and RLE masks are used where given,
    else boxes. ``image_sizes`` (``(width, height)`` by stem, from the images' headers): only these
    images' annotations are read, and one whose image is not the size the file says is refused before
    any of its masks is decoded."""
    path = Path(path)
    text = read_text(path, lambda why: InputError(f"cannot read COCO file ({why})", path), limit=1 << 30)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg})", path, exc.lineno) from None
    except RecursionError:
        raise InputError("not valid JSON (nested too deeply)", path) from None
    if not isinstance(data, dict) or not isinstance(data.get("images"), list) or not isinstance(data.get("annotations"), list):
        raise InputError("a COCO file needs 'images' and 'annotations' lists", path)
    images: dict[object, dict] = {}
    for i, image in enumerate(data["images"]):
        try:
            images[image["id"]] = {"stem": Path(image["file_name"]).stem, "width": int(image["width"]),
                                   "height": int(image["height"]), "boxes": [], "polygons": [], "ellipses": []}
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"images[{i}]: needs id, file_name, width and height ({exc})", path) from None
        size = (images[image["id"]]["width"], images[image["id"]]["height"])
        if not all(1 <= side <= 100_000 for side in size):
            raise InputError(f"images[{i}]: width and height must lie in 1..100000, got {size[0]}x{size[1]}", path)
        actual = image_sizes.get(images[image["id"]]["stem"]) if image_sizes is not None else None
        if actual is not None and actual != size:
            raise InputError(f"images[{i}]: labels are for a {size[0]}x{size[1]} image, the image "
                             f"{images[image['id']]['stem']} is {actual[0]}x{actual[1]}", path)
    for i, ann in enumerate(data["annotations"]):
        where = f"annotations[{i}]"
        image_id = ann.get("image_id") if isinstance(ann, dict) else None
        if not isinstance(image_id, (int, str)) or image_id not in images:
            raise InputError(f"{where}: image_id {ann.get('image_id') if isinstance(ann, dict) else ann!r} "
                             "is not in 'images'", path)
        entry = images[ann["image_id"]]
        if image_sizes is not None and entry["stem"] not in image_sizes:
            continue  # an image not in the folder: its labels are not used
        polygons = []
        segmentation = ann.get("segmentation")
        if isinstance(segmentation, dict):  # run-length encoded mask (iscrowd, or exported masks)
            polygons = _rle_polygons(segmentation, entry["height"], entry["width"], where, path)
        elif isinstance(segmentation, list):
            for poly in segmentation:
                if not isinstance(poly, list) or len(poly) < 6 or len(poly) % 2:
                    raise InputError(f"{where}: a polygon must be a flat list of at least 3 x,y pairs", path)
                try:
                    polygon = np.array(poly, dtype=np.float64).reshape(-1, 2)
                    if not np.isfinite(polygon).all():
                        raise ValueError("not finite")
                    polygons.append(polygon)
                except (TypeError, ValueError, OverflowError):
                    raise InputError(f"{where}: polygon coordinates must be numbers", path) from None
        bbox = ann.get("bbox")
        if bbox is not None:
            shown = repr(bbox) if len(repr(bbox)) <= 80 else repr(bbox)[:60] + "...]"
            try:
                x, y, w, h = (float(v) for v in bbox)
            except (TypeError, ValueError, OverflowError):
                raise InputError(f"{where}: bbox must be [x, y, width, height] numbers, got {shown}", path) from None
            if w <= 0 or h <= 0 or not all(map(math.isfinite, (x, y, w, h))):
                raise InputError(f"{where}: bbox numbers must be finite, width and height > 0, got {shown}", path)
            box = [x, y, x + w, y + h]
        elif polygons:
            points = np.concatenate(polygons)
            box = [*points.min(axis=0), *points.max(axis=0)]
        else:
            raise InputError(f"{where}: needs a bbox or a polygon segmentation", path)
        reach = 2 * max(entry["width"], entry["height"])
        if not (-reach <= box[0] and -reach <= box[1] and box[2] <= 2 * reach and box[3] <= 2 * reach):
            raise InputError(f"{where}: the fruit's box {[round(v, 1) for v in box][:4]} lies far outside its "
                             f"{entry['width']}x{entry['height']} image", path)
        entry["boxes"].append(box)
        if polygons:
            entry["polygons"].extend(polygons)
        else:
            entry["ellipses"].append(box)
    out = {}
    for entry in images.values():
        boxes = np.array(entry["boxes"], dtype=np.float64).reshape(-1, 4)
        ellipses = _ellipses_from_boxes(np.array(entry["ellipses"], dtype=np.float64).reshape(-1, 4))
        out[entry["stem"]] = FruitLabels(width=entry["width"], height=entry["height"], boxes=boxes,
                                         ellipses=ellipses, polygons=tuple(entry["polygons"]))
    return out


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
            for suffix, reader in ((".txt", lambda p: read_yolo(p, width, height, classes)),
                                   (".svg", lambda p: read_svg_circles(p, width, height)),
                                   (".png", lambda p: read_mask(p, width, height))):
                candidate = labels / f"{image_path.stem}{suffix}"
                if candidate.is_file():
                    found = reader(candidate)
                    break
        if found is None:
            found = FruitLabels(width=width, height=height, boxes=np.zeros((0, 4)))
        elif (found.width, found.height) != (width, height):
            raise InputError(f"labels are for a {found.width}x{found.height} image, the image is {width}x{height}",
                             image_path)
        out.append(LabelledImage(image_path=image_path, labels=found))
    return out
