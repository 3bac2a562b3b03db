"""SfM from points followed by KLT (``sfm.features = "klt"``, an option in no preset).

Why: on a 60-frame 1280x960 tree, SIFT on the keyframes and the descriptor matching took most of
SfM's CPU (two cores for 3.1 of its 4.9 s), while consecutive frames at 10 Hz differ so little that
points followed from frame to frame match them for free. So corners (Shi-Tomasi) are found where the
paper's fruit-focused images keep the frame (the fruit boxes plus ``sfm.margin_px``), followed from
frame to frame by pyramidal KLT (kept while it finds them again from the next frame back, within
:data:`FORWARD_BACKWARD_PX`, wherever the detections flicker) and refilled when 40% are lost;
a keyframe's keypoints are the
points alive in it, and two keyframes match on the points followed from one to the other without a
break. A point that breaks the essential matrix between two consecutive keyframes (RANSAC,
:data:`OUTLIER_PX`) is an outlier in every pair. COLMAP's incremental mapping then runs as on SIFT matches, with the focal
held fixed. A pass with too few points, or too few frames registered, is counted with SIFT instead
(``keyframes.reconstruct_keyframes``), which has its own whole-image fallback.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..core.config import SfmConfig
from ..core.progress import ProgressEvent, no_progress
from ..core.types import CameraIntrinsics, SequenceDetections
from .chunks import chunk_ranges, merge_chunks
from .colmap import SfmResult, colmap_options, model_image_name, quiet_colmap, result_from_models
from .fruitfocus import fruit_mask

KLT_WINDOW = 15
KLT_LEVELS = 3
"""Pyramid levels: 3 follows a point moving up to about 50 px a frame (a 1280 px frame crossed in 25 frames)."""
MIN_DISTANCE_PX = 7
CORNER_QUALITY = 0.01
REFILL_BELOW = 0.6
"""New corners are found when fewer than this share of ``sfm.klt_points`` are alive."""
FORWARD_BACKWARD_PX = 1.0
"""A point is lost when KLT from the next frame back lands further than this from where it was: without
the check rendered leaves let 40% of the points slip, and models broke in two."""
OUTLIER_PX = 4.0
"""COLMAP's own two-view RANSAC threshold (``TwoViewGeometryOptions().ransac.max_error``): at 1 px a
third of the points were outliers and a tree's model broke in two (docs/BENCHMARKS.md)."""
MIN_MATCHES = 15
"""Fewer points shared by two keyframes are not written as a pair (COLMAP's own minimum of inliers)."""


@dataclass
class PointTracks:
    """Every frame's followed points: ``ids[k]`` (K,) and ``xy[k]`` (K, 2) in the frame's pixels
    (OpenCV's convention: the first pixel's centre at 0, 0)."""

    ids: list[np.ndarray]
    xy: list[np.ndarray]

    def alive(self, positions: Iterable[int]) -> float:
        """Mean points per frame at ``positions``."""
        counts = [len(self.ids[k]) for k in positions]
        return float(np.mean(counts)) if counts else 0.0


