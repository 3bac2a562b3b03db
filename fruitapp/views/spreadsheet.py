"""The spreadsheet export for farm managers: one XLSX file (openpyxl) beside counts.csv.

Sheets: "Trees" (the per-tree table with a totals row, numbers as numbers), "Calibres" (fruit per
calibre class and tree, where sizes are known) and "Rules" (the counting rules and the size and
yield settings, in words). Written whole or not at all, like every other run file.
"""

from __future__ import annotations

import io
from pathlib import Path

from ..core.atomic import atomic_write_bytes
from ..core.config import CorrectConfig, HarvestConfig
from ..core.rules import RULES
from ..count.counting import TreeView
from ..metrics.yields import block_yield
from .charts import TABLE_COLUMNS, shown_columns, totals_row, tree_rows

HARVEST_WORDS = {
    "fruit_diameter_mm": "Mean caliper diameter for the dataset (mm)",
    "camera_distance_m": "Camera distance to the canopy (m)", "density_g_cm3": "Fruit density (g/cm3)",
    "class_width_mm": "Calibre class width (mm)", "diameter_cv": "Typical spread of diameters (coefficient of variation)",
}


def _cell(key: str, value):
    """A table value as a spreadsheet cell: numbers stay numbers, the error is rounded, blanks are empty."""
    if value == "" or value is None:
        return None
    return round(value, 1) if key == "error_pct" else value


def write_xlsx(path: Path, views: dict[str, TreeView], correct: CorrectConfig, harvest: HarvestConfig,
               dataset: str, root: Path | None = None) -> Path:
    """The XLSX at ``path``; with ``root``, written only inside it (core.atomic)."""
    atomic_write_bytes(Path(path), xlsx_bytes(views, correct, harvest, dataset), root)
    return Path(path)


def xlsx_bytes(views: dict[str, TreeView], correct: CorrectConfig, harvest: HarvestConfig, dataset: str,
               made: dict[str, str] | None = None) -> bytes:
    """The workbook's bytes; ``made`` (provenance.made_with) becomes its "Made with" sheet."""
    from openpyxl import Workbook  # lazy: openpyxl is slow to import
    from openpyxl.styles import Font  # lazy: openpyxl is slow to import

    bold = Font(bold=True)
    book = Workbook()
    trees = book.active
    trees.title = "Trees"
    rows = tree_rows(views)
    columns = shown_columns(rows)
    trees.append([TABLE_COLUMNS[k] for k in columns])
    for row in [*rows, totals_row(rows)]:
        trees.append([_cell(k, row[k]) for k in columns])
    for cell in (*trees[1], *trees[trees.max_row]):
        cell.font = bold
    trees.freeze_panes = "B2"
    for letter, width in zip("ABCDEFGHIJKLMNOPQRSTUVWXYZ", [14] + [12] * (len(columns) - 2) + [60]):
        trees.column_dimensions[letter].width = width

    sized = {t: v.result.calibres for t, v in views.items() if v.result.calibres}
    block = block_yield(v.result for v in views.values())
    if sized and block:
        classes = list(block["calibres"])
        sheet = book.create_sheet("Calibres")
        sheet.append(["tree", *[f"{c} mm" for c in classes], "fruit sized"])
        for tree, calibres in sized.items():
            sheet.append([tree, *[calibres.get(c, 0) for c in classes], sum(calibres.values())])
        sheet.append(["all trees", *block["calibres"].values(), sum(block["calibres"].values())])
        sheet.append(["share of the fruit (%)", *block["calibre_share_pct"].values(), 100.0])
        for cell in (*sheet[1], *sheet[sheet.max_row - 1], *sheet[sheet.max_row]):
            cell.font = bold

    rules = book.create_sheet("Rules")
    rules.append(["Dataset", dataset])
    for rule in RULES:
        value = getattr(correct, rule.name)
        # numbers stay numbers; a name (the depth rule), a switch or "auto" in the report's words
        rules.append([rule.words, value if isinstance(value, (int, float)) and not isinstance(value, bool)
                      else rule.said(value)])
    for key, words in HARVEST_WORDS.items():
        rules.append([words, getattr(harvest, key)])
    rules.column_dimensions["A"].width = 62
    rules.column_dimensions["B"].width = 30

    if made:
        sheet = book.create_sheet("Made with")
        for key, value in made.items():
            sheet.append([key, value])
        sheet.column_dimensions["A"].width = 16
        sheet.column_dimensions["B"].width = 100
    for sheet in book.worksheets:  # names and notes stay text: openpyxl would make "=..." a live formula
        for row in sheet.iter_rows():
            for cell in row:
                if isinstance(cell.value, str):
                    cell.data_type = "s"
    out = io.BytesIO()
    book.save(out)
    return out.getvalue()
