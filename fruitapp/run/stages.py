"""The per-tree pipeline stages and the machinery that describes them.

A stage is a function of (config sections, upstream outputs, frames) returning a typed output, with
a codec that caches it in the run folder. Its fingerprint (``pipeline.run_tree``) hashes exactly what
it depends on: its code version, the config sections it reads, the fingerprints of its upstream
stages and, for stages that read frames, the frames' names, sizes and modification times plus the
camera. The five stages: ``detections`` (segment/), ``tracks`` (track/), ``sfm`` (sfm/),
``landmarks`` (sfm/landmarks.py) and ``fruit``, the landmark-aided tracks (sfm/aided.py). Counting and correction (count/counting.py) are cheap and never cached.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import hashlib
import math
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..core.atomic import atomic_save_npz, load_npz
from ..core.config import PipelineConfig
from ..core.errors import InputError
from ..core.files import check_npz
from ..core.progress import STAGE_NAMES, ProgressCallback, ProgressEvent
from ..core.types import CameraIntrinsics, FruitTracks, Landmarks, SequenceDetections, SequenceTracks
from ..count.counting import Counter, DetectionSummary, count_tree
from ..inputs.datasets import Sequence
from ..sfm.colmap import CachedSfm, SfmResult
from ..sfm.landmarks import localize

DETECTIONS, TRACKS, SFM, LANDMARKS, FRUIT = STAGE_NAMES


def _load_malloc_trim():
    try:
        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):  # not glibc: nothing to do
        return None


_MALLOC_TRIM = _load_malloc_trim()


def release_freed_memory() -> None:
    """Hand freed heap memory back to the OS (glibc's malloc_trim). Long loops that keep a few small
    arrays per frame between large temporary ones fragment the heap: measured, the resident size of a
    detection loop grew by about 1 MB per frame without this and stayed flat with it."""
    if _MALLOC_TRIM is not None:
        _MALLOC_TRIM(0)


@dataclass(frozen=True)
class StageContext:
    """What a stage's compute function gets."""

    tree: str
    sequence: Sequence
    config: PipelineConfig
    upstream: Mapping[str, Any]
    """Outputs of the stages named in ``depends_on``, loaded from cache on first access."""
    report: ProgressCallback
    scratch: Path | None = None
    """The tree's folder in the run folder, for a stage's temporary files (None: the system's temp
    folder). Under the run, files a killed run leaves are found and replaced by the next one."""

    def progress(self, task: str, done: int, total: int | None, unit: str = "frame") -> None:
        self.report(ProgressEvent(task=task, done=done, total=total, tree=self.tree, unit=unit))


@dataclass(frozen=True)
class Stage:
    """One cached step of the per-tree pipeline."""

    name: str
    sections: tuple[str, ...]
    """The PipelineConfig sections the output depends on."""
    depends_on: tuple[str, ...]
    reads_frames: bool
    version: int
    """Bump when the stage's algorithm changes, so old caches are recomputed."""
    compute: Callable[[StageContext], Any]
    save: Callable[[Path, Any, Path], None]
    load: Callable[[Path], Any]
    suffix: str = ".npz"
    """File suffix of the cached output; "" for a folder."""
    extra_key: Callable[[PipelineConfig], Any] | None = None
    """More inputs to fingerprint (e.g. the segmentation model file's hash)."""
    overlaps: bool = False
    """May run in the background while the next tree's earlier stages run (``count_dataset(overlap=True)``);
    such stages come last."""
    check: Callable[[PipelineConfig], None] | None = None
    """What the stage needs from outside the dataset (the model file), checked before a run writes
    anything: a bad one is an error with the run folder untouched, not half a run."""


def npz_codec(cls: Any) -> tuple[Callable[[Path, Any], None], Callable[[Path], Any]]:
    """save/load for a type with ``to_arrays``/``from_arrays``."""
    return (lambda path, value, root: atomic_save_npz(path, value.to_arrays(), root),
            lambda path: cls.from_arrays(load_npz(path)))


def check_model(config: PipelineConfig) -> None:
    """The segmentation model loads (kept loaded for the stage, so the check costs nothing later)."""
    from ..segment.infer import Segmenter  # lazy: torch is slow to import

    Segmenter.from_config(config.segment)


def model_signature(config: PipelineConfig) -> Any:
    """Identifies the segmentation model file by content, so retraining into the same path (or a new
    shipped model) invalidates the cached detections; and the arithmetic ``precision: auto`` chose on
    this machine, so a run folder moved to another CPU is not mixed."""
    from ..segment.infer import model_path  # lazy: torch is slow to import
    from ..segment.network import resolve_precision  # lazy: torch is slow to import

    path = model_path(config.segment.model)
    precision = resolve_precision(config.segment.precision)
    if not path.is_file():
        return [str(path), precision]
    return [hashlib.sha256(path.read_bytes()).hexdigest()[:20], precision]


SCALE_PROBE_FRAMES = 12
"""Frames spread evenly from a sequence's first to its last choose its inference scale
(``Segmenter.choose_scale``). Spread, not the first ones: a decoy, a dark or sky start or a sparse
first stretch then sways one or two of them, and the blob statistic (pooled over all of them, so
weighted by blob count) barely moves (tests/test_scale_decoys.py)."""


MIN_FRAME_SIDE = 32
"""Frames smaller than this on a side are refused: no fruit can be seen, and the tracker's global
shift (phase correlation at 1/4 size) needs a few pixels to work on."""


def detect_sequence(ctx: StageContext) -> SequenceDetections:
    """Segmentation stage: every frame through the FCN, blobs from the fruit pixels.

    ``SCALE_PROBE_FRAMES`` frames spread over the sequence first choose its one inference scale (the
    camera's focal length bounding it); their detections at that scale are kept, so no frame runs
    twice."""
    from ..segment.infer import Segmenter, spread_sample  # lazy: torch is slow to import

    segmenter = Segmenter.from_config(ctx.config.segment)
    source = ctx.sequence.open(step=ctx.config.input.frame_step)
    probes = source.frames_at(spread_sample(range(len(source)), SCALE_PROBE_FRAMES))
    if not probes:
        raise InputError("no frame of this sequence could be decoded", ctx.sequence.path)
    size = _check_frame_size(ctx, probes[0].image)
    camera = _camera(ctx, size)
    _, probe_detections = segmenter.set_sequence_scale([f.image for f in probes], focal_px=(camera.fx + camera.fy) / 2)
    known = {frame.name: found for frame, found in zip(probes, probe_detections)}
    del probes
    frames: list = []
    names: list[str] = []
    ctx.progress(DETECTIONS, 0, len(source))
    for frame in source:
        frame_size = (frame.image.shape[1], frame.image.shape[0])
        if frame_size != size:
            raise InputError(f"frame {frame.name} is {frame_size[0]}x{frame_size[1]} but the sequence's first frame is "
                             f"{size[0]}x{size[1]}; all frames of a tree must have one size (one camera)",
                             ctx.sequence.path)
        found = known.pop(frame.name, None)
        frames.append(found if found is not None else segmenter.detect(frame.image))
        names.append(frame.name)
        ctx.progress(DETECTIONS, len(frames), len(source))
        if len(frames) % 25 == 0:
            release_freed_memory()
    if not frames:
        raise InputError("no frame of this sequence could be decoded", ctx.sequence.path)
    return SequenceDetections(frame_names=tuple(names), image_size=size, frames=tuple(frames),
                              skipped=tuple(source.skipped), inference_scale=float(segmenter.sequence_scale))


def _check_frame_size(ctx: StageContext, image: np.ndarray) -> tuple[int, int]:
    """The sequence's frame size (width, height), refused when too small or not camera.json's."""
    size = (image.shape[1], image.shape[0])
    if min(size) < MIN_FRAME_SIDE:
        raise InputError(f"frames are {size[0]}x{size[1]} pixels: too small to find fruit in (at least "
                         f"{MIN_FRAME_SIDE} px on each side)", ctx.sequence.path)
    camera = ctx.sequence.camera
    if camera is not None and (camera.width, camera.height) != size:
        raise InputError(f"camera.json is for {camera.width}x{camera.height} images but the frames are "
                         f"{size[0]}x{size[1]}: SfM needs the intrinsics of these frames (scale fx, fy, cx, "
                         "cy with the frames, or remove camera.json to use a guess)", ctx.sequence.path)
    return size


def detection_summary(path: Path) -> DetectionSummary | None:
    """Frames, blobs per frame and inference scale of a cached detections stage, read without
    loading its blobs (an npz reads each array on demand); None when it cannot be read."""
    try:
        check_npz(path)  # its declared sizes, before a member is unpacked
        with np.load(path, allow_pickle=False) as data:
            counts = np.asarray(data["counts"], dtype=np.float64).reshape(-1)
            scale = float(data["inference_scale"]) if "inference_scale" in data.files else 1.0
    except (OSError, ValueError, KeyError, EOFError, TypeError, zipfile.BadZipFile):
        return None
    if not (np.isfinite(counts).all() and math.isfinite(scale) and scale > 0):
        return None
    frames = len(counts)
    return DetectionSummary(frames=frames, blobs_per_frame=float(counts.sum()) / max(frames, 1), inference_scale=scale)


def track_sequence_stage(ctx: StageContext) -> SequenceTracks:
    """Tracking stage: the tracker ``track.method`` names (the paper's KLT + Kalman + Hungarian by
    default) over the cached detections."""
    from ..track.methods import track_with  # lazy: scipy is slow to import

    detections: SequenceDetections = ctx.upstream[DETECTIONS]
    source = ctx.sequence.open(step=ctx.config.input.frame_step)
    grays = (cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY) for frame in source)
    def progress(done: int, total: int) -> None:
        ctx.progress(TRACKS, done, total)
        if done % 25 == 0:
            release_freed_memory()

    return track_with(grays, detections, ctx.config.track, progress=progress)


