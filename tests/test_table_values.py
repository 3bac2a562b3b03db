"""Numbers and rows of the per-tree tables read as a person meant them: Python's lenient parsing
(``7_0`` is 70, ``1e-300`` a diameter) is not ours, a tree listed twice is an error, and a position
that cannot be in the block (a row,position_m line in a lat,lon file) names its line."""

from __future__ import annotations

import pytest

from fruitapp.core.errors import InputError
from fruitapp.inputs.datasets import read_ground_truth, read_tree_spans, table_number
from fruitapp.views.blockmap import read_positions


@pytest.mark.parametrize("text, value", [("70", 70.0), (" 70.5 ", 70.5), ("7.05e1", 70.5), (".5", 0.5), ("-3", -3.0)])
def test_numbers_people_write_are_read(text, value):
    assert table_number(text) == value


@pytest.mark.parametrize("text", ["7_0", "nan", "inf", "-Infinity", "0x1F", "７０", "1e999", "", "1,5", "70 mm"])
def test_what_python_would_read_but_a_person_did_not_write_is_not_a_number(text):
    assert table_number(text) is None and table_number(text, whole=True) is None


def test_ground_truth_and_trees_csv_refuse_underscored_and_unicode_digits(tmp_path):
    path = tmp_path / "ground_truth.csv"
    path.write_text("tree,count\nt1,7_0\n")
    with pytest.raises(InputError, match="line 2: count of tree 't1' must be a whole number, got '7_0'"):
        read_ground_truth(path, ["t1"])
    path = tmp_path / "trees.csv"
    path.write_text("tree,start_frame,end_frame\nt1,0,1_0\n")
    with pytest.raises(InputError, match="line 2: start_frame and end_frame of tree 't1' must be whole"):
        read_tree_spans(path, frames=20)


def test_a_row_position_line_in_a_latlon_file_is_named(tmp_path):
    path = tmp_path / "positions.csv"
    path.write_text("tree,lat,lon\na,48.10000,11.50000\nb,48.10004,11.50000\nc,3,12.5\n")
    with pytest.raises(InputError, match=r"line 4: tree 'c' lies 5,0\d\d km from the block's other trees \(a row,position_m"):
        read_positions(path, ["a", "b", "c"])


def test_a_tree_placed_twice_is_an_error_not_the_last_one_winning(tmp_path):
    path = tmp_path / "positions.csv"
    path.write_text("tree,row,position_m\na,1,0\nb,1,4\na,1,8\n")
    with pytest.raises(InputError, match=r"line 4: tree 'a' is listed twice \(first on line 2\)"):
        read_positions(path, ["a", "b"])


def test_positions_of_one_block_are_read_in_metres(tmp_path):
    path = tmp_path / "positions.csv"
    path.write_text("tree,lat,lon\na,48.10000,11.50000\nb,48.10004,11.50000\n")
    metres = read_positions(path, ["a", "b"])
    assert metres["b"][1] - metres["a"][1] == pytest.approx(4.45, abs=0.05)
