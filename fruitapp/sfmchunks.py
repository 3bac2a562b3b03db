"""Structure from motion of a long pass (a row): chunks of frames reconstructed one by one, each
brought into the first one's frame by the similarity that maps the poses of the frames they share.

Why chunks: incremental mapping's bundle adjustments slow faster than linearly with the frames, and a
chunk that fails (a stretch of sky, a gap between trees) loses only its own frames. A chunk is
aligned by a similarity (scale, rotation, translation): the rotation from its shared cameras'
orientations (a chordal mean, so cameras on a straight line, whose centres alone leave the roll about
that line free, still fix it), then scale and translation from their centres by least squares. A
chunk that shares fewer than ``MIN_SHARED`` registered frames with the merged model, or whose shared
cameras disagree by more than ``MAX_ROTATION_DEG``, starts a new group; the group registering most
frames is kept, as the largest model of one reconstruction is.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import SfmConfig
from .progress import ProgressEvent, no_progress
from .sfm import SfmResult, model_image_name, reconstruct_sequence
from .types import CameraIntrinsics, SequenceDetections

MIN_SHARED = 3
"""Registered frames two chunks must share to be merged (two fix a similarity; one more checks it)."""
MAX_ROTATION_DEG = 5.0
"""Shared cameras whose relative rotations disagree by more than this are not one rigid scene."""


def chunk_ranges(frames: int, size: int, overlap: int) -> list[tuple[int, int]]:
    """``[start, end)`` of each chunk: one when ``frames <= size``, else the fewest chunks of at most
    ``size`` frames that overlap by ``overlap``, all of one length (106 frames: 0-63 and 43-106)."""
    if frames <= size:
        return [(0, frames)]
    count = math.ceil((frames - overlap) / (size - overlap))
    length = math.ceil((frames + (count - 1) * overlap) / count)
    starts = [round(i * (frames - length) / (count - 1)) for i in range(count)]
    return [(start, start + length) for start in starts]


@dataclass(frozen=True)
class Similarity:
    """``x_a = scale * rotation @ x_b + translation``."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def points(self, xyz: np.ndarray) -> np.ndarray:
        return self.scale * xyz @ self.rotation.T + self.translation

    def poses(self, cam_from_world: np.ndarray) -> np.ndarray:
        """Poses of frame b as poses of frame a (``(k, 3, 4)``; the camera frames scale with the world)."""
        rotation = cam_from_world[:, :, :3] @ self.rotation.T
        translation = self.scale * cam_from_world[:, :, 3] - rotation @ self.translation
        return np.concatenate([rotation, translation[:, :, None]], axis=2)


def centres(cam_from_world: np.ndarray) -> np.ndarray:
    return -np.einsum("kji,kj->ki", cam_from_world[:, :, :3], cam_from_world[:, :, 3])


def similarity_between(poses_a: np.ndarray, poses_b: np.ndarray) -> Similarity | None:
    """The similarity taking frame b into frame a from the poses of the same frames in both, or None
    when they do not fix one (too few, no baseline, rotations that disagree)."""
    if len(poses_a) < MIN_SHARED:
        return None
    relative = np.einsum("kji,kjl->kil", poses_a[:, :, :3], poses_b[:, :, :3])  # R_a^T R_b for each frame
    u, _, vt = np.linalg.svd(relative.sum(axis=0))
    rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    cosines = (np.einsum("kij,ij->k", relative, rotation) - 1) / 2
    if np.degrees(np.arccos(np.clip(cosines, -1, 1))).max() > MAX_ROTATION_DEG:
        return None
    a, b = centres(poses_a), centres(poses_b) @ rotation.T
    a0, b0 = a - a.mean(axis=0), b - b.mean(axis=0)
    spread = float((b0 ** 2).sum())
    if spread < 1e-12:
        return None
    scale = float((a0 * b0).sum() / spread)
    if not scale > 0:
        return None
    return Similarity(scale, rotation, a.mean(axis=0) - scale * b.mean(axis=0))


@dataclass
class _Group:
    """Chunks merged into one frame so far."""

    names: list[str]
    cam_from_world: np.ndarray
    registered: np.ndarray
    points: list[np.ndarray] = field(default_factory=list)
    errors: list[np.ndarray] = field(default_factory=list)
    observations: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    chunks: list[int] = field(default_factory=list)
    point_count: int = 0

    def add(self, index: int, piece: SfmResult, transform: Similarity | None) -> None:
        """The chunk's frames not registered yet, and its points, in this group's frame."""
        rows = {name: i for i, name in enumerate(self.names)}
        poses = piece.cam_from_world if transform is None else np.where(
            piece.registered[:, None, None], transform.poses(np.nan_to_num(piece.cam_from_world)), np.nan)
        for k, name in enumerate(piece.image_names):
            i = rows[name]
            if piece.registered[k] and not self.registered[i]:
                self.registered[i] = True
                self.cam_from_world[i] = poses[k]
                xy, point_rows = piece.observations.get(name, (np.zeros((0, 2)), np.zeros(0, np.int64)))
                self.observations[name] = (xy, point_rows + self.point_count)
        self.points.append(piece.points if transform is None else transform.points(piece.points))
        self.errors.append(piece.point_error)
        self.point_count += len(piece.points)
        self.chunks.append(index)

    def shared_poses(self, piece: SfmResult) -> tuple[np.ndarray, np.ndarray]:
        rows = {name: i for i, name in enumerate(self.names)}
        both = [(rows[n], k) for k, n in enumerate(piece.image_names) if piece.registered[k] and self.registered[rows[n]]]
        if not both:
            return np.zeros((0, 3, 4)), np.zeros((0, 3, 4))
        mine, theirs = zip(*both)
        return self.cam_from_world[list(mine)], piece.cam_from_world[list(theirs)]


