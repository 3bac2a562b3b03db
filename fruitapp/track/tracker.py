"""Tracking between frames, as in the paper (section "Tracking between frames").

For every pair of frames (k, k+1), with the n fruit of frame k and the m fruit of frame k+1:

1. KLT (cv2.calcOpticalFlowPyrLK) moves each centre p_{i,k} to frame k+1, seeded with the velocity of
   its Kalman state as the initial flow (OPTFLOW_USE_INITIAL_FLOW); the flow is d_{i,k}.
2. Kalman filter (filterpy) per fruit, state x = [u, v, u', v'], A = [[I, I], [0, I]], H = I (4x4),
   measurement z_{i,k+1} = [p_{i,k} + d_{i,k}, mean flow of the previous frame pair]. Q and R have
   the larger noise along the camera's direction of motion, which is measured from the flow.
3. Hungarian assignment (scipy) with the paper's final cost
       c(i, j) = ||p_hat_{i,k+1} - p_{j,k+1}||^2 / (a_{i,k} + a_{j,k+1}) + (1 - overlap(i, j)),
   a = bounding-box areas, overlap = IoU of box i moved to p_hat with box j; costs above ``max_cost``
   are refused (gating).
4. Re-initialisation: every fruit of frame k+1 gets x = [its centre, mean flow of pair (k, k+1)] and
   a fresh covariance (P0 = R: the state is a measurement).

Because all filters share A, H, Q, R and restart from the same P0 every frame, their covariances and
gains are identical; filterpy's ``predict``/``update`` are therefore applied to all n states at once
(a 4 x n state matrix), which is the same arithmetic as n separate filters and keeps tracking fast.

A track's age is the number of frames it was seen in; it is lost when it finds no match, and counted
then if its age reaches the threshold (default: a third of the frames a fruit stays in view).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np
from filterpy.kalman import predict as kalman_predict
from scipy.optimize import linear_sum_assignment

from ..core.config import TrackConfig
from ..core.types import Detections, SequenceDetections, SequenceTracks, Track
from ..geometry.boxes import box_iou

A = np.array([[1.0, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]])
H = np.eye(4)
_KLT_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)


def _directional(along: float, across: float, direction: np.ndarray) -> np.ndarray:
    """2x2 covariance with variance ``along`` in ``direction`` and ``across`` perpendicular to it."""
    e = direction / np.linalg.norm(direction)
    outer = np.outer(e, e)
    return along * outer + across * (np.eye(2) - outer)


def noise_matrices(config: TrackConfig, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Q and R (4x4) for a camera moving along ``direction`` in the image (any non-zero 2-vector).

    Q: ``q_along`` / ``q_across`` for both position and velocity. R: ``r_position`` and ``r_velocity``
    across the motion, scaled by the same along/across ratio as Q along it.
    """
    if not np.any(direction):
        direction = np.array([1.0, 0.0])
    ratio = config.q_along / config.q_across
    q = _directional(config.q_along, config.q_across, direction)
    r_pos = _directional(config.r_position * ratio, config.r_position, direction)
    r_vel = _directional(config.r_velocity * ratio, config.r_velocity, direction)
    zero = np.zeros((2, 2))
    return np.block([[q, zero], [zero, q]]), np.block([[r_pos, zero], [zero, r_vel]])


def paper_cost(predicted: np.ndarray, boxes_k: np.ndarray, centres_k: np.ndarray, boxes_k1: np.ndarray,
               centres_k1: np.ndarray) -> np.ndarray:
    """The paper's final cost (n, m): centre distance^2 over the sum of box areas, plus 1 - overlap."""
    area_k = np.maximum((boxes_k[:, 2] - boxes_k[:, 0]) * (boxes_k[:, 3] - boxes_k[:, 1]), 1.0)
    area_k1 = np.maximum((boxes_k1[:, 2] - boxes_k1[:, 0]) * (boxes_k1[:, 3] - boxes_k1[:, 1]), 1.0)
    distance2 = np.sum((predicted[:, None, :] - centres_k1[None, :, :]) ** 2, axis=2)
    moved = boxes_k + np.tile(predicted - centres_k, 2)
    return distance2 / (area_k[:, None] + area_k1[None, :]) + (1.0 - box_iou(moved, boxes_k1))


