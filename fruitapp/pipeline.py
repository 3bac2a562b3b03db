"""The counting pipeline: stages run per tree, each cached in the run folder by fingerprint.

A stage is a function of (config sections, upstream outputs, frames) returning a typed output. Its
fingerprint hashes exactly what it depends on: its own code version, the config sections it reads,
the fingerprints of its upstream stages and, for stages that read frames, the frames' names, sizes
and modification times plus the camera. An unchanged fingerprint means the cached output is reused;
``force=True`` re-runs everything. Counting and correction are cheap and never cached: they run on
every count and every re-count.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Iterator, Mapping, Sequence as Seq
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .config import CorrectConfig, PipelineConfig
from .errors import InputError
from .io import Dataset, Sequence, open_dataset
from .progress import ProgressCallback, ProgressEvent, iterate, no_progress
from .report import write_counts
from .runfolder import RunFolder, TreeCache, atomic_save_npz, atomic_write_json, load_npz
from .types import Landmarks, SequenceDetections, SequenceTracks, TreeResult

log = logging.getLogger(__name__)

RUN_INFO = "run.json"


def _load_malloc_trim():
    try:
        import ctypes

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
    cache: TreeCache
    report: ProgressCallback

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
    save: Callable[[Path, Any], None]
    load: Callable[[Path], Any]
    suffix: str = ".npz"
    """File suffix of the cached output; "" for a folder."""
    extra_key: Callable[[PipelineConfig], Any] | None = None
    """More inputs to fingerprint (e.g. the segmentation model file's hash)."""


def npz_codec(cls: Any) -> tuple[Callable[[Path, Any], None], Callable[[Path], Any]]:
    """save/load for a type with ``to_arrays``/``from_arrays``."""
    return (lambda path, value: atomic_save_npz(path, value.to_arrays()),
            lambda path: cls.from_arrays(load_npz(path)))


def model_signature(config: PipelineConfig) -> Any:
    """Identifies the segmentation model file by content, so retraining into the same path (or a new
    shipped model) invalidates the cached detections; and the arithmetic ``precision: auto`` chose on
    this machine, so a run folder moved to another CPU is not mixed."""
    from .segment.infer import SHIPPED_MODEL, resolve_precision

    path = Path(config.segment.model) if config.segment.model is not None else SHIPPED_MODEL
    precision = resolve_precision(config.segment.precision)
    if not path.is_file():
        return [str(path), precision]
    return [hashlib.sha256(path.read_bytes()).hexdigest()[:20], precision]


SCALE_PROBE_FRAMES = 8
"""The first frames of a sequence that choose its inference scale (``segment.fruit_radius_px``)."""


def detect_sequence(ctx: StageContext) -> SequenceDetections:
    """Segmentation stage: every frame through the FCN, blobs from the fruit pixels.

    The first frames are held back until they have chosen the sequence's one inference scale;
    their detections at that scale are kept, so no frame runs twice unless the scale moved."""
    from .segment.infer import Segmenter

    segmenter = Segmenter.from_config(ctx.config.segment)
    source = ctx.sequence.open(step=ctx.config.input.frame_step)
    frames: list = []
    names: list[str] = []
    size = None
    held: list = []
    ctx.progress("detections", 0, len(source))

    def keep(detections: list, frame_names: list[str]) -> None:
        frames.extend(detections)
        names.extend(frame_names)
        ctx.progress("detections", len(frames), len(source))
        if len(frames) // 25 > (len(frames) - len(detections)) // 25:  # every 25 frames
            release_freed_memory()

    def release_held() -> None:
        _, detections = segmenter.set_sequence_scale([f.image for f in held])
        keep(detections, [f.name for f in held])
        held.clear()

    for frame in source:
        frame_size = (frame.image.shape[1], frame.image.shape[0])
        if size is None:
            size = frame_size
        elif frame_size != size:
            raise InputError(f"frame {frame.name} is {frame_size[0]}x{frame_size[1]} but the sequence's first frame is "
                             f"{size[0]}x{size[1]}; all frames of a tree must have one size (one camera)",
                             ctx.sequence.path)
        if segmenter.sequence_scale is None:
            held.append(frame)
            if len(held) == SCALE_PROBE_FRAMES:
                release_held()
            continue
        keep([segmenter.detect(frame.image)], [frame.name])
    if held:
        release_held()
    if not frames:
        raise InputError("no frame of this sequence could be decoded", ctx.sequence.path)
    skipped = tuple(source.skipped)
    return SequenceDetections(frame_names=tuple(names), image_size=size, frames=tuple(frames), skipped=skipped,
                              inference_scale=float(segmenter.sequence_scale))


def track_sequence_stage(ctx: StageContext) -> SequenceTracks:
    """Tracking stage: the paper's KLT + Kalman + Hungarian tracker over the cached detections."""
    import cv2

    from .track import track_sequence

    detections: SequenceDetections = ctx.upstream["detections"]
    source = ctx.sequence.open(step=ctx.config.input.frame_step)
    grays = (cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY) for frame in source)
    def progress(done: int, total: int) -> None:
        ctx.progress("tracks", done, total)
        if done % 25 == 0:
            release_freed_memory()

    return track_sequence(grays, detections, ctx.config.track, progress=progress)


