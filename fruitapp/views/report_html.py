"""The exported report, for a farm manager: one self-contained HTML file (plotly.js inlined once)
with the totals in one sentence, the per-tree table with its totals row, the accuracy against the
counts by hand, a frame of each tree with its fruit in the fates' colours, the charts, the counting
rules in words, and the full configuration folded away."""

from __future__ import annotations

import base64
import html
import json
import time
from pathlib import Path

from plotly.offline import get_plotlyjs

from .. import __version__
from ..core.atomic import atomic_write_text
from ..core.config import CorrectConfig, PipelineConfig
from ..core.rules import RULES
from ..core.types import Fate
from ..count.counting import TreeView
from ..count.harvest import UNCERTAINTY
from ..metrics.counts import error_pct
from ..metrics.yields import block_yield
from .charts import calibre_figure, counts_figure, error_figure, size_figure, summary_table_html, tree_table_html
from .review import FATE_COLOURS

STYLE = """
body { font-family: "Segoe UI", Helvetica, Arial, sans-serif; margin: 24px; color: #222; max-width: 1100px; }
table { border-collapse: collapse; margin: 8px 0 16px; }
th, td { border: 1px solid #ccc; padding: 4px 10px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
thead th { background: #f3f3f3; }
.muted { color: #666; font-size: 90%; }
pre { background: #f7f7f7; padding: 8px; overflow-x: auto; font-size: 85%; }
.short { font-size: 115%; }
.bad { color: #b00; }
tfoot th { background: #f3f3f3; }
.thumbs { display: flex; flex-wrap: wrap; gap: 8px; }
.thumbs img { width: 420px; border: 1px solid #ccc; }
.swatch { display: inline-block; width: 12px; height: 12px; margin: 0 4px 0 10px; border: 1px solid #555; }
details { margin: 12px 0; }
.wide { overflow-x: auto; }
table.fruitapp-counts th, table.fruitapp-counts td { padding: 3px 6px; font-size: 88%; }
table.fruitapp-counts tr.fruitapp-note td { text-align: left; color: #555; font-size: 80%; padding-left: 18px; }
@media print { body { margin: 8mm; max-width: none; } table.fruitapp-counts { font-size: 70%; }
  .wide { overflow: visible; } }
"""


def _legend() -> str:
    return " ".join(f"<span class='swatch' style='background:{FATE_COLOURS[f]}'></span>{html.escape(f.value)}"
                    for f in Fate)


def _harvest_html(sized, config: PipelineConfig) -> str:
    """Sizes and yield in words and a table: what gave the sizes their unit, kg and mean diameter per tree."""
    block = block_yield(sized)
    total = block["kg"]
    sources = sorted({r.size_source for r in sized})
    rows = "".join(f"<tr><td>{html.escape(r.tree)}</td><td>{r.corrected}</td>"
                   f"<td>{'' if r.mean_diameter_mm is None else f'{r.mean_diameter_mm:.1f}'}</td><td>{r.kg:.1f}</td>"
                   f"<td>{html.escape(r.size_source)}</td></tr>" for r in sized)
    return (f"<h2>Size and yield</h2><p class='short'><b>{total:.1f} kg</b> on {len(sized)} trees "
            f"(fruit density {config.harvest.density_g_cm3:g} g/cm&sup3;; sizes from {html.escape(', '.join(sources))}).</p>"
            "<table><thead><tr><th>tree</th><th>fruit</th><th>mean diameter (mm)</th><th>kg</th><th>size from</th>"
            f"</tr></thead><tbody>{rows}</tbody><tfoot><tr><th>all</th><th>{block['fruit']}</th><th></th>"
            f"<th>{total:.1f}</th><th></th></tr></tfoot></table>"
            "<p class='muted'>A fruit's diameter comes from its size in the 3D model, given millimetres by the "
            "caliper mean (or the camera's distance); its mass is a sphere of that diameter at the density above. "
            "The calibre chart below counts the fruit per class. Measured on rendered orchards: "
            + html.escape("; ".join(sorted({UNCERTAINTY[r.size_source] for r in sized}))) + ".</p>")


