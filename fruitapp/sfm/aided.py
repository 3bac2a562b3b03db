"""Landmark-aided tracking: each placed fruit's landmark carried back into the frames it should be in,
and offered to the assignment beside the 2D tracks (as the paper's authors did next, RA-L 2019:
"Monocular camera based fruit counting and mapping with semantic data association").

After the 2D pass (track/) and SfM, a track seen in at least ``fruit.min_seen`` frames, placed in
3D, whose landmark projects back onto its own blobs (within ``fruit.max_error`` radii, median over its
frames), *carries* that landmark. Pieces whose landmarks coincide (within their mean radius, never
seen in one frame) carry one landmark together: pieces that share a landmark are one fruit.

In every registered frame from ``fruit.gap`` frames before a carrier's first to ``gap`` after its last,
the landmark is projected (its centre, and its radius at that depth) and the frame's detections are
matched to the projections by the Hungarian assignment (scipy), with the cost (distance / projected
radius)^2, plus ``SWITCH_COST`` when the detection's own 2D track carries another landmark: the link
KLT + Kalman made is the evidence beside the landmark. A detection is a landmark's only within
``fruit.reach`` projected radii, with a radius of 0.4-2.5 times the projected one. So:

- a fruit that comes back after a leaf, as a new 2D track, is joined to its landmark;
- a 2D track that jumped from a fruit to its neighbour is cut where the two landmarks disagree;
- a frame where the detector missed a placed fruit gets a predicted observation (bridged): kept apart
  from the frames it was seen in, and counted towards its age only with ``fruit.count_bridged``.

Detections no landmark takes stay with their 2D tracks (the pieces too short to place, fruit in
frames without a pose). The new tracks are placed in 3D again (landmarks.localize), and the count
joins what is left by its rules (count/fruits.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.config import FruitConfig
from ..core.types import CameraIntrinsics, FruitTracks, Landmarks, SequenceDetections, SequenceTracks, Track
from ..track.tracker import assign
from .colmap import SfmResult
from .landmarks import localize

SWITCH_COST = 0.3
"""Added to a detection's cost for a landmark when the detection's own 2D track carries another one:
the 2D link outweighs a third of a radius of the projection's error."""
NEAR_RADII = 4.0
"""Blobs farther than this many projected radii from a carried fruit are too far for any image rule to
join to it: no pair is kept for them."""
RADIUS_RATIO = (0.4, 2.5)
"""A detection's radius within these times the projected radius (a piece of the fruit, a blob of two)."""