def _camera(ctx: StageContext) -> Any:
    """The sequence's camera.json, or the documented guess from the frame size."""
    from .types import CameraIntrinsics

    width, height = ctx.upstream["detections"].image_size
    return ctx.sequence.camera or CameraIntrinsics.guess(max(width, 1), max(height, 1))


def sfm_stage(ctx: StageContext) -> Any:
    """SfM stage: fruit-focused (or whole) images through pycolmap; a failed model is an output, not an error."""
    import tempfile

    from .sfm import reconstruct_sequence

    detections: SequenceDetections = ctx.upstream["detections"]
    if not ctx.config.sfm.enabled:
        from .sfm import SfmResult

        return SfmResult.failed(list(detections.frame_names), "SfM switched off (sfm.enabled = false)")
    camera = _camera(ctx)

    def frames():  # streamed: a 2,000-frame row never sits in memory at once
        source = ctx.sequence.open(step=ctx.config.input.frame_step)
        return ((frame.name, frame.image) for frame in source)

    with tempfile.TemporaryDirectory(prefix="fruitapp-sfm-") as work:
        result = reconstruct_sequence(frames, detections, camera, ctx.config.sfm, Path(work),
                                      threads=ctx.config.segment.threads, progress=ctx.report, tree=ctx.tree)
    if detections.skipped:
        shown = ", ".join(detections.skipped[:5]) + (" ..." if len(detections.skipped) > 5 else "")
        note = f"skipped {len(detections.skipped)} unreadable frame(s): {shown}"
        result.message = "; ".join(m for m in (result.message, note) if m)
    if ctx.sequence.camera is None:
        note = (f"no camera.json: assumed fx = fy = {camera.fx:.0f} px (1.2 x the longer side), "
                "principal point at the centre")
        result.message = "; ".join(m for m in (result.message, note) if m)
    return result


def landmarks_stage(ctx: StageContext) -> Landmarks:
    """Landmarks stage: every track placed in 3D with its depth and raw size."""
    from .landmarks import localize

    return localize(ctx.upstream["tracks"], ctx.upstream["sfm"], _camera(ctx))


def _sfm_codec() -> tuple[Callable[[Path, Any], None], Callable[[Path], Any]]:
    from .sfm import LazySfmResult

    return (lambda path, value: atomic_save_npz(path, value.to_arrays()), LazySfmResult)


DEFAULT_STAGES: tuple[Stage, ...] = (
    # version 2: the automatic inference scale, blobs cut at the network's input size
    Stage("detections", ("input", "segment"), (), True, 2, detect_sequence,
          *npz_codec(SequenceDetections), extra_key=model_signature),
    Stage("tracks", ("input", "track"), ("detections",), True, 1, track_sequence_stage, *npz_codec(SequenceTracks)),
    Stage("sfm", ("input", "sfm"), ("detections",), True, 1, sfm_stage, *_sfm_codec(),
          extra_key=lambda config: config.segment.threads),
    # version 3: raw sizes from the 90th percentile of the frames, not their mean
    Stage("landmarks", (), ("tracks", "sfm"), True, 3, landmarks_stage, *npz_codec(Landmarks)),
)


def corrected_landmarks(outputs: Mapping[str, Any], correct: CorrectConfig) -> tuple[list, Landmarks]:
    """The counted tracks (age threshold) and their landmarks with reasons: the cheap part of a count."""
    from .correct import correct as apply_correction

    tracks: SequenceTracks = outputs["tracks"]
    counted = tracks.counted(correct.min_age(tracks))
    landmarks: Landmarks = outputs["landmarks"]
    row_of = {int(t): i for i, t in enumerate(landmarks.track_ids)}
    subset = landmarks[np.array([row_of[t.track_id] for t in counted], dtype=np.int64)]
    return counted, apply_correction(subset, correct)


def count_tree_with_landmarks(tree: str, outputs: Mapping[str, Any], correct: CorrectConfig,
                              ground_truth: int | None) -> tuple[TreeResult, Landmarks]:
    """The count and the counted landmarks with their reasons (the dashboard draws both)."""
    from .correct import rejected_counts

    counted, landmarks = corrected_landmarks(outputs, correct)
    sfm = outputs["sfm"]
    notes = [sfm.message] if sfm.message else []
    if sfm.mode == "failed":
        return TreeResult(tree, len(counted), len(counted), ground_truth, sfm_mode="failed",
                          note="; ".join(notes + ["not corrected: no 3D model"])), landmarks
    unlocalized = int((~landmarks.localized).sum())
    if unlocalized:
        notes.append(f"{unlocalized} counted fruit could not be placed in 3D (kept)")
    result = TreeResult(tree, len(counted), int(landmarks.kept.sum()), ground_truth,
                        rejected=rejected_counts(landmarks), sfm_mode=sfm.mode, note="; ".join(notes))
    return result, landmarks


