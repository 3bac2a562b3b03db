"""``fruitapp detect`` on photos of an unknown resolution: the automatic inference scale against fixed sizes.

Runs the command's own code (``detect_images``) on the held-out apple test tiles (640x640, trees never
seen in training; the shipped model's split, ``bench.common.apple_split``), once per setting, and scores the COCO
results against the labelled boxes (a detection is right when its centre lies in a box, each box used
once). Pass --enlarge to also run on the tiles enlarged 2x (1280x1280), as if the same photos came from
a camera of twice the resolution.

    python -m bench detect_scale [--model PATH] [--enlarge]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import cv2
import numpy as np

from bench.common import apple_split, stopwatch
from fruitapp.core.config import SegmentConfig
from fruitapp.metrics.detection import DetectionMetrics, match_detections
from fruitapp.segment.detect import detect_images

SETTINGS = {
    "automatic scale (default: the model's fruit_radius_px)": {},
    "fixed: longer side enlarged to 1280": {"fruit_radius_px": 0},
    "fixed: as they are": {"fruit_radius_px": 0, "min_side": 0, "max_side": 0},
    "fixed: longer side 288 px (0.45 of a 640 tile: a 1280x960 frame's fruit size)": {
        "fruit_radius_px": 0, "min_side": 0, "max_side": 288},
}


def score(results: list[dict], truth: dict[str, np.ndarray]) -> DetectionMetrics:
    by_image: dict[str, list[dict]] = {name: [] for name in truth}
    for row in results:
        by_image[row["image"]].append(row)
    total = DetectionMetrics(0, 0, 0)
    for name, rows in by_image.items():
        boxes = np.array([[r["bbox"][0], r["bbox"][1], r["bbox"][0] + r["bbox"][2], r["bbox"][1] + r["bbox"][3]]
                          for r in rows]).reshape(-1, 4)
        centers = np.column_stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2])
        total = total + match_detections(centers, boxes, np.array([r["score"] for r in rows]), truth[name])
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None, help="model file (default: the shipped one)")
    parser.add_argument("--enlarge", action="store_true", help="also run on the tiles enlarged 2x")
    args = parser.parse_args()
    _, items, held = apple_split()
    print(f"{len(items)} test tiles of {len(held)} held-out trees; model {args.model or 'shipped'}\n")
    print("| images | setting | precision | recall | F1 | seconds |\n| --- | --- | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as tmp:
        folders = {"640x640 tiles": (Path(tmp) / "tiles", 1)}
        if args.enlarge:
            folders["tiles enlarged 2x"] = (Path(tmp) / "enlarged", 2)
        for folder, factor in folders.values():
            folder.mkdir()
            for item in items:
                image = cv2.imread(str(item.image_path))
                if factor != 1:
                    image = cv2.resize(image, None, fx=factor, fy=factor, interpolation=cv2.INTER_CUBIC)
                cv2.imwrite(str(folder / f"{item.image_path.stem}.png"), image)
        for label, (folder, factor) in folders.items():
            truth = {f"{i.image_path.stem}.png": i.labels.boxes * factor for i in items}
            for name, changes in SETTINGS.items():
                config = dataclasses.replace(SegmentConfig(model=str(args.model) if args.model else None), **changes)
                with stopwatch() as watch:
                    results = detect_images(folder, Path(tmp) / "out", config)
                m = score(results, truth)
                print(f"| {label} | {name} | {m.precision:.3f} | {m.recall:.3f} | {m.f1:.3f} | {watch.seconds:.0f} |",
                      flush=True)


if __name__ == "__main__":
    main()
