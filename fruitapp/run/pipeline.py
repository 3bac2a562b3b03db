"""Running the pipeline: every stage of every tree brought up to date in a run folder, then counted.

A stage's fingerprint hashes exactly what it depends on (see ``stages.py``); an unchanged
fingerprint means the cached output is reused, ``force=True`` re-runs everything. Counting and
correction (counting.py) run on every count and every re-count.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import threading
import time
from collections.abc import Callable, Mapping
from collections.abc import Sequence as Seq
from concurrent.futures import Future, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

from ..core.atomic import npz_damage
from ..core.config import CorrectConfig, HarvestConfig, PipelineConfig
from ..core.errors import RunFolderError
from ..core.progress import ProgressCallback, ProgressEvent, iterate, no_progress
from ..core.types import TreeResult
from ..count.counting import with_warnings
from ..count.harvest import focal_px, with_harvest
from ..inputs.datasets import Dataset, Sequence, open_dataset
from ..inputs.fingerprint import sequence_fingerprint, table_fingerprints
from .runfolder import LazyOutputs, RunFolder, RunInfo, load_cached
from .session import LoadedRun, detection_summaries, expand_rows, with_row_warnings
from .stages import Pipeline, Stage, StageContext, model_signature

log = logging.getLogger(__name__)


def run_info(dataset: Dataset, sequences: Seq[Sequence]) -> RunInfo:
    """The run.json of counting ``sequences`` of ``dataset``."""
    return RunInfo(dataset=str(Path(dataset.root).resolve()), trees=tuple(s.name for s in sequences),
                   ground_truth={t: dataset.ground_truth[t] for s in sequences for t in s.trees if t in dataset.ground_truth},
                   rows={s.name: tuple((span.tree, span.start_frame, span.end_frame) for span in s.spans)
                         for s in sequences if s.is_row},
                   inputs={s.name: sequence_fingerprint(s) for s in sequences}, tables=table_fingerprints(dataset.root))


def sequences_of(dataset: Dataset, trees: Seq[str] | None) -> tuple[Sequence, ...]:
    """The sequences that film ``trees`` (all for None), each once: a row counts all its trees."""
    if trees is None:
        return dataset.sequences
    return tuple({id(s): s for s in (dataset.sequence(t) for t in trees)}.values())


def _fingerprint(key: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:20]


def run_tree(run: RunFolder, sequence: Sequence, config: PipelineConfig, pipeline: Pipeline, *,
             force: bool = False, report: ProgressCallback = no_progress, stop_before: str | None = None,
             outputs: LazyOutputs | None = None) -> LazyOutputs:
    """Bring every stage of one tree up to date; returns the outputs (lazily loaded).

    ``stop_before`` a stage's name leaves it and the stages after it for a second call, which passes
    the first call's ``outputs``: the stages already in them are not looked at again."""
    cache = run.tree(sequence.name)
    cache.folder.mkdir(parents=True, exist_ok=True)
    outputs = LazyOutputs() if outputs is None else outputs
    done_before = set(outputs)
    fingerprints: dict[str, str] = {}
    frames_key: list | None = None
    for stage in pipeline.stages:
        if stage.name == stop_before:
            break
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
        if stage.name in done_before:
            continue
        path = cache.path(stage.name, stage.suffix)

        def compute(stage: Stage = stage, path: Path = path, fingerprint: str = fingerprint) -> Any:
            cache.keep(stage.name, stage.suffix, replacing=fingerprint)  # another setting's, for switching back
            cache.invalidate(stage.name)
            ctx = StageContext(tree=sequence.name, sequence=sequence, config=config, upstream=outputs, report=report,
                               scratch=cache.folder)
            started = time.perf_counter()
            value = stage.compute(ctx)
            stage.save(path, value, cache.root)  # written only inside the run folder
            cache.mark_done(stage.name, fingerprint, time.perf_counter() - started)
            log.debug("%s/%s: computed in %.2fs", sequence.name, stage.name, time.perf_counter() - started)
            return value

        def load_or_heal(stage: Stage = stage, path: Path = path, compute: Callable[[], Any] = compute) -> Any:
            try:
                return load_cached(stage, path)
            except RunFolderError as exc:
                # A cache file damaged after it was written (disk, a copy cut short): the stage is
                # computed again from its inputs, which give the same output.
                log.warning("%s; computing the %s stage again", exc.args[0].split(";")[0], stage.name)
                return compute()

        fresh = not force and (cache.is_fresh(stage.name, fingerprint, path)
                               or cache.restore(stage.name, fingerprint, stage.suffix))
        damage = npz_damage(path) if fresh and stage.suffix == ".npz" else None  # only a file to be reused is read
        if fresh and not damage:
            log.debug("%s/%s: cached", sequence.name, stage.name)
            outputs.set_loader(stage.name, load_or_heal)
            continue
        if damage:
            log.warning("%s: damaged cached %s (%s); computing the %s stage again", path, stage.name, damage,
                        stage.name)
        outputs.set(stage.name, compute())
    return outputs