def track_points(frames: Iterable[tuple[str, np.ndarray]], detections: SequenceDetections, config: SfmConfig, *,
                 near_fruit: bool) -> PointTracks:
    """Points followed through the frames that have detections (matched by name; others skipped),
    found near the fruit boxes (``near_fruit``) or anywhere in the frame, followed until lost."""
    index = {name: k for k, name in enumerate(detections.frame_names)}
    ids, xy = np.zeros(0, np.int64), np.zeros((0, 2), np.float32)
    tracks = PointTracks([np.zeros(0, np.int64)] * len(index), [np.zeros((0, 2), np.float32)] * len(index))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    previous, next_id = None, 0
    for name, image in frames:
        k = index.get(name)
        if k is None:
            continue
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        height, width = gray.shape
        if previous is not None and len(xy):
            moved, status, _ = cv2.calcOpticalFlowPyrLK(previous, gray, xy.reshape(-1, 1, 2), None,
                                                        winSize=(KLT_WINDOW, KLT_WINDOW), maxLevel=KLT_LEVELS,
                                                        criteria=criteria)
            ok = status.ravel() == 1
            if FORWARD_BACKWARD_PX:
                back, back_status, _ = cv2.calcOpticalFlowPyrLK(gray, previous, moved, None,
                                                                winSize=(KLT_WINDOW, KLT_WINDOW), maxLevel=KLT_LEVELS,
                                                                criteria=criteria)
                ok &= (back_status.ravel() == 1) & (np.linalg.norm(back.reshape(-1, 2) - xy, axis=1) < FORWARD_BACKWARD_PX)
            moved = moved.reshape(-1, 2)
            ok &= (moved[:, 0] >= 0) & (moved[:, 1] >= 0) & (moved[:, 0] <= width - 1) & (moved[:, 1] <= height - 1)
            ids, xy = ids[ok], moved[ok]
        if len(xy) < REFILL_BELOW * config.klt_points:
            free = (fruit_mask(gray.shape, detections.frames[k].boxes, config.margin_px) if near_fruit
                    else np.full(gray.shape, 255, np.uint8))
            for x, y in xy.astype(int):
                cv2.circle(free, (int(x), int(y)), MIN_DISTANCE_PX, 0, -1)
            found = cv2.goodFeaturesToTrack(gray, config.klt_points - len(xy), CORNER_QUALITY, MIN_DISTANCE_PX,
                                            mask=free, blockSize=5)
            if found is not None:
                found = found.reshape(-1, 2).astype(np.float32)
                ids = np.concatenate([ids, np.arange(next_id, next_id + len(found))])
                xy = np.concatenate([xy, found])
                next_id += len(found)
        tracks.ids[k], tracks.xy[k] = ids, xy
        previous = gray
    return tracks


