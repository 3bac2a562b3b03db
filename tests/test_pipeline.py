import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import toy_pipeline
from conftest import frame_image, write_dataset

from fruitapp.core.config import CorrectConfig, PipelineConfig, SegmentConfig, TrackConfig
from fruitapp.core.errors import RunFolderError
from fruitapp.core.progress import ProgressEvent
from fruitapp.metrics.tables import read_counts
from fruitapp.run.pipeline import count_dataset, recount

TESTS = Path(__file__).parent


@pytest.fixture(autouse=True)
def reset_calls():
    toy_pipeline.calls.clear()


def count(dataset, run, config=None, **kw):
    return count_dataset(dataset, run, config or PipelineConfig(), pipeline=toy_pipeline.PIPELINE, **kw)


def test_first_run_writes_every_output(dataset, tmp_path):
    run = tmp_path / "run"
    results = count(dataset, run)
    assert [(r.tree, r.uncorrected, r.ground_truth) for r in results] == [("tree1", 1, 3), ("tree2", 1, 2)]
    assert toy_pipeline.calls == {"detections": 2, "tracks": 2}
    assert PipelineConfig.from_json(run / "config.json") == PipelineConfig()
    assert [r.tree for r in read_counts(run / "counts.csv")] == ["tree1", "tree2"]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["uncorrected"]["l1"] == 3 and summary["corrected"]["trees"] == 2
    for tree in ("tree1", "tree2"):
        names = sorted(p.name for p in (run / "trees" / tree).iterdir())
        assert names == ["detections.done.json", "detections.npz", "tracks.done.json", "tracks.npz"]


def test_unchanged_rerun_computes_nothing(dataset, tmp_path):
    count(dataset, tmp_path / "run")
    toy_pipeline.calls.clear()
    results = count(dataset, tmp_path / "run")
    assert toy_pipeline.calls == {}
    assert results[0].uncorrected == 1


def test_changing_a_threshold_recounts_from_cache(dataset, tmp_path):
    count(dataset, tmp_path / "run")
    toy_pipeline.calls.clear()
    strict = dataclasses.replace(PipelineConfig(), correct=CorrectConfig(track_age=5))
    results = count(dataset, tmp_path / "run", strict)
    assert toy_pipeline.calls == {}
    assert [r.uncorrected for r in results] == [0, 0]  # tracks of 4 and 3 frames, threshold 5


@pytest.mark.parametrize("config, redone", [
    (dataclasses.replace(PipelineConfig(), track=TrackConfig(max_cost=3.0)), {"tracks": 2}),
    (dataclasses.replace(PipelineConfig(), segment=SegmentConfig(min_area_px=5)), {"detections": 2, "tracks": 2}),
])
def test_a_config_change_reruns_its_stage_and_those_after_it(dataset, tmp_path, config, redone):
    count(dataset, tmp_path / "run")
    toy_pipeline.calls.clear()
    count(dataset, tmp_path / "run", config)
    assert toy_pipeline.calls == redone


def test_changed_frames_rerun_only_that_tree(dataset, tmp_path):
    import cv2

    count(dataset, tmp_path / "run")
    toy_pipeline.calls.clear()
    frame = dataset / "tree2" / "frames" / "0001.png"
    cv2.imwrite(str(frame), frame_image(2))
    os.utime(frame, ns=(time.time_ns(), time.time_ns() + 10**9))
    count(dataset, tmp_path / "run")
    assert toy_pipeline.calls == {"detections": 1, "tracks": 1}


def test_force_recomputes(dataset, tmp_path):
    count(dataset, tmp_path / "run")
    toy_pipeline.calls.clear()
    count(dataset, tmp_path / "run", force=True)
    assert toy_pipeline.calls == {"detections": 2, "tracks": 2}


def test_tampered_marker_is_not_trusted(dataset, tmp_path):
    count(dataset, tmp_path / "run")
    marker = tmp_path / "run" / "trees" / "tree1" / "tracks.done.json"
    marker.write_text(json.dumps({"fingerprint": "something else"}))
    toy_pipeline.calls.clear()
    count(dataset, tmp_path / "run")
    assert toy_pipeline.calls == {"tracks": 1}


def test_recount_uses_only_the_cache(dataset, tmp_path):
    run = tmp_path / "run"
    count(dataset, run)
    toy_pipeline.calls.clear()
    results = recount(run, CorrectConfig(track_age=4), pipeline=toy_pipeline.PIPELINE)
    assert toy_pipeline.calls == {}
    assert [r.uncorrected for r in results] == [1, 0]
    assert [r.uncorrected for r in read_counts(run / "counts.csv")] == [1, 0]
    assert PipelineConfig.from_json(run / "config.json").correct.track_age == 4


