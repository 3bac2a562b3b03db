"""Fruit as points: the centre and radius heads' training targets and loss, and a frame's fruit read
from their maps ("objects as points", Zhou et al. 2019, CenterNet; the paper's own labels are circles).

A network with heads (``SegmentationNet.centres``) gives at 1/8 of its input, beside the two class
scores, a centre logit (one peak per fruit) and the log of the fruit's radius in 1/8 cells at every
cell. A frame's fruit are the peaks of the centre map, each with the radius read at it: two
touching fruit are two peaks however their blobs join, a fruit cut by a leaf keeps one centre, and a
fruit seen in part still has its whole radius.

Cell ``(i, j)`` of the 1/8 grid stands for the input point ``(8 (j + 0.5), 8 (i + 0.5))``: the targets
are drawn on it and the peaks are read back from it, so the two conventions cannot drift apart.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy import ndimage

from ..core.types import Detections

STRIDE = 8
"""The heads' grid: one cell per 8x8 network-input pixels (the class scores' 1/8)."""
SIGMA_SHARE = 1 / 3
"""A fruit's target peak is a Gaussian of this share of its radius (at least ``MIN_SIGMA_CELLS``): two
touching fruit, centres two radii apart, are six sigmas apart."""
MIN_SIGMA_CELLS = 0.5
RADIUS_CORE = 0.3
"""The radius is learnt at the cells where the fruit's own Gaussian is above this (its core), weighted
by it: at a peak, where it is read."""
FOCAL_ALPHA, FOCAL_BETA = 2.0, 4.0
"""CenterNet's penalty-reduced focal loss: hard cells weigh more (alpha), cells near a centre less (beta)."""
RADIUS_WEIGHT = 1.0
"""The radius term's weight beside the centre term (both about 1 at the start)."""
SUPPRESSION = 0.6
"""A peak closer than this share of a stronger peak's radius is that fruit again (a second maximum on
a large fruit); touching fruit are two radii apart, a fruit half behind another about one."""
CIRCLE_POINTS = 24


def _grid_centres(cells: int) -> np.ndarray:
    return (np.arange(cells) + 0.5) * STRIDE