def project(points: np.ndarray, cam_from_world: np.ndarray, camera: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 2)`` pixel positions and ``(n,)`` depths of world ``points`` (n, 3) in one camera [R | t]."""
    in_camera = points @ cam_from_world[:, :3].T + cam_from_world[:, 3]
    z = in_camera[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.c_[camera.fx * in_camera[:, 0] / z + camera.cx, camera.fy * in_camera[:, 1] / z + camera.cy]
    return uv, z


def own_error(track: Track, position: np.ndarray, sfm: SfmResult, camera: CameraIntrinsics) -> float:
    """The median distance, in blob radii, between ``position`` projected into the track's registered
    frames and its blob centres there (inf without a registered frame or in front of no camera)."""
    frames = track.frames
    inside = frames < len(sfm.registered)
    registered = np.zeros(len(frames), bool)
    registered[inside] = sfm.registered[frames[inside]]
    errors = []
    for k, centre, radius in zip(frames[registered], track.centers[registered], track.radii[registered]):
        uv, z = project(position[None], sfm.cam_from_world[k], camera)
        if z[0] <= 0:
            return float("inf")
        errors.append(float(np.linalg.norm(uv[0] - centre)) / max(float(radius), 1.0))
    return float(np.median(errors)) if errors else float("inf")


@dataclass
class Carrier:
    """A landmark carried into other frames: the tracks (rows) that share it, where it is and its size."""

    members: list[int]
    position: np.ndarray
    radius: float
    first: int
    last: int
    track_id: int
    """The id of its longest track, which the new track keeps."""


def carriers(tracks: SequenceTracks, landmarks: Landmarks, sfm: SfmResult, camera: CameraIntrinsics,
             config: FruitConfig) -> list[Carrier]:
    """The landmarks worth carrying (see the module docstring), pieces sharing one joined."""
    placed = landmarks.localized & np.isfinite(landmarks.radii)
    rows = [i for i, track in enumerate(tracks.tracks)
            if placed[i] and track.age >= max(config.min_seen, 1)
            and own_error(track, landmarks.positions_world[i], sfm, camera) <= config.max_error]
    parent = {i: i for i in rows}

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if len(rows) > 1:
        from scipy.spatial import cKDTree  # lazy: scipy is slow to import

        positions, radii = landmarks.positions_world[rows], landmarks.radii[rows]
        for a, b in cKDTree(positions).query_pairs(float(radii.max()), output_type="ndarray").tolist():
            i, j = rows[a], rows[b]
            if np.linalg.norm(positions[a] - positions[b]) >= (radii[a] + radii[b]) / 2:
                continue
            if np.intersect1d(tracks.tracks[i].frames, tracks.tracks[j].frames).size:
                continue  # seen at once: two things, or two pieces the count's together rule joins
            parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in rows:
        groups.setdefault(root(i), []).append(i)
    found = []
    for members in groups.values():
        ages = np.array([tracks.tracks[i].age for i in members], dtype=np.float64)
        longest = members[int(np.argmax(ages))]
        found.append(Carrier(members=sorted(members),
                             position=(landmarks.positions_world[members] * ages[:, None]).sum(axis=0) / ages.sum(),
                             radius=float(np.average(landmarks.radii[members], weights=ages)),
                             first=min(tracks.tracks[i].first_frame for i in members),
                             last=max(tracks.tracks[i].last_frame for i in members),
                             track_id=tracks.tracks[longest].track_id))
    return found


def aided_tracks(tracks: SequenceTracks, landmarks: Landmarks, detections: SequenceDetections, sfm: SfmResult,
                 camera: CameraIntrinsics, config: FruitConfig) -> FruitTracks:
    """The tracks after the landmark-aided pass, placed in 3D again, with the frames it bridged."""
    found = carriers(tracks, landmarks, sfm, camera, config)
    if not found:
        return FruitTracks(tracks, landmarks, aided=True, count_bridged=config.count_bridged)
    frames = detections.frames
    owner = [np.full(len(d), -1, np.int64) for d in frames]  # per detection, the row of its 2D track
    for row, track in enumerate(tracks.tracks):
        for k, j in zip(track.frames.tolist(), track.detection_indices.tolist()):
            owner[k][j] = row
    carrier_of = np.full(len(tracks.tracks), -1, np.int64)
    for c, carrier in enumerate(found):
        carrier_of[carrier.members] = c
    positions = np.array([c.position for c in found])
    radii = np.array([c.radius for c in found])
    first = np.array([c.first for c in found]) - config.gap
    last = np.array([c.last for c in found]) + config.gap
    width, height = detections.image_size
    focal = (camera.fx + camera.fy) / 2
    taken = [np.full(len(d), -1, np.int64) for d in frames]  # per detection, the carrier it went to
    predicted: dict[tuple[int, int], tuple[float, float, float]] = {}
    max_cost = config.reach ** 2 + SWITCH_COST
    for k, current in enumerate(frames):
        if k >= len(sfm.registered) or not sfm.registered[k]:
            continue  # no pose: the 2D tracks decide alone
        active = np.flatnonzero((first <= k) & (k <= last))
        if not len(active):
            continue
        uv, z = project(positions[active], sfm.cam_from_world[k], camera)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = radii[active] * focal / z
        seen = (z > 0) & np.isfinite(uv).all(axis=1) & (uv[:, 0] > -r) & (uv[:, 0] < width + r) \
            & (uv[:, 1] > -r) & (uv[:, 1] < height + r)
        active, uv, r = active[seen], uv[seen], r[seen]
        for c, (u, v), radius in zip(active.tolist(), uv.tolist(), r.tolist()):
            predicted[(c, k)] = (u, v, radius)
        if not len(active) or not len(current):
            continue
        distance = np.linalg.norm(uv[:, None, :] - current.centers[None, :, :], axis=2) / r[:, None]
        ratio = current.radii[None, :] / r[:, None]
        theirs = np.where(owner[k] >= 0, carrier_of[owner[k]], -1)  # a detection no 2D track took: nobody's
        cost = distance ** 2 + np.where((theirs[None, :] >= 0) & (theirs[None, :] != active[:, None]), SWITCH_COST, 0.0)
        allowed = (distance <= config.reach) & (ratio >= RADIUS_RATIO[0]) & (ratio <= RADIUS_RATIO[1])
        rows, cols = assign(np.where(allowed, cost, np.inf), max_cost)
        taken[k][cols] = active[rows]
    return _rebuilt(tracks, detections, found, owner, carrier_of, taken, predicted, sfm, camera, config)


def _rebuilt(tracks: SequenceTracks, detections: SequenceDetections, found: list[Carrier], owner: list[np.ndarray],
             carrier_of: np.ndarray, taken: list[np.ndarray], predicted: dict, sfm: SfmResult,
             camera: CameraIntrinsics, config: FruitConfig) -> FruitTracks:
    """New tracks from the assignment: each carrier's detections (and, in the frames where it took
    none, its own tracks' detections no other landmark took), then what is left of every 2D track."""
    held = [t.copy() for t in taken]
    by_carrier: dict[int, dict[int, int]] = {c: {} for c in range(len(found))}
    for k, chosen in enumerate(held):
        for j in np.flatnonzero(chosen >= 0).tolist():
            by_carrier[int(chosen[j])][k] = j
    for k, rows in enumerate(owner):
        for j in np.flatnonzero((held[k] < 0) & (rows >= 0)).tolist():
            c = int(carrier_of[rows[j]])
            if c >= 0 and k not in by_carrier[c]:
                by_carrier[c][k] = j
                held[k][j] = c
    frames = detections.frames
    new: list[Track] = []
    used: set[int] = set()
    bridged: list[tuple[int, int, float, float, float]] = []
    for c, observed in by_carrier.items():
        if not observed:
            continue
        track_id = found[c].track_id
        new.append(_track(track_id, sorted(observed.items()), frames))
        used.add(track_id)
        span = sorted(observed)
        bridged.extend((track_id, k, *predicted[(c, k)]) for k in range(span[0], span[-1] + 1)
                       if k not in observed and (c, k) in predicted)
    next_id = max((t.track_id for t in tracks.tracks), default=-1) + 1
    for track in tracks.tracks:
        left = [(k, j) for k, j in zip(track.frames.tolist(), track.detection_indices.tolist()) if held[k][j] < 0]
        if not left:
            continue
        track_id = track.track_id
        if track_id in used:
            track_id, next_id = next_id, next_id + 1
        new.append(_track(track_id, left, frames))
        used.add(track_id)
    new.sort(key=lambda t: t.track_id)
    aided = SequenceTracks(tracks=tuple(new), num_frames=tracks.num_frames, frames_in_view=tracks.frames_in_view)
    columns = list(zip(*bridged)) if bridged else [[], [], [], [], []]
    carrying = {c: found[c].track_id for c, seen in by_carrier.items() if seen}
    carried = np.array([t.track_id in carrying.values() for t in new], dtype=bool)
    return FruitTracks(aided, localize(aided, sfm, camera), np.array(columns[0], np.int64),
                       np.array(columns[1], np.int64), np.c_[np.array(columns[2], float), np.array(columns[3], float)],
                       np.array(columns[4], float), aided=True, count_bridged=config.count_bridged,
                       carried=carried, apart_pairs=_outside_pairs(new, carrying, predicted, frames, config.outside))


