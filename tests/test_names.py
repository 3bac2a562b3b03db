"""One name for each per-tree number: the page's table, the tree view's fates, the 3D map's groups, the
report and the XLSX all say what ``views.charts.TABLE_COLUMNS`` says; counts.csv keeps its column
names (the data contract), and README's table maps one to the other."""

from __future__ import annotations

import csv
import re
from pathlib import Path

from fruitapp.core.types import Fate
from fruitapp.metrics.tables import COUNT_COLUMNS
from fruitapp.views.charts import REJECTION_WORDS, TABLE_COLUMNS, shown_columns, tree_rows
from fruitapp.views.map3d import GROUPS

README = Path(__file__).resolve().parents[1] / "README.md"


def _headings(table_html: str) -> list[str]:
    head = re.search(r"<table class='fruitapp-counts'><thead>(.*?)</thead>", table_html, re.S).group(1)
    return [re.sub(r"<[^>]+>|&#9[0-9]+;", "", cell).strip() for cell in re.findall(r"<th[^>]*>(.*?)</th>", head)]


def test_the_page_the_report_and_the_xlsx_name_every_column_alike(tmp_path, rendered_orchard, counted_orchard):
    from openpyxl import load_workbook
    from test_dashboard import _board_on

    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    board.yield_tab.diameter.value = "75"  # the size columns too
    views = board.controller.views
    expected = [TABLE_COLUMNS[k] for k in shown_columns(tree_rows(views))]
    assert "yield (kg)" in expected and "merged tracks" in expected
    on_screen = [h for h in expected if h != TABLE_COLUMNS["note"]]  # the notes: a line under their tree's row
    assert _headings(board.counts_tab.trees_table.value) == on_screen
    exported = board.controller.export()
    assert _headings(exported.report.read_text()) == on_screen
    notes = [r["note"] for r in tree_rows(views) if r["note"]]
    assert notes and board.counts_tab.trees_table.value.count(f"<td colspan='{len(on_screen)}'>notes: ") == len(notes)
    assert [c.value for c in load_workbook(exported.spreadsheet)["Trees"][1]] == expected
    with open(exported.counts) as f:
        header = next(csv.reader(f))
    made = {h for h in header if h.startswith("made_with_")}  # an export's provenance (views.exports)
    assert set(TABLE_COLUMNS) <= set(header) - made <= set(COUNT_COLUMNS) | {"row"}  # the keys are counts.csv's columns
    # the tree view's fates and the 3D map's groups use the table's words for what each rule removed
    fates = {box.description for box in board.tree_tab.fate_boxes.values()}
    assert set(REJECTION_WORDS.values()) <= fates == {f.value for f in Fate}
    assert set(REJECTION_WORDS.values()) <= {fate.value for fate, _ in GROUPS.values()}


def test_readme_maps_every_counts_csv_column_to_its_name_on_the_page():
    text = README.read_text()
    mapped = dict(re.findall(r"^\| `(\w+)` \| ([^|]+?) \|$", text, re.M))
    assert set(mapped) == set(TABLE_COLUMNS), sorted(set(mapped) ^ set(TABLE_COLUMNS))
    for key, words in TABLE_COLUMNS.items():
        assert mapped[key] == words or mapped[key].startswith(f"{words} ("), (key, mapped[key], words)
