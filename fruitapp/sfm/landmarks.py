"""Fruit landmarks: each track placed in 3D from the SfM model, with its depth and size.

Paper: "To compute the 3D location of the fruit centers, we average the 3D locations of each feature
associated with that fruit ... we can compute the relative depth by projecting the 3D fruit center
from the global frame to the local camera frame. The relative sizes can then be estimated by
multiplying the fruit area in image pixels with the square of the relative depth."

Here a feature belongs to a fruit when its keypoint lies inside the ellipse inscribed in the fruit's
box in a registered frame; the average is robust (points farther than 3 median absolute deviations
from the median are dropped first, since a box also shows leaves behind the fruit). With fewer than
``min_points`` such points, the centre is triangulated from the blob centres seen from the
registered cameras (pycolmap's multi-view triangulation); a track seen from fewer than two registered frames, or
landing behind a camera, stays unlocalized (and is kept in the count: nothing rejects it).

A track's raw size is an upper percentile (``SIZE_PERCENTILE``) of its frames' pixel area x depth^2,
not their mean: leaves and neighbours only ever hide part of a fruit, so its least hidden views tell
its size, and a fruit half hidden in most frames is not taken for a small one (the size rule's
misses, docs/BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np

from ..core.types import CameraIntrinsics, Landmarks, SequenceTracks, Track
from ..track.refind import refind_candidates
from .colmap import SfmResult

MIN_POINTS = 3
SIZE_PERCENTILE = 90.0
"""Percentile of a track's per-frame area x depth^2 taken as its raw size. Measured on 16 rendered
trees (docs/BENCHMARKS.md): the mean rejected 134 of the trees' own fruit as small, the 90th
percentile 110; day L1 41 -> 27, night 39 -> 33."""


def points_on_fruit(track: Track, sfm: SfmResult) -> np.ndarray:
    """``(P, 3)`` the model's points whose keypoints lie inside the ellipse of the track's box in
    a registered frame (each point once)."""
    rows: list[np.ndarray] = []
    for frame, box in zip(track.frames, track.boxes):
        if frame >= len(sfm.image_names) or not sfm.registered[frame]:
            continue
        xy, point_rows = sfm.observations.get(sfm.image_names[frame], (np.zeros((0, 2)), np.zeros(0, np.int64)))
        if not len(xy):
            continue
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        rx, ry = max((box[2] - box[0]) / 2, 1.0), max((box[3] - box[1]) / 2, 1.0)
        inside = ((xy[:, 0] - cx) / rx) ** 2 + ((xy[:, 1] - cy) / ry) ** 2 <= 1.0
        rows.append(point_rows[inside])
    if not rows:
        return np.zeros((0, 3))
    return sfm.points[np.unique(np.concatenate(rows))]


def robust_mean(points: np.ndarray) -> np.ndarray:
    """Mean of the points within 3 median absolute deviations (of the distance) from the median."""
    median = np.median(points, axis=0)
    distance = np.linalg.norm(points - median, axis=1)
    mad = np.median(np.abs(distance - np.median(distance))) + 1e-12
    keep = distance <= np.median(distance) + 3 * 1.4826 * mad
    return points[keep].mean(axis=0) if keep.any() else median


def triangulate(centres: np.ndarray, cam_from_world: np.ndarray, camera: CameraIntrinsics) -> np.ndarray | None:
    """3D point (world frame) from its pixel positions (k, 2) seen by cameras ``cam_from_world`` (k, 3, 4)
    [R | t]: pycolmap's multi-view triangulation of the bearing rays (as accurate and as fast as a
    hand-written DLT on noisy blob centres: ``python -m bench triangulation``). None for fewer than two
    views or no baseline (every camera at one place gives no depth)."""
    import pycolmap  # lazy: pycolmap is slow to import

    if len(centres) < 2:
        return None
    cam_from_world = np.asarray(cam_from_world, dtype=np.float64)
    rotations, translations = cam_from_world[:, :, :3], cam_from_world[:, :, 3]
    positions = -np.einsum("kji,kj->ki", rotations, translations)  # camera centres in the world
    if np.linalg.norm(positions - positions[0], axis=1).max() < 1e-9:
        return None
    rays = np.c_[np.asarray(centres, dtype=np.float64), np.ones(len(centres))] @ np.linalg.inv(camera.matrix).T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    point = pycolmap.triangulate_multi_view_point(list(cam_from_world), rays)
    if point is None or not np.isfinite(point).all():
        return None
    return np.asarray(point, dtype=np.float64).reshape(3)


def _registered(frames: np.ndarray, sfm: SfmResult) -> np.ndarray:
    """``(k,)`` bool: which of ``frames`` the SfM model registered (frames past its end: not)."""
    inside = frames < len(sfm.registered)
    registered = np.zeros(len(frames), bool)
    registered[inside] = sfm.registered[frames[inside]]
    return registered


def localize(tracks: SequenceTracks, sfm: SfmResult, camera: CameraIntrinsics, min_points: int = MIN_POINTS) -> Landmarks:
    """A landmark for every track (NaN position where it cannot be placed)."""
    n = len(tracks.tracks)
    positions = np.full((n, 3), np.nan)
    depths = np.full(n, np.nan)
    sizes = np.full(n, np.nan)
    radii = np.full(n, np.nan)
    focal = (camera.fx + camera.fy) / 2
    for i, track in enumerate(tracks.tracks):
        registered = _registered(track.frames, sfm)
        if registered.sum() == 0:
            continue
        points = points_on_fruit(track, sfm)
        centre = robust_mean(points) if len(points) >= min_points else \
            triangulate(track.centers[registered], sfm.cam_from_world[track.frames[registered]], camera)
        if centre is None:
            continue
        cam_from_world = sfm.cam_from_world[track.frames[registered]]
        z = np.einsum("kj,j->k", cam_from_world[:, 2, :3], centre) + cam_from_world[:, 2, 3]  # depth in each camera
        if np.any(z <= 0):
            continue  # behind a camera: a bad fit, not a fruit position
        areas = track.areas[registered]
        positions[i] = centre
        depths[i] = z.mean()
        sizes[i] = float(np.percentile(areas * z ** 2, SIZE_PERCENTILE))
        radii[i] = float(np.mean(track.radii[registered] * z / focal))
    pairs, scores = rejoin_candidates(tracks, sfm, camera, positions, radii)
    return Landmarks(
        track_ids=[t.track_id for t in tracks.tracks], positions_world=positions, depths=depths, radii=radii, sizes=sizes,
        first_frames=[t.first_frame for t in tracks.tracks], last_frames=[t.last_frame for t in tracks.tracks],
        rejoin_pairs=pairs, rejoin_scores=scores)


REJOIN_SEARCH_RADII = 8.0
"""Pairs of tracks whose landmarks lie within this many mean radii are tried as one fruit (the
landmarks of two tracks of one fruit lie a median 3 radii apart, docs/BENCHMARKS.md)."""
REJOIN_GAP = 12
"""Pairs where the later track starts at most this many frames after the earlier one ends ...
"""
REJOIN_REACH = 12.0
"""... within this many blob radii of where the earlier one's fruit would be by then (track.refind)
are tried too, whatever their landmarks say: a short track's landmark scatters in depth by several
radii, its blob centres seen from the registered cameras do not (docs/BENCHMARKS.md)."""
REJOIN_DEPTH_RATIO = 1.25
"""An image-near pair's joint point must lie within this factor of each placed track's own depth: on a
straight pass at constant speed, a point far deeper explains two neighbours' centres."""
REJOIN_MAX_SCORE = 1.0
"""Pairs whose joint reprojection error exceeds this many blob radii are not kept as candidates."""