def _outside_pairs(new: list[Track], carrying: dict[int, int], predicted: dict, frames: tuple,
                   outside: float) -> np.ndarray:
    """``(m, 2)`` track ids (carried, other): the other track's blob, in a frame where the carried
    fruit is projected, lies beyond ``outside`` projected radii of it (and within ``NEAR_RADII``, where
    the count's image rules could join them)."""
    if outside <= 0:
        return np.zeros((0, 2), np.int64)
    owner = [np.full(len(d), -1, np.int64) for d in frames]
    for track in new:
        for k, j in zip(track.frames.tolist(), track.detection_indices.tolist()):
            owner[k][j] = track.track_id
    by_frame: dict[int, list[tuple[int, float, float, float]]] = {}
    for (c, k), (u, v, r) in predicted.items():
        if c in carrying:
            by_frame.setdefault(k, []).append((carrying[c], u, v, r))
    distances: dict[tuple[int, int], list[float]] = {}
    for k, projected in by_frame.items():
        if not len(frames[k]):
            continue
        ids, where, radii = np.array([p[0] for p in projected]), np.array([p[1:3] for p in projected]), \
            np.array([p[3] for p in projected])
        distance = np.linalg.norm(where[:, None, :] - frames[k].centers[None, :, :], axis=2) / radii[:, None]
        for a, j in zip(*np.nonzero(distance < NEAR_RADII)):
            other = int(owner[k][j])
            if other >= 0 and other != ids[a]:
                distances.setdefault((int(ids[a]), other), []).append(float(distance[a, j]))
    # the median over the frames both are seen in: one frame's pose error does not part a fruit's pieces
    pairs = [pair for pair, found in distances.items() if np.median(found) > outside]
    return np.array(sorted(pairs), np.int64).reshape(-1, 2)


def _track(track_id: int, observed: list[tuple[int, int]], frames: tuple) -> Track:
    ks = np.array([k for k, _ in observed], np.int64)
    js = np.array([j for _, j in observed], np.int64)
    return Track(track_id=track_id, frames=ks, detection_indices=js,
                 centers=np.array([frames[k].centers[j] for k, j in observed]).reshape(-1, 2),
                 boxes=np.array([frames[k].boxes[j] for k, j in observed]).reshape(-1, 4),
                 areas=np.array([frames[k].areas[j] for k, j in observed]))