def _in_short(views: dict[str, TreeView]) -> str:
    results = [v.result for v in views.values()]
    total = sum(r.corrected for r in results)
    judged = [r for r in results if r.ground_truth is not None]
    line = f"<b>{len(results)} trees, {total} fruit counted</b> (after the correction; {sum(r.uncorrected for r in results)} before)"
    if judged:
        truth = sum(r.ground_truth for r in judged)
        mine = sum(r.corrected for r in judged)
        error = error_pct(mine, truth)
        line += (f". On the {len(judged)} trees counted by hand: {mine} against {truth}"
                 + (f" ({error:+.1f}%)" if error is not None else ""))
    warned = [r.tree for r in results if r.warning]
    if warned:
        line += f". <span class='bad'>Check {html.escape(', '.join(warned))}: see the notes.</span>"
    return f"<p class='short'>{line}.</p>"


def report_html(views: dict[str, TreeView], correct: CorrectConfig, config: PipelineConfig, dataset: str,
                thumbnails: dict[str, bytes] | None = None, block=None, made: str = "") -> str:
    """The report. ``thumbnails``: tree -> a JPEG of one of its frames with the fruit in fate colours;
    ``block``: the plotly map of the block (``blockmap.block_figure``) when the trees' positions are known;
    ``made``: what made its numbers, in one line (provenance.made_with_line)."""
    figures = [counts_figure(views), error_figure(views), size_figure(views, correct)]
    sized = [v.result for v in views.values() if v.result.kg is not None]
    if sized:
        figures.append(calibre_figure(views))
    if block is not None:
        figures.append(block)
    charts = "".join(f.to_html(full_html=False, include_plotlyjs="inline" if i == 0 else False, div_id=f"fruitapp-chart-{i}",
                               config={"displaylogo": False}) for i, f in enumerate(figures))
    thresholds = "".join(f"<tr><th>{html.escape(rule.words)}</th><td>{html.escape(rule.said(getattr(correct, rule.name)))}</td></tr>"
                         for rule in RULES)
    pictures = "".join(
        f"<figure><img src='data:image/jpeg;base64,{base64.b64encode(jpeg).decode()}' alt='{html.escape(tree)}'>"
        f"<figcaption>{html.escape(tree)}: {views[tree].result.corrected} fruit counted</figcaption></figure>"
        for tree, jpeg in (thumbnails or {}).items() if tree in views)
    picture_bytes = sum(len(j) for j in (thumbnails or {}).values())
    stamp = time.strftime("%Y-%m-%d %H:%M %Z")
    name = html.escape(Path(dataset).name)
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Fruit count: {name} ({time.strftime("%Y-%m-%d")})</title>
<style>{STYLE}</style></head><body>
<h1>Fruit count: {name}</h1>
<p class="muted">Dataset <code>{html.escape(dataset)}</code> &middot; {stamp} &middot; fruitapp {__version__}</p>
{f'<p class="muted made-with">Made with: {html.escape(made)}</p>' if made else ""}
{_in_short(views)}
<h2>Per tree</h2><div class='wide'>{tree_table_html(views)}</div>
<p class="muted">Before correction: every fruit followed long enough to count. The correction then removes what is
too small or too large to be a fruit, fruit of the row behind, and a fruit counted twice. Error: the corrected
count against the count by hand.</p>
<h2>Accuracy against the counts by hand</h2>{summary_table_html(views)}
{_harvest_html(sized, config) if sized else ""}
{f"<h2>What the count saw</h2><p>{_legend()}</p><div class='thumbs'>{pictures}</div>" if pictures else ""}
<h2>Charts</h2>{charts}
<h2>Counting rules used</h2><table>{thresholds}</table>
<details><summary>Full configuration (for reproducing this run)</summary>
<pre>{html.escape(json.dumps(config.to_dict(), indent=2))}</pre></details>
<p class="muted">This file is self-contained and works offline: the chart library (plotly.js, about
{len(get_plotlyjs()) / 1e6:.1f} MB) is inlined once; the pictures take {picture_bytes / 1024:.0f} kB.</p>
</body></html>
"""


def write_report(path: Path, views: dict[str, TreeView], correct: CorrectConfig, config: PipelineConfig,
                 dataset: str, thumbnails: dict[str, bytes] | None = None, block=None, root: Path | None = None) -> Path:
    """The report at ``path``; with ``root``, written only inside it (core.atomic)."""
    atomic_write_text(Path(path), report_html(views, correct, config, dataset, thumbnails, block), root)
    return Path(path)