def assign(cost: np.ndarray, max_cost: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost matching (scipy's Hungarian solver) without pairs costing more than ``max_cost``.

    Returns matched row and column indices; handles empty sides and non-finite costs.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    allowed = np.isfinite(cost) & (cost <= max_cost)
    # Refused pairs cost more than any allowed matching could, so they are only chosen when nothing else
    # is left, and are dropped afterwards.
    big = max_cost * (min(cost.shape) + 1) + 1.0
    rows, cols = linear_sum_assignment(np.where(allowed, cost, big))
    keep = allowed[rows, cols]
    return rows[keep].astype(np.int64), cols[keep].astype(np.int64)


def kalman_gain(p_prior: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The Kalman gain, shared by all fruit this frame (it does not depend on their states):
    K = P⁻ Hᵀ (H P⁻ Hᵀ + R)⁻¹, computed as filterpy's ``update`` does (its own function takes one
    state vector; here every fruit's state is a column of one matrix)."""
    s = H @ p_prior @ H.T + r            # innovation covariance S = H P⁻ Hᵀ + R
    return p_prior @ H.T @ np.linalg.inv(s)


def kalman_correct(centres: np.ndarray, velocity: np.ndarray, flow: np.ndarray, mean_flow_prev: np.ndarray,
                   q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The paper's Kalman step for n fruit at once; returns the corrected centres p_hat (n, 2).

    State x = [p_{i,k}, velocity] (the re-initialised state, covariance P0 = R), predicted with A and Q,
    then updated with z = [p_{i,k} + d_{i,k}, mean flow of the previous pair] through H and R.
    """
    n = len(centres)
    x = np.vstack([centres.T, np.repeat(np.asarray(velocity, float)[:, None], n, axis=1)])        # (4, n)
    z = np.vstack([(centres + flow).T, np.repeat(np.asarray(mean_flow_prev, float)[:, None], n, axis=1)])
    x_prior, p_prior = kalman_predict(x, r.copy(), A, q)   # x⁻ = A x, P⁻ = A P0 Aᵀ + Q (filterpy)
    gain = kalman_gain(p_prior, r)
    return (x_prior + gain @ (z - H @ x_prior))[:2].T.reshape(-1, 2)  # x̂ = x⁻ + K (z − H x⁻)


def global_shift(prev_gray: np.ndarray, gray: np.ndarray) -> np.ndarray:
    """Whole-image translation between two frames (phase correlation at 1/4 size), in pixels [dx, dy].

    Only used before the first flow is known (the paper's velocity needs a previous frame pair).
    """
    scale = 0.25
    a = cv2.resize(prev_gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA).astype(np.float32)
    b = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA).astype(np.float32)
    window = cv2.createHanningWindow(a.shape[::-1], cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(a, b, window)
    return np.array([dx, dy]) / scale


@dataclass
class _OpenTrack:
    track_id: int
    frames: list[int] = field(default_factory=list)
    rows: list[int] = field(default_factory=list)
    missed: int = 0

    def close(self, detections: list[Detections]) -> Track:
        frames = np.array(self.frames)
        rows = np.array(self.rows)
        return Track(track_id=self.track_id, frames=frames, detection_indices=rows,
                     centers=np.array([detections[f].centers[r] for f, r in zip(frames, rows)]).reshape(-1, 2),
                     boxes=np.array([detections[f].boxes[r] for f, r in zip(frames, rows)]).reshape(-1, 4),
                     areas=np.array([detections[f].areas[r] for f, r in zip(frames, rows)]))


@dataclass
class StepResult:
    """What one frame pair gave: the matches, the flow and the filtered predictions (for drawing)."""

    rows: np.ndarray         # matched heads (rows of the previous frame's heads)
    cols: np.ndarray         # matched detections of the new frame
    flow: np.ndarray         # (n, 2) KLT flow of the heads
    predicted: np.ndarray    # (n, 2) Kalman-corrected centres in the new frame
    mean_flow: np.ndarray    # (2,)


class PaperTracker:
    """The paper's frame-to-frame step: flow, filter and assign the previous frame's fruit ("heads").

    Heads are the fruit detected in the previous frame, plus, with ``max_missed`` > 0, tracks carried
    on by their prediction through frames where they were not detected (``observed`` False: they do
    not count towards the mean flow).
    """

    def __init__(self, config: TrackConfig = TrackConfig()):
        self.config = config
        self._gray: np.ndarray | None = None
        self._velocity = np.zeros(2)        # re-initialised velocity of every fruit: mean flow of the last pair
        self._mean_flow_prev = np.zeros(2)  # the measured velocity: mean flow of the previous pair
        self._have_flow = False
        self.mean_flows: list[np.ndarray] = []

    def step(self, gray: np.ndarray, centres: np.ndarray, boxes: np.ndarray, observed: np.ndarray,
             detections: Detections) -> StepResult | None:
        """Advance to frame ``gray`` (uint8) with its ``detections``; heads are in the previous frame."""
        prev_gray, self._gray = self._gray, gray
        if prev_gray is None:
            return None
        if not self._have_flow:
            self._velocity = self._mean_flow_prev = global_shift(prev_gray, gray)
            self._have_flow = True
        n = len(centres)
        if n:
            guess = centres + self._velocity
            window = (self.config.klt_window, self.config.klt_window)
            moved, status, _ = cv2.calcOpticalFlowPyrLK(
                prev_gray, gray, centres.astype(np.float32).reshape(-1, 1, 2),
                guess.astype(np.float32).reshape(-1, 1, 2), winSize=window, maxLevel=self.config.klt_levels,
                criteria=_KLT_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            ok = status.reshape(-1).astype(bool)
            flow = np.where(ok[:, None], moved.reshape(-1, 2).astype(np.float64) - centres, self._velocity)
            good = ok & observed
            mean_flow = flow[good].mean(axis=0) if good.any() else self._velocity.copy()
        else:
            flow = np.zeros((0, 2))
            mean_flow = self._velocity.copy()
        q, r = noise_matrices(self.config, mean_flow if np.any(mean_flow) else self._velocity)
        predicted = kalman_correct(centres, self._velocity, flow, self._mean_flow_prev, q, r)
        cost = paper_cost(predicted, boxes, centres, detections.boxes, detections.centers)
        rows, cols = assign(cost, self.config.max_cost)
        # Re-initialisation for the next pair: every fruit of the new frame starts from this pair's mean flow.
        self._mean_flow_prev = mean_flow
        self._velocity = mean_flow
        self.mean_flows.append(mean_flow)
        return StepResult(rows, cols, flow, predicted, mean_flow)


def frames_in_view(mean_flows: Iterable[np.ndarray], image_size: tuple[int, int]) -> float:
    """How many frames a fruit stays in view: the image extent along the motion over the median speed."""
    flows = np.array(list(mean_flows)).reshape(-1, 2)
    speed = np.linalg.norm(flows, axis=1)
    moving = flows[speed > 0.5]
    if not len(moving):
        return float(len(flows) + 1)
    direction = np.median(moving, axis=0)
    direction = direction / max(np.linalg.norm(direction), 1e-9)
    width, height = image_size
    extent = abs(direction[0]) * width + abs(direction[1]) * height
    return float(extent / np.median(np.linalg.norm(moving, axis=1)))


@dataclass
class _Head:
    """An open track's position in the current frame: observed, or predicted while it is missed."""

    track: _OpenTrack
    centre: np.ndarray
    box: np.ndarray
    observed: bool


def track_sequence(grays: Iterable[np.ndarray], detections: SequenceDetections, config: TrackConfig = TrackConfig(),
                   progress: Callable[[int, int], None] | None = None) -> SequenceTracks:
    """Track every fruit of a sequence; returns all tracks (lost ones and those open at the end).

    ``grays``: the frames as grey uint8 images, in the order of ``detections.frames``.
    """
    tracker = PaperTracker(config)
    heads: list[_Head] = []
    closed: list[Track] = []
    frames = list(detections.frames)
    next_id = 0
    total = len(frames)
    seen = 0
    for k, gray in enumerate(grays):
        if k >= total:
            break
        seen = k + 1
        current = frames[k]
        centres = np.array([h.centre for h in heads]).reshape(-1, 2)
        boxes = np.array([h.box for h in heads]).reshape(-1, 4)
        observed = np.array([h.observed for h in heads], dtype=bool)
        result = tracker.step(gray, centres, boxes, observed, current)
        new_heads: list[_Head] = []
        matched_cols: set[int] = set()
        matched_rows: set[int] = set()
        if result is not None:
            for i, j in zip(result.rows.tolist(), result.cols.tolist()):
                track = heads[i].track
                track.frames.append(k)
                track.rows.append(j)
                track.missed = 0
                new_heads.append(_Head(track, current.centers[j], current.boxes[j], True))
                matched_cols.add(j)
                matched_rows.add(i)
            for i, head in enumerate(heads):
                if i in matched_rows:
                    continue
                head.track.missed += 1
                if head.track.missed > config.max_missed:
                    closed.append(head.track.close(frames))     # lost: counted now if old enough
                else:                                           # carried on by its prediction
                    shift = result.predicted[i] - head.centre
                    new_heads.append(_Head(head.track, result.predicted[i], head.box + np.tile(shift, 2), False))
        for j in range(len(current)):
            if j not in matched_cols:
                track = _OpenTrack(next_id, [k], [j])
                next_id += 1
                new_heads.append(_Head(track, current.centers[j], current.boxes[j], True))
        heads = new_heads
        if progress is not None:
            progress(k + 1, total)
    if seen < total:
        raise ValueError(f"got {seen} frames for {total} frames of detections")
    closed.extend(h.track.close(frames) for h in heads)                 # end of the sequence: flush
    closed.sort(key=lambda t: t.track_id)
    return SequenceTracks(tracks=tuple(closed), num_frames=total,
                          frames_in_view=frames_in_view(tracker.mean_flows, detections.image_size))