def count_dataset(dataset: str | Path | Dataset, run_path: str | Path, config: PipelineConfig | None = None, *,
                  pipeline: Pipeline | None = None, force: bool = False, trees: Seq[str] | None = None,
                  report: ProgressCallback = no_progress, overlap: bool = False) -> list[TreeResult]:
    """Count every tree of a dataset into a run folder; finished stages are reused from the cache.

    With ``overlap`` a tree's SfM and landmarks run in a second thread while the next tree is
    segmented and tracked (the outputs are the same either way): on two cores it fills the second
    core while the other stage runs single-threaded work (blob extraction, decoding, bundle
    adjustment). It pays only when torch's OpenMP threads wait passively (``OMP_WAIT_POLICY=PASSIVE``
    before torch loads, as ``fruitapp count`` and the dashboard's kernels set it: :func:`overlap_pays`);
    measured on one 2-core machine, 35-40 s against 39-59 s one tree after the other, and no
    different on another (docs/BENCHMARKS.md)."""
    dataset = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    config = config or PipelineConfig()
    pipeline = pipeline or Pipeline()
    sequences = sequences_of(dataset, trees)
    pipeline.check(config)
    run = RunFolder(run_path)
    with run.lock():
        info = run_info(dataset, sequences)
        run.start(info, config)
        if overlap and len(sequences) > 1 and pipeline.first_overlapping:
            units = _run_overlapped(run, sequences, config, pipeline, force, report)
        else:
            units = {sequence.name: run_tree(run, sequence, config, pipeline, force=force, report=report)
                     for sequence in iterate(sequences, report, "trees", unit=progress_unit(sequences))}
        outputs, unit_of, _ = expand_rows(units, info.rows, config.input.frame_step)
        views, focal = {}, {}
        for tree, tree_outputs in outputs.items():
            views[tree] = pipeline.counter(tree, tree_outputs, config.correct, dataset.ground_truth.get(tree))
            if "detections" in tree_outputs:
                focal[tree] = focal_px(dataset.sequence(tree).camera, tree_outputs["detections"].image_size)
        views = with_row_warnings(with_warnings(views, detection_summaries(run, unit_of, pipeline, units)), info.rows)
        if (config.harvest.has_scale or dataset.calipers) and len(focal) == len(views):
            views = with_harvest(views, config.harvest, focal, dataset.calipers,
                                 rows={s[0]: row for row, spans in info.rows.items() for s in spans})
        results = [v.result for v in views.values()]
        run.write_counts(results, config=config, info=info)
        run.record_count(results, config, model_signature(config)[0])  # what made them: the model's checksum
    return results


BACKGROUND_NICE = 10
WAIT_POLICY = ("OMP_WAIT_POLICY", "PASSIVE")
"""Torch's OpenMP threads sleep between layers instead of spinning on the core SfM needs: with
spinning waits overlapped counts ran 1.1-1.5x slower (docs/BENCHMARKS.md, "Real time")."""


def wait_passively() -> None:
    """Ask for :data:`WAIT_POLICY` in this process; OpenMP reads it once, so only before torch loads."""
    if "torch" not in sys.modules:
        os.environ.setdefault(*WAIT_POLICY)


def overlap_pays() -> bool:
    """Whether this process's torch waits passively, so an overlapped count is the faster one
    (``fruitapp app`` starts the dashboard's kernels so)."""
    return os.environ.get(WAIT_POLICY[0], "").upper() == WAIT_POLICY[1]


def _lower_priority() -> None:
    """The background thread (and COLMAP's threads, which inherit it) yields the cores to the
    segmentation in front: Linux gives each thread its own nice value."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), BACKGROUND_NICE)
    except (AttributeError, OSError):  # not Linux, or not allowed: run at the same priority
        pass


def progress_unit(sequences: Seq[Sequence]) -> str:
    """What the outer progress counts: trees, or sequences where a row's pass holds several trees
    (a 3-tree row is one sequence: "Sequences 0/1", not "Trees 0/1")."""
    return "sequence" if any(s.is_row for s in sequences) else "tree"


def _run_overlapped(run: RunFolder, sequences: Seq[Sequence], config: PipelineConfig, pipeline: Pipeline,
                    force: bool, report: ProgressCallback) -> dict[str, Mapping[str, Any]]:
    """``run_tree`` of every sequence, the overlapping stages of one in a second thread while the
    next one's first stages run here. At most one tree waits for its SfM, so a failure or a cancel
    stops the run after the step under way, as without overlap."""
    split = pipeline.first_overlapping
    units: dict[str, Mapping[str, Any]] = {}
    unit = progress_unit(sequences)
    report(ProgressEvent("trees", 0, len(sequences), unit=unit))

    def finish(name: str, future: Future) -> None:
        units[name] = future.result()
        report(ProgressEvent("trees", len(units), len(sequences), unit=unit))

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="fruitapp-sfm", initializer=_lower_priority) as background:
        waiting: tuple[str, Future] | None = None
        try:
            for sequence in sequences:
                first = run_tree(run, sequence, config, pipeline, force=force, report=report, stop_before=split)
                if waiting is not None:
                    finish(*waiting)
                waiting = (sequence.name, background.submit(run_tree, run, sequence, config, pipeline, force=force,
                                                            report=report, outputs=first))
            if waiting is not None:
                finish(*waiting)
        except BaseException:
            if waiting is not None:
                waiting[1].cancel()
                wait([waiting[1]])  # a tree's SfM under way finishes (its cache stays whole) before the error goes up
            raise
    return {sequence.name: units[sequence.name] for sequence in sequences}


def recount(run_path: str | Path, correct: CorrectConfig | None = None, *, pipeline: Pipeline | None = None,
            harvest: HarvestConfig | None = None, note: Callable[[str], None] | None = None) -> list[TreeResult]:
    """Re-apply the counting thresholds to a finished run's cache: no segmentation, tracking or SfM.

    ``correct`` (and ``harvest``) replace the run's sections (and are saved in its config.json).
    ``note`` hears what changed in the dataset since the count (``session.check_dataset``; logged
    without it); a dataset that is not the one counted is a RunFolderError.
    """
    loaded = LoadedRun(run_path, pipeline or Pipeline())
    for text in loaded.notes:
        if note is not None:
            note(text)
        else:
            log.warning("%s", text)
    return loaded.save(correct or loaded.config.correct, harvest)