def outlier_points(tracks: PointTracks, positions: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Ids of the points that break the essential matrix between two consecutive ``positions``."""
    matrix = np.array([[camera.fx, 0, camera.cx - 0.5], [0, camera.fy, camera.cy - 0.5], [0, 0, 1]])
    bad: list[np.ndarray] = []
    for a, b in zip(positions[:-1], positions[1:]):
        common, ia, ib = np.intersect1d(tracks.ids[a], tracks.ids[b], return_indices=True)
        if len(common) < 8:
            continue
        _, inliers = cv2.findEssentialMat(tracks.xy[a][ia], tracks.xy[b][ib], matrix, cv2.RANSAC, 0.999, OUTLIER_PX)
        if inliers is not None:
            bad.append(common[inliers.ravel() == 0])
    return np.unique(np.concatenate(bad)) if bad else np.zeros(0, np.int64)


def reconstruct_points(tracks: PointTracks, positions: np.ndarray, names: list[str], camera: CameraIntrinsics,
                       config: SfmConfig, work_dir: Path, *, threads: int = 2) -> SfmResult:
    """COLMAP's incremental mapping on the points of the frames at ``positions`` (named ``names``)."""
    import pycolmap  # lazy: pycolmap is slow to import

    quiet_colmap()
    work_dir = Path(work_dir)
    shutil.rmtree(work_dir, ignore_errors=True)
    images = work_dir / "images"
    images.mkdir(parents=True)
    started = time.perf_counter()
    # COLMAP reads each image's size from its file: a blank one says it (and costs nothing to read).
    blank = cv2.imencode(".png", np.zeros((camera.height, camera.width), np.uint8))[1].tobytes()
    for name in names:
        (images / name).write_bytes(blank)
    options = colmap_options(camera, first_octave=0, overlap=config.sequential_overlap, threads=threads)
    database = work_dir / "database.db"
    pycolmap.Database.open(str(database)).close()
    pycolmap.import_images(database, images, pycolmap.CameraMode.SINGLE, names, options.reader)
    bad = outlier_points(tracks, positions, camera)
    db = pycolmap.Database.open(str(database))
    try:
        image_id = {image.name: image.image_id for image in db.read_all_images()}
        for name, k in zip(names, positions):
            db.write_keypoints(image_id[name], (tracks.xy[k] + 0.5).astype(np.float32))  # COLMAP: pixel corner at 0
        for a in range(len(positions)):
            for b in range(a + 1, min(a + 1 + config.sequential_overlap, len(positions))):
                common, ia, ib = np.intersect1d(tracks.ids[positions[a]], tracks.ids[positions[b]], return_indices=True)
                good = ~np.isin(common, bad)
                if good.sum() < MIN_MATCHES:
                    continue
                matches = np.stack([ia[good], ib[good]], axis=1).astype(np.uint32)
                geometry = pycolmap.TwoViewGeometry()
                geometry.config = pycolmap.TwoViewGeometryConfiguration.CALIBRATED
                geometry.inlier_matches = matches
                db.write_matches(image_id[names[a]], image_id[names[b]], matches)
                db.write_two_view_geometry(image_id[names[a]], image_id[names[b]], geometry)
    finally:
        db.close()
    matched = time.perf_counter()
    models = pycolmap.incremental_mapping(database, images, work_dir / "sparse", options=options.mapping)
    result = result_from_models(models, names)
    result.features_per_image = tracks.alive(positions)
    result.stage_seconds = {"matching": matched - started, "mapping": time.perf_counter() - matched}
    return result


def reconstruct_klt(frames: Callable[[], Iterable[tuple[str, np.ndarray]]], detections: SequenceDetections,
                    positions: np.ndarray, camera: CameraIntrinsics, config: SfmConfig, work_dir: Path, *,
                    threads: int = 2, progress: Callable[[ProgressEvent], None] = no_progress,
                    tree: str | None = None) -> SfmResult:
    """A model of the frames at ``positions`` (keyframes, sorted) from points followed through every
    frame of ``frames()``, near the fruit (``sfm.fruit_focused``) or anywhere; chunked as
    ``chunks.reconstruct_pass`` chunks a long pass. The result names the keyframes' images
    (``.png``) in order. Never raises on a failed model: the caller falls back to SIFT."""
    names = [model_image_name(detections.frame_names[k]) for k in positions]
    if len(names) < 3:
        return SfmResult.failed(names, f"only {len(names)} frames: SfM needs at least 3")
    mode = "fruit" if config.fruit_focused else "full"
    progress(ProgressEvent("sfm", 0, 3, tree=tree, unit="step", message="following points"))
    started = time.perf_counter()
    tracks = track_points(frames(), detections, config, near_fruit=mode == "fruit")
    followed = time.perf_counter() - started
    if tracks.alive(positions) < config.min_fruit_features:
        result = SfmResult.failed(names, f"{tracks.alive(positions):.0f} points followed per frame "
                                         f"(< {config.min_fruit_features})")
        result.features_per_image = tracks.alive(positions)
        return result
    progress(ProgressEvent("sfm", 1, 3, tree=tree, unit="step", message="matching"))
    ranges = chunk_ranges(len(positions), config.chunk_frames, config.chunk_overlap)
    try:
        pieces = [reconstruct_points(tracks, positions[start:end], names[start:end], camera, config,
                                     Path(work_dir) / f"points_{i:03d}", threads=threads)
                  for i, (start, end) in enumerate(ranges)]
    except Exception as exc:  # COLMAP raises RuntimeError on degenerate input; a tree must never crash a run
        return SfmResult.failed(names, f"SfM on points followed by KLT failed ({exc})")
    finally:
        shutil.rmtree(work_dir, ignore_errors=True)
    progress(ProgressEvent("sfm", 3, 3, tree=tree, unit="step", message="done"))
    result = pieces[0] if len(pieces) == 1 else _merged(names, pieces)
    result.mode = mode
    result.stage_seconds = {"features": followed,
                            **{k: sum(p.stage_seconds.get(k, 0.0) for p in pieces) for k in ("matching", "mapping")}}
    return result


def _merged(names: list[str], pieces: list[SfmResult]) -> SfmResult:
    result, how = merge_chunks(names, pieces)
    result.message = f"SfM in {how}"
    return result