def _camera(ctx: StageContext, size: tuple[int, int] | None = None) -> CameraIntrinsics:
    """The sequence's camera.json, or the documented guess from the frame size (``size``, else the
    detections' image size)."""
    width, height = size or ctx.upstream[DETECTIONS].image_size
    return ctx.sequence.camera or CameraIntrinsics.guess(max(width, 1), max(height, 1))


@contextlib.contextmanager
def _scratch_folder(ctx: StageContext, name: str) -> Iterator[Path]:
    """An empty folder for a stage's temporary files, removed afterwards (a killed run's copy is
    emptied by the next run of the stage)."""
    if ctx.scratch is None:
        with tempfile.TemporaryDirectory(prefix=f"fruitapp-{name}-") as work:
            yield Path(work)
        return
    work = ctx.scratch / name
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    try:
        yield work
    finally:
        shutil.rmtree(work, ignore_errors=True)


def sfm_stage(ctx: StageContext) -> Any:
    """SfM stage: fruit-focused (or whole) images through pycolmap; a failed model is an output, not an
    error. Its message says why it fell back or failed, and what the tree's inputs lacked."""
    from ..sfm.keyframes import reconstruct_keyframes  # lazy: scipy is slow to import

    detections: SequenceDetections = ctx.upstream[DETECTIONS]
    camera = _camera(ctx)
    if not ctx.config.sfm.enabled:
        result = SfmResult.failed(list(detections.frame_names), "SfM switched off (sfm.enabled = false)")
    else:
        def frames(positions, grey=False):  # streamed: a 2,000-frame row never sits in memory at once
            source = ctx.sequence.open(step=ctx.config.input.frame_step)
            chosen = source if positions is None else source.iter_at(positions, grey=grey)
            return ((frame.name, frame.image) for frame in chosen)

        with _scratch_folder(ctx, "sfm-work") as work:
            result = reconstruct_keyframes(frames, detections, ctx.upstream[TRACKS], camera, ctx.config.sfm, work,
                                           threads=ctx.config.segment.threads, progress=ctx.report, tree=ctx.tree,
                                           greys_at=lambda positions: frames(positions, grey=True))
    notes = [result.message] if result.message else []
    if detections.skipped:
        shown = ", ".join(detections.skipped[:5]) + (" ..." if len(detections.skipped) > 5 else "")
        notes.append(f"skipped {len(detections.skipped)} unreadable frame(s): {shown}")
    if ctx.sequence.camera is None and ctx.config.sfm.enabled:
        notes.append(f"no camera.json: assumed fx = fy = {camera.fx:.0f} px (1.2 x the longer side), "
                     "principal point at the centre")
    return dataclasses.replace(result, message="; ".join(notes))


