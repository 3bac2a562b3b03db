"""Trees on a Dask LocalCluster: same counts as one process, failures retried and reported, a killed
worker's tree rescheduled."""

from __future__ import annotations

import json

import pytest
from conftest import write_dataset

from fruitapp.cli import main
from fruitapp.core.config import PipelineConfig, SegmentConfig
from fruitapp.run.batch import count_dataset_distributed
from fruitapp.run.pipeline import count_dataset

pytestmark = pytest.mark.slow


def _config(model) -> PipelineConfig:
    return PipelineConfig(segment=SegmentConfig(model=str(model), threads=1))


def test_two_workers_give_the_single_process_counts(tmp_path, tiny_model):
    root = write_dataset(tmp_path / "orchard", trees={"a": 4, "b": 4, "c": 3}, truth={"a": 2})
    single = count_dataset(root, tmp_path / "single", _config(tiny_model))
    batch = count_dataset_distributed(root, tmp_path / "batch", _config(tiny_model), workers=2)
    assert batch.failed == {}
    assert [(r.tree, r.uncorrected, r.corrected) for r in batch.results] == \
        [(r.tree, r.uncorrected, r.corrected) for r in single]
    assert (tmp_path / "batch" / "counts.csv").read_text() == (tmp_path / "single" / "counts.csv").read_text()
    # a finished tree is never recomputed
    marker = tmp_path / "batch" / "trees" / "a" / "detections.done.json"
    stamp = marker.stat().st_mtime_ns
    count_dataset_distributed(root, tmp_path / "batch", _config(tiny_model), workers=2)
    assert marker.stat().st_mtime_ns == stamp


def test_a_failing_tree_is_reported_and_the_others_finish(tmp_path, tiny_model, capsys):
    root = write_dataset(tmp_path / "orchard", trees={"good": 3, "bad": 3})
    for f in (root / "bad" / "frames").iterdir():
        f.write_bytes(b"broken")  # no frame of this tree decodes
    code = main(["count", str(root), "--out", str(tmp_path / "run"), "-q", "--model", str(tiny_model),
                 "--workers", "2"])
    assert code == 2
    assert "bad: FAILED" in capsys.readouterr().err
    rows = (tmp_path / "run" / "counts.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["good"]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert "no frame of this sequence could be decoded" in summary["failed_trees"]["bad"]


def test_a_worker_killed_mid_run_still_finishes_with_the_right_counts(tmp_path, tiny_model):
    import functools

    import cloudpickle
    import faults

    root = write_dataset(tmp_path / "orchard", trees={"a": 4, "b": 4, "c": 4, "d": 4})
    expected = count_dataset(root, tmp_path / "single", _config(tiny_model))
    marker = tmp_path / "killed-once"
    # the first worker to start tree "b" dies (os._exit, like an OOM kill); Dask reschedules the task
    cloudpickle.register_pickle_by_value(faults)
    try:
        batch = count_dataset_distributed(root, tmp_path / "batch", _config(tiny_model), workers=2,
                                          task=functools.partial(faults.die_once_on, "b", str(marker)))
    finally:
        cloudpickle.unregister_pickle_by_value(faults)
    assert marker.exists(), "the worker was not killed: the test did not test anything"
    assert batch.failed == {}
    assert [(r.tree, r.corrected) for r in batch.results] == [(r.tree, r.corrected) for r in expected]


def test_an_existing_scheduler_gets_the_trees(tmp_path, tiny_model):
    from dask.distributed import LocalCluster

    root = write_dataset(tmp_path / "orchard", trees={"a": 3, "b": 3})
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert main(["count", str(root), "--out", str(tmp_path / "run"), "-q", "--model", str(tiny_model),
                     "--scheduler", cluster.scheduler_address]) == 0
    rows = (tmp_path / "run" / "counts.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["a", "b"]
