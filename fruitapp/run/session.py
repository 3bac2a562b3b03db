"""A finished run held in memory, so that a threshold change re-counts in milliseconds.

The dashboard and ``fruitapp recount`` share this: the cached tracks, landmarks and SfM model of every
tree are loaded once; :meth:`LoadedRun.count` applies a :class:`CorrectConfig` to them without touching
the disk; :meth:`LoadedRun.save` writes counts.csv and summary.json.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Mapping
from collections.abc import Sequence as Sequence_
from pathlib import Path

from ..core.config import CorrectConfig, HarvestConfig, PipelineConfig
from ..core.errors import FruitappError, InputError, RunFolderError
from ..core.files import inside, present
from ..core.progress import STAGES
from ..core.types import SequenceDetections, TreeResult
from ..count.counting import DetectionSummary, TreeView, with_warnings
from ..count.harvest import focal_px, with_harvest
from ..count.rows import RowSections, gap_warnings, split_row
from ..inputs.datasets import (
    CALIPERS_FILE,
    GROUND_TRUTH_FILE,
    POSITIONS_FILE,
    TREES_FILE,
    Sequence,
    read_calipers,
    read_ground_truth,
)
from ..inputs.fingerprint import find_sequence, sequence_fingerprint, table_fingerprints
from .runfolder import LazyOutputs, RunFolder, RunInfo
from .stages import Pipeline, detection_summary


def default_runs_dir() -> Path:
    """Where the dashboard keeps its runs: ``$FRUITAPP_RUNS_DIR`` or ``~/.cache/fruitapp/runs``."""
    if os.environ.get("FRUITAPP_RUNS_DIR"):
        return Path(os.environ["FRUITAPP_RUNS_DIR"])
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "fruitapp" / "runs"


def run_dir_for(dataset_root: Path, runs_dir: Path | None = None) -> Path:
    """One run folder per dataset folder (its name plus a hash of its absolute path)."""
    root = Path(dataset_root).resolve()
    digest = hashlib.sha256(str(root).encode()).hexdigest()[:10]
    return (runs_dir or default_runs_dir()) / f"{root.name}-{digest}"


def detection_summaries(run: RunFolder, unit_of: Mapping[str, str], pipeline: Pipeline,
                        units: Mapping[str, Mapping] | None = None) -> dict[str, DetectionSummary]:
    """Each tree's detections in brief (a row's trees share the row's; none for a pipeline without a
    detections stage). ``unit_of``: tree -> the sequence it was counted in; ``units``: the outputs at
    hand, whose detections already in memory are summarised there instead of read again."""
    stage = next((s for s in pipeline.stages if s.name == "detections"), None)
    if stage is None:
        return {}

    def summary(unit: str) -> DetectionSummary | None:
        outputs = (units or {}).get(unit)
        held = outputs.in_memory(stage.name) if isinstance(outputs, LazyOutputs) else None
        if isinstance(held, SequenceDetections):
            return DetectionSummary.of(held)
        return detection_summary(run.tree(unit).path(stage.name, stage.suffix))

    found = {tree: summary(unit) for tree, unit in unit_of.items()}
    return {tree: summary for tree, summary in found.items() if summary is not None}


def with_row_warnings(views: Mapping[str, TreeView], rows: Mapping[str, Sequence_[tuple[str, int, int]]]
                      ) -> dict[str, TreeView]:
    """``views`` with the warning of each row's frames that no tree holds (``rows.gap_warnings``)
    added to the trees beside them."""
    out = dict(views)
    for row, spans in rows.items():
        for tree, text in gap_warnings(row, spans).items():
            if tree in out:
                result = out[tree].result
                out[tree] = dataclasses.replace(out[tree], result=dataclasses.replace(
                    result, warning="; ".join(w for w in (result.warning, text) if w)))
    return out


TABLE_CHANGED = {
    GROUND_TRUTH_FILE: "the counts are still scored against the hand counts recorded at the count "
                       "(`fruitapp evaluate RUN --ground-truth FILE --write` takes new ones)",
    CALIPERS_FILE: "the sizes and kg are from the one there now",
    POSITIONS_FILE: "the block map shows the one there now",
}
"""What a side table changed since the count means for a recount: said, not refused (README, "The run folder")."""


def check_dataset(run: RunFolder, info: RunInfo) -> tuple[dict[str, Sequence], list[str]]:
    """The counted sequences as the run's dataset holds them now, and notes for the user (a side table
    changed since the count, a run folder too old to hold a fingerprint). A dataset that is not the
    one counted (another orchard, a folder that is none, frames added, removed or replaced, another
    camera.json or trees.csv) is a RunFolderError naming the run folder, the dataset and what differs:
    its counts would be another orchard's sizes and kg. A dataset gone from its folder: nothing to
    check (a recount goes on without what needs it, ``LoadedRun.count``)."""
    root = Path(info.dataset)
    if not (root.exists() or root.is_symlink()):
        return {}, []

    def mismatch(why: str) -> RunFolderError:
        return RunFolderError(f"{run.path}: run.json says this run counted {root}, but {why}; count the dataset "
                              f"again (`fruitapp count DATASET --out {run.path}` reuses what still matches)")

    if not root.is_dir():
        raise mismatch("that is not a folder")
    sequences: dict[str, Sequence] = {}
    differences: list[str] = []
    for unit in info.trees:
        try:
            sequence = find_sequence(root, unit)
            now = sequence_fingerprint(sequence) if sequence is not None and info.inputs else None
        except InputError as exc:
            raise mismatch(f"its {unit!r} cannot be read ({exc})") from None
        if sequence is None:
            differences.append(f"no tree or row {unit!r} in it")
            continue
        sequences[unit] = sequence
        changed = info.inputs[unit].differences(now) if now is not None else []
        spans = tuple((s.tree, s.start_frame, s.end_frame) for s in sequence.spans)
        if spans != tuple(tuple(s) for s in info.rows.get(unit, ())) and not any(TREES_FILE in c for c in changed):
            changed.append(f"its {TREES_FILE} is not the spans run.json records" if spans else
                           f"run.json records it as a row, with no {TREES_FILE} now")
        differences += [f"{unit!r}: {c}" for c in changed]
    if differences:
        shown = "; ".join(differences[:4]) + (f"; {len(differences) - 4} more" if len(differences) > 4 else "")
        raise mismatch(f"that is not the dataset it counted ({shown})")
    now_tables = table_fingerprints(root)
    notes = [f"{root / name} changed since the count: {TABLE_CHANGED[name]}" for name, digest in info.tables.items()
             if name != GROUND_TRUTH_FILE and now_tables.get(name, "") != digest]
    if info.tables.get(GROUND_TRUTH_FILE) != now_tables[GROUND_TRUTH_FILE]:
        notes += _truth_changed(root, info)
    if not info.inputs:
        notes.insert(0, f"run.json holds no fingerprint of its dataset (a run folder of fruitapp "
                        f"{info.fruitapp_version[:20]!r}): only that {root} holds its trees was checked; count "
                        "the dataset again to record one")
    return sequences, notes


def _truth_changed(root: Path, info: RunInfo) -> list[str]:
    """A note where the dataset's ground_truth.csv no longer gives the counted trees the hand counts
    run.json recorded (and a recount scores against)."""
    path = root / GROUND_TRUTH_FILE
    try:
        now = read_ground_truth(inside(root, path, lambda why: InputError(why, path)), None) if present(path) else {}
    except InputError as exc:
        return [f"{exc} ({TABLE_CHANGED[GROUND_TRUTH_FILE]})"]
    counted = set(info.counted_trees())
    if {tree: count for tree, count in now.items() if tree in counted} == info.ground_truth:
        return []
    return [f"{path} changed since the count: {TABLE_CHANGED[GROUND_TRUTH_FILE]}"]


def expand_rows(units: Mapping[str, Mapping], rows: Mapping[str, Sequence_[tuple[str, int, int]]], step: int = 1
                ) -> tuple[dict[str, Mapping], dict[str, str], dict[str, RowSections]]:
    """Per tree: its outputs (a row's split into its trees, ``rows.split_row``) and the sequence it
    was counted in; per row: its sections."""
    outputs: dict[str, Mapping] = {}
    unit_of: dict[str, str] = {}
    sections: dict[str, RowSections] = {}
    for unit, unit_outputs in units.items():
        if unit not in rows:
            outputs[unit], unit_of[unit] = unit_outputs, unit
            continue
        trees, sections[unit] = split_row(unit_outputs, rows[unit], step)
        for tree, tree_outputs in trees.items():
            outputs[tree], unit_of[tree] = tree_outputs, unit
    return outputs, unit_of, sections


class LoadedRun:
    """Every tree's cached outputs, loaded once (each stage's output on first use)."""

    def __init__(self, path: str | Path, pipeline: Pipeline | None = None, skip_incomplete: bool = False):
        """``skip_incomplete`` leaves out trees without every stage cached (a failed tree of a batch)
        instead of raising."""
        self.run = RunFolder(path)
        self.info = self.run.read_info()
        self.config: PipelineConfig = self.run.read_config()
        self.pipeline = pipeline or Pipeline()
        self.sequences, self.notes = check_dataset(self.run, self.info)
        """The counted sequences as the dataset holds them (none where it is gone), and what the user
        should know of the dataset's changes since the count (``check_dataset``)."""
        units: dict[str, LazyOutputs] = {}
        for unit in self.info.trees:
            outputs = self.run.cached_outputs(unit, self.pipeline.stages)
            if isinstance(outputs, LazyOutputs):
                units[unit] = outputs
            elif not skip_incomplete:
                holder = self.run.writer()
                if holder is not None:  # a count under way: its stages are not written yet
                    raise self.run.busy(holder, f"tree {unit!r} has no cached {outputs} yet",
                                        "wait for it to finish, then recount")
                step = next((s.words for s in STAGES if s.name == outputs), None)
                raise RunFolderError(f"{self.run.path}: tree {unit!r} has no cached {outputs}"
                                     + (f" ('{step}' never finished: a count stopped early, or made by an older fruitapp)" if step else "")
                                     + "; run `fruitapp count` on it first (only the missing steps run)")
        self.units = units
        """Each counted sequence's cached outputs (a row's whole)."""
        self.outputs: dict[str, Mapping] = {}
        """Each tree's stage outputs (a row's trees: their share of the row's)."""
        self.unit_of: dict[str, str] = {}
        """Tree -> the sequence it was counted in (itself, or its row)."""
        self.sections: dict[str, RowSections] = {}
        """Row -> where its trees are (``rows.RowSections``)."""
        self.outputs, self.unit_of, self.sections = expand_rows(units, self.info.rows, self.config.input.frame_step)
        self.summaries = detection_summaries(self.run, self.unit_of, self.pipeline)
        """What each tree's segmentation found (for the warnings on unusual trees)."""
        self._calipers: dict[str, list[float]] | None = None
        self._focal: dict[str, float] | None = None

    @property
    def trees(self) -> list[str]:
        return list(self.outputs)

    @property
    def dataset(self) -> Path:
        return Path(self.info.dataset)

    def ground_truth(self, tree: str) -> int | None:
        return self.info.ground_truth.get(tree)

    def row_of(self, tree: str) -> str | None:
        """The row ``tree`` was counted in, or None for a tree filmed alone."""
        unit = self.unit_of.get(tree)
        return unit if unit in self.info.rows else None

    def span(self, tree: str) -> tuple[int, int] | None:
        """The frames (0-based, inclusive, in the pass's frames after ``input.frame_step``) of its row
        that show ``tree``; None for a tree filmed alone."""
        row = self.row_of(tree)
        if row is None:
            return None
        step = self.config.input.frame_step
        _, start, end = next(s for s in self.info.rows[row] if s[0] == tree)
        return start // step, end // step

    def count(self, correct: CorrectConfig | None = None, harvest: HarvestConfig | None = None) -> dict[str, TreeView]:
        """Counts and reasons of every tree under ``correct`` (the run's own thresholds when None),
        with sizes and yield under ``harvest`` (the run's own when None) where a unit is known."""
        correct = correct or self.config.correct
        harvest = harvest or self.config.harvest
        views = {tree: self.pipeline.counter(tree, outputs, correct, self.ground_truth(tree))
                 for tree, outputs in self.outputs.items()}
        views = with_row_warnings(with_warnings(views, self.summaries), self.info.rows)
        if not self.dataset.is_dir():
            self._check_yield_without_dataset(harvest)
            return views
        calipers = self.calipers
        if not (harvest.has_scale or calipers):
            return views
        return with_harvest(views, harvest, self.focal_lengths(), calipers, rows=self.tree_rows)

    @property
    def tree_rows(self) -> dict[str, str]:
        """Tree -> the row it was counted in, for the trees of a row."""
        return {tree: row for tree in self.outputs if (row := self.row_of(tree)) is not None}

    def _check_yield_without_dataset(self, harvest: HarvestConfig) -> None:
        """Sizes and kg need the dataset (calipers.csv, camera.json): where it moved or vanished since
        the count, a count with yield is refused, never written without its kg and mm."""
        try:
            had_yield = any(r.kg is not None or r.mean_diameter_mm is not None for r in self.run.read_counts())
        except FruitappError:
            had_yield = False
        if harvest.has_scale or had_yield:
            raise RunFolderError(f"{self.run.path}: the dataset this run counted is gone from {self.dataset}; its "
                                 "sizes and kg need its calipers.csv and camera.json: move it back, or count it "
                                 "again where it is now")

    @property
    def calipers(self) -> dict[str, list[float]]:
        """The dataset's calipers.csv as it is now (a file added after the count counts too)."""
        if self._calipers is None:
            path = self.dataset / CALIPERS_FILE
            # as open_dataset reads it: no link out of the dataset
            self._calipers = (read_calipers(inside(self.dataset, path, lambda why: InputError(why, path)), self.trees)
                              if path.is_file() else {})
        return self._calipers

    def focal_lengths(self) -> dict[str, float]:
        """Each tree's focal length in pixels: its camera.json's, else the guess from its frame size."""
        if self._focal is None:
            self._focal = {}
            for tree, outputs in self.outputs.items():
                sequence = self.sequences.get(self.unit_of[tree])  # a lone sequence's camera.json too
                camera = sequence.camera if sequence is not None else None
                size = outputs["detections"].image_size if "detections" in outputs else (0, 0)
                self._focal[tree] = focal_px(camera, size)
        return self._focal

    def save(self, correct: CorrectConfig, harvest: HarvestConfig | None = None) -> list[TreeResult]:
        """Write counts.csv and summary.json for ``correct`` (and ``harvest``) and keep them as the run's."""
        harvest = harvest or self.config.harvest
        results = [v.result for v in self.count(correct, harvest).values()]
        with self.run.lock():
            self.config = dataclasses.replace(self.config, correct=correct, harvest=harvest)
            self.run.write_config(self.config)
            self.run.write_counts(results, config=self.config, info=self.info)
            if self.info.tables and self.sequences:
                # calipers.csv and positions.csv are used as they are now: noted once, not at every recount
                # (ground_truth.csv is not: its note compares the hand counts, ``_truth_changed``)
                now = table_fingerprints(self.dataset)
                tables = {name: now[name] if name != GROUND_TRUTH_FILE else digest
                          for name, digest in self.info.tables.items()}
                if tables != self.info.tables:
                    self.info = dataclasses.replace(self.info, tables=tables)
                    self.run.write_info(self.info)
        return results