def centre_targets(fruit: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The heads' targets for an input of ``height`` x ``width`` pixels (multiples of ``STRIDE``) with
    ``fruit`` ``(k, 3)`` = ``[x, y, radius]`` in its pixels (fruit whose centre lies outside still
    shade the cells they reach).

    Returns ``(heat, peaks, log_radius, weight)``, each ``(height / 8, width / 8)`` float32: the
    Gaussian peaks (1 at each fruit's own cell), 1 at those cells, the log radius in cells, and where
    (and how much) the radius is learnt."""
    rows, cols = height // STRIDE, width // STRIDE
    heat = np.zeros((rows, cols), np.float32)
    peaks = np.zeros((rows, cols), np.float32)
    log_radius = np.zeros((rows, cols), np.float32)
    weight = np.zeros((rows, cols), np.float32)
    ys, xs = _grid_centres(rows), _grid_centres(cols)
    for x, y, radius in np.asarray(fruit, np.float64).reshape(-1, 3):
        if radius <= 0 or not (-radius <= x <= width + radius and -radius <= y <= height + radius):
            continue
        sigma = max(MIN_SIGMA_CELLS * STRIDE, SIGMA_SHARE * radius)
        reach = 3 * sigma
        r0, r1 = np.searchsorted(ys, y - reach), np.searchsorted(ys, y + reach, side="right")
        c0, c1 = np.searchsorted(xs, x - reach), np.searchsorted(xs, x + reach, side="right")
        if r0 >= r1 or c0 >= c1:
            continue
        gauss = np.exp(-((ys[r0:r1, None] - y) ** 2 + (xs[None, c0:c1] - x) ** 2) / (2 * sigma ** 2)).astype(np.float32)
        core = gauss > np.maximum(weight[r0:r1, c0:c1], RADIUS_CORE)
        log_radius[r0:r1, c0:c1][core] = np.log(radius / STRIDE)
        weight[r0:r1, c0:c1][core] = gauss[core]
        np.maximum(heat[r0:r1, c0:c1], gauss, out=heat[r0:r1, c0:c1])
        row, col = int(y // STRIDE), int(x // STRIDE)
        if 0 <= row < rows and 0 <= col < cols:
            peaks[row, col] = 1.0
            heat[row, col] = 1.0
    return heat, peaks, log_radius, weight


def centre_loss(heads: torch.Tensor, heat: torch.Tensor, peaks: torch.Tensor, log_radius: torch.Tensor,
                weight: torch.Tensor) -> torch.Tensor:
    """The heads' loss: ``heads`` ``(B, 2, h, w)`` (centre logit, log radius), the rest ``(B, h, w)``
    from :func:`centre_targets`. Focal loss on the centres over the number of fruit, plus L1 on the
    log radius at the fruit cores."""
    logit, predicted_radius = heads[:, 0].float(), heads[:, 1].float()
    log_p = torch.nn.functional.logsigmoid(logit)
    log_not_p = torch.nn.functional.logsigmoid(-logit)
    p = log_p.exp()
    positive = peaks * (1 - p) ** FOCAL_ALPHA * log_p
    negative = (1 - peaks) * (1 - heat) ** FOCAL_BETA * p ** FOCAL_ALPHA * log_not_p
    centres = -(positive.sum() + negative.sum()) / peaks.sum().clamp(min=1)
    radius = (weight * (predicted_radius - log_radius).abs()).sum() / weight.sum().clamp(min=1)
    return centres + RADIUS_WEIGHT * radius


def circle_outline(x: float, y: float, radius: float) -> np.ndarray:
    """``CIRCLE_POINTS`` points of a circle, ``[x, y]`` int32 (a detection's outline)."""
    angles = np.linspace(0, 2 * np.pi, CIRCLE_POINTS, endpoint=False)
    return np.round(np.stack([x + radius * np.cos(angles), y + radius * np.sin(angles)], axis=1) - 0.5).astype(np.int32)


def _subcell(p: np.ndarray, row: int, col: int) -> tuple[float, float]:
    """The peak's offset within its cell from a parabola through it and its neighbours, each axis."""
    def offset(before: float, at: float, after: float) -> float:
        curve = before - 2 * at + after
        return float(np.clip(0.5 * (before - after) / curve, -0.5, 0.5)) if curve < 0 else 0.0

    rows, cols = p.shape
    dy = offset(p[row - 1, col], p[row, col], p[row + 1, col]) if 0 < row < rows - 1 else 0.0
    dx = offset(p[row, col - 1], p[row, col], p[row, col + 1]) if 0 < col < cols - 1 else 0.0
    return dx, dy


def fruit_from_centres(centre_logit: np.ndarray, log_radius: np.ndarray, threshold: float,
                       min_radius_px: float = 0.0) -> Detections:
    """A frame's fruit from its heads' maps (``(h, w)`` each, the network input being ``8h x 8w``):
    the local maxima of the centre probability above ``threshold``, strongest first, each dropped
    within ``SUPPRESSION`` x the radius of a stronger one, each with the radius read at its cell.

    The detections are in network-input pixels: centre, the circle's box, area pi r^2, the peak's
    probability as score, the circle as outline. Fruit of a radius under ``min_radius_px`` are left out."""
    p = 1 / (1 + np.exp(-np.asarray(centre_logit, np.float64)))
    peak = (p >= ndimage.maximum_filter(p, size=3, mode="constant", cval=0.0)) & (p > threshold)
    rows, cols = np.nonzero(peak)
    order = np.argsort(-p[rows, cols], kind="stable")
    kept: list[tuple[float, float, float, float]] = []
    for i in order:
        row, col = int(rows[i]), int(cols[i])
        dx, dy = _subcell(p, row, col)
        x, y = (col + 0.5 + dx) * STRIDE, (row + 0.5 + dy) * STRIDE
        radius = float(np.exp(np.clip(log_radius[row, col], -3.0, 6.0))) * STRIDE
        if radius < min_radius_px:
            continue
        if any((x - kx) ** 2 + (y - ky) ** 2 < (SUPPRESSION * kr) ** 2 for kx, ky, kr, _ in kept):
            continue
        kept.append((x, y, radius, float(p[row, col])))
    if not kept:
        return Detections.empty()
    x, y, r, score = (np.array(v) for v in zip(*kept))
    height, width = np.array(centre_logit.shape) * STRIDE
    boxes = np.stack([np.clip(x - r, 0, width), np.clip(y - r, 0, height),
                      np.clip(x + r, 0, width), np.clip(y + r, 0, height)], axis=1)
    return Detections(boxes=boxes, centers=np.stack([x, y], axis=1), areas=np.pi * r ** 2,
                      scores=np.clip(score, 0, 1), contours=tuple(circle_outline(*f) for f in zip(x, y, r)))


def with_uncovered_blobs(fruit: Detections, blobs: Detections) -> Detections:
    """``fruit`` (found by their centres) and the ``blobs`` whose centroid no fruit's circle covers: a
    fruit whose centre the heads missed is still found where the mask sees it, while the pieces of a
    fruit cut by a leaf, and the halves of two touching fruit, lie within their fruit's circles and
    add nothing."""
    if not len(blobs):
        return fruit
    if not len(fruit):
        return blobs
    offsets = blobs.centers[:, None, :] - fruit.centers[None, :, :]
    covered = (np.hypot(offsets[..., 0], offsets[..., 1]) < fruit.radii[None, :]).any(axis=1)
    extra = blobs[~covered]
    if not len(extra):
        return fruit
    contours = fruit.contours + extra.contours if fruit.contours and extra.contours else ()
    return Detections(boxes=np.concatenate([fruit.boxes, extra.boxes]),
                      centers=np.concatenate([fruit.centers, extra.centers]),
                      areas=np.concatenate([fruit.areas, extra.areas]),
                      scores=np.concatenate([fruit.scores, extra.scores]), contours=contours)
