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
from ..count.counting import DetectionSummary, TreeView, with_warnings
from ..core.errors import FruitappError, RunFolderError
from ..count.harvest import focal_px, with_harvest
from ..inputs.datasets import CALIPERS_FILE, CAMERA_FILE, read_calipers, read_camera
from ..count.rows import RowSections, split_row
from .runfolder import LazyOutputs, RunFolder
from .stages import Pipeline, detection_summary
from ..core.types import SequenceDetections, TreeResult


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
        units: dict[str, LazyOutputs] = {}
        for unit in self.info.trees:
            outputs = self.run.cached_outputs(unit, self.pipeline.stages)
            if isinstance(outputs, LazyOutputs):
                units[unit] = outputs
            elif not skip_incomplete:
                raise RunFolderError(f"{self.run.path}: tree {unit!r} has no cached {outputs}; "
                                     "run `fruitapp count` on it first")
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
        views = with_warnings(views, self.summaries)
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
            self._calipers = read_calipers(path, self.trees) if path.is_file() else {}
        return self._calipers

    def focal_lengths(self) -> dict[str, float]:
        """Each tree's focal length in pixels: its camera.json's, else the guess from its frame size."""
        if self._focal is None:
            self._focal = {}
            for tree, outputs in self.outputs.items():
                camera = None
                folder = self.dataset / self.unit_of[tree]
                if (folder / CAMERA_FILE).is_file():
                    camera = read_camera(folder / CAMERA_FILE)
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
        return results