def joint_fit(first: Track, second: Track, sfm: SfmResult, camera: CameraIntrinsics) -> tuple[float, np.ndarray | None]:
    """The blob centres of both tracks triangulated as one point: (median reprojection error in blob
    radii, the point); ``(inf, None)`` when they cannot be.

    Two tracks of one fruit (lost behind a leaf, then found again) see one 3D point, so their centres
    triangulate together with an error of a fraction of the blob; two fruit side by side do not,
    except on a straight pass at constant speed, where a point far deeper explains both (the caller
    checks the point against the two landmarks).
    """
    frames = np.concatenate([first.frames, second.frames])
    centres = np.concatenate([first.centers, second.centers])
    areas = np.concatenate([first.areas, second.areas])
    registered = _registered(frames, sfm)
    if registered.sum() < 3:
        return np.inf, None
    cam_from_world = sfm.cam_from_world[frames[registered]]
    point_world = triangulate(centres[registered], cam_from_world, camera)
    if point_world is None:
        return np.inf, None
    point_cam = np.einsum("kij,j->ki", cam_from_world[:, :, :3], point_world) + cam_from_world[:, :, 3]
    if np.any(point_cam[:, 2] <= 0):
        return np.inf, None
    u = camera.fx * point_cam[:, 0] / point_cam[:, 2] + camera.cx
    v = camera.fy * point_cam[:, 1] / point_cam[:, 2] + camera.cy
    error = np.hypot(u - centres[registered, 0], v - centres[registered, 1])
    return float(np.median(error / np.sqrt(np.maximum(areas[registered], 1.0) / np.pi))), point_world


