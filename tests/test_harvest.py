"""Fruit size in millimetres and yield in kilograms."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

from fruitapp.cli import main
from fruitapp.core.config import HarvestConfig
from fruitapp.core.errors import InputError
from fruitapp.count.harvest import _with_spread, calibre_classes, sphere_grams
from fruitapp.inputs.datasets import open_dataset, read_calipers


def test_a_sphere_of_80_mm_at_apple_density_weighs_228_g():
    assert sphere_grams(np.array([80.0]), 0.85)[0] == pytest.approx(227.9, abs=0.1)


def test_calibre_classes_cover_every_fruit_from_the_smallest_class_to_the_largest():
    classes = calibre_classes(np.array([61.0, 64.9, 65.0, 79.9, 72.0]), 5.0)
    assert classes == {"60-65": 2, "65-70": 1, "70-75": 1, "75-80": 1}
    assert sum(classes.values()) == 5 and calibre_classes(np.zeros(0), 5) == {}


def test_estimates_wider_than_the_real_spread_are_pulled_in_never_pushed_out():
    rng = np.random.default_rng(0)
    noisy = 80 + rng.normal(0, 12, 500)
    pulled = _with_spread(noisy, 5.0)
    assert pulled.std(ddof=1) == pytest.approx(5.0) and pulled.mean() == pytest.approx(noisy.mean())
    narrow = 80 + rng.normal(0, 2, 50)
    assert np.array_equal(_with_spread(narrow, 5.0), narrow)


def test_calipers_csv_is_read_per_tree_and_bad_rows_are_named(tmp_path):
    path = tmp_path / "calipers.csv"
    path.write_text("tree,diameter_mm\nt1,72\nt1,78.5\n\nt2,80\n")
    assert read_calipers(path, ["t1", "t2"]) == {"t1": [72.0, 78.5], "t2": [80.0]}
    for text, message in (("tree,count\nt1,3\n", "header 'tree,diameter_mm'"), ("tree,diameter_mm\nt1,big\n", "line 2"),
                          ("tree,diameter_mm\nt1,7500\n", "not a fruit's"), ("tree,diameter_mm\nt1,nan\n", "must be a number"),
                          ("tree,diameter_mm\nt1,1e-300\n", r"not a fruit's \(5 to 500 mm\)"),
                          ("tree,diameter_mm\nt1,7_0\n", "must be a number of millimetres, got '7_0'"),
                          ("tree,diameter_mm\nt9,70\n", "no sequence folder")):
        path.write_text(text)
        with pytest.raises(InputError, match=message):
            read_calipers(path, ["t1", "t2"])


@pytest.fixture
def sized_run(tmp_path, rendered_orchard, counted_orchard):
    data = tmp_path / "orchard"
    shutil.copytree(rendered_orchard, data)
    run = tmp_path / "run"
    shutil.copytree(counted_orchard, run)
    info = json.loads((run / "run.json").read_text())
    info["dataset"] = str(data.resolve())
    (run / "run.json").write_text(json.dumps(info))
    return data, run


def _rows(run):
    return {r["tree"]: r for r in csv.DictReader((run / "counts.csv").open())}


def test_a_caliper_mean_gives_millimetres_and_kilograms_in_every_output(sized_run):
    data, run = sized_run
    assert main(["recount", str(run), "-q"]) == 0
    assert all(r["kg"] == "" and r["mean_diameter_mm"] == "" for r in _rows(run).values())  # no unit: no yield
    assert main(["recount", str(run), "--fruit-diameter-mm", "80", "-q"]) == 0
    rows = _rows(run)
    for r in rows.values():
        assert float(r["mean_diameter_mm"]) == pytest.approx(80.0, abs=0.1)
        assert r["size_source"] == "one caliper mean for every tree"
        # mass: the counted fruit at about 228 g each (their spread adds a little)
        assert 0.2 * int(r["corrected"]) < float(r["kg"]) < 0.3 * int(r["corrected"])
    summary = json.loads((run / "summary.json").read_text())["harvest"]
    assert summary["kg"] == pytest.approx(sum(float(r["kg"]) for r in rows.values()), abs=0.02)
    assert sum(summary["calibres"].values()) == sum(sum(t["calibres"].values()) for t in summary["per_tree"].values())
    assert abs(sum(summary["calibre_share_pct"].values()) - 100) < 0.5 and summary["calibre_share_pct"].keys() == summary["calibres"].keys()
    assert json.loads((run / "config.json").read_text())["harvest"]["fruit_diameter_mm"] == 80.0
    # a tree's own caliper sample wins over the dataset's mean
    (data / "calipers.csv").write_text("tree,diameter_mm\n" + "".join(f"tree_01,{d}\n" for d in (60, 62, 64, 66, 68)))
    assert main(["recount", str(run), "-q"]) == 0
    rows = _rows(run)
    assert float(rows["tree_01"]["mean_diameter_mm"]) == pytest.approx(64.0, abs=0.1)
    assert rows["tree_01"]["size_source"] == "calipers (tree)" and rows["tree_02"]["size_source"] == "one caliper mean for every tree"


def test_the_camera_distance_gives_sizes_too(sized_run):
    data, run = sized_run
    assert main(["recount", str(run), "--camera-distance-m", "2.5", "-q"]) == 0
    for r in _rows(run).values():
        assert r["size_source"] == "camera distance" and 30 < float(r["mean_diameter_mm"]) < 200


def test_a_bad_calipers_file_stops_the_dataset_at_once_naming_it(tmp_path, rendered_orchard):
    data = tmp_path / "orchard"
    shutil.copytree(rendered_orchard, data)
    (data / "calipers.csv").write_text("tree,diameter_mm\ntree_01,seventy\n")
    with pytest.raises(InputError, match="calipers.csv.*line 2"):
        open_dataset(data)


def test_harvest_config_round_trips():
    config = HarvestConfig(fruit_diameter_mm=72.0, density_g_cm3=0.95)
    from fruitapp.core.config import PipelineConfig

    full = PipelineConfig(harvest=config)
    assert PipelineConfig.from_json(full.to_json()).harvest == config


def test_the_yield_tab_takes_a_caliper_mean_and_exports_a_spreadsheet(tmp_path, rendered_orchard, counted_orchard):
    from openpyxl import load_workbook
    from test_dashboard import _board_on

    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    tab = board.yield_tab
    board.tabs.selected_index = board.tabs_list.index(tab)
    assert "no unit yet" in tab.yield_summary.value
    assert list(tab.block_box.children[0].data[0].x) == [0.0, 3.5]  # synth's positions.csv: one row
    tab.diameter.value = "78"
    views = board.controller.views
    assert all(v.result.mean_diameter_mm == pytest.approx(78.0, abs=0.1) for v in views.values())
    total = sum(v.result.kg for v in views.values())
    assert f"<b>{total:.1f} kg</b>" in tab.yield_summary.value
    assert [list(f.data[0].y) for f in tab.yield_charts.children][0] == [v.result.kg for v in views.values()]
    assert "yield (kg)" in board.counts_tab.trees_table.value    # the size columns appear in the table
    # the block on a map, from positions.csv
    data = board.controller.dataset.root
    (data / "positions.csv").write_text("tree,row,position_m\ntree_01,1,0\ntree_02,2,3.5\n")
    tab.colour_by.value = "kg"
    figure = tab.block_box.children[0]
    assert list(figure.data[0].y) == [4.0, 8.0] and list(figure.data[0].marker.color) == [v.result.kg for v in views.values()]
    board.export()
    exported = board.controller.export()
    book = load_workbook(exported.spreadsheet)
    assert book.sheetnames == ["Trees", "Calibres", "Rules", "Made with"]
    calibres = list(book["Calibres"].values)
    assert calibres[-1][0] == "share of the fruit (%)" and abs(sum(calibres[-1][1:-1]) - 100) < 0.5
    trees = list(book["Trees"].values)
    assert trees[0][0] == "tree" and "yield (kg)" in trees[0] and trees[-1][0] == "all 2 trees"
    kg = trees[0].index("yield (kg)")
    assert trees[-1][kg] == pytest.approx(total, abs=0.02)
    report = exported.report.read_text()
    assert "Size and yield" in report and "The block: kg per tree" in report
    assert json.loads((board.controller.loaded.run.path / "config.json").read_text())["harvest"]["fruit_diameter_mm"] == 78.0


def test_positions_from_lat_lon_and_from_exif(tmp_path):
    from PIL import Image

    from fruitapp.views.blockmap import exif_latlon, read_positions

    path = tmp_path / "positions.csv"
    path.write_text("tree,lat,lon\na,45.0,7.0\nb,45.0,7.0001\n")
    metres = read_positions(path, ["a", "b"])
    assert metres["b"][0] - metres["a"][0] == pytest.approx(7.86, abs=0.05) and metres["a"][1] == pytest.approx(0)
    for text, message in (("tree,x\na,1\n", "header"), ("tree,lat,lon\na,95,7\n", "out of range"),
                          ("tree,lat,lon\nz,45,7\n", "no sequence folder"), ("tree,lat,lon\na,north,7\n", "two numbers")):
        path.write_text(text)
        with pytest.raises(InputError, match=message):
            read_positions(path, ["a", "b"])
    image = Image.new("RGB", (8, 8))
    exif = Image.Exif()
    exif.get_ifd(0x8825).update({1: "S", 2: (33.0, 52.0, 12.0), 3: "E", 4: (151.0, 12.0, 36.0)})
    image.save(tmp_path / "gps.jpg", exif=exif)
    lat, lon = exif_latlon(tmp_path / "gps.jpg")
    assert lat == pytest.approx(-33.87, abs=0.001) and lon == pytest.approx(151.21, abs=0.001)
    Image.new("RGB", (8, 8)).save(tmp_path / "plain.jpg")
    assert exif_latlon(tmp_path / "plain.jpg") is None


def test_a_caliper_mean_typed_over_a_calipers_csv_says_which_trees_it_sizes(tmp_path, rendered_orchard, counted_orchard):
    from test_dashboard import _board_on

    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    root = board.controller.dataset.root
    (root / "calipers.csv").write_text("tree,diameter_mm\ntree_01,70\ntree_01,74\n")
    board.open(str(root))  # reopened: the dataset's calipers.csv is read
    tab = board.yield_tab
    assert not tab.diameter.disabled and "1 of 2 trees have their own caliper sample" in tab.caliper_note.value
    assert "sizes only the other 1 (tree_02)" in tab.caliper_note.value
    tab.diameter.value = "80"
    views = board.controller.views
    assert views["tree_01"].result.mean_diameter_mm == pytest.approx(72.0, abs=0.1)  # its own sample wins
    assert views["tree_02"].result.mean_diameter_mm == pytest.approx(80.0, abs=0.1)
    (root / "calipers.csv").write_text("tree,diameter_mm\ntree_01,70\ntree_02,76\n")
    board.open(str(root))
    assert tab.diameter.disabled and "would change nothing" in tab.caliper_note.value


def test_the_yield_boxes_are_empty_when_not_known_and_name_a_bad_number(tmp_path, rendered_orchard, counted_orchard):
    from test_dashboard import _board_on

    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    tab = board.yield_tab
    assert tab.diameter.value == "" and tab.distance.value == "" and tab.diameter.placeholder == "not known"
    tab.diameter.value = "78,5"  # a decimal comma
    assert all(v.result.mean_diameter_mm == pytest.approx(78.5, abs=0.1) for v in board.controller.views.values())
    tab.diameter.value = "big"
    assert "Caliper mean (mm): &#x27;big&#x27; is not a number from 5 to 500" in board.message.value
    assert all(v.result.mean_diameter_mm == pytest.approx(78.5, abs=0.1) for v in board.controller.views.values())
    tab.diameter.value = ""
    assert all(v.result.kg is None for v in board.controller.views.values())


def test_the_yield_tab_redraws_while_shown_and_catches_up_when_picked(tmp_path, rendered_orchard, counted_orchard):
    """Its charts cost most of a threshold change: hidden, it waits; picked, it shows the counts set now."""
    from test_dashboard import _board_on

    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    tab = board.yield_tab
    board.tabs.selected_index = board.tabs_list.index(tab)
    tab.diameter.value = "78"
    board.tabs.selected_index = board.tabs_list.index(board.counts_tab)
    charts = tab.yield_charts.children
    board.thresholds.size_range.value = (1.5, 4.0)  # fruit become "too small": fewer kg
    assert tab.yield_charts.children is charts  # not redrawn while hidden
    board.tabs.selected_index = board.tabs_list.index(tab)
    views = board.controller.views
    total = sum(v.result.kg for v in views.values())
    assert f"<b>{total:.1f} kg</b>" in tab.yield_summary.value
    assert list(tab.yield_charts.children[0].data[0].y) == [v.result.kg for v in views.values()]
    board.thresholds.size_range.value = (0.5, 4.0)  # shown: redrawn at once
    assert list(tab.yield_charts.children[0].data[0].y) == [v.result.kg for v in board.controller.views.values()]
    assert sum(v.result.kg for v in board.controller.views.values()) > total


def test_a_bad_yield_number_is_said_beside_its_box_and_changes_nothing_until_fixed(tmp_path, rendered_orchard,
                                                                                   counted_orchard):
    from test_dashboard import _board_on

    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    tab = board.yield_tab
    board.tabs.selected_index = board.tabs_list.index(tab)
    tab.diameter.value = "78"
    kg = [v.result.kg for v in board.controller.views.values()]
    tab.density.value = "-1"  # never quietly made 0.1
    assert "Density (g/cm³): &#x27;-1&#x27; is not a number from 0.1 to 3" in tab.box_error.value
    assert [v.result.kg for v in board.controller.views.values()] == kg
    tab.distance.value = "abc"
    tab.density.value = "0.95"  # still refused: the distance box is bad
    assert "Camera distance (m)" in tab.box_error.value and [v.result.kg for v in board.controller.views.values()] == kg
    tab.distance.value = ""
    assert tab.box_error.value == "" and board.message.value == ""
    assert sum(v.result.kg for v in board.controller.views.values()) == pytest.approx(sum(kg) * 0.95 / 0.85, rel=0.01)
    # the calibre classes hold only the fruit placed in 3D, and the page says so
    views = board.controller.views
    placed = sum(sum(v.result.calibres.values()) for v in views.values())
    fruit = sum(v.result.corrected for v in views.values())
    assert placed < fruit and f"hold the {placed} fruit placed in 3D; the other {fruit - placed}" in tab.yield_summary.value
