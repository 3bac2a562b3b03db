"""Whole rows: trees.csv, the chunked SfM merged into one frame, fruit to trees, counts per tree and
the row's total, and the dashboard's view of a row."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from cameras import camera_walk
from conftest import write_sequence
from scipy.spatial.transform import Rotation

from fruitapp.core.errors import InputError
from fruitapp.core.types import Landmarks, SequenceTracks, Track, TreeResult
from fruitapp.count.counting import fruit_tracks
from fruitapp.count.rows import assign_tracks, row_sections
from fruitapp.inputs.datasets import open_dataset
from fruitapp.metrics.tables import counts_csv_text, read_counts
from fruitapp.sfm.chunks import chunk_ranges, merge_chunks
from fruitapp.sfm.colmap import SfmResult
from fruitapp.sfm.merge import Similarity, centres, similarity_between


def _row(root: Path, frames: int = 12, spans: str = "tree,start_frame,end_frame\na,0,4\nb,5,11\n") -> Path:
    write_sequence(root / "row1", frames)
    (root / "row1" / "trees.csv").write_text(spans)
    return root


# -- the data contract ---------------------------------------------------------------------------------


def test_a_row_lists_its_trees_beside_single_sequences(tmp_path):
    root = _row(tmp_path / "orchard")
    write_sequence(root / "lone", 4)
    (root / "ground_truth.csv").write_text("tree,count\na,3\nb,4\nlone,2\n")
    dataset = open_dataset(root)
    assert dataset.trees == ["lone", "a", "b"]  # folders in natural order, a row's trees in its place
    assert [s.name for s in dataset.sequences] == ["lone", "row1"]
    assert dataset.sequence("b").name == dataset.sequence("row1").name == "row1"
    assert dataset.span("b").start_frame == 5 and dataset.span("lone") is None
    assert dataset.ground_truth == {"a": 3, "b": 4, "lone": 2}


@pytest.mark.parametrize("text, message", [
    ("tree,start_frame,end_frame\na,0,4\nb,5,12\n", "line 3: tree 'b' ends at frame 12, past the row's last frame 11"),
    ("tree,start_frame,end_frame\na,5,8\nb,0,4\n", "line 3: tree 'b' starts at frame 0, not after 'a'"),
    ("tree,start_frame,end_frame\na,0,4\na,5,8\n", "line 3: tree 'a' is listed twice"),
    ("tree,start_frame,end_frame\na,4,2\n", "line 2: tree 'a': need 0 <= start_frame <= end_frame"),
    ("tree,start_frame,end_frame\na,x,2\n", "line 2: start_frame and end_frame of tree 'a' must be whole"),
    ("tree,start,end\na,0,2\n", "line 1: the first line must be the header 'tree,start_frame,end_frame'"),
    ("tree,start_frame,end_frame\nrow1,0,4\n", "tree 'row1' has the row's own name"),
    ("tree,start_frame,end_frame\n", "no trees listed"),
])
def test_a_bad_trees_csv_is_refused_naming_the_file_and_line(tmp_path, text, message):
    root = _row(tmp_path / "orchard", spans=text)
    with pytest.raises(InputError, match="trees.csv") as caught:
        open_dataset(root)
    assert message in str(caught.value)


def test_a_tree_named_twice_in_a_dataset_is_refused(tmp_path):
    root = _row(tmp_path / "orchard")
    write_sequence(root / "a", 4)
    with pytest.raises(InputError, match="tree 'a' is named by both"):
        open_dataset(root)


def test_ground_truth_of_an_unknown_tree_names_the_rows_too(tmp_path):
    root = _row(tmp_path / "orchard")
    (root / "ground_truth.csv").write_text("tree,count\nc,3\n")
    with pytest.raises(InputError, match="in no row's trees.csv"):
        open_dataset(root)


# -- SfM in chunks -------------------------------------------------------------------------------------


def test_chunks_cover_the_pass_with_their_overlap():
    assert chunk_ranges(80, 100, 20) == [(0, 80)]
    for frames in (101, 250, 1000):
        ranges = chunk_ranges(frames, 100, 20)
        assert ranges[0][0] == 0 and ranges[-1][1] == frames
        assert all(end - start <= 100 for start, end in ranges)
        assert all(a[1] - b[0] >= 20 for a, b in zip(ranges, ranges[1:]))


def _piece(names, poses, points, transform: Similarity | None) -> SfmResult:
    """A chunk's model in its own frame: the truth seen through the inverse of ``transform``."""
    if transform is not None:
        inverse_rotation = transform.rotation.T
        inverse = Similarity(1 / transform.scale, inverse_rotation,
                             -inverse_rotation @ transform.translation / transform.scale)
        poses, points = inverse.poses(poses), inverse.points(points)
    observations = {n: (np.zeros((1, 2)), np.array([i % len(points)])) for i, n in enumerate(names)}
    return SfmResult(list(names), np.ones(len(names), bool), poses, points, np.full(len(points), 0.5), observations,
                     1, 0.5, "fruit")


