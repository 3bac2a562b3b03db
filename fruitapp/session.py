"""A finished run held in memory, so that a threshold change re-counts in milliseconds.

The dashboard and ``fruitapp recount`` share this: the cached tracks, landmarks and SfM model of every
tree are loaded once; :meth:`LoadedRun.count` applies a :class:`CorrectConfig` to them without touching
the disk; :meth:`LoadedRun.save` writes counts.csv and summary.json.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path

from .config import CorrectConfig, PipelineConfig
from .counting import DetectionSummary, TreeView, with_warnings
from .errors import RunFolderError
from .runfolder import LazyOutputs, RunFolder
from .stages import Pipeline, detection_summary
from .types import TreeResult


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


def detection_summaries(run: RunFolder, trees, pipeline: Pipeline) -> dict[str, DetectionSummary]:
    """Each tree's cached detections in brief (none for a pipeline without a detections stage)."""
    stage = next((s for s in pipeline.stages if s.name == "detections"), None)
    if stage is None:
        return {}
    found = {tree: detection_summary(run.tree(tree).path(stage.name, stage.suffix)) for tree in trees}
    return {tree: summary for tree, summary in found.items() if summary is not None}


class LoadedRun:
    """Every tree's cached outputs, loaded once (each stage's output on first use)."""

    def __init__(self, path: str | Path, pipeline: Pipeline | None = None, skip_incomplete: bool = False):
        """``skip_incomplete`` leaves out trees without every stage cached (a failed tree of a batch)
        instead of raising."""
        self.run = RunFolder(path)
        self.info = self.run.read_info()
        self.config: PipelineConfig = self.run.read_config()
        self.pipeline = pipeline or Pipeline()
        self.outputs: dict[str, LazyOutputs] = {}
        for tree in self.info.trees:
            outputs = self.run.cached_outputs(tree, self.pipeline.stages)
            if isinstance(outputs, LazyOutputs):
                self.outputs[tree] = outputs
            elif not skip_incomplete:
                raise RunFolderError(f"{self.run.path}: tree {tree!r} has no cached {outputs}; "
                                     "run `fruitapp count` on it first")
        self.summaries = detection_summaries(self.run, self.outputs, self.pipeline)
        """What each tree's segmentation found (for the warnings on unusual trees)."""

    @property
    def trees(self) -> list[str]:
        return list(self.outputs)

    @property
    def dataset(self) -> Path:
        return Path(self.info.dataset)

    def ground_truth(self, tree: str) -> int | None:
        return self.info.ground_truth.get(tree)

    def count(self, correct: CorrectConfig | None = None) -> dict[str, TreeView]:
        """Counts and reasons of every tree under ``correct`` (the run's own thresholds when None)."""
        correct = correct or self.config.correct
        views = {tree: self.pipeline.counter(tree, outputs, correct, self.ground_truth(tree))
                 for tree, outputs in self.outputs.items()}
        return with_warnings(views, self.summaries)

    def save(self, correct: CorrectConfig) -> list[TreeResult]:
        """Write counts.csv and summary.json for ``correct`` and keep it as the run's thresholds."""
        results = [v.result for v in self.count(correct).values()]
        with self.run.lock():
            self.config = dataclasses.replace(self.config, correct=correct)
            self.run.write_config(self.config)
            self.run.write_counts(results)
        return results
