"""Blob settings on validation trees: F1 over probability threshold x minimum blob area.

Uses the validation trees recorded in the model card (never the held-out test trees), so picking
settings here does not leak into the test numbers of ``python -m bench train_apple_model``.

    python -m bench tune_blobs MODEL.pt [--data ../shared/data/applebbch81]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from bench.common import APPLES
from fruitapp.core.config import SegmentConfig
from fruitapp.metrics.detection import DetectionMetrics, match_detections
from fruitapp.segment.blobs import blobs_from_probability
from fruitapp.segment.infer import Segmenter, load_model
from fruitapp.segment.labels import load_labelled_images
from fruitapp.segment.samples import group_of, load_samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path)
    parser.add_argument("--data", type=Path, default=APPLES)
    parser.add_argument("--thresholds", type=float, nargs="+", default=[0.3, 0.4, 0.5, 0.6, 0.7, 0.8])
    parser.add_argument("--min-areas", type=int, nargs="+", default=[20, 60, 150],
                        help="minimum blob areas in pixels at frame scale (0.45 of the tiles)")
    args = parser.parse_args()
    loaded = load_model(args.model)
    groups = set(loaded.card.get("validation_groups", []))
    if not groups:
        sys.exit("the model card names no validation trees")
    items = [i for i in load_labelled_images(args.data / "images", args.data / "labels") if group_of(i.image_path) in groups]
    samples = load_samples(items)
    segmenter = Segmenter(loaded.model, SegmentConfig(max_side=0, min_side=0, fruit_radius_px=0))
    print(f"{args.model.name}: {len(samples)} validation tiles of {len(groups)} trees\n")
    print("| scale | threshold | min area | P | R | F1 |\n| ---: | ---: | ---: | ---: | ---: | ---: |")
    for scale in (1.0, 0.45):
        probs = []
        for s in samples:
            bgr = np.ascontiguousarray(s.image[:, :, ::-1])
            if scale != 1:
                bgr = cv2.resize(bgr, (round(bgr.shape[1] * scale), round(bgr.shape[0] * scale)), interpolation=cv2.INTER_AREA)
            probs.append((segmenter.probability(bgr), s.boxes * scale))
        for threshold in args.thresholds:
            for min_area in args.min_areas:
                total = DetectionMetrics(0, 0, 0)
                for prob, boxes in probs:
                    # min area is given at frame scale (0.45); areas grow with the square of the scale
                    det = blobs_from_probability(prob, threshold=threshold, min_area_px=round(min_area * (scale / 0.45) ** 2))
                    total = total + match_detections(det.centers, det.boxes, det.scores, boxes)
                print(f"| {scale} | {threshold} | {min_area} | {total.precision:.3f} | {total.recall:.3f} | {total.f1:.3f} |",
                      flush=True)


if __name__ == "__main__":
    main()
