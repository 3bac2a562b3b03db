"""Look at the segmentation: a contact sheet of tiles with the fruit probability (red tint), the
blobs found (cyan outlines, yellow centres) and the labelled boxes (green).

    python -m bench segment_contact_sheet MODEL.pt OUT.png [--trees validation|test] [--scale 1.0] [--count 8]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from bench.common import APPLES, apple_split
from fruitapp.core.config import SegmentConfig
from fruitapp.segment.infer import Segmenter, load_model
from fruitapp.segment.labels import load_labelled_images
from fruitapp.segment.samples import group_of


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--trees", choices=["validation", "test"], default="validation")
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--count", type=int, default=8)
    parser.add_argument("--data", type=Path, default=APPLES)
    args = parser.parse_args()
    loaded = load_model(args.model)
    items = load_labelled_images(args.data / "images", args.data / "labels")
    groups = set(loaded.card.get("validation_groups", [])) if args.trees == "validation" else apple_split(items=items)[2]
    items = [i for i in items if group_of(i.image_path) in groups]
    items = items[:: max(1, len(items) // args.count)][: args.count]
    segmenter = Segmenter(loaded.model, SegmentConfig(max_side=0, min_side=0, fruit_radius_px=0), model_threshold=float(loaded.card.get("threshold", 0.5)))
    cells = []
    for item in items:
        image = cv2.imread(str(item.image_path))
        if args.scale != 1:
            image = cv2.resize(image, None, fx=args.scale, fy=args.scale, interpolation=cv2.INTER_AREA)
        prob = segmenter.probability(image)
        det = segmenter.detect(image)
        view = image.astype(np.float32)
        view[..., 2] = np.maximum(view[..., 2], prob * 255)
        view = view.astype(np.uint8)
        for x1, y1, x2, y2 in (item.labels.boxes * args.scale).astype(int):
            cv2.rectangle(view, (x1, y1), (x2, y2), (0, 255, 0), 1)
        cv2.drawContours(view, [c.reshape(-1, 1, 2) for c in det.contours], -1, (255, 255, 0), 1)
        for x, y in det.centers.astype(int):
            cv2.circle(view, (x, y), 2, (0, 255, 255), -1)
        cv2.putText(view, f"{item.image_path.stem}: {len(det)} blobs / {len(item.labels)} boxes", (4, 16),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
        cells.append(cv2.resize(view, (480, 480)))
    while len(cells) % 4:
        cells.append(np.zeros_like(cells[0]))
    sheet = np.vstack([np.hstack(cells[i:i + 4]) for i in range(0, len(cells), 4)])
    cv2.imwrite(str(args.out), sheet)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