def test_recount_without_a_run_says_so(tmp_path):
    with pytest.raises(RunFolderError, match="not a run folder"):
        recount(tmp_path / "nothing", pipeline=toy_pipeline.PIPELINE)


def test_a_failing_stage_keeps_earlier_stages_and_writes_no_counts(dataset, tmp_path, monkeypatch):
    run = tmp_path / "run"

    def broken(ctx):
        raise RuntimeError("tracker crashed")

    stages = (toy_pipeline.PIPELINE.stages[0], dataclasses.replace(toy_pipeline.PIPELINE.stages[1], compute=broken))
    pipeline = dataclasses.replace(toy_pipeline.PIPELINE, stages=stages)
    with pytest.raises(RuntimeError, match="tracker crashed"):
        count_dataset(dataset, run, PipelineConfig(), pipeline=pipeline)
    assert (run / "trees" / "tree1" / "detections.done.json").exists()
    assert not (run / "trees" / "tree1" / "tracks.npz").exists()
    assert not (run / "counts.csv").exists()
    toy_pipeline.calls.clear()
    count(dataset, run)
    assert toy_pipeline.calls == {"detections": 1, "tracks": 2}  # tree2 never got to detection


def test_progress_events_cover_trees_and_frames(dataset, tmp_path):
    events: list[ProgressEvent] = []
    count(dataset, tmp_path / "run", report=events.append)
    trees = [e for e in events if e.task == "trees"]
    assert [(e.done, e.total) for e in trees] == [(0, 2), (1, 2), (2, 2)]
    frames = [e for e in events if e.task == "detections" and e.tree == "tree1"]
    assert frames[-1].done == frames[-1].total == 4


def test_default_pipeline_runs_every_stage_and_survives_a_failed_sfm(dataset, tmp_path, tiny_model):
    config = dataclasses.replace(PipelineConfig(), segment=SegmentConfig(model=str(tiny_model), threads=1))
    results = count_dataset(dataset, tmp_path / "run", config)
    assert (tmp_path / "run" / "counts.csv").exists()
    from fruitapp.core.atomic import load_npz
    from fruitapp.core.types import SequenceDetections, SequenceTracks

    detections = SequenceDetections.from_arrays(load_npz(tmp_path / "run" / "trees" / "tree1" / "detections.npz"))
    assert detections.frame_names == ("0000.png", "0001.png", "0002.png", "0003.png")
    assert detections.image_size == (64, 48)
    tracks = SequenceTracks.from_arrays(load_npz(tmp_path / "run" / "trees" / "tree1" / "tracks.npz"))
    assert tracks.num_frames == 4
    for r in results:  # tiny frames: no 3D model, so no correction, and the note says so
        assert r.sfm_mode == "failed" and r.corrected == r.uncorrected and "not corrected" in r.note


KILLED_RUN = """
import sys
sys.path.insert(0, {tests!r})
import toy_pipeline
from fruitapp.core.config import PipelineConfig
from fruitapp.run.pipeline import count_dataset
count_dataset({dataset!r}, {run!r}, PipelineConfig(), pipeline=toy_pipeline.PIPELINE)
"""


@pytest.mark.parametrize("kill_after_trees", [0, 1])
def test_killed_run_resumes_without_redoing_work_or_leaving_partial_files(dataset, tmp_path, kill_after_trees):
    run = tmp_path / "run"
    if kill_after_trees:  # first tree finished in an earlier, complete run of that tree
        count(dataset, run, trees=["tree1"])
    started = tmp_path / "started"
    env = dict(os.environ, TOY_SLOW_TRACKS="60", TOY_STARTED_FILE=str(started))
    script = KILLED_RUN.format(tests=str(TESTS), dataset=str(dataset), run=str(run))
    proc = subprocess.Popen([sys.executable, "-c", script], env=env)
    try:
        deadline = time.time() + 60
        while not started.exists():
            assert proc.poll() is None, "the run ended before it could be killed"
            assert time.time() < deadline
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert [p for p in run.rglob("*") if ".tmp-" in p.name] == []
    toy_pipeline.calls.clear()
    results = count(dataset, run)
    # only the work after the last finished stage is redone: the killed tracks stage and what follows
    expected = {"detections": 1, "tracks": 2} if not kill_after_trees else {"tracks": 1}
    assert toy_pipeline.calls == expected
    uninterrupted = count(dataset, tmp_path / "clean")
    assert [(r.tree, r.uncorrected) for r in results] == [(r.tree, r.uncorrected) for r in uninterrupted]


