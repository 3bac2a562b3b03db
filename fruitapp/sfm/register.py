"""The frames between keyframes registered to the keyframes' model: the keyframes' triangulated
keypoints followed into each frame by KLT, then its pose from those 2D-3D matches (pycolmap's
absolute pose: RANSAC, then refinement with the focal held fixed).

Why: poses interpolated between keyframes missed every-frame SfM's rotations by a median 0.13
degrees on rendered day blocks, a fifth of the median blob's radius (11 px), and
the duplicate rule's joint fits need the blob centres of two tracks of one fruit to meet within a
quarter radius: the keyframes lost duplicates that every-frame SfM found. Registered, the frames
missed by 0.07 degrees (docs/BENCHMARKS.md, "Real time").

A frame keeps its interpolated pose when too few keypoints follow into it or when the registered
pose lies far from the interpolated one (a wrong RANSAC fit on a frame of few fruit).

The frames before the first registered keyframe and after the last, where no spline reaches, are
registered from that keyframe alone: left without a pose, their fruit could not be placed in 3D,
so no size or depth rule could reject them (a seed-3 day tree counted 14 such fruit, 126 against
every-frame SfM's 113; docs/BENCHMARKS.md).
"""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from ..core.types import CameraIntrinsics
from .colmap import RANDOM_SEED, SfmResult
from .merge import centres, turn_degrees

FOLLOW_SIDE = 640
"""The keypoints are followed in the frames shrunk to this longer side (at most halved): at full size
on 1280x960 frames KLT was 80% of the time, and the poses came out no closer (docs/BENCHMARKS.md)."""
KLT_WINDOW = 21
KLT_LEVELS = 3
"""Pyramid levels: a keyframe's fruit moved ``sfm.keyframe_parallax`` of the width (32 px of a 640
px frame at 5%) by the next keyframe; 3 levels follow about 80 px."""
GUESSED_LEVELS = 1
"""Levels when KLT starts from where the interpolated pose projects a keypoint (a median 0.13 degrees,
2 px at 1024 px focal, off): the search needs no coarse levels, and is about 3x faster."""
FORWARD_BACKWARD_PX = 1.0
"""A keypoint is dropped when KLT back from the frame lands further than this (in the shrunk frame's
pixels) from where it was."""
MAX_ERROR_PX = 4.0
"""RANSAC's inlier threshold (COLMAP's own two-view default)."""
MIN_INLIERS = 30
"""Fewer inliers and the frame keeps its interpolated pose."""
MAX_TURN_DEGREES = 1.0
"""A registered pose turned further than this from the interpolated one (whose median error is 0.13
degrees) is a wrong fit; so is one whose centre moved further than the median step between keyframes."""
MAX_WAITING = 60
"""Frames held (grey and shrunk: 0.3 MB a 1280x960 frame) until the next registered keyframe; past
this, as in a long stretch whose keyframes did not register, the oldest is registered from the last
keyframe alone."""
END_SLACK = 2.0
"""A frame past the first or last registered keyframe has no interpolated pose to be checked against:
its pose may lie at most this many times the pass's median motion per frame (turn and distance,
between registered keyframes) times the frames from that keyframe, beyond the between-frames' own
bounds. Every-frame SfM's rendered walks turned 0.8-0.9 degrees over 5 frames (at most 2.3)."""


