"""Models of overlapping sets of frames brought into one frame: the similarity that maps the poses of
the frames both register, and a group that gathers the models' cameras and points in the first
one's frame. Chunks of a long pass (``chunks``) and the whole-image retry of a model's
unregistered ends (``sequence.reconstruct_sequence``) are merged with it.

The similarity (scale, rotation, translation) comes from the shared cameras: the rotation from
their orientations (a chordal mean, so cameras on a straight line, whose centres alone leave the roll
about that line free, still fix it), then scale and translation from their centres by least
squares. Fewer than ``MIN_SHARED`` shared frames, or shared cameras that disagree by more than
``MAX_ROTATION_DEG``, give none.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol, TypeVar

import numpy as np

MIN_SHARED = 3
"""Registered frames two models must share to be merged (two fix a similarity; one more checks it)."""
MAX_ROTATION_DEG = 5.0
"""Shared cameras whose relative rotations disagree by more than this are not one rigid scene."""


class Model(Protocol):
    """What merging reads of a reconstruction (``colmap.SfmResult`` is one)."""

    image_names: list[str]
    registered: np.ndarray
    cam_from_world: np.ndarray
    points: np.ndarray
    point_error: np.ndarray
    observations: dict[str, tuple[np.ndarray, np.ndarray]]
    models: int
    stage_seconds: dict[str, float]


M = TypeVar("M", bound=Model)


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


def turn_degrees(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees between the rotations of ``a`` and ``b`` (``(..., 3, 3)``, or poses ``(..., 3, 4)``)."""
    traces = np.einsum("...ij,...ij->...", a[..., :3, :3], b[..., :3, :3])  # trace(A B^T)
    return np.degrees(np.arccos(np.clip((traces - 1) / 2, -1.0, 1.0)))


def similarity_between(poses_a: np.ndarray, poses_b: np.ndarray) -> Similarity | None:
    """The similarity taking frame b into frame a from the poses of the same frames in both, or None
    when they do not fix one (too few, no baseline, rotations that disagree)."""
    if len(poses_a) < MIN_SHARED:
        return None
    relative = np.einsum("kji,kjl->kil", poses_a[:, :, :3], poses_b[:, :, :3])  # R_a^T R_b for each frame
    u, _, vt = np.linalg.svd(relative.sum(axis=0))
    rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    if turn_degrees(relative, rotation).max() > MAX_ROTATION_DEG:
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
class ModelGroup:
    """Models merged into one frame so far, over the frames ``names``."""

    names: list[str]
    cam_from_world: np.ndarray
    registered: np.ndarray
    points: list[np.ndarray] = field(default_factory=list)
    errors: list[np.ndarray] = field(default_factory=list)
    observations: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    members: list[int] = field(default_factory=list)
    """Which models were added, by the index the caller gave."""
    point_count: int = 0

    @classmethod
    def empty(cls, names: list[str]) -> ModelGroup:
        return cls(list(names), np.full((len(names), 3, 4), np.nan), np.zeros(len(names), bool))

    def add(self, index: int, piece: Model, transform: Similarity | None) -> None:
        """The model's frames not registered yet, and its points, in this group's frame."""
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
        self.members.append(index)

    def shared_poses(self, piece: Model) -> tuple[np.ndarray, np.ndarray]:
        rows = {name: i for i, name in enumerate(self.names)}
        both = [(rows[n], k) for k, n in enumerate(piece.image_names) if piece.registered[k] and self.registered[rows[n]]]
        if not both:
            return np.zeros((0, 3, 4)), np.zeros((0, 3, 4))
        mine, theirs = zip(*both)
        return self.cam_from_world[list(mine)], piece.cam_from_world[list(theirs)]

    def joined_points(self) -> tuple[np.ndarray, np.ndarray]:
        """``(P, 3)`` points and ``(P,)`` errors of every model added, in the group's frame."""
        if not self.points:
            return np.zeros((0, 3)), np.zeros(0)
        return np.concatenate(self.points), np.concatenate(self.errors)


def extended(model: M, pieces: list[Model]) -> M:
    """``model`` with the frames the ``pieces`` register and it does not (each a model of some of its
    frames, brought into its frame by the similarity of the frames both register); a piece that
    failed, or shares too few frames, adds nothing."""
    group = ModelGroup.empty(model.image_names)
    group.add(0, model, None)
    for index, piece in enumerate(pieces, start=1):
        transform = similarity_between(*group.shared_poses(piece)) if piece.registered.sum() >= MIN_SHARED else None
        if transform is not None:
            group.add(index, piece, transform)
    points, errors = group.joined_points()
    seconds = {k: model.stage_seconds.get(k, 0.0) + sum(p.stage_seconds.get(k, 0.0) for p in pieces)
               for k in ("features", "matching", "mapping")}
    return dataclasses.replace(model, registered=group.registered, cam_from_world=group.cam_from_world, points=points,
                               point_error=errors, observations=group.observations,
                               models=model.models + sum(p.models for p in pieces), stage_seconds=seconds)


def unregistered_ends(registered: np.ndarray, shared: int) -> list[np.ndarray]:
    """Frame indices of each end of a pass that a model left unregistered (before its first
    registered frame, after its last), each with the ``shared`` registered frames beside it, to
    reconstruct again and merge back (:func:`extended`)."""
    known = np.flatnonzero(registered)
    if len(known) < MIN_SHARED:
        return []
    ends = []
    if known[0] > 0:
        ends.append(np.concatenate([np.arange(known[0]), known[:shared]]))
    if known[-1] < len(registered) - 1:
        ends.append(np.concatenate([known[-shared:], np.arange(known[-1] + 1, len(registered))]))
    return ends
