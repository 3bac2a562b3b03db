"""Run folders bound to their datasets, rows whose trees.csv leaves frames to no tree or gives one
frame to two, the block map's trees without a position or across the 180th meridian, and a recount
while a count writes (issue 53, items 9, 11 and 12), tried as a careless user or an attacker would."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import toy_pipeline
from conftest import CAMERA, write_dataset, write_sequence

from fruitapp.cli import main
from fruitapp.core.config import PipelineConfig
from fruitapp.core.errors import InputError, RunFolderError
from fruitapp.core.types import Landmarks, SequenceTracks, Track, TreeResult
from fruitapp.count.counting import TreeView
from fruitapp.count.rows import assign_tracks, row_sections
from fruitapp.inputs.datasets import read_tree_spans
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.session import LoadedRun


def _point(run: Path, dataset: str, drop: tuple[str, ...] = ()) -> None:
    """run.json edited as an attacker would: another dataset named, fields dropped."""
    info = json.loads((run / "run.json").read_text())
    info["dataset"] = dataset
    for key in drop:
        info.pop(key, None)
    (run / "run.json").write_text(json.dumps(info))


@pytest.fixture
def counted_copy(tmp_path, rendered_orchard, counted_orchard):
    """The rendered orchard and its counted run, copied and pointed at each other, with yield."""
    data, run = tmp_path / "orchard", tmp_path / "run"
    shutil.copytree(rendered_orchard, data)
    shutil.copytree(counted_orchard, run)
    _point(run, str(data.resolve()))
    assert main(["recount", str(run), "--fruit-diameter-mm", "75", "-q"]) == 0
    return data, run


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


# -- item 9: a run is bound to its dataset ---------------------------------------------------------


@pytest.mark.parametrize("where", ["another orchard", "/etc", "a file", "../../../../etc"])
def test_a_run_json_naming_another_dataset_is_refused_naming_both(tmp_path, counted_copy, capsys, where):
    data, run = counted_copy
    with_yield = (run / "counts.csv").read_text()
    assert "one caliper mean for every tree" in with_yield
    if where == "another orchard":  # the same tree names, other frames
        other = tmp_path / "other"
        for tree in ("tree_01", "tree_02"):
            write_sequence(other / tree, frames=16)
        target = str(other.resolve())
    elif where == "a file":
        target = str(tmp_path / "not-a-folder")
        Path(target).write_text("x")
    else:
        target = where
    _point(run, target)
    capsys.readouterr()
    assert main(["recount", str(run), "-q"]) == 2
    err = _one_error_line(capsys)
    assert str(run) in err and target in err, err
    assert {"another orchard": "'tree_01': its frame files' names or sizes changed",
            "/etc": "no tree or row 'tree_01' in it", "a file": "that is not a folder",
            "../../../../etc": "damaged run file (the dataset path '../../../../etc' is not absolute)"}[where] in err, err
    assert (run / "counts.csv").read_text() == with_yield  # kg, mm and the size source kept


@pytest.mark.parametrize("change, message", [
    ("a frame removed", "'tree1': 4 frame file(s) at the count, 3 now"),
    ("a frame replaced", "'tree1': its frame files' names or sizes changed"),
    ("camera.json changed", "'tree2': camera.json changed"),
    ("camera.json removed", "'tree2': camera.json removed"),
    ("a row made up in run.json", "'tree1': run.json records it as a row, with no trees.csv now"),
])
def test_a_dataset_changed_since_the_count_is_refused_naming_what_differs(tmp_path, capsys, change, message):
    data = write_dataset(tmp_path / "orchard")
    run = tmp_path / "run"
    count_dataset(data, run, pipeline=toy_pipeline.PIPELINE)
    if change == "a frame removed":
        (data / "tree1" / "frames" / "0000.png").unlink()
    elif change == "a frame replaced":
        cv2.imwrite(str(data / "tree1" / "frames" / "0001.png"), np.random.default_rng(0).integers(0, 255, (48, 64, 3),
                                                                                                   dtype=np.uint8))
    elif change == "camera.json changed":
        (data / "tree2" / "camera.json").write_text(json.dumps({**CAMERA, "fx": 90.0}))
    elif change == "camera.json removed":
        (data / "tree2" / "camera.json").unlink()
    else:
        info = json.loads((run / "run.json").read_text())
        info["rows"] = {"tree1": [["x", 0, 1], ["y", 2, 3]]}
        (run / "run.json").write_text(json.dumps(info))
    with pytest.raises(RunFolderError) as caught:
        LoadedRun(run, toy_pipeline.PIPELINE)
    text = str(caught.value)
    assert str(run) in text and str(data.resolve()) in text and message in text, text
    assert main(["recount", str(run), "-q"]) == 2  # the command line says the same, in one line
    assert message in _one_error_line(capsys)


def test_an_old_run_folder_without_a_fingerprint_is_checked_for_its_trees_and_says_so(tmp_path, counted_copy, capsys):
    data, run = counted_copy
    _point(run, str(data.resolve()), drop=("inputs", "tables"))
    capsys.readouterr()
    assert main(["recount", str(run), "-q"]) == 0
    err = capsys.readouterr().err
    assert "note: run.json holds no fingerprint of its dataset" in err and str(data.resolve()) in err, err
    _point(run, "/etc", drop=("inputs", "tables"))
    assert main(["recount", str(run), "-q"]) == 2
    err = _one_error_line(capsys)
    assert "run.json says this run counted /etc" in err and "no tree or row 'tree_01' in it" in err, err


def test_a_side_table_changed_after_the_count_is_named_in_a_message_not_refused(counted_copy, capsys):
    data, run = counted_copy
    (data / "calipers.csv").write_text("tree,diameter_mm\ntree_01,70\ntree_01,74\n")
    capsys.readouterr()
    assert main(["recount", str(run), "-q"]) == 0
    err = capsys.readouterr().err
    assert f"note: {data.resolve() / 'calipers.csv'} changed since the count: the sizes and kg are from the one" in err
    assert "calipers (tree)" in (run / "counts.csv").read_text()
    assert main(["recount", str(run), "-q"]) == 0  # said once: the recount used it
    assert "calipers.csv" not in capsys.readouterr().err
    truth = data / "ground_truth.csv"
    truth.write_text(truth.read_text() + "\n")  # the same hand counts: nothing to say
    assert main(["recount", str(run), "-q"]) == 0
    assert "ground_truth.csv" not in capsys.readouterr().err
    truth.write_text("tree,count\ntree_01,1\ntree_02,2\n")
    for _ in range(2):  # still scored against the truth of the count: said every time
        assert main(["recount", str(run), "-q"]) == 0
        assert "ground_truth.csv changed since the count: the counts are still scored" in capsys.readouterr().err
    assert main(["evaluate", str(run), "--ground-truth", str(truth), "--write", "-q"]) == 0
    assert main(["recount", str(run), "-q"]) == 0  # the new hand counts taken: nothing more to say
    assert "ground_truth.csv" not in capsys.readouterr().err
    from fruitapp.metrics.tables import read_counts

    assert {r.tree: r.ground_truth for r in read_counts(run / "counts.csv")} == {"tree_01": 1, "tree_02": 2}


def test_the_dashboard_does_not_reopen_a_run_of_a_changed_dataset_it_is_named_to(tmp_path, rendered_orchard,
                                                                                 counted_orchard):
    from test_controller import Recorder

    from fruitapp.app.controller import Controller
    from fruitapp.run.session import run_dir_for

    data = tmp_path / "data" / "orchard"
    shutil.copytree(rendered_orchard, data)
    run = run_dir_for(data, tmp_path / "runs")
    shutil.copytree(counted_orchard, run)
    _point(run, str(data.resolve()))
    first = sorted((data / "tree_01" / "frames").iterdir())[0]
    first.write_bytes(first.read_bytes() + b"\0")  # one frame file changed since the count
    recorder = Recorder()
    controller = Controller([(tmp_path / "data").resolve()], tmp_path / "runs", listener=recorder)
    assert controller.open(data)
    assert controller.loaded is None  # not the counts of these frames: counted again, not shown as theirs
    errors = [text for kind, text in recorder.events if kind == "error"]
    assert errors and "tree_01" in errors[-1] and "Count the fruit again" in errors[-1]  # said, not silent


# -- item 11: rows' frames to no tree or to two, trees off the map -----------------------------------


def test_overlapping_spans_in_trees_csv_are_refused_naming_the_line_and_both_trees(tmp_path, capsys):
    row = write_sequence(tmp_path / "orchard" / "row1", frames=20)
    (row / "trees.csv").write_text("tree,start_frame,end_frame\na,0,9\nb,8,19\n")
    with pytest.raises(InputError, match=r"trees.csv, line 3: tree 'b' \(frames 8-19\) overlaps 'a''s frames 0-9"):
        read_tree_spans(row / "trees.csv", frames=20)
    assert main(["count", str(tmp_path / "orchard"), "--out", str(tmp_path / "run"), "-q"]) == 2
    err = _one_error_line(capsys)
    assert "trees.csv, line 3" in err and "'a'" in err and "'b'" in err
    assert not (tmp_path / "run").exists()


def _row_of_three_fruit(root: Path, spans: str) -> Path:
    """A row of 19 frames with a fruit in frames 0-3, one in 5-10 and one in 12-18 (blank between)."""
    frames = root / "row1" / "frames"
    frames.mkdir(parents=True)
    for index in range(19):
        image = np.full((48, 64, 3), 40, np.uint8)
        if index not in (4, 11):
            cv2.circle(image, (10 + 2 * index, 24), 5, (0, 0, 220), -1)
        cv2.imwrite(str(frames / f"{index:04d}.png"), image)
    (root / "row1" / "trees.csv").write_text(spans)
    return root


def test_frames_between_two_trees_are_counted_into_no_tree_and_named_in_a_warning(tmp_path):
    config = PipelineConfig()
    config = dataclasses.replace(config, correct=dataclasses.replace(config.correct, track_age=2))
    touching = _row_of_three_fruit(tmp_path / "touching", "tree,start_frame,end_frame\na,0,8\nb,9,18\n")
    results = {r.tree: r for r in count_dataset(touching, tmp_path / "run1", config, pipeline=toy_pipeline.PIPELINE)}
    assert (results["a"].corrected, results["b"].corrected) == (2, 1) and "no tree" not in results["a"].warning
    gap = _row_of_three_fruit(tmp_path / "gap", "tree,start_frame,end_frame\na,0,3\nb,12,18\n")
    results = {r.tree: r for r in count_dataset(gap, tmp_path / "run2", config, pipeline=toy_pipeline.PIPELINE)}
    assert (results["a"].corrected, results["b"].corrected) == (1, 1)  # the fruit of frames 5-10 is no tree's
    for tree in "ab":
        assert "frames 4-11 of row 'row1' lie between 'a' and 'b' and belong to no tree" in results[tree].warning
    recounted = {t: v.result for t, v in LoadedRun(tmp_path / "run2", toy_pipeline.PIPELINE).count().items()}
    assert recounted == results  # a recount says the same
    counts = (tmp_path / "run2" / "counts.csv").read_text()
    assert "WARNING: " in counts and "frames 4-11 of row 'row1' lie between" in counts


def test_fruit_placed_in_3d_between_two_trees_are_no_trees_too():
    # a camera walking along x, 0.1 m a frame, looking along +z; trees a (frames 0-9) and b (20-29)
    poses = np.array([np.hstack([np.eye(3), [[-0.1 * f], [0.0], [0.0]]]) for f in range(30)])
    sections = row_sections([("a", 0, 9), ("b", 20, 29)], poses, np.ones(30, bool), depth=2.0)
    assert np.allclose(sections.gaps, [[0.95, 1.95]])
    xs = np.array([0.5, 1.2, 1.7, 2.5, np.nan])
    frames = [5, 5, 25, 25, 15]  # the last one not placed: in time, frame 15 is in the gap
    tracks = SequenceTracks(tuple(Track(i, [f], [0], [[0.0, 0.0]], [[0, 0, 1, 1]], [1.0]) for i, f in enumerate(frames)),
                            30, 10.0)
    landmarks = Landmarks(track_ids=np.arange(5), positions_world=np.c_[xs, np.zeros(5), np.full(5, 2.0)],
                          depths=np.full(5, 2.0), radii=np.full(5, 0.04), sizes=np.ones(5),
                          first_frames=np.zeros(5, int), last_frames=np.zeros(5, int),
                          rejoin_pairs=np.zeros((0, 2), int), rejoin_scores=np.zeros(0))
    assert assign_tracks(tracks, landmarks, sections).tolist() == [0, -1, -1, 1, -1]
    touching = row_sections([("a", 0, 14), ("b", 15, 29)], poses, np.ones(30, bool), depth=2.0)
    assert touching.gaps is None and touching.frame_gaps is None  # nothing changes for trees that touch


def _views(*trees: str) -> dict[str, TreeView]:
    return {t: TreeView(TreeResult(t, 10, 9), None, 3) for t in trees}


def test_a_tree_with_no_line_in_positions_csv_is_named_on_the_map_and_in_the_geojson(tmp_path):
    from fruitapp.views.blockmap import block_figure, read_positions_table, trees_geojson

    path = tmp_path / "positions.csv"
    path.write_text("tree,lat,lon\nt1,-41.0,174.0\nt2,-41.0,174.0001\n")
    positions = read_positions_table(path, ["t1", "t2", "t3"])
    views = _views("t1", "t2", "t3")
    figure = block_figure(views, positions)
    assert list(figure.data[0].text) == ["t1", "t2"]
    assert "1 of 3 trees are not on the map, with no position in positions.csv: t3" in figure.layout.annotations[0].text
    geojson = trees_geojson(views, positions)
    assert [f["properties"]["tree"] for f in geojson["features"]] == ["t1", "t2"]
    assert geojson["note"].endswith(": t3")
    assert "note" not in trees_geojson(_views("t1", "t2"), positions)  # every tree on it: nothing to say


def test_trees_across_the_180th_meridian_are_not_placed_too_far_apart(tmp_path):
    from fruitapp.views.blockmap import read_positions

    path = tmp_path / "positions.csv"
    # Fiji: 0.0002 degrees of longitude apart across the meridian, about 21 m at 17 degrees south
    path.write_text("tree,lat,lon\na,-17.0,179.9999\nb,-17.0,-179.9999\n")
    metres = read_positions(path, ["a", "b"])
    assert np.hypot(*np.subtract(metres["a"], metres["b"])) == pytest.approx(21.27, abs=0.05)
    path.write_text("tree,lat,lon\na,10.0,180\nb,10.0,-180\n")  # one meridian, written both ways
    metres = read_positions(path, ["a", "b"])
    assert np.hypot(*np.subtract(metres["a"], metres["b"])) == pytest.approx(0.0, abs=1e-6)


# -- item 12: a recount while a count writes -------------------------------------------------------


HOLD_LOCK = ("import sys\nfrom fruitapp.run.runfolder import RunFolder\n"
             "with RunFolder(sys.argv[1]).lock():\n    print('held', flush=True)\n    sys.stdin.read()\n")


def test_a_recount_while_a_count_writes_the_run_folder_is_refused_naming_its_pid(tmp_path, capsys):
    data = write_dataset(tmp_path / "orchard")
    run = tmp_path / "run"
    count_dataset(data, run, pipeline=toy_pipeline.PIPELINE)  # no sfm: what a count not yet at SfM leaves
    empty = tmp_path / "starting"
    empty.mkdir()
    assert main(["recount", str(run), "-q"]) == 2
    line = _one_error_line(capsys)
    assert "has no cached sfm ('building the 3D model' never finished" in line and "run `fruitapp count`" in line
    for folder, message in ((run, "tree 'tree1' has no cached sfm yet"), (empty, "no run.json yet")):
        holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(folder)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True)
        try:
            assert holder.stdout.readline().strip() == "held"
            assert main(["recount", str(folder), "-q"]) == 2
            err = _one_error_line(capsys)
            assert f"another fruitapp run is writing this run folder (pid {holder.pid}): {message}" in err, err
            assert "run `fruitapp count`" not in err
        finally:
            holder.stdin.close()
            holder.wait(timeout=30)


def test_hand_counts_stored_by_evaluate_write_are_not_undone_by_the_next_recount_with_the_wrong_truth(tmp_path):
    from fruitapp.run.pipeline import recount

    data = write_dataset(tmp_path / "orchard", truth={"tree1": 3, "tree2": 2})
    run = tmp_path / "run"
    count_dataset(data, run, pipeline=toy_pipeline.PIPELINE)
    (tmp_path / "new.csv").write_text("tree,count\ntree1,7\ntree2,5\n")
    assert main(["evaluate", str(run), "--ground-truth", str(tmp_path / "new.csv"), "--write", "-q"]) == 0
    assert {r.tree: r.ground_truth for r in recount(run, pipeline=toy_pipeline.PIPELINE)} == {"tree1": 7, "tree2": 5}


def test_the_export_names_the_trees_its_map_file_leaves_off_in_its_message(tmp_path, rendered_orchard, counted_orchard):
    from test_controller import Recorder

    from fruitapp.app.controller import Controller
    from fruitapp.run.session import run_dir_for

    data = tmp_path / "data" / "orchard"
    shutil.copytree(rendered_orchard, data)
    (data / "positions.csv").write_text("tree,lat,lon\ntree_01,-17.0,179.9999\n")  # tree_02 has no line
    run = run_dir_for(data, tmp_path / "runs")
    shutil.copytree(counted_orchard, run)
    _point(run, str(data.resolve()))
    controller = Controller([(tmp_path / "data").resolve()], tmp_path / "runs", listener=Recorder())
    assert controller.open(data) and controller.loaded is not None
    exported = controller.export()
    assert "1 of 2 trees are not on the map, with no position in positions.csv: tree_02" in exported.map_note
    geojson = json.loads(exported.trees_map.read_text())
    assert [f["properties"]["tree"] for f in geojson["features"]] == ["tree_01"] and "tree_02" in geojson["note"]
