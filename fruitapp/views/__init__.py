"""What a run looks like, without widgets: every export, one writer each (exports), the fates drawn
and each fruit's crop (review), frames drawn by track state (draw), plotly charts and tables
(charts), the viser 3D map (map3d), a row's neighbours and whole-row map (rowview), the block on a
map (blockmap), what made the numbers (provenance), the report (report_html) and the spreadsheet
(spreadsheet).

Modules: exports, review, draw, charts, map3d, rowview, blockmap, provenance, report_html, spreadsheet.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "blockmap": ("PositionsCache", "block_figure"),
    "charts": ("TABLE_COLUMNS", "calibre_figure", "counts_figure", "error_figure", "size_figure",
        "size_histogram_data", "summary_table_html", "tree_table_html", "update_charts", "update_size_chart",
        "yield_figure"),
    "draw": ("draw_frame", "export_annotated"),
    "exports": ("ExportInputs", "REPORT_THUMBNAILS", "REPORT_THUMBNAIL_WIDTH", "WRITERS", "export_run",
        "fate_frame", "jpeg", "write_exports"),
    "map3d": ("FruitMap", "GROUPS"),
    "provenance": ("provenance_html",),
    "report_html": ("write_report",),
    "review": ("FATE_COLOURS", "FATE_HELP", "PREDICTED_HELP", "best_views", "fate_counts", "fruit_crops", "tree_colour"),
    "rowview": ("middle_frame", "row_map", "row_trees"),
})