def landmarks_stage(ctx: StageContext) -> Landmarks:
    """Landmarks stage: every track placed in 3D with its depth and raw size."""
    return localize(ctx.upstream[TRACKS], ctx.upstream[SFM].full(), _camera(ctx))


def fruit_stage(ctx: StageContext) -> FruitTracks:
    """Fruit stage: the landmark-aided pass over the cached detections (sfm/aided.py), the 2D tracks
    as they are when it is off or no 3D model was made."""
    from ..sfm.aided import aided_tracks  # lazy: scipy is slow to import

    tracks, landmarks, sfm = ctx.upstream[TRACKS], ctx.upstream[LANDMARKS], ctx.upstream[SFM]
    if not ctx.config.fruit.landmark_aid or sfm.mode == "failed":
        return FruitTracks(tracks, landmarks)
    return aided_tracks(tracks, landmarks, ctx.upstream[DETECTIONS], sfm.full(), _camera(ctx), ctx.config.fruit)


def _sfm_codec() -> tuple[Callable[[Path, Any], None], Callable[[Path], Any]]:
    return (lambda path, value, root: atomic_save_npz(path, value.full().to_arrays(), root), CachedSfm)


DEFAULT_STAGES: tuple[Stage, ...] = (
    # version 2: the automatic inference scale, blobs cut at the network's input size; 3: the scale
    # search needs enough blobs, refuses a collapse and is bounded by the camera; 4: fruit asking past
    # a scale limit go to it, the int8 network keeps the strided stem in float32; 5: its calibration
    # reads every 4th row of an activation
    Stage(DETECTIONS, ("input", "segment"), (), True, 5, detect_sequence,
          *npz_codec(SequenceDetections), extra_key=model_signature, check=check_model),
    Stage(TRACKS, ("input", "track"), (DETECTIONS,), True, 1, track_sequence_stage, *npz_codec(SequenceTracks)),
    # version 2: the tracks choose the keyframes (sfm.keyframe_parallax); 3: images shrunk before SIFT;
    # 4: whole images retried at a pass's unregistered ends first, the frames between keyframes registered;
    # 5: the frames past the first and last registered keyframe registered too; 6: a keyframe model short
    # of its fraction retried on whole images only when the frames registered to it stay short
    Stage(SFM, ("input", "sfm"), (DETECTIONS, TRACKS), True, 6, sfm_stage, *_sfm_codec(),
          extra_key=lambda config: config.segment.threads, overlaps=True),
    # version 3: raw sizes from the 90th percentile of the frames, not their mean; 4: blob centres
    # triangulated by pycolmap; 5: rejoin candidates from the image too (track.refind)
    Stage(LANDMARKS, (), (TRACKS, SFM), True, 5, landmarks_stage, *npz_codec(Landmarks), overlaps=True),
    Stage(FRUIT, ("fruit",), (DETECTIONS, TRACKS, SFM, LANDMARKS), True, 1, fruit_stage, *npz_codec(FruitTracks),
          overlaps=True),
)




@dataclass(frozen=True)
class Pipeline:
    """The stages, in dependency order, and the cheap counting step after them."""

    stages: tuple[Stage, ...] = DEFAULT_STAGES
    counter: Counter = count_tree

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for stage in self.stages:
            missing = [d for d in stage.depends_on if d not in seen]
            if missing:
                raise ValueError(f"stage {stage.name!r} depends on {missing} which do not come before it")
            seen.add(stage.name)
        flags = [stage.overlaps for stage in self.stages]
        if flags != sorted(flags):
            raise ValueError("the stages that overlap the next tree must come last")

    def check(self, config: PipelineConfig) -> None:
        """Every stage's :attr:`Stage.check`: what a run needs, before it writes anything."""
        for stage in self.stages:
            if stage.check is not None:
                stage.check(config)

    @property
    def first_overlapping(self) -> str | None:
        """The first stage run in the background, None when none is."""
        return next((stage.name for stage in self.stages if stage.overlaps), None)
