"""`fruitapp export`: every format written from the command line (the dashboard's writers, views.exports)
and read back by the reader a grower's tool would use."""

from __future__ import annotations

import csv
import json

import pytest

from fruitapp.cli import main
from fruitapp.metrics.mot import read_mot
from fruitapp.views.exports import WRITERS
from tests.test_controller import _counted


@pytest.fixture
def counted_with_positions(tmp_path, rendered_orchard, counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    trees = list(controller.views)
    (controller.dataset.root / "positions.csv").write_text(
        "tree,lat,lon\n" + "".join(f"{t},{48.1 + i * 4e-5:.6f},11.5\n" for i, t in enumerate(trees)))
    return controller


def test_export_writes_every_format_and_each_reads_back(counted_with_positions, tmp_path, capsys):
    import pyogrio.raw
    from openpyxl import load_workbook

    controller = counted_with_positions
    run = controller.loaded.run.path
    views = controller.views
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    out = tmp_path / "out"
    for fmt, name in (("report", "r.html"), ("csv", "c.csv"), ("xlsx", "c.xlsx"), ("geojson", "t.geojson"),
                      ("mot", "mot")):
        assert main(["export", str(run), "--format", fmt, "--out", str(out / name)]) == 0, fmt
        assert str(out / name) in capsys.readouterr().out
    assert set(WRITERS) == {"report", "csv", "xlsx", "geojson", "mot"}

    rows = list(csv.DictReader((out / "c.csv").open()))
    assert [r["tree"] for r in rows] == list(views)
    assert [int(r["corrected"]) for r in rows] == [v.result.corrected for v in views.values()]
    own = list(csv.DictReader((run / "counts.csv").open()))  # the run's own rules, and what made them
    assert [{k: v for k, v in r.items() if not k.startswith("made_with_")} for r in rows] == own
    assert {r["made_with_model"] for r in rows} == {"shipped fast model"}
    assert len(rows[0]["made_with_model_sha256"]) == 20 and rows[0]["made_with_fruitapp"]
    assert rows[0]["made_with_counted"] and rows[0]["made_with_rules"].startswith("seen in at least")

    made = dict(load_workbook(out / "c.xlsx")["Made with"].iter_rows(values_only=True))
    assert made["model"] == "shipped fast model" and made["dataset"] == str(controller.loaded.dataset)
    sheet = load_workbook(out / "c.xlsx")["Trees"]
    table = list(sheet.iter_rows(values_only=True))
    assert table[0][0] == "tree" and [r[0] for r in table[1:1 + len(views)]] == list(views)

    meta, _, geometry, fields = pyogrio.raw.read(out / "t.geojson")  # GDAL's reader, as QGIS uses
    assert meta["crs"] == "EPSG:4326" and len(geometry) == len(views)
    assert json.loads((out / "t.geojson").read_text())["made_with"]["model_sha256"] == rows[0]["made_with_model_sha256"]

    report = (out / "r.html").read_text()
    assert report.lower().startswith("<!doctype html>") and all(t in report for t in views)
    assert report.count("data:image/jpeg") == len(views)  # the trees' pictures, drawn without a page
    assert "Made with: counted" in report and rows[0]["made_with_model_sha256"][:12] in report

    for tree, view in views.items():
        mot = read_mot(out / "mot" / f"{tree}.txt")
        counted = {t.track_id + 1 for t in controller.tracks(tree).tracks if t.age >= view.min_age}
        assert set(mot[:, 1].astype(int)) == counted
    after = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    assert after == before  # an export changes nothing in the run


def test_export_at_other_rules_writes_them_and_leaves_the_run_as_it_was(counted_with_positions, tmp_path):
    run = counted_with_positions.loaded.run.path
    counts = (run / "counts.csv").read_bytes()
    assert main(["export", str(run), "--format", "csv", "--size-min", "0.9", "--out", str(tmp_path / "c.csv")]) == 0
    rows = list(csv.DictReader((tmp_path / "c.csv").open()))
    assert {r["rule_size_min"] for r in rows} == {"0.9"} and (run / "counts.csv").read_bytes() == counts


def test_export_of_a_map_without_degrees_is_refused_with_a_message(tmp_path, rendered_orchard, counted_orchard,
                                                                     capsys):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    (controller.dataset.root / "positions.csv").unlink(missing_ok=True)
    out = tmp_path / "t.geojson"
    assert main(["export", str(controller.loaded.run.path), "--format", "geojson", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no map file" in err and "Traceback" not in err and not out.exists()


def test_export_of_a_folder_that_is_no_run_is_refused_with_a_message(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--format", "csv", "--out", str(tmp_path / "c.csv")]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_the_dashboard_export_and_the_command_line_write_the_same_files(counted_with_positions, tmp_path):
    controller = counted_with_positions
    exported = controller.export()
    run = controller.loaded.run.path
    for fmt, path in (("csv", exported.counts), ("geojson", exported.trees_map)):
        assert main(["export", str(run), "--format", fmt, "--out", str(tmp_path / path.name), "-q"]) == 0
        # the same but for the minute each was exported
        mine, theirs = ((p.read_text().replace(json.loads(json.dumps(_exported(p))), "WHEN")) for p in
                        (tmp_path / path.name, path))
        assert mine == theirs, fmt


def _exported(path) -> str:
    """The time an export says it was made (made_with's "exported")."""
    text = path.read_text()
    if path.suffix == ".geojson":
        return json.loads(text)["made_with"]["exported"]
    return list(csv.DictReader(text.splitlines()))[0]["made_with_exported"]


def test_two_exports_of_one_day_never_overwrite_each_other(counted_with_positions):
    first = counted_with_positions.export()
    firsts = {p: p.read_bytes() for p in (first.counts, first.report, first.spreadsheet, first.trees_map)}
    second = counted_with_positions.export()
    assert second.counts.name.endswith("_2_counts.csv") and second.report.name.endswith("_2_report.html")
    assert all(p.read_bytes() == data for p, data in firsts.items())
