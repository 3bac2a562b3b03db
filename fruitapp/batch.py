"""Whole orchards on Dask: one task per tree, on a LocalCluster or an existing scheduler.

Each task brings one tree's stages up to date in the shared run folder (the per-tree cache makes a
finished tree a no-op) and returns nothing big: the counts are made afterwards, in the calling
process, from the cache. A task that fails is retried once (``retries``); a worker that dies has its
task rescheduled by Dask. A tree that still fails is reported in summary.json and on the console,
without stopping the others. The run folder must be on storage every worker can reach.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__
from .config import PipelineConfig
from .errors import FruitappError, RunCancelled
from .io import Dataset, open_dataset
from .pipeline import RUN_INFO, Pipeline, run_tree
from .progress import ProgressCallback, ProgressEvent, no_progress
from .report import write_counts
from .runfolder import RunFolder, atomic_write_json
from .session import LoadedRun
from .types import TreeResult

log = logging.getLogger(__name__)


KILL_HOOK = "FRUITAPP_KILL_WORKER_ON"
"""Fault injection for the tests: ``TREE:MARKER`` makes the first worker that starts TREE create the
file MARKER and die at once (like an out-of-memory kill)."""


def run_one_tree(dataset_root: str, tree: str, run_path: str, config_json: str) -> str:
    """The Dask task: every stage of one tree into the run folder (runs in a worker process)."""
    hook = os.environ.get(KILL_HOOK, "")
    if hook.partition(":")[0] == tree:
        marker = Path(hook.partition(":")[2])
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass
        else:
            os.close(fd)
            os._exit(1)
    config = PipelineConfig.from_json(config_json)
    dataset = open_dataset(dataset_root)
    run_tree(RunFolder(run_path), dataset.sequence(tree), config, Pipeline())
    return tree


@dataclass
class BatchResult:
    results: list[TreeResult]
    failed: dict[str, str] = field(default_factory=dict)
    """Trees that failed after their retry, with the error."""


def count_dataset_distributed(dataset: str | Path | Dataset, run_path: str | Path, config: PipelineConfig | None = None,
                              *, workers: int | None = None, scheduler: str | None = None, retries: int = 1,
                              trees: Seq[str] | None = None, report: ProgressCallback = no_progress) -> BatchResult:
    """Like :func:`fruitapp.pipeline.count_dataset`, with the trees spread over Dask workers."""
    from dask.distributed import Client, LocalCluster, as_completed

    dataset = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    config = config or PipelineConfig()
    pipeline = Pipeline()
    sequences = dataset.sequences if trees is None else tuple(dataset.sequence(t) for t in trees)
    run = RunFolder(run_path)
    root = str(Path(dataset.root).resolve())
    cluster = None
    with run.lock():
        config.to_json(run.config_path)
        atomic_write_json(run.path / RUN_INFO, {
            "dataset": root, "trees": [s.name for s in sequences],
            "ground_truth": {s.name: dataset.ground_truth[s.name] for s in sequences if s.name in dataset.ground_truth},
            "fruitapp_version": __version__,
        })
        if scheduler:
            client = Client(scheduler, timeout="30s")
        else:
            # one thread per worker process: torch and COLMAP use the threads of config.segment.threads
            cluster = LocalCluster(n_workers=workers or 1, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        failed: dict[str, str] = {}
        try:
            text = config.to_json()
            futures = {client.submit(run_one_tree, root, s.name, str(run.path.resolve()), text, retries=retries,
                                     pure=False, key=f"fruitapp-tree-{s.name}-{id(run)}"): s.name for s in sequences}
            report(ProgressEvent("trees", 0, len(futures), unit="tree"))
            done = 0
            for future in as_completed(futures):
                tree = futures[future]
                try:
                    future.result()
                except (RunCancelled, KeyboardInterrupt):
                    raise
                except Exception as exc:  # noqa: BLE001 - one tree's failure is reported, the batch goes on
                    failed[tree] = f"{type(exc).__name__}: {exc}"
                    log.error("tree %s failed after %d retries: %s", tree, retries, failed[tree])
                done += 1
                report(ProgressEvent("trees", done, len(futures), unit="tree", message=tree))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        loaded = LoadedRun(run.path, pipeline, skip_incomplete=True)
        results = [view.result for tree, view in loaded.count(config.correct).items() if tree not in failed]
        if not results:
            raise FruitappError("every tree failed: " + "; ".join(f"{t}: {e}" for t, e in failed.items()))
        write_counts(run.path, results)
        if failed:
            summary_path = run.summary_path
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
            summary["failed_trees"] = failed
            atomic_write_json(summary_path, summary)
    return BatchResult(results, failed)