def test_chunks_in_their_own_frames_merge_into_the_first_ones():
    rng = np.random.default_rng(0)
    truth = camera_walk(30, rng)
    names = [f"f{k:03d}.png" for k in range(30)]
    points = rng.uniform(-1, 1, (40, 3)) + [3, 0, 3]
    turn = Similarity(2.5, Rotation.from_euler("xyz", [0.3, -1.1, 0.7]).as_matrix(), np.array([1.0, -4.0, 2.0]))
    first = _piece(names[:18], truth[:18], points[:20], None)
    second = _piece(names[12:], truth[12:], points[20:], turn)
    merged, how = merge_chunks(names, [first, second])
    assert merged.registered.all() and "2 chunks merged" in how
    assert np.allclose(centres(merged.cam_from_world), centres(truth), atol=1e-6)
    assert np.allclose(merged.cam_from_world[:, :, :3], truth[:, :, :3], atol=1e-6)
    assert np.allclose(merged.points, points, atol=1e-6)
    # the second chunk's observations point at its own points, after the first chunk's
    assert merged.observations[names[25]][1][0] >= 20


def test_a_chunk_that_failed_splits_the_pass_and_the_larger_part_is_kept():
    rng = np.random.default_rng(1)
    truth = camera_walk(40, rng)
    names = [f"f{k:03d}.png" for k in range(40)]
    points = rng.uniform(-1, 1, (10, 3))
    pieces = [_piece(names[:12], truth[:12], points, None),
              SfmResult.failed(names[8:22], "too few features"),
              _piece(names[18:], truth[18:], points, None)]
    merged, how = merge_chunks(names, pieces)
    assert merged.registered[18:].all() and not merged.registered[:18].any()
    assert "1 of 3 chunks merged" in how


def test_shared_cameras_that_disagree_are_no_similarity():
    rng = np.random.default_rng(2)
    a = camera_walk(5, rng)
    b = a.copy()
    b[2, :, :3] = Rotation.from_euler("x", 0.5).as_matrix() @ b[2, :, :3]
    assert similarity_between(a, a) is not None
    assert similarity_between(a, b) is None
    assert similarity_between(a[:2], a[:2]) is None  # two frames fix it but cannot check it


# -- fruit to trees ------------------------------------------------------------------------------------


def _track(track_id: int, first: int, last: int) -> Track:
    frames = np.arange(first, last + 1)
    return Track(track_id, frames, np.zeros(len(frames)), np.zeros((len(frames), 2)),
                 np.tile([0.0, 0, 10, 10], (len(frames), 1)), np.full(len(frames), 50.0))


def test_fruit_go_to_the_section_that_holds_them_and_unplaced_ones_by_their_frames():
    rng = np.random.default_rng(3)
    poses = camera_walk(30, rng)  # the camera walks 0.2 per frame along x: frame k is at x = 0.2 k
    spans = [("a", 0, 9), ("b", 10, 19), ("c", 20, 29)]
    sections = row_sections(spans, poses, np.ones(30, bool))
    assert np.allclose(sections.cuts, [0.2 * 9.5, 0.2 * 19.5], atol=0.02)
    tracks = SequenceTracks((_track(1, 0, 8), _track(2, 2, 12), _track(3, 12, 18), _track(4, 21, 29)), 30, 10.0)
    # track 2 is seen mostly in a's frames but hangs at x = 2.5: b's; track 3 could not be placed
    positions = np.array([[0.5, 0, 3], [2.5, 0, 3], [np.nan] * 3, [5.0, 0, 3]])
    landmarks = Landmarks([1, 2, 3, 4], positions, [3, 3, np.nan, 3], [0.1] * 4, [1.0] * 4, [0, 2, 12, 21],
                          [8, 12, 18, 29], np.zeros((0, 2)), np.zeros(0))
    assert assign_tracks(tracks, landmarks, sections).tolist() == [0, 1, 1, 2]
    # a camera looking 30 degrees ahead cuts at the fruit it faces 3 units deep: sin(30) x 3 further on
    ahead = Rotation.from_euler("y", -np.radians(30)).as_matrix()
    turned = np.concatenate([ahead @ poses[:, :, :3], (ahead @ poses[:, :, 3:])], axis=2)
    cuts = row_sections(spans, turned, np.ones(30, bool), depth=3.0).cuts
    shift = cuts - sections.cuts
    assert np.allclose(np.abs(shift), np.sin(np.radians(30)) * 3, atol=0.1), shift
    no_model = row_sections(spans, None, None)
    assert not no_model.placed
    assert assign_tracks(tracks, landmarks, no_model).tolist() == [0, 0, 1, 2]


