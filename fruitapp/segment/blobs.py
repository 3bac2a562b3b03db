"""From a fruit probability map to fruit blobs: threshold, contours, and optional splitting of
touching fruit (distance transform + watershed). The paper: "the region inside every contour
represents our initial guess for the fruit".
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from ..types import Detections


def _fruit_seeds(dist: np.ndarray, min_radius: float, overlap: float) -> np.ndarray:
    """Seed points ``(k, 2)`` [row, col]: centres of the largest inscribed circles, greedily.

    Local maxima of the distance transform are taken deepest first; one is dropped when it lies
    within ``overlap`` x the radius of an accepted seed (the same fruit), so the rule does not depend
    on the fruit's size in pixels.
    """
    local_max = (dist >= cv2.dilate(dist, np.ones((3, 3), np.uint8))) & (dist >= min_radius)
    rows, cols = np.nonzero(local_max)
    order = np.argsort(-dist[rows, cols], kind="stable")
    accepted: list[tuple[int, int, float]] = []
    for i in order:
        r, c, d = rows[i], cols[i], dist[rows[i], cols[i]]
        if all((r - ar) ** 2 + (c - ac) ** 2 >= (overlap * ad) ** 2 for ar, ac, ad in accepted):
            accepted.append((r, c, d))
    return np.array([(r, c) for r, c, _ in accepted], dtype=np.int64).reshape(-1, 2)


def _split_touching(mask: np.ndarray, min_radius: float, overlap: float = 1.0) -> np.ndarray:
    """Label image where touching round blobs get one label per fruit seed.

    Seeds come from the distance transform (:func:`_fruit_seeds`). Inside a blob with several
    seeds, each pixel goes to its nearest seed (a watershed of the distance to the seeds), so two
    touching discs are cut along the bisector through the neck between them. A blob no larger than
    1.3 x the disc of its deepest point is one round fruit and is left alone (most blobs: fast).
    """
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    count, labels = cv2.connectedComponents(mask, connectivity=8)
    labels = labels.astype(np.int32)
    if count <= 1:
        return labels
    areas = np.bincount(labels.ravel(), minlength=count)
    for label, window in enumerate(ndimage.find_objects(labels), start=1):
        if window is None:
            continue
        inside = labels[window] == label
        depth_map = np.where(inside, dist[window], 0)
        depth = float(depth_map.max())
        if depth < min_radius or areas[label] <= 1.3 * np.pi * depth ** 2:
            continue
        seeds = _fruit_seeds(depth_map, min_radius, overlap)
        if len(seeds) < 2:
            continue
        own_seeds = np.zeros(inside.shape, np.int32)
        own_seeds[seeds[:, 0], seeds[:, 1]] = np.arange(1, len(seeds) + 1)
        # nearest seed of this blob for every pixel of the window
        _, nearest = ndimage.distance_transform_edt(own_seeds == 0, return_indices=True)
        parts = own_seeds[nearest[0], nearest[1]]
        for seed in range(2, len(seeds) + 1):  # seed 1 keeps the blob's label
            labels[window][inside & (parts == seed)] = count
            count += 1
    return labels


def blobs_from_probability(probability: np.ndarray, threshold: float = 0.5, min_area_px: int = 20,
                           split_touching: bool = False, min_radius_px: float = 3.0) -> Detections:
    """Fruit blobs of one frame.

    Args:
        probability: ``(H, W)`` float fruit probability in [0, 1].
        threshold: pixels above it are fruit.
        min_area_px: smaller blobs are dropped.
        split_touching: split blobs with several distance-transform peaks (watershed).
        min_radius_px: with ``split_touching``, peaks closer than about twice this merge.

    Returns:
        Detections with centroid centres, bounding boxes, pixel areas, mean probability as score,
        and outer contours.
    """
    probability = np.asarray(probability, dtype=np.float32)
    if probability.ndim != 2:
        raise ValueError(f"probability must be (H, W), got {probability.shape}")
    mask = (probability > threshold).astype(np.uint8)
    if split_touching:
        labels = _split_touching(mask, min_radius_px)
    else:
        _, labels = cv2.connectedComponents(mask, connectivity=8)
    flat = labels.ravel()
    counts = np.bincount(flat)
    sums = np.bincount(flat, weights=probability.ravel(), minlength=len(counts))
    boxes, centers, areas, scores, contours = [], [], [], [], []
    # Work inside each blob's bounding slice: whole-frame masks per blob would cost O(blobs x pixels).
    for index, window in enumerate(ndimage.find_objects(labels), start=1):
        if window is None or counts[index] < max(1, min_area_px):
            continue
        rows, cols = window
        blob = (labels[window] == index).astype(np.uint8)
        found, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(cols.start, rows.start))
        moments = cv2.moments(blob, binaryImage=True)
        area = float(counts[index])
        boxes.append([cols.start, rows.start, cols.stop, rows.stop])
        # +0.5: pixel (i, j) covers [i, i+1) x [j, j+1), its centre is at (i + 0.5, j + 0.5).
        centers.append([cols.start + moments["m10"] / moments["m00"] + 0.5,
                        rows.start + moments["m01"] / moments["m00"] + 0.5])
        areas.append(area)
        scores.append(float(np.clip(sums[index] / area, 0, 1)))
        # a copy: OpenCV's arrays keep the whole frame's contour storage alive (about 1 MB a frame)
        contours.append(max(found, key=len).reshape(-1, 2).copy())
    if not boxes:
        return Detections.empty()
    return Detections(boxes=boxes, centers=centers, areas=areas, scores=scores, contours=tuple(contours))