def count_tree(tree: str, outputs: Mapping[str, Any], correct: CorrectConfig, ground_truth: int | None) -> TreeResult:
    """Count by track age (``SequenceTracks.counted``), then correct with the landmarks."""
    return count_tree_with_landmarks(tree, outputs, correct, ground_truth)[0]


Counter = Callable[[str, Mapping[str, Any], CorrectConfig, "int | None"], TreeResult]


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


class _LazyOutputs(Mapping[str, Any]):
    """Stage outputs, loaded from the cache only if a later stage or the counter reads them."""

    def __init__(self) -> None:
        self._values: dict[str, Any] = {}
        self._loaders: dict[str, Callable[[], Any]] = {}

    def set_loader(self, name: str, loader: Callable[[], Any]) -> None:
        self._values.pop(name, None)
        self._loaders[name] = loader

    def set(self, name: str, value: Any) -> None:
        self._values[name] = value

    def __getitem__(self, name: str) -> Any:
        if name not in self._values:
            self._values[name] = self._loaders[name]()
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter({**self._loaders, **self._values})

    def __len__(self) -> int:
        return len({**self._loaders, **self._values})


def _fingerprint(key: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:20]


def run_tree(run: RunFolder, sequence: Sequence, config: PipelineConfig, pipeline: Pipeline, *,
             force: bool = False, report: ProgressCallback = no_progress) -> Mapping[str, Any]:
    """Bring every stage of one tree up to date; returns the outputs (lazily loaded)."""
    cache = run.tree(sequence.name)
    cache.folder.mkdir(parents=True, exist_ok=True)
    outputs = _LazyOutputs()
    fingerprints: dict[str, str] = {}
    frames_key: list | None = None
    for stage in pipeline.stages:
        key: dict[str, Any] = {
            "stage": stage.name, "version": stage.version,
            "config": config.fingerprint(*stage.sections) if stage.sections else "",
            "upstream": {d: fingerprints[d] for d in stage.depends_on},
        }
        if stage.reads_frames:
            if frames_key is None:
                source = sequence.open(step=config.input.frame_step)
                frames_key = [source.signature(), sequence.camera.to_dict() if sequence.camera else None]
            key["frames"] = frames_key
        if stage.extra_key is not None:
            key["extra"] = stage.extra_key(config)
        fingerprint = fingerprints[stage.name] = _fingerprint(key)
        path = cache.path(stage.name, stage.suffix)
        if not force and cache.is_fresh(stage.name, fingerprint, path):
            log.debug("%s/%s: cached", sequence.name, stage.name)
            outputs.set_loader(stage.name, lambda s=stage, p=path: s.load(p))
            continue
        cache.invalidate(stage.name)
        ctx = StageContext(tree=sequence.name, sequence=sequence, config=config, upstream=outputs,
                           cache=cache, report=report)
        started = time.perf_counter()
        value = stage.compute(ctx)
        stage.save(path, value)
        cache.mark_done(stage.name, fingerprint, time.perf_counter() - started)
        log.debug("%s/%s: computed in %.2fs", sequence.name, stage.name, time.perf_counter() - started)
        outputs.set(stage.name, value)
    return outputs


def count_dataset(dataset: str | Path | Dataset, run_path: str | Path, config: PipelineConfig | None = None, *,
                  pipeline: Pipeline | None = None, force: bool = False, trees: Seq[str] | None = None,
                  report: ProgressCallback = no_progress) -> list[TreeResult]:
    """Count every tree of a dataset into a run folder; finished stages are reused from the cache."""
    dataset = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    config = config or PipelineConfig()
    pipeline = pipeline or Pipeline()
    sequences = dataset.sequences if trees is None else tuple(dataset.sequence(t) for t in trees)
    run = RunFolder(run_path)
    with run.lock():
        config.to_json(run.config_path)
        atomic_write_json(run.path / RUN_INFO, {
            "dataset": str(Path(dataset.root).resolve()), "trees": [s.name for s in sequences],
            "ground_truth": {s.name: dataset.ground_truth[s.name] for s in sequences if s.name in dataset.ground_truth},
            "fruitapp_version": __version__,
        })
        results = []
        for sequence in iterate(sequences, report, "trees", unit="tree"):
            outputs = run_tree(run, sequence, config, pipeline, force=force, report=report)
            results.append(pipeline.counter(sequence.name, outputs, config.correct,
                                            dataset.ground_truth.get(sequence.name)))
        write_counts(run.path, results)
    return results


def recount(run_path: str | Path, correct: CorrectConfig | None = None, *, pipeline: Pipeline | None = None) -> list[TreeResult]:
    """Re-apply the counting thresholds to a finished run's cache: no segmentation, tracking or SfM.

    ``correct`` replaces the run's ``correct`` section (and is saved in its config.json).
    """
    from .session import LoadedRun

    loaded = LoadedRun(run_path, pipeline or Pipeline())
    return loaded.save(correct or loaded.config.correct)
