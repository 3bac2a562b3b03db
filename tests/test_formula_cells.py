"""A tree's name or a note that a spreadsheet would read as a formula is written as text (OWASP's rule
for CSV injection) in counts.csv and the XLSX, and reads back as it was."""

from __future__ import annotations

import csv
import io

import pytest

from fruitapp.core.config import CorrectConfig, HarvestConfig
from fruitapp.core.types import TreeResult
from fruitapp.count.counting import TreeView
from fruitapp.metrics.tables import counts_csv_text, read_counts

NAMES = ["=1+1", "@SUM(1)", "+1+2", "-3+4", '=HYPERLINK("http://x","y")', "\tx", "'quoted", "plain"]


def test_formula_names_are_text_in_counts_csv_and_read_back_unchanged(tmp_path):
    results = [TreeResult(name, 3, 2, 2, note=f"note {name}" if i % 2 else name) for i, name in enumerate(NAMES)]
    text = counts_csv_text(results, CorrectConfig())
    cells = [row[0] for row in csv.reader(io.StringIO(text))][1:]
    assert all(not c.startswith(("=", "+", "-", "@", "\t")) for c in cells), cells
    path = tmp_path / "counts.csv"
    path.write_text(text)
    back = read_counts(path)
    assert [r.tree for r in back] == NAMES
    assert [r.note for r in back] == [r.note for r in results]


def test_formula_names_are_text_in_the_spreadsheet(tmp_path):
    openpyxl = pytest.importorskip("openpyxl")
    from fruitapp.views.spreadsheet import write_xlsx

    views = {name: TreeView(TreeResult(name, 3, 2, 2), None, 3) for name in NAMES}
    path = tmp_path / "counts.xlsx"
    write_xlsx(path, views, CorrectConfig(), HarvestConfig(), "orchard")
    sheet = openpyxl.load_workbook(path)["Trees"]
    cells = {c.value: c.data_type for row in sheet.iter_rows() for c in row if isinstance(c.value, str)}
    assert all(cells[name] == "s" for name in NAMES), cells
