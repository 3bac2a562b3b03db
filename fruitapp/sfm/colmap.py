"""Structure from motion with pycolmap: SIFT on the CPU, sequential matching, incremental mapping.

The intrinsics are known (camera.json) and kept fixed: a camera sliding sideways along a row cannot
pin down its focal length, so refining it lets the model drift. The largest reconstruction is kept.
COLMAP's glog output is quieted unless ``FRUITAPP_COLMAP_VERBOSE`` is set.

A count repeats: the same frames and settings give the same model (:data:`RANDOM_SEED`). COLMAP's
worker threads made three things depend on which thread finished first: image ids (given in the
order the extraction threads finished; the mapper's choices of initial pair and next image break
ties by id), each pair's two-view RANSAC (unseeded, it drew from its worker thread's random stream,
so from the pairs that thread verified before) and the mapper's parallel RANSAC and bundle
adjustment. So the images are put in the database in order before extraction, every RANSAC is
seeded, and the mapper runs on one thread; extraction and matching keep their threads.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from fruitapp.core.atomic import load_npz
from fruitapp.core.config import SfmConfig
from fruitapp.core.files import check_npz
from fruitapp.core.progress import ProgressEvent, no_progress
from fruitapp.core.types import CameraIntrinsics

log = logging.getLogger(__name__)


@dataclass
class SfmResult:
    """What one reconstruction gave, in plain arrays (no pycolmap objects leave this module)."""

    image_names: list[str]
    registered: np.ndarray         # (images,) bool
    cam_from_world: np.ndarray     # (images, 3, 4); NaN where not registered
    points: np.ndarray             # (P, 3) world points
    point_error: np.ndarray        # (P,) mean reprojection error (px)
    observations: dict[str, tuple[np.ndarray, np.ndarray]]
    """image name -> ((K, 2) pixel positions, (K,) point index) of its triangulated features."""
    models: int
    mean_reprojection_error: float
    mode: str = ""
    """``fruit`` (fruit-focused images), ``full`` (whole images) or ``failed``."""
    features_per_image: float = 0.0
    message: str = ""
    """Why the reconstruction fell back or failed, for the summary."""
    stage_seconds: dict[str, float] = field(default_factory=dict)
    """Seconds of features / matching / mapping in this run (for benchmarks; not cached)."""

    @property
    def registered_fraction(self) -> float:
        return float(self.registered.mean()) if len(self.registered) else 0.0

    def to_arrays(self) -> dict[str, np.ndarray]:
        names = sorted(self.observations)
        xy = [self.observations[n][0] for n in names]
        rows = [self.observations[n][1] for n in names]
        return {
            "image_names": np.array(self.image_names, dtype=np.str_),
            "registered": self.registered, "cam_from_world": self.cam_from_world,
            "points": self.points, "point_error": self.point_error,
            "obs_names": np.array(names, dtype=np.str_),
            "obs_lengths": np.array([len(r) for r in rows], dtype=np.int64),
            "obs_xy": np.concatenate(xy) if xy else np.zeros((0, 2)),
            "obs_rows": np.concatenate(rows) if rows else np.zeros(0, np.int64),
            "models": np.array(self.models), "mean_reprojection_error": np.array(self.mean_reprojection_error),
            "mode": np.array(self.mode), "features_per_image": np.array(self.features_per_image),
            "message": np.array(self.message),
        }

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray]) -> SfmResult:
        ends = np.cumsum(a["obs_lengths"])
        observations = {str(n): (a["obs_xy"][e - k:e], a["obs_rows"][e - k:e].astype(np.int64))
                        for n, e, k in zip(a["obs_names"], ends, a["obs_lengths"])}
        return cls([str(n) for n in a["image_names"]], a["registered"].astype(bool), a["cam_from_world"],
                   a["points"].reshape(-1, 3), a["point_error"], observations, int(a["models"]),
                   float(a["mean_reprojection_error"]), str(a["mode"]), float(a["features_per_image"]),
                   str(a["message"]))

    def full(self) -> SfmResult:
        """Itself (a :class:`CachedSfm` reads its model here)."""
        return self

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """``cam_from_world`` ``(images, 3, 4)`` and ``registered`` ``(images,)``."""
        return self.cam_from_world, self.registered

    @classmethod
    def failed(cls, names: list[str], message: str) -> SfmResult:
        return cls(list(names), np.zeros(len(names), bool), np.full((len(names), 3, 4), np.nan), np.zeros((0, 3)),
                   np.zeros(0), {}, 0, float("nan"), "failed", 0.0, message)


class CachedSfm:
    """A cached sfm stage output: ``mode`` and ``message`` read at once, the model itself (points,
    observations: most of the cache) by :meth:`full` on first use. A re-count needs only the first two."""

    def __init__(self, path: Path):
        self._path = Path(path)
        self._full: SfmResult | None = None
        check_npz(self._path)  # its declared sizes, before a member is unpacked
        with np.load(self._path, allow_pickle=False) as data:
            self.mode = str(data["mode"])
            self.message = str(data["message"])

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """The cameras alone (a row's tree sections need them), without reading the points."""
        if self._full is not None:
            return self._full.poses()
        with np.load(self._path, allow_pickle=False) as data:
            return np.asarray(data["cam_from_world"]), np.asarray(data["registered"]).astype(bool)

    def full(self) -> SfmResult:
        if self._full is None:
            self._full = SfmResult.from_arrays(load_npz(self._path))
        return self._full


def quiet_colmap() -> None:
    if os.environ.get("FRUITAPP_COLMAP_VERBOSE"):
        return
    import pycolmap  # lazy: pycolmap is slow to import

    try:
        pycolmap.logging.minloglevel = 3  # fatal only: failed models are reported in the summary instead
        pycolmap.logging.stderrthreshold = 3
    except AttributeError:  # older pycolmap: nothing to set
        pass


FULL_OCTAVE_MIN_SIDE = 720
"""SIFT starts at octave 0 (no doubling) on images at least this large; smaller ones start at -1."""


def first_octave_for(longer_side: int, max_image_size: int = SfmConfig.max_image_side) -> int:
    """The automatic ``sfm.sift_first_octave`` for images whose longer side is ``longer_side``."""
    return 0 if min(longer_side, max_image_size) >= FULL_OCTAVE_MIN_SIDE else -1


@dataclass
class ColmapOptions:
    """pycolmap's option objects for one reconstruction, built by :func:`colmap_options` (a benchmark
    may change a field before passing them to :func:`reconstruct`)."""

    reader: object
    extraction: object
    pairing: object
    matching: object
    mapping: object
    verification: object


RANDOM_SEED = 0
"""Seeds COLMAP's every RANSAC (each call starts from it, whatever thread runs it) and the mapper."""

MAX_FEATURES = 4096
"""SIFT features kept per image by default (a fruit-focused image has about a quarter of that)."""


def colmap_options(camera: CameraIntrinsics, *, first_octave: int, max_features: int = MAX_FEATURES,
                   overlap: int = SfmConfig.sequential_overlap, threads: int = 2,
                   max_image_size: int = SfmConfig.max_image_side, mask_dir: Path | None = None) -> ColmapOptions:
    """SIFT on the CPU, sequential matching, incremental mapping with the intrinsics held fixed."""
    import pycolmap  # lazy: pycolmap is slow to import

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{camera.fx},{camera.fy},{camera.cx},{camera.cy}"
    if mask_dir is not None:
        reader.mask_path = str(mask_dir)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    extraction.use_gpu = False
    extraction.sift.max_num_features = max_features
    extraction.max_image_size = max_image_size
    extraction.sift.first_octave = first_octave
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = overlap
    pairing.num_threads = threads
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    matching.use_gpu = False
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = RANDOM_SEED  # unseeded, a pair's inliers depended on its worker thread
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.ba_refine_focal_length = False
    mapping.ba_refine_principal_point = False
    mapping.ba_refine_extra_params = False
    # One thread: its parallel RANSAC (structure-less registration) and multi-threaded bundle adjustment
    # do not repeat, even seeded; it is the least of SfM's time
    mapping.num_threads = 1
    mapping.random_seed = RANDOM_SEED
    return ColmapOptions(reader, extraction, pairing, matching, mapping, verification)


def reconstruct(image_dir: Path, camera: CameraIntrinsics, work_dir: Path, *, image_names: Sequence[str] | None = None,
                max_features: int = MAX_FEATURES, overlap: int = SfmConfig.sequential_overlap, threads: int = 2, mask_dir: Path | None = None,
                max_image_size: int = SfmConfig.max_image_side, first_octave: int | None = SfmConfig.sift_first_octave,
                options: ColmapOptions | None = None, min_features: float = 0,
                progress: Callable[[ProgressEvent], None] = no_progress, tree: str | None = None) -> SfmResult:
    """Run SIFT + sequential matching + incremental mapping on ``image_dir``; ``work_dir`` is scratch.

    ``options`` replaces the ones the other keyword arguments would build (:func:`colmap_options`).
    With fewer than ``min_features`` SIFT features per image it stops before matching and returns a
    model-less result that says how many there were (the caller's fallback needs no more).
    """
    import pycolmap  # lazy: pycolmap is slow to import

    quiet_colmap()
    work_dir = Path(work_dir)
    if work_dir.exists():
        shutil.rmtree(work_dir)
    work_dir.mkdir(parents=True)
    database = work_dir / "database.db"
    names = list(image_names) if image_names is not None else sorted(p.name for p in Path(image_dir).iterdir()
                                                                     if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    if options is None:
        if first_octave is None:
            first = cv2.imread(str(Path(image_dir) / names[0]), cv2.IMREAD_REDUCED_GRAYSCALE_2) if names else None
            first_octave = first_octave_for(2 * max(first.shape) if first is not None else 0, max_image_size)
        options = colmap_options(camera, first_octave=first_octave, max_features=max_features, overlap=overlap,
                                 threads=threads, max_image_size=max_image_size, mask_dir=mask_dir)
    times = [time.perf_counter()]
    progress(ProgressEvent("sfm", 0, 3, tree=tree, unit="step", message="features"))
    # ids in name order: extraction itself gives them in the order its threads finish
    pycolmap.Database.open(str(database)).close()
    pycolmap.import_images(database, image_dir, pycolmap.CameraMode.SINGLE, names, options.reader)
    pycolmap.extract_features(database, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=options.reader, extraction_options=options.extraction,
                              device=pycolmap.Device.cpu)
    db = pycolmap.Database.open(str(database))
    try:
        features = db.num_keypoints() / max(db.num_images(), 1)
    finally:
        db.close()
    times.append(time.perf_counter())
    if features < min_features:
        result = result_from_models({}, names)
        result.features_per_image = float(features)
        result.stage_seconds = {"features": times[1] - times[0]}
        return result
    progress(ProgressEvent("sfm", 1, 3, tree=tree, unit="step", message="matching"))
    pycolmap.match_sequential(database, matching_options=options.matching, pairing_options=options.pairing,
                              verification_options=options.verification, device=pycolmap.Device.cpu)
    times.append(time.perf_counter())
    progress(ProgressEvent("sfm", 2, 3, tree=tree, unit="step", message="mapping"))
    models = pycolmap.incremental_mapping(database, image_dir, work_dir / "sparse", options=options.mapping)
    times.append(time.perf_counter())
    progress(ProgressEvent("sfm", 3, 3, tree=tree, unit="step", message="done"))
    result = result_from_models(models, names)
    result.features_per_image = float(features)
    result.stage_seconds = dict(zip(("features", "matching", "mapping"), np.diff(times).tolist()))
    return result


def result_from_models(models: dict, names: list[str]) -> SfmResult:
    index = {name: i for i, name in enumerate(names)}
    registered = np.zeros(len(names), bool)
    poses = np.full((len(names), 3, 4), np.nan)
    if not models:
        return SfmResult(names, registered, poses, np.zeros((0, 3)), np.zeros(0), {}, 0, float("nan"))
    best = max(models.values(), key=lambda r: r.num_reg_images())
    point_ids = sorted(best.points3D)
    row_of = {pid: i for i, pid in enumerate(point_ids)}
    points = np.array([best.points3D[pid].xyz for pid in point_ids]).reshape(-1, 3)
    errors = np.array([best.points3D[pid].error for pid in point_ids])
    observations = {}
    for image in best.images.values():
        if not image.has_pose or image.name not in index:
            continue
        i = index[image.name]
        registered[i] = True
        poses[i] = image.cam_from_world().matrix()
        xy, rows = [], []
        for p2d in image.points2D:
            if p2d.has_point3D():
                xy.append(p2d.xy)
                rows.append(row_of[p2d.point3D_id])
        observations[image.name] = (np.array(xy).reshape(-1, 2), np.array(rows, dtype=np.int64))
    return SfmResult(names, registered, poses, points, errors, observations, len(models),
                     float(best.compute_mean_reprojection_error()))




SIFT_IMAGE_SUFFIX = ".bmp"
"""The images SfM writes for COLMAP: written and read 3x faster than PNG; scratch, removed after."""


def sift_scale(image_size: tuple[int, int], max_image_side: int) -> float:
    """How much the frames are shrunk before SIFT: so their longer side is at most ``max_image_side``."""
    return min(1.0, max_image_side / max(image_size))


def scaled_camera(camera: CameraIntrinsics, scale: float) -> CameraIntrinsics:
    """The intrinsics of the frames resized by ``scale`` (COLMAP's pixel-corner convention)."""
    width, height = max(round(camera.width * scale), 1), max(round(camera.height * scale), 1)
    sx, sy = width / camera.width, height / camera.height
    return CameraIntrinsics(width=width, height=height, fx=camera.fx * sx, fy=camera.fy * sy,
                            cx=min(camera.cx * sx, width), cy=min(camera.cy * sy, height))


def with_full_size(result: SfmResult, names: list[str], sx: float, sy: float) -> SfmResult:
    """A model made on resized images (named ``result.image_names``) in the frames' own pixels and
    names: the observations and the reprojection errors scaled back; poses and points do not change."""
    rename = dict(zip(result.image_names, names))
    back = np.array([1 / sx, 1 / sy])
    result.image_names = list(names)
    result.observations = {rename[n]: (xy * back, rows) for n, (xy, rows) in result.observations.items()}
    result.point_error = result.point_error / np.sqrt(sx * sy)
    result.mean_reprojection_error = result.mean_reprojection_error / float(np.sqrt(sx * sy))
    return result


def model_image_name(frame_name: str) -> str:
    """The name a frame has in an SfmResult (and in COLMAP's database): its file name as ``.png``."""
    return Path(frame_name).with_suffix(".png").name