def merge_chunks(names: list[str], pieces: list[SfmResult]) -> tuple[SfmResult, str]:
    """One model from the chunks' (in pass order), and a sentence on how they merged."""
    groups: list[_Group] = []
    current: _Group | None = None
    for index, piece in enumerate(pieces):
        if piece.mode == "failed" or piece.registered.sum() < 3:
            current = None
            continue
        if current is not None:
            transform = similarity_between(*current.shared_poses(piece))
            if transform is not None:
                current.add(index, piece, transform)
                continue
        current = _Group(list(names), np.full((len(names), 3, 4), np.nan), np.zeros(len(names), bool))
        current.add(index, piece, None)
        groups.append(current)
    if not groups:
        failed = SfmResult.failed(names, "")
        return failed, f"none of the {len(pieces)} chunks reconstructed"
    best = max(groups, key=lambda g: int(g.registered.sum()))
    used = [pieces[i] for i in best.chunks]
    modes = [p.mode for p in used]
    points = np.concatenate(best.points) if best.points else np.zeros((0, 3))
    errors = np.concatenate(best.errors) if best.errors else np.zeros(0)
    weights = np.array([max(len(p.points), 1) for p in used], np.float64)
    result = SfmResult(
        image_names=list(names), registered=best.registered, cam_from_world=best.cam_from_world, points=points,
        point_error=errors, observations=best.observations, models=sum(p.models for p in pieces),
        mean_reprojection_error=float(np.average([p.mean_reprojection_error for p in used], weights=weights)),
        mode=max(set(modes), key=modes.count), features_per_image=float(np.mean([p.features_per_image for p in used])),
        stage_seconds={k: sum(p.stage_seconds.get(k, 0.0) for p in pieces) for k in ("features", "matching", "mapping")})
    parts = [f"{len(pieces)} chunks merged into one frame"]
    if len(used) < len(pieces):
        parts = [f"{len(used)} of {len(pieces)} chunks merged into one frame (the others failed or shared too few "
                 "frames; their frames are not registered)"]
    if len(set(modes)) > 1:
        parts.append(f"{modes.count('fruit')} on fruit-focused images, {modes.count('full')} on whole images")
    return result, ", ".join(parts)


def reconstruct_pass(frames_at: Callable[[range | None], Iterable[tuple[str, np.ndarray]]],
                     detections: SequenceDetections, camera: CameraIntrinsics, config: SfmConfig, work_dir: Path, *,
                     threads: int = 2, progress: Callable[[ProgressEvent], None] = no_progress,
                     tree: str | None = None) -> SfmResult:
    """:func:`sfm.reconstruct_sequence` on the whole pass, or chunk by chunk when it is longer than
    ``config.chunk_frames``. ``frames_at(positions)`` yields (name, image) of the frames at those
    positions of the pass (all for None); a few more are fine, they are skipped by name."""
    ranges = chunk_ranges(len(detections), config.chunk_frames, config.chunk_overlap)
    if len(ranges) == 1:
        return reconstruct_sequence(lambda: frames_at(None), detections, camera, config, work_dir, threads=threads,
                                    progress=progress, tree=tree)
    slack = len(detections.skipped)  # unreadable frames shift a position past the detections' index
    pieces = []
    for index, (start, end) in enumerate(ranges):
        progress(ProgressEvent("sfm chunks", index, len(ranges), tree=tree, unit="chunk"))
        part = SequenceDetections(frame_names=detections.frame_names[start:end], image_size=detections.image_size,
                                  frames=detections.frames[start:end], inference_scale=detections.inference_scale)
        folder = Path(work_dir) / f"chunk_{index:03d}"
        pieces.append(reconstruct_sequence(lambda s=start, e=end: frames_at(range(s, e + slack)), part, camera, config,
                                           folder, threads=threads, tree=tree))
        shutil.rmtree(folder, ignore_errors=True)  # a 1,000-frame row would otherwise keep every chunk's images
    progress(ProgressEvent("sfm chunks", len(ranges), len(ranges), tree=tree, unit="chunk"))
    names = _all_names(detections)
    result, how = merge_chunks(names, pieces)
    notes = [p.message for p in pieces if p.message]
    shown = "; ".join(dict.fromkeys(notes))
    result.message = f"SfM in {how}" + (f" ({shown})" if shown else "")
    if result.registered.sum() < 3:
        return SfmResult.failed(names, result.message)
    return result


def _all_names(detections: SequenceDetections) -> list[str]:
    return [model_image_name(n) for n in detections.frame_names]
