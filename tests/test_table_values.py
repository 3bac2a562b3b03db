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


def test_a_recount_whose_dataset_vanished_refuses_to_drop_the_yield(tmp_path, rendered_orchard, counted_orchard, capsys):
    import json
    import shutil

    from fruitapp.cli import main
    from fruitapp.metrics.tables import read_counts

    data, run = tmp_path / "orchard", tmp_path / "run"
    shutil.copytree(rendered_orchard, data)
    shutil.copytree(counted_orchard, run)
    info = json.loads((run / "run.json").read_text())
    info["dataset"] = str(data.resolve())
    (run / "run.json").write_text(json.dumps(info))
    assert main(["recount", str(run), "--fruit-diameter-mm", "75", "-q"]) == 0
    with_yield = (run / "counts.csv").read_text()
    assert all(r.kg is not None and r.mean_diameter_mm == 75 for r in read_counts(run / "counts.csv"))
    shutil.rmtree(data)
    assert main(["recount", str(run), "-q"]) == 2
    err = capsys.readouterr().err
    assert "the dataset this run counted is gone" in err and str(data.resolve()) in err
    assert (run / "counts.csv").read_text() == with_yield  # nothing rewritten without its kg


@pytest.mark.parametrize("circle, message", [('cx="10" cy="10" r="1e300"', "radius 1e\\+300 is not on the 64x48 image"),
                                             ('cx="1e300" cy="10" r="5"', "is not on the 64x48 image"),
                                             ('cx="10" cy="-400" r="5"', "is not on the 64x48 image")])
def test_a_label_circle_off_its_image_is_named_by_line(tmp_path, circle, message):
    from fruitapp.segment.labels import read_svg_circles

    path = tmp_path / "a.svg"
    path.write_text(f'<svg width="64" height="48">\n<circle cx="20" cy="20" r="4"/>\n<circle {circle}/>\n</svg>\n')
    with pytest.raises(InputError, match=f"a.svg, line 3: circle at .*{message}"):
        read_svg_circles(path)


@pytest.mark.parametrize("size, message", [('width="128" height="96"', "the SVG is 128x96 but its image is 64x48"),
                                           ('width="1e300" height="48"', "whole pixels of 1 to 20,000")])
def test_a_label_svg_of_another_size_than_its_image_is_refused(tmp_path, size, message):
    from fruitapp.segment.labels import read_svg_circles

    path = tmp_path / "a.svg"
    path.write_text(f'<svg {size}><circle cx="20" cy="20" r="4"/></svg>')
    with pytest.raises(InputError, match=message):
        read_svg_circles(path, 64, 48)


@pytest.mark.parametrize("text, message", [("[" * 30_000 + "]" * 30_000, "not a JSON object with a 'model' name"),
                                           ('{"model": ' * 3_000 + "1" + "}" * 3_000, "not a JSON object with a 'model'"),
                                           ("[1]", "not a JSON object with a 'model' name"),
                                           ("[" * 100_000 + "]" * 100_000, "200,000 bytes, more than the 65,536")])
def test_a_damaged_model_choice_is_named(tmp_path, text, message):
    from fruitapp.adapt.labelstore import CHOICE_FILE, chosen_model, models_dir

    models_dir(tmp_path).mkdir()
    (models_dir(tmp_path) / CHOICE_FILE).write_text(text)
    with pytest.raises(InputError, match=f"chosen.json: .*{message}"):
        chosen_model(tmp_path)