# -- the counts ----------------------------------------------------------------------------------------


def test_counts_csv_gives_each_row_its_total_after_its_trees(tmp_path):
    results = [TreeResult("lone", 5, 4, 4), TreeResult("a", 10, 8, 9), TreeResult("b", 7, 6, 5)]
    text = counts_csv_text(results, rows={"row1": ["a", "b"]})
    lines = list(csv.DictReader(text.splitlines()))
    assert [(r["tree"], r["row"], r["corrected"], r["ground_truth"]) for r in lines] == [
        ("lone", "", "4", "4"), ("a", "row1", "8", "9"), ("b", "row1", "6", "5"), ("row1", "row1", "14", "14")]
    assert "row total" in lines[-1]["note"]
    path = tmp_path / "counts.csv"
    path.write_text(text)
    assert [r.tree for r in read_counts(path)] == ["lone", "a", "b"]  # the total is not a tree
    assert "row" not in counts_csv_text(results).splitlines()[0].split(",")  # no rows: the columns of before


def test_synth_renders_one_pass_past_the_trees_with_their_own_truth(rendered_row):
    spans = list(csv.DictReader((rendered_row / "row_01" / "trees.csv").read_text().splitlines()))
    assert [s["tree"] for s in spans] == ["tree_01", "tree_02", "tree_03"]
    assert int(spans[0]["start_frame"]) == 0
    assert all(int(a["end_frame"]) + 1 == int(b["start_frame"]) for a, b in zip(spans, spans[1:]))
    frames = len(list((rendered_row / "row_01" / "frames").iterdir()))
    assert int(spans[-1]["end_frame"]) == frames - 1 and frames > 2 * 12
    own = dict(csv.reader((rendered_row / "ground_truth.csv").read_text().splitlines()[1:]))
    seen = dict(csv.reader((rendered_row / "ground_truth_per_sequence.csv").read_text().splitlines()[1:]))
    fruits = list(csv.DictReader((rendered_row / "row_01" / "gt" / "fruits.csv").read_text().splitlines()))
    for tree in own:
        mine = [f for f in fruits if f["tree"] == tree and f["kind"] == "fruit" and float(f["max_visible"]) >= 0.3]
        assert int(own[tree]) == len(mine) > 0
    # a tree's stretch of frames also shows its neighbours' fruit: what split-and-count gets wrong
    assert sum(map(int, seen.values())) > sum(map(int, own.values()))


def test_a_row_is_counted_once_with_one_line_per_tree_and_its_total(counted_row, rendered_row):
    from fruitapp.run.session import LoadedRun

    lines = list(csv.DictReader((counted_row / "counts.csv").read_text().splitlines()))
    assert [r["tree"] for r in lines] == ["tree_01", "tree_02", "tree_03", "row_01"]
    trees, total = lines[:3], lines[3]
    assert int(total["corrected"]) == sum(int(r["corrected"]) for r in trees)
    assert int(total["ground_truth"]) == sum(int(r["ground_truth"]) for r in trees)
    summary = json.loads((counted_row / "summary.json").read_text())
    assert summary["rows"]["row_01"]["trees"] == ["tree_01", "tree_02", "tree_03"]
    assert summary["trees"] == 3
    own = sum(int(r["ground_truth"]) for r in trees)
    assert abs(int(total["corrected"]) - own) <= 0.3 * own  # a loose bound: 480x360 frames, 12 per tree
    assert (counted_row / "trees" / "row_01" / "sfm.npz").is_file()  # one SfM model for the row
    assert not (counted_row / "trees" / "tree_01").exists()
    loaded = LoadedRun(counted_row)
    sfm = loaded.outputs["tree_01"]["sfm"].full()
    assert "chunks merged into one frame" in sfm.message and sfm.registered.mean() > 0.7
    # every track of the row belongs to one tree at most; the others lie beyond the first and last trees
    ids = [int(t.track_id) for tree in loaded.trees for t in loaded.outputs[tree]["tracks"].tracks]
    row_tracks = fruit_tracks(loaded.units["row_01"]).tracks.tracks
    assert len(ids) == len(set(ids)) and 0.9 * len(row_tracks) <= len(ids) <= len(row_tracks)
    views = loaded.count()
    assert [v.result.corrected for v in views.values()] == [int(r["corrected"]) for r in trees]


