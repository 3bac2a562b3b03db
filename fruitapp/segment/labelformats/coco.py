"""COCO JSON: one file for a folder, ``images`` (``file_name``, ``width``, ``height``) and ``annotations``
(``bbox [x, y, w, h]``, optional ``segmentation`` polygons or RLE masks, checked against the real
image's size before anything is decoded)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from ...core.errors import InputError
from ...core.files import read_text
from ...inputs.frames import MAX_FRAME_PIXELS
from .shapes import FruitLabels, ellipses_from_boxes


def _rle_polygons(segmentation: dict, height: int, width: int, where: str, path: Path) -> list[np.ndarray]:
    """A COCO run-length encoded mask (compressed or not) as the outlines of its pieces, decoded with
    pycocotools (the COCO API's own codec)."""
    from pycocotools import mask as coco_mask  # lazy: pycocotools is slow to import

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
        ellipses = ellipses_from_boxes(np.array(entry["ellipses"], dtype=np.float64).reshape(-1, 4))
        out[entry["stem"]] = FruitLabels(width=entry["width"], height=entry["height"], boxes=boxes,
                                         ellipses=ellipses, polygons=tuple(entry["polygons"]))
    return out
