"""Whole-row videos into trees: user ranges, automatic cuts at the gaps, and the written dataset."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitapp.cli import main
from fruitapp.core.errors import InputError
from fruitapp.inputs.datasets import open_dataset
from fruitapp.run.split import TreeRange, gaps_to_ranges, near_row_counts, read_ranges


def test_ranges_file_and_its_errors(tmp_path):
    path = tmp_path / "r.csv"
    path.write_text("tree,start,end\nA,0,10\nB,10,25\n")
    assert read_ranges(path, frames=30) == [TreeRange("A", 0, 10), TreeRange("B", 10, 25)]
    for text, message in (("A,0\n", "expected tree,start,end"), ("A,x,3\n", "whole frame numbers"),
                          ("A,5,5\n", "start < end"), ("A,0,99\n", "past the video"), ("A,0,3\nA,3,6\n", "twice"),
                          ("../x,0,3\n", "holds / or")):
        path.write_text(text)
        with pytest.raises(InputError, match=message) as info:
            read_ranges(path, frames=30)
        assert "r.csv" in str(info.value)


def test_gaps_between_trees_become_cuts():
    tree = [0, 4, 10, 20, 30, 32, 30, 25, 12, 3, 0, 0]
    counts = np.array(tree * 3, dtype=float)
    ranges = gaps_to_ranges(counts, step=1, smooth=1, min_gap=2)
    assert [r.start for r in ranges] == [0, 11, 23] and ranges[-1].end == 36
    # no gap at all: one tree
    assert len(gaps_to_ranges(np.full(20, 30.0))) == 1
    # the row behind fills the gaps: the count barely dips, but with the number of trees known it cuts there
    shallow = np.array([22, 25, 30, 32, 30, 26, 20, 18] * 3, dtype=float)
    ranges = gaps_to_ranges(shallow, smooth=1, trees=3)
    assert [r.start for r in ranges] == [0, 7, 15] or [r.start for r in ranges] == [0, 8, 15]


def test_far_blobs_do_not_count_as_the_filmed_row():
    areas = [np.array([400.0, 380, 30, 25]), np.array([20.0, 22, 25]), np.array([410.0, 35])]
    assert near_row_counts(areas).tolist() == [2, 0, 1]


def _row_video(video):
    """20 frames of a grey ramp: a video to cut."""
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for k in range(20):
        writer.write(np.full((48, 64, 3), k * 10, np.uint8))
    writer.release()
    return video


def test_split_cli_writes_one_sequence_per_tree(tmp_path, capsys):
    video = _row_video(tmp_path / "row.avi")
    ranges = tmp_path / "ranges.csv"
    ranges.write_text("tree,start,end\nwest,0,8\neast,8,20\n")
    camera = tmp_path / "camera.json"
    camera.write_text('{"model":"PINHOLE","width":64,"height":48,"fx":60,"fy":60,"cx":32,"cy":24}')
    out = tmp_path / "dataset"
    assert main(["split", str(video), "--ranges", str(ranges), "--camera", str(camera), "--out", str(out), "-q"]) == 0
    dataset = open_dataset(out)
    assert sorted(dataset.trees) == ["east", "west"]
    assert len(dataset.sequence("west").open()) == 8 and len(dataset.sequence("east").open()) == 12
    assert dataset.sequence("east").camera.fx == 60
    # a second split into the same folder is refused, the first one left alone
    assert main(["split", str(video), "--ranges", str(ranges), "--out", str(out), "-q"]) == 2
    assert "not empty" in capsys.readouterr().err


def test_split_row_keeps_the_video_whole_and_writes_trees_csv_beside_it(tmp_path, capsys):
    (tmp_path / "row").mkdir()
    video = _row_video(tmp_path / "row" / "row.avi")
    ranges = tmp_path / "ranges.csv"
    ranges.write_text("tree,start,end\nwest,0,8\neast,8,20\n")
    assert main(["split", str(video), "--ranges", str(ranges), "--row", "-q"]) == 0
    assert (video.parent / "trees.csv").read_text() == "tree,start_frame,end_frame\nwest,0,7\neast,8,19\n"
    dataset = open_dataset(video.parent)
    assert dataset.trees == ["west", "east"] and [s.name for s in dataset.sequences] == ["row"]
    # written once: a second --row is refused, and --row with --out too
    assert main(["split", str(video), "--ranges", str(ranges), "--row", "-q"]) == 2
    assert "already beside the video" in capsys.readouterr().err
    assert main(["split", str(video), "--ranges", str(ranges), "--row", "--out", str(tmp_path / "d"), "-q"]) == 2
