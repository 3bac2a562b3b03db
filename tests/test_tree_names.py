"""One rule for a tree's name, wherever it comes from (a sequence folder, a video, trees.csv, split's
ranges): what README says a name may hold, and a named error for anything else, before anything is
written. A row's trees follow each other: one may overlap the next, never lie inside it."""

from __future__ import annotations

import pytest

from fruitapp.cli import main
from fruitapp.core.errors import InputError
from fruitapp.inputs.datasets import MAX_TREE_NAME, check_tree_name, open_dataset, read_tree_spans
from tests.conftest import write_sequence, write_video

BAD_NAMES = {"a NUL": "t\0x", "a newline": "t\nx", "a tab": "t\tx", "300 characters": "x" * 300,
             "a slash": "a/b", "a backslash": "a\\b", "a leading dot": ".hidden", "only spaces": "   ",
             "an escape": "t\x1b[31m"}


@pytest.mark.parametrize("name", BAD_NAMES.values(), ids=BAD_NAMES.keys())
def test_a_bad_tree_name_is_refused_naming_the_file(tmp_path, name):
    with pytest.raises(InputError, match="tree name|empty tree name") as info:
        check_tree_name(name, tmp_path / "trees.csv", 3)
    message = str(info.value)
    assert "trees.csv, line 3" in message and "\n" not in message and "\0" not in message


@pytest.mark.parametrize("name", ["t01", "äpfel-baum ñ", "row 3 / tree 7".replace("/", "-"), "=1+1", "x" * MAX_TREE_NAME])
def test_names_a_grower_uses_are_fine(tmp_path, name):
    assert check_tree_name(name, tmp_path) == name


@pytest.mark.parametrize("name", ['"t1\x00",0,2', '"t1\nsecond line",0,2', f"{'y' * 300},0,2"],
                         ids=["NUL", "newline", "300 characters"])
def test_trees_csv_names_are_checked_before_anything_is_counted(tmp_path, capsys, name):
    row = write_sequence(tmp_path / "orchard" / "row", frames=6)
    (row / "trees.csv").write_text(f"tree,start_frame,end_frame\n{name}\nt2,3,5\n")
    assert main(["count", str(tmp_path / "orchard"), "--out", str(tmp_path / "run"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "trees.csv, line 2" in err and "Traceback" not in err and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_a_tree_inside_another_trees_frames_is_refused(tmp_path):
    path = tmp_path / "trees.csv"
    path.write_text("tree,start_frame,end_frame\nt1,0,40\nt2,10,30\nt3,35,60\n")
    with pytest.raises(InputError, match=r"line 3: tree 't2' \(frames 10-30\) lies inside 't1'"):
        read_tree_spans(path, frames=61)
    path.write_text("tree,start_frame,end_frame\nt1,0,40\nt2,30,60\n")  # a frame shows one tree
    with pytest.raises(InputError, match=r"line 3: tree 't2' \(frames 30-60\) overlaps 't1'"):
        read_tree_spans(path, frames=61)
    path.write_text("tree,start_frame,end_frame\nt1,0,40\nt2,41,60\n")
    assert [s.tree for s in read_tree_spans(path, frames=61)] == ["t1", "t2"]


def test_a_folder_or_video_with_a_bad_name_is_refused_by_name(tmp_path):
    write_sequence(tmp_path / "orchard" / "t1", frames=3)
    write_sequence(tmp_path / "orchard" / "t2\nx", frames=3)
    with pytest.raises(InputError, match="holds a control character"):
        open_dataset(tmp_path / "orchard")
    video = write_video(tmp_path / "lone" / ("v" * 120 + ".mp4"), frames=3)
    with pytest.raises(InputError, match="120 characters"):
        open_dataset(video)
