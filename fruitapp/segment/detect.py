"""``fruitapp detect``: fruit detections of image files as COCO results JSON, with optional overlays."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from ..core.atomic import atomic_write_bytes, atomic_write_text
from ..core.config import SegmentConfig
from ..core.errors import InputError
from ..core.progress import ProgressCallback, iterate, no_progress
from ..core.types import Detections
from ..inputs.frames import IMAGE_SUFFIXES, FrameTooLarge, image_files, read_image
from ..inputs.frames import image_size as header_size
from .infer import Segmenter, spread_sample


def list_images(path: Path) -> list[Path]:
    path = Path(path)
    if path.is_file():
        if path.suffix.lower() not in IMAGE_SUFFIXES:
            raise InputError(f"not an image file (expected one of {', '.join(sorted(IMAGE_SUFFIXES))})", path)
        return [path]
    if not path.is_dir():
        raise InputError("image file or folder not found", path)
    images = image_files(path)
    if not images:
        raise InputError("no images in the folder", path)
    return images


def coco_results(image_name: str, detections: Detections) -> list[dict]:
    """COCO results rows: ``bbox`` is ``[x, y, width, height]`` in pixels; each fruit's circle beside it,
    ``center`` ``[x, y]`` and ``radius`` (a centre-map fruit's own; a blob's equivalent radius)."""
    rows = []
    for box, score, area, centre, radius in zip(detections.boxes, detections.scores, detections.areas,
                                                detections.centers, detections.radii):
        x1, y1, x2, y2 = (float(v) for v in box)
        rows.append({"image": image_name, "category_id": 1, "bbox": [x1, y1, x2 - x1, y2 - y1],
                     "score": round(float(score), 4), "area": float(area),
                     "center": [round(float(centre[0]), 2), round(float(centre[1]), 2)],
                     "radius": round(float(radius), 2)})
    return rows


def draw_overlay(image_bgr: np.ndarray, detections: Detections) -> np.ndarray:
    out = image_bgr.copy()
    if detections.contours:
        cv2.drawContours(out, [c.reshape(-1, 1, 2) for c in detections.contours], -1, (255, 255, 0), 2)
    for x1, y1, x2, y2 in detections.boxes.astype(int):
        cv2.rectangle(out, (x1, y1), (x2, y2), (0, 255, 0), 1)
    return out


def image_size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` from the file's header, without decoding it; None when unreadable (the
    full decode then reports the error). An image above the pixel limit is refused here."""
    try:
        return header_size(path)
    except FrameTooLarge:
        raise
    except InputError:
        return None


def shared_scales(paths: list[Path], segmenter: Segmenter) -> dict[tuple[int, int], float]:
    """One inference scale per image size: photos of one camera share the fruit size the scale is
    chosen for, and one image alone is a noisy judge of it (a tile of a few close fruit, another of
    the row behind). Up to ``infer.SCALE_SAMPLE_IMAGES`` evenly spread images of each size choose it."""
    groups: dict[tuple[int, int], list[Path]] = {}
    for path in paths:
        size = image_size(path)
        if size is not None:
            groups.setdefault(size, []).append(path)
    scales = {}
    for size, members in groups.items():
        sample = [image for image in map(read_image, spread_sample(members)) if image.shape[1::-1] == size]
        if sample:
            scales[size] = segmenter.choose_scale(sample)[0]
    return scales


def detect_images(images: Path, out: Path, config: SegmentConfig, *, overlays: bool = False,
                  report: ProgressCallback = no_progress,
                  segmenter_factory: Callable[[SegmentConfig], Segmenter] = Segmenter.from_config) -> list[dict]:
    """Detect fruit in every image; writes ``out/detections.json`` (and ``out/overlays/``)."""
    paths = list_images(images)
    segmenter = segmenter_factory(config)
    scales = shared_scales(paths, segmenter) if segmenter.target_radius else {}
    results: list[dict] = []
    for path in iterate(paths, report, "detect", unit="image"):
        image = read_image(path)
        detections = segmenter.detect(image, scales.get(image.shape[1::-1]))
        results.extend(coco_results(path.name, detections))
        if overlays:
            ok, data = cv2.imencode(".jpg", draw_overlay(image, detections), [cv2.IMWRITE_JPEG_QUALITY, 90])
            atomic_write_bytes(out / "overlays" / f"{path.stem}.jpg", data.tobytes())
    atomic_write_text(out / "detections.json", json.dumps(results, indent=1) + "\n")
    return results
