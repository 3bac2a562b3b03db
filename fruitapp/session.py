"""A finished run held in memory, so that a threshold change re-counts in milliseconds.

The dashboard and ``fruitapp recount`` share this: the cached tracks, landmarks and SfM model of every
tree are loaded once; :meth:`LoadedRun.count` applies a :class:`CorrectConfig` to them without touching
the disk; :meth:`LoadedRun.save` writes counts.csv and summary.json.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from .config import CorrectConfig, PipelineConfig
from .errors import RunFolderError
from .pipeline import RUN_INFO, Pipeline, _LazyOutputs, count_tree, count_tree_with_landmarks
from .report import write_counts
from .runfolder import RunFolder
from .types import Landmarks, TreeResult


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


@dataclass
class TreeView:
    """What the charts and the 3D map show for one tree at the current thresholds."""

    result: TreeResult
    landmarks: Landmarks | None   # the counted tracks' landmarks, with reasons (None in pipelines without them)
    min_age: int                  # the track-age threshold in use (auto resolved)


class LoadedRun:
    """Every tree's cached outputs, loaded once."""

    def __init__(self, path: str | Path, pipeline: Pipeline | None = None, skip_incomplete: bool = False):
        self.run = RunFolder(path)
        if not (self.run.path / RUN_INFO).is_file():
            raise RunFolderError(f"{self.run.path}: not a run folder (no {RUN_INFO}); run `fruitapp count` first")
        self.info = json.loads((self.run.path / RUN_INFO).read_text(encoding="utf-8"))
        self.config = PipelineConfig.from_json(self.run.config_path)
        pipeline = pipeline or Pipeline()
        self.pipeline = pipeline
        self.outputs: dict[str, _LazyOutputs] = {}
        self.incomplete: list[str] = []
        """Trees without every stage cached (a failed tree of a batch), left out with ``skip_incomplete``."""
        for tree in self.info["trees"]:
            cache = self.run.tree(tree)
            outputs = _LazyOutputs()  # a stage's output is read from disk the first time it is used
            for stage in pipeline.stages:
                path = cache.path(stage.name, stage.suffix)
                if cache.record(stage.name) is None or not path.exists():
                    if skip_incomplete:
                        self.incomplete.append(tree)
                        break
                    raise RunFolderError(f"{self.run.path}: tree {tree!r} has no cached {stage.name}; "
                                         "run `fruitapp count` on it first")
                outputs.set_loader(stage.name, lambda s=stage, p=path: s.load(p))
            else:
                self.outputs[tree] = outputs

    @property
    def trees(self) -> list[str]:
        return list(self.outputs)

    @property
    def dataset(self) -> Path:
        return Path(self.info["dataset"])

    def ground_truth(self, tree: str) -> int | None:
        return self.info.get("ground_truth", {}).get(tree)

    def count(self, correct: CorrectConfig | None = None) -> dict[str, TreeView]:
        """Counts and reasons of every tree under ``correct`` (the run's own thresholds when None)."""
        correct = correct or self.config.correct
        views = {}
        for tree, outputs in self.outputs.items():
            if self.pipeline.counter is count_tree:  # one correction gives both the count and the reasons
                result, landmarks = count_tree_with_landmarks(tree, outputs, correct, self.ground_truth(tree))
            else:
                result, landmarks = self.pipeline.counter(tree, outputs, correct, self.ground_truth(tree)), None
            min_age = correct.min_age(outputs["tracks"]) if "tracks" in outputs else 0
            views[tree] = TreeView(result, landmarks, min_age)
        return views

    def save(self, correct: CorrectConfig) -> list[TreeResult]:
        """Write counts.csv and summary.json for ``correct`` and keep it as the run's thresholds."""
        results = [v.result for v in self.count(correct).values()]
        with self.run.lock():
            self.config = dataclasses.replace(self.config, correct=correct)
            self.config.to_json(self.run.config_path)
            write_counts(self.run.path, results)
        return results