def register_between(frames: Iterable[tuple[str, np.ndarray]], frame_names: list[str], keys: np.ndarray,
                     model: SfmResult, prior: np.ndarray, camera: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``(len(frame_names), 3, 4)`` and which frames have one: the registered keyframes' own
    poses, the frames between the first and last of them registered to the model, and those before
    the first and after the last registered from it alone.

    ``frames`` yields (name, image) of the frames in order (those it leaves out get no pose); ``keys``
    are the keyframes' positions in ``frame_names`` (the model's images in order); ``prior`` the
    interpolated poses, against which each registered pose between keyframes is checked."""
    poses = np.full((len(frame_names), 3, 4), np.nan)
    registered = np.zeros(len(frame_names), bool)
    poses[keys] = model.cam_from_world
    registered[keys] = model.registered
    known = keys[model.registered]
    if len(known) < 2:
        return poses, registered
    position = {name: k for k, name in enumerate(frame_names)}
    moves = np.linalg.norm(np.diff(centres(poses[known]), axis=0), axis=1)
    step = float(np.median(moves))
    fit = _PoseFit(model.points, camera, step)
    gaps = np.diff(known)
    per_frame = (float(np.median(moves / gaps)), float(np.median(turn_degrees(poses[known[:-1]], poses[known[1:]]) / gaps)))
    keypoints = {k: model.observations.get(model.image_names[i], (np.zeros((0, 2)), np.zeros(0, np.int64)))
                 for i, k in enumerate(keys) if model.registered[i]}
    last_key: tuple[np.ndarray, int] | None = None  # the last registered keyframe's grey image, position
    waiting: list[tuple[int, np.ndarray]] = []

    def register(frame: int, target: np.ndarray, sources: list[tuple[np.ndarray, int]]) -> None:
        near = None
        if len(sources) == 1 and not known[0] <= frame <= known[-1]:  # past an end: near its keyframe
            anchor = sources[0][1]
            apart = END_SLACK * abs(frame - anchor)
            near = (poses[anchor], MAX_TURN_DEGREES + apart * per_frame[1], step + apart * per_frame[0])
        pose = fit.pose(target, [(g, keypoints[s]) for g, s in sources], prior[frame], near)
        if pose is not None:
            poses[frame], registered[frame] = pose, True

    for name, image in frames:
        k = position.get(name)
        if k is None:
            continue
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if fit.scale < 1:
            gray = cv2.resize(gray, None, fx=fit.scale, fy=fit.scale, interpolation=cv2.INTER_AREA)
        if k not in keypoints:
            waiting.append((k, gray))
            if len(waiting) > MAX_WAITING:
                register(*waiting.pop(0), [last_key] if last_key is not None else [])
            continue
        for frame, target in waiting:
            register(frame, target, ([last_key] if last_key is not None else []) + [(gray, k)])
        waiting, last_key = [], (gray, k)
    for frame, target in waiting:  # after the last registered keyframe
        register(frame, target, [last_key] if last_key is not None else [])
    return poses, registered


class _PoseFit:
    """A frame's pose from a model's keypoints followed into it: what every frame of one pass shares
    (the model's points, the camera, COLMAP's options, the scale the frames are followed at)."""

    def __init__(self, points: np.ndarray, camera: CameraIntrinsics, step: float):
        import pycolmap  # lazy: pycolmap is slow to import

        self.points, self.camera, self.step = points, camera, step
        self.scale = max(min(1.0, FOLLOW_SIDE / max(camera.width, camera.height)), 0.5)
        self.colmap_camera = pycolmap.Camera(model="PINHOLE", width=camera.width, height=camera.height,
                                             params=[camera.fx, camera.fy, camera.cx, camera.cy])
        self.estimation = pycolmap.AbsolutePoseEstimationOptions()
        self.estimation.ransac.max_error = MAX_ERROR_PX
        # unseeded, each fit drew on from the fits this thread made before (another tree, another count)
        self.estimation.ransac.random_seed = RANDOM_SEED
        self.refinement = pycolmap.AbsolutePoseRefinementOptions()
        self.refinement.refine_focal_length = False
        self.refinement.refine_extra_params = False
        self.solve = pycolmap.estimate_and_refine_absolute_pose

    def projected(self, rows: np.ndarray, cam_from_world: np.ndarray) -> np.ndarray:
        """``(P, 2)`` the pixels (COLMAP's convention) of the points ``rows`` seen from ``cam_from_world``."""
        seen = self.points[rows] @ cam_from_world[:, :3].T + cam_from_world[:, 3]
        depth = np.where(np.abs(seen[:, 2]) > 1e-9, seen[:, 2], 1e-9)
        return np.column_stack([self.camera.fx * seen[:, 0] / depth + self.camera.cx,
                                self.camera.fy * seen[:, 1] / depth + self.camera.cy])

    def pose(self, target: np.ndarray, sources: list[tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]],
             prior: np.ndarray, near: tuple[np.ndarray, float, float] | None = None) -> np.ndarray | None:
        """The ``(3, 4)`` pose of the frame ``target`` (grey, shrunk by ``scale``) from the keypoints
        of ``sources`` (keyframe grey image, (pixels, point rows)) followed into it; None when too few
        follow or the fit lies far from ``prior`` (NaN: no prior, KLT from where the keypoints were).
        ``near`` (pose, degrees, distance): without a prior, how far from that pose the fit may lie."""
        found_xy, found_rows = [], []
        guessed = bool(np.all(np.isfinite(prior)))
        for source, (xy, rows) in sources:
            if not len(xy):
                continue
            # COLMAP's pixels start at the first pixel's corner, OpenCV's at its centre
            start = (xy * self.scale - 0.5).astype(np.float32).reshape(-1, 1, 2)
            if guessed:  # from where the interpolated pose puts them: a few pixels off, one level
                moved, levels, flags = (self.projected(rows, prior) * self.scale - 0.5).astype(
                    np.float32).reshape(-1, 1, 2), GUESSED_LEVELS, cv2.OPTFLOW_USE_INITIAL_FLOW
            else:  # from where they were, through the whole pyramid
                moved, levels, flags = start.copy(), KLT_LEVELS, 0
            moved, status, _ = cv2.calcOpticalFlowPyrLK(source, target, start, moved,
                                                        winSize=(KLT_WINDOW, KLT_WINDOW), maxLevel=levels, flags=flags)
            back, back_status, _ = cv2.calcOpticalFlowPyrLK(target, source, moved, start.copy(),
                                                            winSize=(KLT_WINDOW, KLT_WINDOW), maxLevel=levels,
                                                            flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            ok = (status.ravel() == 1) & (back_status.ravel() == 1)
            ok &= np.linalg.norm((back - start).reshape(-1, 2), axis=1) < FORWARD_BACKWARD_PX
            found_xy.append((moved.reshape(-1, 2)[ok] + 0.5) / self.scale)
            found_rows.append(rows[ok])
        if not found_xy or sum(len(r) for r in found_rows) < MIN_INLIERS:
            return None
        fit = self.solve(np.concatenate(found_xy).astype(np.float64), self.points[np.concatenate(found_rows)],
                         self.colmap_camera, self.estimation, self.refinement)
        if fit is None or int(np.sum(fit["inlier_mask"])) < MIN_INLIERS:
            return None
        pose = np.asarray(fit["cam_from_world"].matrix(), np.float64)
        if guessed:
            near = (prior, MAX_TURN_DEGREES, self.step)
        if near is None:
            return pose
        reference, max_turn, max_move = near
        moved_by = np.linalg.norm(centres(pose[None])[0] - centres(reference[None])[0])
        return pose if turn_degrees(pose, reference) <= max_turn and moved_by <= max_move else None
