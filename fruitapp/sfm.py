"""Structure from motion with pycolmap: SIFT on the CPU, sequential matching, incremental mapping.

The intrinsics are known (camera.json) and kept fixed: a camera sliding sideways along a row cannot
pin down its focal length, so refining it lets the model drift. The largest reconstruction is kept.
COLMAP's glog output is quieted unless ``FRUITAPP_COLMAP_VERBOSE`` is set.
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fruitapp.progress import ProgressEvent, no_progress
from fruitapp.types import CameraIntrinsics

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

    @property
    def registered_fraction(self) -> float:
        return float(self.registered.mean()) if len(self.registered) else 0.0


def _quiet_colmap() -> None:
    if os.environ.get("FRUITAPP_COLMAP_VERBOSE"):
        return
    import pycolmap

    try:
        pycolmap.logging.minloglevel = 2  # errors only
        pycolmap.logging.stderrthreshold = 2
    except AttributeError:  # older pycolmap: nothing to set
        pass


def reconstruct(image_dir: Path, camera: CameraIntrinsics, work_dir: Path, *, image_names: Sequence[str] | None = None,
                max_features: int = 4096, overlap: int = 10, threads: int = 2, mask_dir: Path | None = None,
                progress: Callable[[ProgressEvent], None] = no_progress, tree: str | None = None) -> SfmResult:
    """Run SIFT + sequential matching + incremental mapping on ``image_dir``; ``work_dir`` is scratch."""
    import pycolmap

    _quiet_colmap()
    work_dir = Path(work_dir)
    if work_dir.exists():
        shutil.rmtree(work_dir)
    work_dir.mkdir(parents=True)
    database = work_dir / "database.db"
    names = list(image_names) if image_names is not None else sorted(p.name for p in Path(image_dir).iterdir()
                                                                     if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{camera.fx},{camera.fy},{camera.cx},{camera.cy}"
    if mask_dir is not None:
        reader.mask_path = str(mask_dir)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    extraction.use_gpu = False
    extraction.sift.max_num_features = max_features
    progress(ProgressEvent("sfm", 0, 3, tree=tree, unit="step", message="features"))
    pycolmap.extract_features(database, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)
    progress(ProgressEvent("sfm", 1, 3, tree=tree, unit="step", message="matching"))
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = overlap
    pairing.num_threads = threads
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    matching.use_gpu = False
    pycolmap.match_sequential(database, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu)
    progress(ProgressEvent("sfm", 2, 3, tree=tree, unit="step", message="mapping"))
    options = pycolmap.IncrementalPipelineOptions()
    options.ba_refine_focal_length = False
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = False
    options.num_threads = threads
    options.random_seed = 0
    models = pycolmap.incremental_mapping(database, image_dir, work_dir / "sparse", options=options)
    progress(ProgressEvent("sfm", 3, 3, tree=tree, unit="step", message="done"))
    return _to_result(models, names)


def _to_result(models: dict, names: list[str]) -> SfmResult:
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
