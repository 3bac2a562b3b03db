"""The dashboard's controller, driven without any widget: what the page shows comes from here."""

from __future__ import annotations

import csv
import json
import shutil
import time

import pytest
from conftest import write_dataset

from fruitapp.app.controller import Controller, Listener
from fruitapp.core.errors import ConfigError
from fruitapp.run.session import run_dir_for


class Recorder(Listener):
    def __init__(self):
        self.events = []

    def on_status(self, text):
        self.events.append(("status", text))

    def on_error(self, text):
        self.events.append(("error", text))

    def on_opened(self, dataset, rows):
        self.events.append(("opened", [r.tree for r in rows]))

    def on_loaded(self, note):
        self.events.append(("loaded", note))

    def on_run_finished(self):
        self.events.append(("finished", None))


@pytest.mark.parametrize("link", ["tree folder", "frame"])
def test_a_link_inside_a_data_root_to_frames_outside_it_is_refused(tmp_path, link):
    outside = write_dataset(tmp_path / "private" / "orchard", trees={"secret": 2})
    root = write_dataset(tmp_path / "data" / "orchard", trees={"t1": 2})
    if link == "tree folder":
        (root / "secret").symlink_to(outside / "secret")
    else:
        frame = sorted((root / "t1" / "frames").iterdir())[0]
        frame.unlink()
        frame.symlink_to(sorted((outside / "secret" / "frames").iterdir())[0])
    recorder = Recorder()
    controller = Controller([(tmp_path / "data").resolve()], tmp_path / "runs", listener=recorder)
    assert not controller.open(root)
    kind, text = recorder.events[-1]
    assert kind == "error" and "links out of" in text and str(tmp_path / "private") in text
    assert controller.dataset is None


@pytest.mark.parametrize("typed", ["/data/orchard\0/etc", "a" * 5000, "/" + "b/" * 3000, "x" * 300])
def test_odd_paths_typed_into_the_page_get_a_message(tmp_path, typed):
    write_dataset(tmp_path / "data" / "orchard", trees={"t1": 2})
    recorder = Recorder()
    controller = Controller([(tmp_path / "data").resolve()], tmp_path / "runs", listener=recorder)
    assert not controller.open(typed)
    kind, text = recorder.events[-1]
    assert kind == "error" and text.count("\n") == 0 and len(text) < 400, text


def _counted(tmp_path, rendered_orchard, counted_orchard):
    data = tmp_path / "data"
    shutil.copytree(rendered_orchard, data / "orchard")
    runs = tmp_path / "runs"
    run = run_dir_for(data / "orchard", runs)
    shutil.copytree(counted_orchard, run)
    info = json.loads((run / "run.json").read_text())
    info["dataset"] = str((data / "orchard").resolve())
    (run / "run.json").write_text(json.dumps(info))
    recorder = Recorder()
    controller = Controller([data.resolve()], runs, listener=recorder)
    assert controller.open(data / "orchard")
    return controller, recorder


def test_open_refuses_outside_paths_and_keeps_the_open_dataset(tmp_path):
    write_dataset(tmp_path / "data" / "orchard", trees={"t1": 2, "t2": 2})
    recorder = Recorder()
    controller = Controller([(tmp_path / "data").resolve()], tmp_path / "runs", listener=recorder)
    assert controller.open(tmp_path / "data" / "orchard")
    assert recorder.events[0] == ("opened", ["t1", "t2"]) and recorder.events[1][1].startswith("Not counted yet")
    assert not controller.open("/etc")
    assert recorder.events[-1][0] == "error" and "refused" in recorder.events[-1][1]
    assert controller.dataset.trees == ["t1", "t2"] and controller.loaded is None


def test_a_counted_dataset_reopens_and_recounts_in_memory(tmp_path, rendered_orchard, counted_orchard):
    controller, recorder = _counted(tmp_path, rendered_orchard, counted_orchard)
    assert ("loaded", "Opened the saved counts of this dataset.") in recorder.events
    before = {t: v.result.corrected for t, v in controller.views.items()}
    counts_csv = controller.loaded.run.counts_path.read_text()
    controller.recount(size_min=2.5)                   # most fruit are now "too small"
    assert sum(v.result.corrected for v in controller.views.values()) < sum(before.values())
    assert controller.correct.size_min == 2.5 and controller.correct.depth_factor == 1.5  # the rest kept
    assert controller.loaded.run.counts_path.read_text() == counts_csv  # a re-count writes nothing
    with pytest.raises(ConfigError, match="size_max"):
        controller.recount(size_min=5.0)              # above size_max: refused, nothing half-changed
    image = controller.tree_frame_jpeg("tree_01", 3)
    assert image[:2] == b"\xff\xd8"


