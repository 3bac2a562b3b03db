"""Where the segmentation's misses come from, on the held-out apple test trees at frame scale.

For each missed labelled fruit (no blob centre matched its box), the probability map says why:
* merged: a blob centre lies inside its box, but that blob matched a neighbouring box (touching or
  overlapping fruit came out as one blob);
* covered: over a quarter of its box is above the threshold, but no blob is centred there (the
  fruit is part of a blob centred elsewhere: touching fruit whose blob's centre fell off both);
* glimpsed: some of its box is above the threshold, a quarter or less: mostly a sliver of a
  neighbouring fruit's blob over a fruit hidden behind leaves (contact sheet), or a fragment below
  the minimum blob area;
* weak: the highest probability inside the box is between 0.3 and the threshold;
* unseen: below 0.3, the network does not see the fruit at all.

And a table of thresholds with and without splitting touching fruit. Same test trees and frame
scale as ``python -m bench segment``.

    python -m bench misses [MODEL.pt] [--scale 0.45] [--sheet misses.png]

``--sheet`` draws the first 48 misses with threshold pixels in their box (covered and glimpsed) at
3x: the missed box red, other boxes green, blob outlines cyan, blob centres magenta.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import cv2
import numpy as np

from bench.common import apple_split
from fruitapp.core.config import SegmentConfig
from fruitapp.core.types import Detections
from fruitapp.metrics.detection import DetectionMetrics, detection_matches, match_detections
from fruitapp.segment.blobs import blobs_from_probability
from fruitapp.segment.infer import Segmenter, load_model
from fruitapp.segment.samples import load_samples, scaled_bgr

UNSEEN_BELOW = 0.3
COVERED_FRACTION = 0.25
CAUSES = ("merged", "covered", "glimpsed", "weak", "unseen")


def miss_causes(probability: np.ndarray, boxes: np.ndarray, threshold: float, det: Detections) -> list[tuple[int, str]]:
    """(box index, cause) of every labelled fruit that ``det`` (blobs at ``threshold``) misses."""
    matches = detection_matches(det.centers, det.boxes, det.scores, boxes)
    taken = set(matches[matches >= 0].tolist())
    centers = np.asarray(det.centers).reshape(-1, 2)
    misses = []
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        if k in taken:
            continue
        inside = (centers[:, 0] >= x0) & (centers[:, 0] <= x1) & (centers[:, 1] >= y0) & (centers[:, 1] <= y1)
        window = probability[max(0, int(y0)):int(np.ceil(y1)), max(0, int(x0)):int(np.ceil(x1))]
        peak = float(window.max()) if window.size else 0.0
        if inside.any():
            cause = "merged"
        elif peak > threshold:
            cause = "covered" if (window > threshold).mean() > COVERED_FRACTION else "glimpsed"
        else:
            cause = "weak" if peak >= UNSEEN_BELOW else "unseen"
        misses.append((k, cause))
    return misses


def miss_cell(image: np.ndarray, probability: np.ndarray, boxes: np.ndarray, k: int, threshold: float,
              centers: np.ndarray, half: int = 40, zoom: int = 3) -> np.ndarray:
    """A ``2 * half * zoom`` square crop around box ``k`` with the blobs drawn."""
    cx, cy = (boxes[k, 0] + boxes[k, 2]) / 2, (boxes[k, 1] + boxes[k, 3]) / 2
    x0, y0 = int(max(0, cx - half)), int(max(0, cy - half))
    crop = cv2.resize(image[y0:y0 + 2 * half, x0:x0 + 2 * half], None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)
    fruit = cv2.resize((probability[y0:y0 + 2 * half, x0:x0 + 2 * half] > threshold).astype(np.uint8), None,
                       fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)
    outlines, _ = cv2.findContours(fruit, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(crop, outlines, -1, (255, 255, 0), 1)
    to_crop = lambda x, y: (int((x - x0) * zoom), int((y - y0) * zoom))  # noqa: E731
    for j, b in enumerate(boxes):
        cv2.rectangle(crop, to_crop(b[0], b[1]), to_crop(b[2], b[3]), (0, 0, 255) if j == k else (0, 255, 0), 2 if j == k else 1)
    for x, y in centers:
        cv2.circle(crop, to_crop(x, y), 4, (255, 0, 255), -1)
    side = 2 * half * zoom
    return cv2.copyMakeBorder(crop, 0, side - crop.shape[0], 0, side - crop.shape[1], cv2.BORDER_CONSTANT)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, nargs="?", default=None, help="model file (default: the shipped model)")
    parser.add_argument("--scale", type=float, default=0.45, help="test tile scale (0.45: a 1280x960 frame's fruit size)")
    parser.add_argument("--sheet", type=Path, help="write a PNG of covered and glimpsed misses (model's threshold)")
    args = parser.parse_args()
    loaded = load_model(args.model)
    threshold = float(loaded.card.get("threshold", 0.5))
    _, test_items, held = apple_split()
    samples = load_samples(test_items)
    config = dataclasses.replace(SegmentConfig(), max_side=0, min_side=0, fruit_radius_px=0)
    segmenter = Segmenter(loaded.model, config)
    images = [scaled_bgr(s, args.scale) for s in samples]
    maps = [(segmenter.probability(image), s.boxes * args.scale) for image, s in zip(images, samples)]
    fruit = sum(len(b) for _, b in maps)
    print(f"{loaded.path.name} (threshold {threshold}), {len(samples)} test tiles of {len(held)} held-out trees at "
          f"scale {args.scale}, {fruit} labelled fruit\n")
    thresholds = sorted({0.5, 0.6, 0.7, 0.8, 0.9, threshold})
    blobs = {(t, split): [blobs_from_probability(prob, t, config.min_area_px, split, config.min_radius_px)
                          for prob, _ in maps]
             for t in thresholds for split in (True, False)}
    print("| threshold | split touching | TP | FP | FN | F1 |\n| ---: | --- | ---: | ---: | ---: | ---: |")
    for (t, split), found in blobs.items():
        total = DetectionMetrics(0, 0, 0)
        for det, (_, boxes) in zip(found, maps):
            total = total + match_detections(det.centers, det.boxes, det.scores, boxes)
        print(f"| {t} | {'on' if split else 'off'} | {total.true_positives} | {total.false_positives} | "
              f"{total.false_negatives} | {total.f1:.3f} |")
    print("\n| threshold | missed | " + " | ".join(CAUSES) + " |\n| ---: | ---: | " + " | ".join("---:" for _ in CAUSES) + " |")
    misses = {t: [miss_causes(prob, boxes, t, det) for det, (prob, boxes) in zip(blobs[t, config.split_touching], maps)]
              for t in sorted({0.5, threshold})}
    for t, per_image in misses.items():
        causes = [cause for image_misses in per_image for _, cause in image_misses]
        print(f"| {t} | {len(causes)} | " + " | ".join(str(causes.count(c)) for c in CAUSES) + " |")
    if args.sheet:
        cells = [miss_cell(image, prob, boxes, k, threshold, np.asarray(det.centers).reshape(-1, 2))
                 for image, (prob, boxes), det, image_misses in zip(images, maps, blobs[threshold, config.split_touching],
                                                                    misses[threshold])
                 for k, cause in image_misses if cause in ("covered", "glimpsed")][:48]
        if cells:
            cells += [np.zeros_like(cells[0])] * (-len(cells) % 8)
            cv2.imwrite(str(args.sheet), np.vstack([np.hstack(cells[i:i + 8]) for i in range(0, len(cells), 8)]))
            print(f"\n{args.sheet}: {len(cells)} cells")

if __name__ == "__main__":
    main()
