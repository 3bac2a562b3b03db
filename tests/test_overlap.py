"""Overlapped counting: a tree's later stages (SfM, landmarks) in a second thread while the next
tree's first stages run; the same outputs as one after the other, and an error or a cancel stops
the run with every finished stage cached."""

from __future__ import annotations

import dataclasses
import json
import threading

import pytest
import toy_pipeline

from fruitapp.core.config import PipelineConfig
from fruitapp.core.errors import RunCancelled
from fruitapp.core.progress import ProgressEvent
from fruitapp.inputs.datasets import open_dataset
from fruitapp.run.pipeline import count_dataset, run_tree
from fruitapp.run.runfolder import RunFolder
from fruitapp.run.stages import Pipeline

threads_of: dict[tuple[str, str], str] = {}


def _recording(stage):
    def compute(ctx):
        threads_of[(ctx.tree, stage.name)] = threading.current_thread().name
        return stage.compute(ctx)

    return compute


def overlapped_pipeline(**changes) -> Pipeline:
    """The toy pipeline with its tracks stage run in the background, each stage noting its thread."""
    detect, track = toy_pipeline.PIPELINE.stages
    detect = dataclasses.replace(detect, compute=changes.get("detect", _recording(detect)))
    track = dataclasses.replace(track, overlaps=True, compute=changes.get("track", _recording(track)))
    return dataclasses.replace(toy_pipeline.PIPELINE, stages=(detect, track))


@pytest.fixture(autouse=True)
def clear():
    threads_of.clear()
    toy_pipeline.calls.clear()


def _markers(run):
    return {p.relative_to(run).as_posix(): json.loads(p.read_text())["fingerprint"]
            for p in sorted((run / "trees").glob("*/*.done.json"))}


def test_the_later_stages_run_in_a_second_thread_with_the_same_outputs(dataset, tmp_path):
    events: list[ProgressEvent] = []
    serial = count_dataset(dataset, tmp_path / "serial", PipelineConfig(), pipeline=overlapped_pipeline())
    threads_of.clear()
    both = count_dataset(dataset, tmp_path / "both", PipelineConfig(), pipeline=overlapped_pipeline(), overlap=True,
                         report=events.append)
    assert both == serial and [r.tree for r in both] == ["tree1", "tree2"]
    assert _markers(tmp_path / "both") == _markers(tmp_path / "serial")  # the same inputs to every stage
    main = threading.main_thread().name
    assert threads_of[("tree1", "detections")] == threads_of[("tree2", "detections")] == main
    assert threads_of[("tree1", "tracks")].startswith("fruitapp-sfm")
    assert threads_of[("tree2", "tracks")].startswith("fruitapp-sfm")
    assert [(e.done, e.total) for e in events if e.task == "trees"] == [(0, 2), (1, 2), (2, 2)]
    assert (tmp_path / "both" / "counts.csv").read_text() == (tmp_path / "serial" / "counts.csv").read_text()


def test_a_failing_tree_in_front_stops_the_run_after_the_tree_behind_is_cached(dataset, tmp_path):
    detect = toy_pipeline.PIPELINE.stages[0]

    def broken_on_tree2(ctx):
        if ctx.tree == "tree2":
            raise RuntimeError("tree2's frames are broken")
        return detect.compute(ctx)

    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="tree2's frames"):
        count_dataset(dataset, run, PipelineConfig(), pipeline=overlapped_pipeline(detect=broken_on_tree2),
                      overlap=True)
    assert (run / "trees" / "tree1" / "tracks.done.json").exists()  # finished before the error went up
    assert not (run / "counts.csv").exists()


def test_a_cancel_from_the_background_thread_stops_the_run(dataset, tmp_path):
    def cancelled(ctx):
        raise RunCancelled("cancelled from the dashboard")

    with pytest.raises(RunCancelled):
        count_dataset(dataset, tmp_path / "run", PipelineConfig(), pipeline=overlapped_pipeline(track=cancelled),
                      overlap=True)
    assert not (tmp_path / "run" / "counts.csv").exists()
    assert (tmp_path / "run" / "trees" / "tree2" / "detections.done.json").exists()


def test_a_tree_run_in_two_calls_equals_one_call(dataset, tmp_path):
    sequence = open_dataset(dataset).sequences[0]
    pipeline = overlapped_pipeline()
    first = run_tree(RunFolder(tmp_path / "a"), sequence, PipelineConfig(), pipeline, stop_before="tracks")
    assert list(first) == ["detections"]
    whole = run_tree(RunFolder(tmp_path / "a"), sequence, PipelineConfig(), pipeline, outputs=first)
    assert set(whole) == {"detections", "tracks"} and toy_pipeline.calls == {"detections": 1, "tracks": 1}
    run_tree(RunFolder(tmp_path / "b"), sequence, PipelineConfig(), pipeline)
    assert _markers(tmp_path / "a") == _markers(tmp_path / "b")


def test_an_overlapping_stage_must_come_after_the_others():
    detect, track = toy_pipeline.PIPELINE.stages
    with pytest.raises(ValueError, match="must come last"):
        Pipeline(stages=(dataclasses.replace(detect, overlaps=True), track))
    assert overlapped_pipeline().first_overlapping == "tracks" and toy_pipeline.PIPELINE.first_overlapping is None