def test_retrained_model_in_the_same_path_changes_the_detection_fingerprint(tmp_path):
    from fruitapp.run.stages import model_signature

    model = tmp_path / "model.pt"
    model.write_bytes(b"v1")
    config = dataclasses.replace(PipelineConfig(), segment=SegmentConfig(model=str(model)))
    before = model_signature(config)
    model.write_bytes(b"version 2")
    assert model_signature(config) != before
    assert model_signature(PipelineConfig()) != before  # the shipped model, by its content


def test_a_sequence_runs_at_one_scale_chosen_from_frames_spread_over_it(tmp_path, monkeypatch):
    """SCALE_PROBE_FRAMES frames from first to last choose the scale and are kept at it (not run
    again); the others run once at it; frame order and the chosen scale reach the cache."""
    from test_infer import FixedFruit

    from fruitapp.run.stages import SCALE_PROBE_FRAMES
    from fruitapp.segment.infer import SEQUENCE_FRUIT_RADIUS_PX, Segmenter

    frames = 2 * SCALE_PROBE_FRAMES + 5
    root = write_dataset(tmp_path / "orchard", trees={"tree1": frames})
    segmenter = FixedFruit(3.0)  # 3 px fruit in 64x48 frames: enlarged to 16 / 3
    monkeypatch.setattr(Segmenter, "from_config", classmethod(lambda cls, config: segmenter))
    config = dataclasses.replace(PipelineConfig(), sfm=dataclasses.replace(PipelineConfig().sfm, enabled=False))
    count_dataset(root, tmp_path / "run", config)
    from fruitapp.core.atomic import load_npz
    from fruitapp.core.types import SequenceDetections

    detections = SequenceDetections.from_arrays(load_npz(tmp_path / "run" / "trees" / "tree1" / "detections.npz"))
    assert detections.frame_names == tuple(f"{i:04d}.png" for i in range(frames))
    chosen = SEQUENCE_FRUIT_RADIUS_PX / 3
    assert detections.inference_scale == pytest.approx(chosen)
    start = 256 / 64  # the scale search's first look
    assert segmenter.ran == [start] * SCALE_PROBE_FRAMES + [pytest.approx(chosen)] * frames


@pytest.mark.parametrize("stage", ["detections", "tracks"])
def test_a_damaged_cache_file_is_computed_again_with_a_warning(dataset, tmp_path, stage, caplog):
    count(dataset, tmp_path / "run")
    before = (tmp_path / "run" / "counts.csv").read_text()
    damaged = tmp_path / "run" / "trees" / "tree1" / f"{stage}.npz"
    damaged.write_bytes(damaged.read_bytes()[:40])  # a copy cut short
    toy_pipeline.calls.clear()
    with caplog.at_level("WARNING", logger="fruitapp.run.pipeline"):
        count(dataset, tmp_path / "run")
    assert toy_pipeline.calls == {stage: 1}
    assert f"{stage}.npz: damaged cached {stage}" in caplog.text and "computing the" in caplog.text
    assert (tmp_path / "run" / "counts.csv").read_text() == before
    toy_pipeline.calls.clear()
    count(dataset, tmp_path / "run")  # healed: nothing left to do
    assert toy_pipeline.calls == {}


def test_switching_back_to_an_earlier_setting_reuses_its_outputs(dataset, tmp_path):
    """Each stage keeps the outputs of the settings it ran with before (``kept/``), so counting with
    another model or segmentation setting and back computes nothing the second time."""
    other = dataclasses.replace(PipelineConfig(), segment=SegmentConfig(min_area_px=5))
    first = count(dataset, tmp_path / "run")
    count(dataset, tmp_path / "run", other)
    toy_pipeline.calls.clear()
    assert count(dataset, tmp_path / "run") == first
    assert toy_pipeline.calls == {}
    count(dataset, tmp_path / "run", other)
    assert toy_pipeline.calls == {}
    for area in (6, 7, 8, 9):  # more settings than are kept: the oldest go
        count(dataset, tmp_path / "run", dataclasses.replace(PipelineConfig(), segment=SegmentConfig(min_area_px=area)))
    kept = tmp_path / "run" / "trees" / "tree1" / "kept"
    assert len(list(kept.glob("detections-*.done.json"))) == 3 and len(list(kept.glob("detections-*.npz"))) == 3
    toy_pipeline.calls.clear()
    count(dataset, tmp_path / "run")  # the first setting was dropped: computed again
    assert toy_pipeline.calls == {"detections": 2, "tracks": 2}
