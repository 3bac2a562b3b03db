"""From a fruit probability map to fruit blobs: threshold, contours, and optional splitting of
touching fruit (distance transform + watershed). The paper: "the region inside every contour
represents our initial guess for the fruit".
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from ..core.types import Detections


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


def _split_blob(inside: np.ndarray, depth_map: np.ndarray, min_radius: float, overlap: float = 1.0) -> list[np.ndarray]:
    """One blob's pixels (``inside``, a window's boolean mask) as one mask per fruit seed.

    Seeds come from the distance transform (:func:`_fruit_seeds`). With several seeds, each pixel
    goes to its nearest seed (a watershed of the distance to the seeds), so two touching discs are
    cut along the bisector through the neck between them.
    """
    seeds = _fruit_seeds(depth_map, min_radius, overlap)
    if len(seeds) < 2:
        return [inside]
    own_seeds = np.zeros(inside.shape, np.int32)
    own_seeds[seeds[:, 0], seeds[:, 1]] = np.arange(1, len(seeds) + 1)
    _, nearest = ndimage.distance_transform_edt(own_seeds == 0, return_indices=True)
    parts = own_seeds[nearest[0], nearest[1]]
    return [inside & (parts == seed) for seed in range(1, len(seeds) + 1)]


def blobs_from_probability(probability: np.ndarray, threshold: float = 0.5, min_area_px: int = 20,
                           split_touching: bool = False, min_radius_px: float = 3.0) -> Detections:
    """Fruit blobs of one frame.

    Args:
        probability: ``(H, W)`` float fruit probability in [0, 1].
        threshold: pixels above it are fruit.
        min_area_px: smaller blobs are dropped.
        split_touching: split blobs with several distance-transform peaks (watershed). A blob no
            larger than 1.3 x the disc of its deepest point is one round fruit and is left alone.
        min_radius_px: with ``split_touching``, peaks closer than about twice this merge.

    Returns:
        Detections with centroid centres, bounding boxes, pixel areas, mean probability as score,
        and outer contours. Whole blobs come in OpenCV's label order; the further parts of split
        blobs follow them.
    """
    probability = np.asarray(probability, dtype=np.float32)
    if probability.ndim != 2:
        raise ValueError(f"probability must be (H, W), got {probability.shape}")
    mask = (probability > threshold).astype(np.uint8)
    # Labels and find_objects, not connectedComponentsWithStats: its statistics pass costs 4x the labelling.
    count, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 5) if split_touching and count > 1 else None
    first_parts: list[tuple[tuple[slice, slice], np.ndarray]] = []
    further_parts: list[tuple[tuple[slice, slice], np.ndarray]] = []
    # Everything per blob happens inside its bounding window: whole-frame masks per blob would cost
    # O(blobs x pixels).
    for label, window in enumerate(ndimage.find_objects(labels), start=1):
        if window is None:
            continue
        inside = labels[window] == label
        parts = [inside]
        if dist is not None:
            depth_map = np.where(inside, dist[window], 0)
            depth = float(depth_map.max())
            if depth >= min_radius_px and inside.sum() > 1.3 * np.pi * depth ** 2:
                parts = _split_blob(inside, depth_map, min_radius_px)
        first_parts.append((window, parts[0]))
        further_parts.extend((window, part) for part in parts[1:])
    boxes, centers, areas, scores, contours = [], [], [], [], []
    for (rows, cols), part in first_parts + further_parts:
        area = int(part.sum())
        if area < max(1, min_area_px):
            continue
        blob = part.astype(np.uint8)
        found, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(cols.start, rows.start))
        moments = cv2.moments(blob, binaryImage=True)
        part_rows, part_cols = np.nonzero(part.any(axis=1))[0], np.nonzero(part.any(axis=0))[0]
        boxes.append([cols.start + part_cols[0], rows.start + part_rows[0],
                      cols.start + part_cols[-1] + 1, rows.start + part_rows[-1] + 1])
        # +0.5: pixel (i, j) covers [i, i+1) x [j, j+1), its centre is at (i + 0.5, j + 0.5).
        centers.append([cols.start + moments["m10"] / moments["m00"] + 0.5,
                        rows.start + moments["m01"] / moments["m00"] + 0.5])
        areas.append(float(area))
        scores.append(float(np.clip(probability[rows, cols][part].mean(), 0, 1)))
        # a copy: OpenCV's arrays keep the whole frame's contour storage alive (about 1 MB a frame)
        contours.append(max(found, key=len).reshape(-1, 2).copy())
    if not boxes:
        return Detections.empty()
    return Detections(boxes=boxes, centers=centers, areas=areas, scores=scores, contours=tuple(contours))