def test_export_writes_the_thresholds_in_use(tmp_path, rendered_orchard, counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    controller.recount(depth_factor=1.3)
    exported = controller.export()
    today = time.strftime("%Y-%m-%d")
    assert exported.report.name == f"orchard_{today}_report.html" and exported.counts.name == f"orchard_{today}_counts.csv"
    assert exported.report.read_bytes() == (controller.loaded.run.path / "report.html").read_bytes()
    report = exported.report.read_text()
    assert "1.3" in report and "all 2 trees" in report and report.count("data:image/jpeg") == 2
    assert "<details><summary>Full configuration" in report and "is inlined once" in report
    assert report.count("<script type=\"text/javascript\">") <= 2 and len(report) < 6e6
    assert json.loads((controller.loaded.run.path / "config.json").read_text())["correct"]["depth_factor"] == 1.3
    rows = list(csv.DictReader(exported.counts.open()))
    assert len(rows) == 2 and [r["corrected"] for r in rows] == [str(v.result.corrected) for v in controller.views.values()]
    for row, view in zip(rows, controller.views.values()):
        truth = view.result.ground_truth
        assert float(row["error_pct"]) == round(100 * (view.result.corrected - truth) / truth, 1)
        assert row["rule_depth_factor"] == "1.3" and row["rule_track_age"] == "auto 0.1"
        assert int(row["track_age_used"]) == view.min_age


def test_a_bad_positions_csv_costs_the_report_its_block_map_not_the_export(tmp_path, rendered_orchard, counted_orchard):
    controller, recorder = _counted(tmp_path, rendered_orchard, counted_orchard)
    trees = list(controller.views)
    (controller.dataset.root / "positions.csv").write_text(f"tree,lat,lon\n{trees[0]},48.1,11.5\n{trees[1]},oops,11.5\n")
    exported = controller.export()
    assert exported is not None and exported.report.is_file() and exported.spreadsheet.is_file()
    kind, text = recorder.events[-1]
    assert kind == "error" and "positions.csv, line 3" in text and "without its block map" in text


def test_the_export_gives_the_farm_map_a_geojson_of_the_trees(tmp_path, rendered_orchard, counted_orchard):
    import pyogrio.raw

    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    trees = list(controller.views)
    (controller.dataset.root / "positions.csv").write_text(
        "tree,lat,lon\n" + "".join(f"{t},{48.1 + i * 4e-5:.6f},11.5\n" for i, t in enumerate(trees)))
    exported = controller.export()
    assert exported.trees_map.name.endswith("_trees.geojson") and not exported.map_note
    meta, _, geometry, fields = pyogrio.raw.read(exported.trees_map)  # GDAL's reader, as QGIS uses
    assert meta["crs"] == "EPSG:4326" and meta["geometry_type"] == "Point" and len(geometry) == len(trees)
    columns = dict(zip(meta["fields"], fields))
    assert list(columns["tree"]) == trees
    assert [int(n) for n in columns["corrected"]] == [controller.views[t].result.corrected for t in trees]
    assert {"kg", "mean_diameter_mm", "warnings", "ground_truth", "uncorrected"} <= set(meta["fields"])
    (controller.dataset.root / "positions.csv").write_text(
        "tree,row,position_m\n" + "".join(f"{t},1,{4 * i}\n" for i, t in enumerate(trees)))
    again = controller.export()
    assert again.trees_map is None and "row numbers and metres" in again.map_note
    # the new export is a set of its own (no export replaces another), and it has no map of old positions
    assert again.counts.name.endswith("_2_counts.csv") and exported.trees_map.exists()
    assert not again.counts.with_name(again.counts.name.replace("_counts.csv", "_trees.geojson")).exists()
