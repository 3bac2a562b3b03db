"""SfM on keyframes: reconstruct a subset of the frames, far enough apart to see parallax, then
register the frames between them to that model (``register.py``), or interpolate their poses along
the camera's path where they do not register.

Why: SfM is most of a tree's cost (SIFT on every frame, matching, bundle adjustment) while neighbouring
frames at 10 Hz add little to the model: the camera moved a few centimetres. The fruit's own motion
in the image says how far it moved: a keyframe is taken each time the fruit have moved
``parallax`` of the image width since the last one (the median displacement of the tracked fruit
from frame to frame, summed). The frames between two registered keyframes are posed from the
keyframes' keypoints followed into them; a frame where too few follow gets the pose between its
neighbours': rotations and centres along cubic splines, by frame index (a hand-held camera sways
smoothly at 10 Hz). They have no 3D points of their own: the landmarks stage gathers a fruit's
points from the keyframes it is seen in, and triangulates its blob centres with every frame's pose.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from ..core.config import SfmConfig
from ..core.progress import ProgressEvent, no_progress
from ..core.types import CameraIntrinsics, SequenceDetections, SequenceTracks
from .chunks import reconstruct_pass
from .colmap import SfmResult, model_image_name
from .klt import reconstruct_klt
from .merge import centres
from .register import register_between


def frame_motion(tracks: SequenceTracks, frames: int) -> np.ndarray:
    """``(frames,)`` the median displacement (px) of the tracked fruit into each frame from the one
    before (0 for the first; a frame without a fruit seen in both keeps the previous value)."""
    steps: list[list[float]] = [[] for _ in range(frames)]
    for track in tracks.tracks:
        consecutive = np.flatnonzero(np.diff(track.frames) == 1)
        moves = np.linalg.norm(np.diff(track.centers, axis=0)[consecutive], axis=1)
        for k, move in zip(track.frames[consecutive + 1], moves):
            if k < frames:
                steps[int(k)].append(float(move))
    motion = np.zeros(frames)
    for k in range(1, frames):
        motion[k] = float(np.median(steps[k])) if steps[k] else motion[k - 1]
    return motion


def choose_keyframes(tracks: SequenceTracks, frames: int, image_width: int, parallax: float) -> np.ndarray:
    """Sorted frame indices: the first, then one each time the fruit moved ``parallax`` x the image
    width, and the last. Every frame when ``parallax`` is 0 or nothing is tracked."""
    if parallax <= 0 or frames < 3 or not tracks.tracks:
        return np.arange(frames)
    motion = frame_motion(tracks, frames)
    keys, moved = [0], 0.0
    for k in range(1, frames):
        moved += motion[k]
        if moved >= parallax * image_width:
            keys.append(k)
            moved = 0.0
    if keys[-1] != frames - 1:
        keys.append(frames - 1)
    return np.array(keys, np.int64)


def interpolate_poses(cam_from_world: np.ndarray, registered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses for the frames between two registered ones (``(frames, 3, 4)``, and which frames have
    a pose now); frames before the first or after the last registered one stay without.

    Cubic splines through the registered poses (rotations by scipy's ``RotationSpline``, centres by
    ``CubicSpline``), not straight lines: a hand-held camera sways at 0.2-1.5 Hz, and on day blocks
    lines between keyframes 2-3 frames apart missed every-frame SfM's rotations by a median 0.22
    degrees, splines by 0.13. The duplicate rule's joint fits need those blob centres to meet
    within a blob radius (docs/BENCHMARKS.md)."""
    known = np.flatnonzero(registered)
    poses, filled = cam_from_world.copy(), registered.copy()
    if len(known) < 2:
        return poses, filled
    wanted = np.setdiff1d(np.arange(known[0], known[-1] + 1), known)
    if not len(wanted):
        return poses, filled
    times, between = known.astype(np.float64), wanted.astype(np.float64)
    rotation = RotationSpline(times, Rotation.from_matrix(cam_from_world[known, :, :3]))(between).as_matrix()
    centre = CubicSpline(times, centres(cam_from_world[known]), axis=0)(between)
    poses[wanted, :, :3] = rotation
    poses[wanted, :, 3] = -np.einsum("kij,kj->ki", rotation, centre)
    filled[wanted] = True
    return poses, filled


