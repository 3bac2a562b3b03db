"""What a run looks like, without widgets: every track's fate and its crops (review), frames drawn
by fate (draw), plotly charts and tables (charts), the viser 3D map (map3d), a row's neighbours and
whole-row map (rowview), the block on a map (blockmap), the exported report (report_html) and
spreadsheet (spreadsheet).

Modules: review, draw, charts, map3d, rowview, blockmap, report_html, spreadsheet.
"""