def rejoin_candidates(tracks: SequenceTracks, sfm: SfmResult, camera: CameraIntrinsics, positions: np.ndarray,
                      radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(m, 2)`` track-id pairs (earlier, later) and their :func:`joint_fit` scores.

    Only pairs never seen in one frame are tried, of two kinds: both landmarks placed within
    ``REJOIN_SEARCH_RADII`` mean radii (kept when the joint point lies within half that distance of
    both landmarks), or the later track starting where the image says the earlier one's fruit would
    be (``REJOIN_GAP``, ``REJOIN_REACH``; kept when the joint point's depth is within
    ``REJOIN_DEPTH_RATIO`` of each placed track's own). A pair is kept when its score is under
    ``REJOIN_MAX_SCORE``.
    """
    found: dict[tuple[int, int], float] = {}
    ok = np.flatnonzero(np.isfinite(positions).all(axis=1) & np.isfinite(radii))
    if len(ok) >= 2:
        first = np.array([tracks.tracks[i].first_frame for i in ok])
        last = np.array([tracks.tracks[i].last_frame for i in ok])
        for a, b in _near_pairs(positions[ok], radii[ok], first, last):
            i, j = int(ok[a]), int(ok[b])
            score, point = joint_fit(tracks.tracks[i], tracks.tracks[j], sfm, camera)
            reach = REJOIN_SEARCH_RADII / 2 * (radii[i] + radii[j]) / 2
            if score < REJOIN_MAX_SCORE and all(np.linalg.norm(point - positions[k]) < reach for k in (i, j)):
                found[(i, j)] = score
    image = refind_candidates(tracks, REJOIN_GAP)
    for i, j in image.pairs[image.within(REJOIN_GAP, REJOIN_REACH)].tolist():
        if (i, j) in found:
            continue
        score, point = joint_fit(tracks.tracks[i], tracks.tracks[j], sfm, camera)
        if score < REJOIN_MAX_SCORE and all(_depth_agrees(point, positions[k], tracks.tracks[k], sfm) for k in (i, j)):
            found[(i, j)] = score
    ids = [(tracks.tracks[i].track_id, tracks.tracks[j].track_id) for i, j in sorted(found)]
    return np.array(ids, np.int64).reshape(-1, 2), np.array([found[k] for k in sorted(found)], np.float64)


def _depth_agrees(point: np.ndarray, own: np.ndarray, track: Track, sfm: SfmResult) -> bool:
    """Whether ``point`` lies within ``REJOIN_DEPTH_RATIO`` of the track's own landmark ``own`` in depth,
    seen from its registered frames (a track not placed has no depth to disagree with)."""
    if not np.isfinite(own).all():
        return True
    cam_from_world = sfm.cam_from_world[track.frames[_registered(track.frames, sfm)]]
    if not len(cam_from_world):
        return True
    depth = lambda p: float(np.mean(cam_from_world[:, 2, :3] @ p + cam_from_world[:, 2, 3]))  # noqa: E731
    ratio = depth(point) / max(depth(own), 1e-9)
    return 1 / REJOIN_DEPTH_RATIO <= ratio <= REJOIN_DEPTH_RATIO


def _near_pairs(positions: np.ndarray, radii: np.ndarray, first: np.ndarray, last: np.ndarray) -> list[tuple[int, int]]:
    """Index pairs (i, j), in row-major order, of landmarks within ``REJOIN_SEARCH_RADII`` mean radii
    of each other where i ends before j starts. A k-d tree finds the near ones: a row has thousands
    of tracks, and all their distances would be hundreds of MB and most of a minute."""
    from scipy.spatial import cKDTree  # lazy: scipy is slow to import

    reach = REJOIN_SEARCH_RADII * float(radii.max())
    candidates = cKDTree(positions).query_pairs(reach, output_type="ndarray")
    found = []
    for a, b in candidates.tolist():
        if np.linalg.norm(positions[a] - positions[b]) >= REJOIN_SEARCH_RADII * (radii[a] + radii[b]) / 2:
            continue
        if last[a] < first[b]:
            found.append((a, b))
        elif last[b] < first[a]:
            found.append((b, a))
    return sorted(found)