def reconstruct_keyframes(frames_at: Callable[[Iterable[int] | None], Iterable[tuple[str, np.ndarray]]],
                          detections: SequenceDetections, tracks: SequenceTracks, camera: CameraIntrinsics,
                          config: SfmConfig, work_dir: Path, *, threads: int = 2,
                          progress: Callable[[ProgressEvent], None] = no_progress, tree: str | None = None,
                          greys_at: Callable[[Iterable[int]], Iterable[tuple[str, np.ndarray]]] | None = None) -> SfmResult:
    """:func:`chunks.reconstruct_pass` on the keyframes (every frame when
    ``config.keyframe_parallax`` is 0), the other frames registered to it (``register.register_between``)
    (those past its first and last registered keyframe too) or, where they do not register between
    keyframes, their poses interpolated. ``greys_at``, like ``frames_at`` with
    grey images, feeds the registration (``frames_at`` when None).

    A keyframe model registering under ``min_registered_fraction`` of the keyframes gets the
    whole-image retry at its ends only when, with the other frames registered to it, under that
    share of all frames has a pose: the frames between and past its keyframes often do, and a retry
    skipped so saved 3.5-6 s of a night tree's SfM, with the same count (docs/BENCHMARKS.md)."""
    frames = len(detections)
    keys = choose_keyframes(tracks, frames, detections.image_size[0], config.keyframe_parallax)
    every = len(keys) == frames
    registered_last: list[tuple[SfmResult, np.ndarray, np.ndarray]] = []  # (model, poses, posed) of the last model

    def register_others(model: SfmResult) -> tuple[np.ndarray, np.ndarray]:
        """Every frame's pose ``(frames, 3, 4)`` and which have one: the keyframes' own, the others
        registered to ``model`` (``register_between``); NaN where neither. Once per model."""
        if registered_last and registered_last[0][0] is model:
            return registered_last[0][1], registered_last[0][2]
        posed = np.zeros(frames, bool)
        poses = np.full((frames, 3, 4), np.nan)
        posed[keys], poses[keys] = model.registered, model.cam_from_world
        if model.registered.sum() >= 2:
            progress(ProgressEvent("sfm", 0, 1, tree=tree, unit="step", message="registering the frames between keyframes"))
            poses, posed = register_between((greys_at or frames_at)(range(frames)), list(detections.frame_names), keys,
                                            model, interpolate_poses(poses, posed)[0], camera)
            progress(ProgressEvent("sfm", 1, 1, tree=tree, unit="step", message="done"))
        registered_last[:] = [(model, poses, posed)]
        return poses, posed

    def ends_covered(model: SfmResult) -> str | None:
        """A note when, with the other frames registered to a keyframe model short of
        ``min_registered_fraction``, the pass's frames reach it (no whole-image retry then), else None."""
        share = float(register_others(model)[1].mean())
        if share < config.min_registered_fraction:
            return None
        return f"with the other frames registered to it by followed keypoints, {share:.0%} of all frames: no retry"

    def with_sift() -> SfmResult:
        if every:
            return reconstruct_pass(frames_at, detections, camera, config, work_dir, threads=threads, progress=progress,
                                    tree=tree)
        return reconstruct_pass(_keyframes_only(frames_at, keys), _part(detections, keys), camera, config, work_dir,
                                threads=threads, progress=progress, tree=tree, ends_covered=ends_covered)

    if config.features == "klt":
        model = reconstruct_klt(lambda: frames_at(None), detections, keys, camera, config, work_dir, threads=threads,
                                progress=progress, tree=tree)
        matched = ", matched on points followed by KLT"
        if model.registered_fraction < config.min_registered_fraction:
            # the paper's SIFT (with its own whole-image retry) where the followed points fell short
            note = (f"SfM on points followed by KLT registered {int(model.registered.sum())} of {len(keys)} frames"
                    f"{' (' + model.message + ')' if model.message else ''}: tried SIFT")
            sift = with_sift()
            if sift.registered.sum() >= model.registered.sum():
                model, matched = sift, ""
            model.message = "; ".join(p for p in (note, model.message) if p)
    else:
        model, matched = with_sift(), ""
    if every:
        return model
    names = [model_image_name(n) for n in detections.frame_names]
    poses, registered = register_others(model)
    poses, filled = interpolate_poses(poses, registered)
    between, interpolated = int(registered.sum() - model.registered.sum()), int(filled.sum() - registered.sum())
    note = (f"SfM on {len(keys)} keyframes of {frames} (fruit moved {config.keyframe_parallax:.0%} of the width "
            f"between them{matched}), {between} other frames registered to them by followed keypoints, "
            f"{interpolated} pose{'' if interpolated == 1 else 's'} interpolated")
    return SfmResult(names, filled, poses, model.points, model.point_error, model.observations, model.models,
                     model.mean_reprojection_error, model.mode, model.features_per_image,
                     "; ".join(p for p in (note, model.message) if p), model.stage_seconds)


def _part(detections: SequenceDetections, keys: np.ndarray) -> SequenceDetections:
    return SequenceDetections(frame_names=tuple(detections.frame_names[k] for k in keys),
                              image_size=detections.image_size, frames=tuple(detections.frames[k] for k in keys),
                              inference_scale=detections.inference_scale)


def _keyframes_only(frames_at: Callable[[Iterable[int] | None], Iterable[tuple[str, np.ndarray]]],
                    keys: np.ndarray) -> Callable[[Iterable[int] | None], Iterable[tuple[str, np.ndarray]]]:
    """``frames_at`` of the keyframes' pass: position p is keyframe p."""
    def keyframes_at(positions):
        chosen = keys if positions is None else keys[[p for p in positions if p < len(keys)]]
        return frames_at(chosen.tolist())
    return keyframes_at
