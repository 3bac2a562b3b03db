"""The count correction (paper, end of "3D Fruit Localization"): pure functions on landmarks.

Each counted landmark gets one reason, in this order:

1. ``unlocalized``: not placed in 3D; kept (no evidence rejects it).
2. ``depth``: deeper than ``depth_factor`` x the reference depth, i.e. the row behind (paper: 1.5 x
   the mean depth). The reference is, with ``depth_rule="paper"``, the mean depth of the localized
   counted fruit; with ``"near_cluster"``, the median depth of the nearer of two depth clusters
   (log depths split by Otsu's rule, kept when the far cluster is at least 1.5 x as deep; otherwise
   the median of all).
   When the row behind shows as many fruit as the target row, the paper's mean moves back and its
   rule keeps them; the near cluster does not move.
3. ``size_small`` / ``size_large``: relative size (size over the mean size of the fruit left after
   the depth rule) below ``size_min`` or above ``size_max`` (paper: 0.5 and 4). The paper applies
   size before depth; here depth comes first because the far row's blobs, bloated by the
   segmentation at a few pixels across, inflate the mean size and make the near row's fruit look
   small (measured on rendered trees: docs/BENCHMARKS.md).
4. ``duplicate_of N``: two tracks of one fruit (lost, then found again). They were never seen in
   the same frame (their frame spans do not overlap), and either their 3D centres lie closer than
   ``duplicate_distance`` x the mean of their two radii, or their blob centres, triangulated together
   as one point, reproject within ``duplicate_reprojection`` blob radii (the landmarks'
   ``rejoin_scores``; this test does not suffer the depth scatter of the 3D centres). The later
   track is the duplicate of the earlier one.

The corrected count is the number of ``kept`` and ``unlocalized`` landmarks.
"""

from __future__ import annotations

import numpy as np

from ..core.config import CorrectConfig
from ..core.types import Correction, Landmarks, Reason

MIN_CLUSTER_GAP = np.log(1.5)
"""The near-cluster rule keeps a two-cluster split only when the far cluster's median depth is at
least 1.5 times the near one's (a row behind; within one canopy the depths spread far less)."""


def reference_depth(depths: np.ndarray, rule: str) -> float:
    """The depth the depth rule compares with (see the module docstring)."""
    depths = depths[np.isfinite(depths) & (depths > 0)]
    if not len(depths):
        return float("nan")
    if rule == "paper":
        return float(depths.mean())
    if rule != "near_cluster":
        raise ValueError(f"depth_rule must be 'paper' or 'near_cluster', got {rule!r}")
    logs = np.sort(np.log(depths))
    n = len(logs)
    if n >= 4:
        # two clusters of log depth split where the between-class variance is largest (Otsu's rule on a
        # line): a few fruit in between do not hide a gap as they would for a largest-gap rule
        k = np.arange(1, n)
        prefix = np.cumsum(logs)[:-1]
        near_mean = prefix / k
        far_mean = (logs.sum() - prefix) / (n - k)
        between = k * (n - k) * (far_mean - near_mean) ** 2
        allowed = k >= max(2, n // 10)   # at least a tenth of the fruit (and two) in the near cluster
        if allowed.any():
            best = int(np.argmax(np.where(allowed, between, -np.inf)))
            near, far = logs[:best + 1], logs[best + 1:]
            if np.median(far) - np.median(near) >= MIN_CLUSTER_GAP:
                return float(np.exp(np.median(near)))
    return float(np.exp(np.median(logs)))


def correct(landmarks: Landmarks, config: CorrectConfig, merged_into: np.ndarray | None = None) -> Correction:
    """Give every landmark its reason, with the relative sizes and depths the rules compared.
    ``merged_into``: per landmark, the track id of the fruit it was merged into (count.fruits), -1 for
    the ones that stand for a fruit; the merged ones take no part in the rules."""
    n = len(landmarks)
    reasons = np.full(n, Reason.KEPT, dtype=np.int8)
    duplicate_of = np.full(n, -1, dtype=np.int64)
    merged = np.zeros(n, bool) if merged_into is None else np.asarray(merged_into) >= 0
    localized = landmarks.localized & np.isfinite(landmarks.sizes) & ~merged
    reasons[~localized] = Reason.UNLOCALIZED
    reasons[merged] = Reason.MERGED
    if merged.any():
        duplicate_of[merged] = np.asarray(merged_into)[merged]
    relative_sizes = np.full(n, np.nan)
    relative_depths = np.full(n, np.nan)
    if localized.any():
        reference = reference_depth(landmarks.depths[localized], config.depth_rule)
        relative_depths[localized] = landmarks.depths[localized] / reference
        deep = localized & (relative_depths > config.depth_factor)
        reasons[deep] = Reason.DEPTH
        near = localized & ~deep
        if near.any():
            mean_size = landmarks.sizes[near].mean()
            relative_sizes[localized] = landmarks.sizes[localized] / mean_size
            reasons[near & (relative_sizes < config.size_min)] = Reason.SIZE_SMALL
            reasons[near & (relative_sizes > config.size_max)] = Reason.SIZE_LARGE
        _mark_duplicates(landmarks, reasons, duplicate_of, config.duplicate_distance, config.duplicate_reprojection)
    return Correction(landmarks=landmarks, reasons=reasons, duplicate_of=duplicate_of,
                      relative_depths=relative_depths, relative_sizes=relative_sizes)


def _mark_duplicates(landmarks: Landmarks, reasons: np.ndarray, duplicate_of: np.ndarray, factor: float,
                     reprojection: float = 0.0) -> None:
    if factor <= 0 and reprojection <= 0:
        return
    candidates = np.flatnonzero(reasons == Reason.KEPT)
    order = candidates[np.argsort(landmarks.first_frames[candidates], kind="stable")]
    if len(order) < 2:
        return
    positions = landmarks.positions_world[order]
    first, last = landmarks.first_frames[order], landmarks.last_frames[order]
    radii = landmarks.radii[order]
    distance = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
    apart = (first[None, :] > last[:, None]) | (first[:, None] > last[None, :])  # never in one frame together
    close = apart & (distance < factor * (radii[:, None] + radii[None, :]) / 2)
    if reprojection > 0 and len(landmarks.rejoin_pairs):
        column = {int(t): k for k, t in enumerate(landmarks.track_ids[order])}
        for (a, b), score in zip(landmarks.rejoin_pairs.tolist(), landmarks.rejoin_scores.tolist()):
            if score < reprojection and a in column and b in column:
                close[column[a], column[b]] = close[column[b], column[a]] = True
    np.fill_diagonal(close, False)
    taken = np.zeros(len(order), bool)
    for i in range(len(order)):  # earliest first: a kept fruit claims the later tracks close to it
        if taken[i] or not close[i].any():
            continue
        later = np.flatnonzero(close[i] & ~taken)
        later = later[later > i]
        taken[later] = True
        reasons[order[later]] = Reason.DUPLICATE
        duplicate_of[order[later]] = landmarks.track_ids[order[i]]
