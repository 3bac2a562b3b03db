"""Whole orchards on Dask: one task per tree, on a LocalCluster or an existing scheduler.

Each task brings one tree's stages up to date in the shared run folder (the per-tree cache makes a
finished tree a no-op) and returns nothing big: the counts are made afterwards, in the calling
process, from the cache. A task that fails is retried once (``retries``); a worker that dies has its
task rescheduled by Dask. A tree that still fails is reported in summary.json and on the console,
without stopping the others. The run folder must be on storage every worker can reach.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field
from pathlib import Path

from ..core.config import PipelineConfig
from ..core.errors import FruitappError, RunCancelled
from ..core.progress import ProgressCallback, ProgressEvent, no_progress
from ..core.types import TreeResult
from ..inputs.datasets import Dataset, open_dataset
from .pipeline import count_dataset, run_info, run_tree, sequences_of
from .runfolder import RunFolder
from .session import LoadedRun
from .stages import Pipeline, model_signature

log = logging.getLogger(__name__)

TreeTask = Callable[[str, str, str, str], str]
"""(dataset root, tree, run folder, config JSON) -> tree: what a worker runs."""


def run_one_tree(dataset_root: str, tree: str, run_path: str, config_json: str) -> str:
    """The Dask task: every stage of one tree into the run folder (runs in a worker process)."""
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
                              trees: Seq[str] | None = None, report: ProgressCallback = no_progress,
                              task: TreeTask = run_one_tree) -> BatchResult:
    """Like :func:`fruitapp.run.pipeline.count_dataset`, with the trees spread over Dask workers
    (``task``: what each worker runs; the tests wrap it to kill a worker)."""
    from dask.distributed import Client, LocalCluster, as_completed  # lazy: dask is slow to import

    dataset = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    config = config or PipelineConfig()
    pipeline = Pipeline()
    sequences = sequences_of(dataset, trees)
    pipeline.check(config)
    run = RunFolder(run_path)
    info = run_info(dataset, sequences)
    root = info.dataset
    cluster = None
    with run.lock():
        run.start(info, config)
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
            futures = {client.submit(task, root, s.name, str(run.path.resolve()), text, retries=retries,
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
        run.write_counts(results, failed, config=config, info=info)
        run.record_count(results, config, model_signature(config)[0])  # what made them: the model's checksum
    return BatchResult(results, failed)



def count_trees(dataset: str | Path | Dataset, run_path: str | Path, config: PipelineConfig | None = None, *,
                workers: int | None = None, scheduler: str | None = None, retries: int = 1,
                trees: Seq[str] | None = None, force: bool = False, overlap: bool = False,
                report: ProgressCallback = no_progress) -> BatchResult:
    """Count a dataset in this process, or on Dask when ``workers`` or ``scheduler`` asks for it: the
    one place that chooses (the command line and the dashboard both call it). ``overlap`` and ``force``
    are for this process; a Dask run refuses ``force`` (delete the run folder instead)."""
    if workers is None and not scheduler:
        return BatchResult(count_dataset(dataset, run_path, config, force=force, trees=trees, report=report,
                                         overlap=overlap))
    if force:
        raise FruitappError("--force is not supported with --workers/--scheduler; delete the run folder instead")
    if workers is not None and workers < 1:
        raise FruitappError(f"--workers must be >= 1, got {workers}")
    return count_dataset_distributed(dataset, run_path, config, workers=workers, scheduler=scheduler,
                                     retries=retries, trees=trees, report=report)