def test_the_dashboard_opens_a_row_like_a_dataset(counted_row, rendered_row, tmp_path):
    import shutil

    from fruitapp.app.browse import describe
    from fruitapp.app.controller import Controller
    from fruitapp.run.session import run_dir_for
    from fruitapp.views.rowview import neighbours, row_map

    dataset = open_dataset(rendered_row)
    rows = describe(dataset)
    assert [r.tree for r in rows] == ["tree_01", "tree_02", "tree_03"]
    assert rows[1].source.startswith("row row_01 (frames/), frames ")
    runs = tmp_path / "runs"
    shutil.copytree(counted_row, run_dir_for(rendered_row, runs))
    controller = Controller(roots=[rendered_row.parent], runs_dir=runs)
    assert controller.open(rendered_row)
    assert controller.loaded is not None and list(controller.views) == ["tree_01", "tree_02", "tree_03"]
    span = controller.loaded.span("tree_02")
    middle = (span[0] + span[1]) // 2
    plain = controller.tree_frame_jpeg("tree_02", middle)
    assert plain and plain[:2] == b"\xff\xd8"
    beside = neighbours(controller.loaded, controller.views, "tree_02", controller.fates)
    assert [n.tree for n in beside] == ["tree_01", "tree_03"] and all(n.tracks.tracks for n in beside)
    assert neighbours(controller.loaded, controller.views, "tree_01", controller.fates)[0].tree == "tree_02"
    mapped = row_map(controller.loaded, controller.views, "tree_02")
    assert mapped.trees == ("tree_01", "tree_02", "tree_03") and mapped.sections.placed
    assert len(mapped.correction) == sum(len(v.correction) for v in controller.views.values())
    assert sorted(set(mapped.tree_of.tolist())) == [0, 1, 2]


def test_fruit_beyond_the_first_and_last_trees_are_no_trees():
    from fruitapp.count.rows import assign_tracks, row_sections

    # a camera walking along x, one frame per 0.1 m, looking along +z; three trees of 10 frames each
    poses = np.array([np.hstack([np.eye(3), [[-0.1 * f], [0.0], [0.0]]]) for f in range(30)])
    spans = [("a", 0, 9), ("b", 10, 19), ("c", 20, 29)]
    sections = row_sections(spans, poses, np.ones(30, bool), depth=2.0)
    xs = np.array([-0.5, 0.2, 1.5, 2.5, 2.85, 3.5])
    tracks = SequenceTracks(tuple(Track(i, [int(np.clip(10 * x, 0, 29))], [0], [[0.0, 0.0]], [[0, 0, 1, 1]], [1.0])
                                  for i, x in enumerate(xs)), 30, 10.0)
    landmarks = Landmarks(track_ids=np.arange(len(xs)), positions_world=np.c_[xs, np.zeros(len(xs)), np.full(len(xs), 2.0)],
                          depths=np.full(len(xs), 2.0), radii=np.full(len(xs), 0.04), sizes=np.ones(len(xs)),
                          first_frames=np.zeros(len(xs), int), last_frames=np.zeros(len(xs), int),
                          rejoin_pairs=np.zeros((0, 2), int), rejoin_scores=np.zeros(0))
    assert assign_tracks(tracks, landmarks, sections).tolist() == [-1, 0, 1, 2, 2, -1]


def test_one_caliper_mean_for_a_row_keeps_its_trees_sizes_apart(counted_row, tmp_path):
    """A row is one 3D model: a typed caliper mean is the row's, so its trees' mean diameters differ
    as the model sees them (each was given exactly the typed mean before), around that mean."""
    import dataclasses
    import shutil

    import numpy as np

    from fruitapp.core.config import HarvestConfig
    from fruitapp.count.harvest import placed_radius_units
    from fruitapp.run.session import LoadedRun

    run = tmp_path / "run"
    shutil.copytree(counted_row, run)
    loaded = LoadedRun(run)
    harvest = dataclasses.replace(HarvestConfig(), fruit_diameter_mm=75.0)
    views = loaded.count(harvest=harvest)
    means = {t: v.result.mean_diameter_mm for t, v in views.items() if v.result.mean_diameter_mm}
    assert len(means) >= 2 and len(set(means.values())) == len(means), means
    radii = {t: placed_radius_units(views[t], loaded.focal_lengths()[t]) for t in means}
    pooled = np.concatenate(list(radii.values()))
    for tree, mean in means.items():  # each tree's mean is the row's 75 mm scaled by its own fruit's size
        assert mean == pytest.approx(75.0 * radii[tree].mean() / pooled.mean(), abs=0.6)
