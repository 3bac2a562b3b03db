"""The exported report: one self-contained HTML file (plotly.js inlined) with the summary table, the
charts, the per-tree counts, the thresholds used, and where the numbers came from."""

from __future__ import annotations

import html
import json
import time
from pathlib import Path

from . import __version__
from .charts import counts_figure, error_figure, size_figure, summary_table_html
from .config import CorrectConfig, PipelineConfig
from .report import REJECTION_COLUMNS
from .atomic import atomic_write_text
from .counting import TreeView

THRESHOLD_WORDS = {
    "track_age": "Frames a fruit must be followed before it counts",
    "size_min": "Smallest size kept (x the average fruit)",
    "size_max": "Largest size kept (x the average fruit)",
    "depth_factor": "Farther than this x the row's distance is the row behind",
    "depth_rule": "Row distance measured as",
    "duplicate_distance": "Two tracks closer than this x the fruit radius are one fruit",
}
REJECTION_WORDS = {"size_small": "too small", "size_large": "too large", "depth": "row behind",
                   "duplicate": "counted twice"}
STYLE = """
body { font-family: "Segoe UI", Helvetica, Arial, sans-serif; margin: 24px; color: #222; max-width: 1100px; }
table { border-collapse: collapse; margin: 8px 0 16px; }
th, td { border: 1px solid #ccc; padding: 4px 10px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
thead th { background: #f3f3f3; }
.muted { color: #666; font-size: 90%; }
pre { background: #f7f7f7; padding: 8px; overflow-x: auto; font-size: 85%; }
"""


def _threshold_value(key: str, value) -> str:
    if key == "track_age" and value is None:
        return "auto (a share of the frames a fruit stays in view)"
    if key == "depth_rule":
        return {"paper": "the mean distance of all fruit (paper)", "near_cluster": "the nearest row's distance"}[value]
    return html.escape(str(value))


def tree_table_html(views: dict[str, TreeView]) -> str:
    head = ("<tr><th>tree</th><th>before correction</th><th>corrected</th><th>ground truth</th>"
            + "".join(f"<th>{REJECTION_WORDS[c]}</th>" for c in REJECTION_COLUMNS)
            + "<th>3D model</th><th>notes</th></tr>")
    rows = []
    for tree, v in views.items():
        r = v.result
        rows.append(f"<tr><td>{html.escape(tree)}</td><td>{r.uncorrected}</td><td><b>{r.corrected}</b></td>"
                    f"<td>{'' if r.ground_truth is None else r.ground_truth}</td>"
                    + "".join(f"<td>{r.rejected.get(c, 0)}</td>" for c in REJECTION_COLUMNS)
                    + f"<td>{html.escape(r.sfm_mode)}</td><td style='text-align:left'>{html.escape(r.note)}</td></tr>")
    return f"<table class='fruitapp-trees'><thead>{head}</thead><tbody>{''.join(rows)}</tbody></table>"


def report_html(views: dict[str, TreeView], correct: CorrectConfig, config: PipelineConfig, dataset: str) -> str:
    figures = [counts_figure(views), error_figure(views), size_figure(views, correct)]
    charts = "".join(f.to_html(full_html=False, include_plotlyjs="inline" if i == 0 else False,
                               config={"displaylogo": False}) for i, f in enumerate(figures))
    thresholds = "".join(f"<tr><th>{html.escape(THRESHOLD_WORDS[k])}</th><td>{_threshold_value(k, getattr(correct, k))}</td></tr>"
                         for k in THRESHOLD_WORDS)
    stamp = time.strftime("%Y-%m-%d %H:%M %Z")
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>fruitapp report: {html.escape(Path(dataset).name)}</title>
<style>{STYLE}</style></head><body>
<h1>Fruit count report</h1>
<p class="muted">Dataset <code>{html.escape(dataset)}</code> &middot; {stamp} &middot; fruitapp {__version__}</p>
<h2>Summary</h2>{summary_table_html(views)}
<h2>Per tree</h2>{tree_table_html(views)}
<h2>Charts</h2>{charts}
<h2>Thresholds used</h2><table>{thresholds}</table>
<h2>Full configuration</h2><pre>{html.escape(json.dumps(config.to_dict(), indent=2))}</pre>
</body></html>
"""


def write_report(path: Path, views: dict[str, TreeView], correct: CorrectConfig, config: PipelineConfig,
                 dataset: str) -> Path:
    atomic_write_text(Path(path), report_html(views, correct, config, dataset))
    return Path(path)
