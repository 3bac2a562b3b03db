"""Plotly figures of a run: per-tree counts, per-tree error, the relative-size histogram (the paper's
size figure) and the paper-style summary table. The dashboard wraps them in FigureWidgets (updated in
place when a threshold moves); the HTML report embeds them."""

from __future__ import annotations

import html

import numpy as np
import plotly.graph_objects as go

from ..core.config import CorrectConfig
from ..core.types import Fate, Reason
from ..count.counting import TreeView
from ..metrics.counts import error_pct, summarize
from ..metrics.tables import REJECTION_COLUMNS
from ..metrics.yields import block_yield

COLOURS = {"uncorrected": "#9aa5b1", "corrected": "#c0392b", "truth": "#2c3e50"}
FONT = dict(family="Segoe UI, Helvetica, Arial, sans-serif", size=13)


def _layout(title: str, **kw) -> dict:
    return dict(title=dict(text=title, x=0.01), font=FONT, margin=dict(l=50, r=10, t=40, b=40), height=300,
                template="plotly_white", **kw)


def counts_figure(views: dict[str, TreeView]) -> go.Figure:
    trees = list(views)
    fig = go.Figure(layout=_layout("Fruit per tree", barmode="group", legend=dict(orientation="h", y=-0.2)))
    before, after, truth = counts_series(views)
    fig.add_bar(name="before correction", x=trees, y=before,
                marker_color=COLOURS["uncorrected"], hovertemplate="%{x}: %{y} before correction<extra></extra>")
    fig.add_bar(name="corrected count", x=trees, y=after,
                marker_color=COLOURS["corrected"], hovertemplate="%{x}: %{y} after correction<extra></extra>")
    fig.add_bar(name="ground truth", x=trees, y=truth,
                marker_color=COLOURS["truth"], hovertemplate="%{x}: %{y} counted by hand<extra></extra>")
    return fig


def _errors(views: dict[str, TreeView], field: str) -> list[float | None]:
    return [error_pct(getattr(v.result, field), v.result.ground_truth) for v in views.values()]


def error_figure(views: dict[str, TreeView]) -> go.Figure:
    trees = list(views)
    fig = go.Figure(layout=_layout("Error per tree (% of the ground truth)", barmode="group",
                                   legend=dict(orientation="h", y=-0.2), yaxis=dict(ticksuffix="%")))
    fig.add_bar(name="before correction", x=trees, y=_errors(views, "uncorrected"), marker_color=COLOURS["uncorrected"],
                hovertemplate="%{x}: %{y:.1f}%<extra></extra>")
    fig.add_bar(name="corrected count", x=trees, y=_errors(views, "corrected"), marker_color=COLOURS["corrected"],
                hovertemplate="%{x}: %{y:.1f}%<extra></extra>")
    return fig


def size_title(views: dict[str, TreeView]) -> str:
    """The size histogram's title, saying whose fruit it shows."""
    trees = list(views)
    whose = (f"tree {trees[0]}" if len(trees) == 1 else f"trees {', '.join(trees)}" if len(trees) <= 3
             else f"all {len(trees)} trees")
    return html.escape(f"Relative fruit size, {whose} (1 = each tree's average)")


def size_figure(views: dict[str, TreeView], correct: CorrectConfig) -> go.Figure:
    """Histogram of relative sizes of the fruit in the counted row, with the two size limits."""
    sizes = size_histogram_data(views)
    fig = go.Figure(layout=_layout(size_title(views), showlegend=False,
                                   xaxis=dict(title="relative size"), yaxis=dict(title="fruit")))
    fig.add_histogram(x=sizes, xbins=dict(start=0, end=8.0, size=0.1),
                      marker_color="#e67e22", hovertemplate="size %{x}: %{y} fruit<extra></extra>")
    for value, colour, label in ((correct.size_min, "#2471a3", "too small"), (correct.size_max, "#c0392b", "too large")):
        fig.add_vline(x=value, line=dict(color=colour, width=2, dash="dash"),
                      annotation=dict(text=f"{label} ({value:g})", font=dict(color=colour)))
    return fig


def summary_table_html(views: dict[str, TreeView]) -> str:
    """The paper's table: count / ground truth, L1, error mean, error std, before and after correction."""
    summary = summarize([v.result for v in views.values()])

    def cell(part: dict, key: str, fmt: str) -> str:
        value = part.get(key)
        return "n/a" if value is None else fmt.format(value)

    rows = [("Count / ground truth", "count_over_truth"), ("Fruit off, summed over trees", "l1"),
            ("Mean error per tree", "error_mean_pct"), ("Spread of the errors (std dev)", "error_std_pct")]
    tips = {"l1": "each tree's |count - hand count| summed (the paper's L1): misses and extras do not cancel",
            "error_mean_pct": "the mean of the trees' own errors (%), each tree weighing the same; the table's "
                              "total row gives the error of the summed counts, where big trees weigh more",
            "error_std_pct": "the standard deviation of the trees' errors (%)"}
    body = []
    for label, key in rows:
        values = []
        for part in ("uncorrected", "corrected"):
            p = summary.get(part, {})
            if key == "count_over_truth":
                values.append(f"{p['total']} / {p['ground_truth_total']}" if p.get("trees") else "n/a")
            elif key == "l1":
                values.append(cell(p, "l1", "{}"))
            else:
                values.append(cell(p, key, "{:.1f}%"))
        tip = f" title='{html.escape(tips[key], quote=True)}'" if key in tips else ""
        body.append(f"<tr><th{tip}>{html.escape(label)}</th><td>{values[0]}</td><td><b>{values[1]}</b></td></tr>")
    warnings = "".join(f"<li><b>{html.escape(tree)}</b>: {html.escape(text)}</li>"
                       for tree, text in summary.get("warnings", {}).items())
    return ("<table class='fruitapp-summary'><thead><tr><th></th><th>before correction</th>"
            "<th>after correction</th></tr></thead><tbody>" + "".join(body) + "</tbody></table>"
            "<p class='muted' style='color:#666;font-size:90%'>The mean error per tree weighs every tree the same; "
            "the total row under the table is the error of the summed counts, where big trees weigh more, so "
            "the two differ.</p>"
            + (f"<div class='bad fruitapp-warnings' style='color:#b00'>Check these trees:<ul>{warnings}</ul></div>"
               if warnings else ""))


def counts_series(views: dict[str, TreeView]) -> list[list]:
    """y values of the counts chart's three bars: before, after, ground truth."""
    return [[v.result.uncorrected for v in views.values()], [v.result.corrected for v in views.values()],
            [v.result.ground_truth for v in views.values()]]


def update_charts(counts: go.Figure, errors: go.Figure, views: dict[str, TreeView]) -> None:
    """Move new numbers into the count and error figures, in place (no figure is rebuilt:
    rebuilding plotly figures costs most of a threshold change's time)."""
    trees = list(views)
    for fig, series in ((counts, counts_series(views)),
                        (errors, [_errors(views, "uncorrected"), _errors(views, "corrected")])):
        with fig.batch_update():
            for trace, y in zip(fig.data, series):
                trace.x, trace.y = trees, y


def update_size_chart(sizes: go.Figure, views: dict[str, TreeView], correct: CorrectConfig) -> None:
    """The size histogram and its two threshold lines, in place."""
    with sizes.batch_update():
        sizes.data[0].x = size_histogram_data(views)
        sizes.layout.title.text = size_title(views)
        for shape, annotation, value, label in zip(sizes.layout.shapes, sizes.layout.annotations,
                                                   (correct.size_min, correct.size_max), ("too small", "too large")):
            shape.x0 = shape.x1 = value
            annotation.x = value
            annotation.text = f"{label} ({value:g})"


def size_histogram_data(views: dict[str, TreeView]) -> np.ndarray:
    sizes = np.concatenate([v.correction.relative_sizes[v.correction.reasons != Reason.DEPTH]
                            for v in views.values() if v.correction is not None] or [np.zeros(0)])
    return sizes[np.isfinite(sizes)]


REJECTION_WORDS = {r.label: Fate.of_reason(r).value for r in Reason if r.label in REJECTION_COLUMNS}
"""counts.csv's rejection columns in the words of the tree view's fates (too small, row behind, ...)."""
TABLE_COLUMNS = {"tree": "tree", "uncorrected": "before correction", "corrected": "corrected",
                 "ground_truth": "ground truth", "error_pct": "error (%)", **REJECTION_WORDS,
                 "merged": "merged tracks",  # tracks, not fruit: it may pass the count, and is not subtracted
                 "track_age_used": "track age",
                 "mean_diameter_mm": "mean diameter (mm)", "kg": "yield (kg)", "sfm_mode": "3D model", "note": "notes"}
"""The per-tree table's columns (key: counts.csv's column, value: its heading on the page, in the
report and in the XLSX); every one sorts. The size columns show once a
caliper mean or the camera distance gives the 3D model a unit."""
COLUMN_HELP = {
    "uncorrected": "the fruit followed long enough to count, each once, before the rules below",
    "corrected": "before correction, less the fruit that too small, too large, row behind and duplicate removed",
    "size_small": "fruit this rule removed", "size_large": "fruit this rule removed",
    "depth": "fruit this rule removed: farther than the row", "duplicate": "fruit this rule removed: seen twice",
    "merged": ("tracks joined into a fruit counted once (a piece cut off by a leaf, the fruit found again): not "
               "subtracted, as before correction already counts each fruit once"),
    "track_age_used": "frames a fruit must be followed to count, as used for this tree",
}
"""A heading's tooltip, where its numbers need a word: how the columns add up."""
SIZE_COLUMNS = ("mean_diameter_mm", "kg")
SFM_MODE_WORDS = {"fruit": "from the fruit", "full": "from whole frames", "failed": "none (failed)"}
"""The 3D model column in words (counts.csv keeps ``sfm_mode``: fruit, full, failed)."""


def tree_rows(views: dict[str, TreeView]) -> list[dict]:
    """One dict per tree with the per-tree table's columns (numbers, not text)."""
    rows = []
    for tree, v in views.items():
        r = v.result
        rows.append({"tree": tree, "uncorrected": r.uncorrected, "corrected": r.corrected,
                     "ground_truth": r.ground_truth, "error_pct": error_pct(r.corrected, r.ground_truth),
                     **{c: r.rejected.get(c, 0) for c in REJECTION_COLUMNS}, "track_age_used": v.min_age,
                     "mean_diameter_mm": r.mean_diameter_mm, "kg": r.kg,
                     "sfm_mode": SFM_MODE_WORDS.get(r.sfm_mode, r.sfm_mode),
                     "note": "; ".join(p for p in (r.warning, r.note) if p)})
    return rows


def shown_columns(rows: list[dict]) -> list[str]:
    """The table's columns for these rows: the size columns only once some tree has a size."""
    return [k for k in TABLE_COLUMNS if k not in SIZE_COLUMNS or any(r[k] is not None for r in rows)]


def totals_row(rows: list[dict]) -> dict:
    """The totals under the per-tree rows (the error is the total's, over the trees counted by hand)."""
    truths = [r for r in rows if r["ground_truth"] is not None]
    truth = sum(r["ground_truth"] for r in truths) if truths else None
    return {"tree": f"all {len(rows)} trees", "uncorrected": sum(r["uncorrected"] for r in rows),
            "corrected": sum(r["corrected"] for r in rows), "ground_truth": truth,
            "error_pct": error_pct(sum(r["corrected"] for r in truths), truth) if truths else None,
            **{c: sum(r[c] for r in rows) for c in REJECTION_COLUMNS}, "track_age_used": "", "sfm_mode": "", "note": "",
            "mean_diameter_mm": None, "kg": round(sum(r["kg"] for r in rows if r["kg"] is not None), 2)}


SORT_ON_CLICK = ("const pick = Array.from((this.closest('.fruitapp') || document).querySelectorAll('.widget-dropdown'))"
                 ".find(d => d.querySelector('label') && d.querySelector('label').innerText.trim() === 'Sort trees by');"
                 " if (!pick) return; const s = pick.querySelector('select');"
                 " const i = Array.from(s.options).findIndex(o => o.text.replace(/\\u00a0/g, ' ') === this.dataset.label);"
                 " if (i < 0) return;"
                 " if (s.selectedIndex === i) { const b = pick.parentElement.querySelector('button'); if (b) b.click(); }"
                 " else { s.selectedIndex = i; s.dispatchEvent(new Event('change', {bubbles: true})); }")
"""A heading's click on the page: sort by its column through the "Sort trees by" picker (the kernel
sorts), or, on the sorted column, press the order button; the page's HTML widget cannot call the
kernel itself."""


def tree_table_html(views: dict[str, TreeView], sort_by: str = "tree", descending: bool = False,
                    clickable: bool = False) -> str:
    """Every tree's counts before and after the correction, its ground truth and error, the fruit
    each rule removed, the track age used, its notes in a line under it; sorted by any column; a
    totals row under them. ``clickable``: on the page, a click on a heading sorts by it."""
    rows = tree_rows(views)
    if sort_by not in TABLE_COLUMNS:
        raise ValueError(f"no column {sort_by!r} to sort by")
    present = [r for r in rows if r[sort_by] is not None]
    present.sort(key=lambda r: r[sort_by], reverse=descending)
    rows = present + [r for r in rows if r[sort_by] is None]  # no ground truth: always last
    totals = totals_row(rows)
    # the notes go under their tree's row, across the table: as a column they pushed the numbers
    # past a 1366-px screen once the size columns show
    columns = [k for k in shown_columns(rows) if k != "note"]

    def cells(row: dict, tag: str) -> str:
        out = []
        for key in columns:
            value = row[key]
            if value is None:
                text = ""
            elif key == "error_pct":
                text = f"{value:+.1f}%"
            else:
                text = html.escape(str(value))
            if key == "corrected":
                text = f"<b>{text}</b>"
            out.append(f"<{tag}>{text}</{tag}>")
        return "".join(out)

    def note(row: dict) -> str:
        if not row["note"]:
            return ""
        return (f"<tr class='fruitapp-note'><td colspan='{len(columns)}'>{html.escape(TABLE_COLUMNS['note'])}: "
                f"{html.escape(row['note'])}</td></tr>")

    arrow = " &#9660;" if descending else " &#9650;"
    order = "largest" if descending else "smallest"

    def heading(key: str) -> str:
        label = html.escape(TABLE_COLUMNS[key])
        help_text = f"{COLUMN_HELP[key]}. " if key in COLUMN_HELP else ""
        if not clickable:
            title = help_text + (f"The trees are sorted by this column, {order} first." if key == sort_by else "")
            return f"<th{f' title={html.escape(title)!r}' if title else ''}>{label}</th>"  # no arrow where nothing sorts
        title = help_text + (f"Sorted by this column, {order} first: click for {'smallest' if descending else 'largest'} "
                             "first." if key == sort_by else "Click to sort the trees by this column.")
        return (f"<th title=\"{html.escape(title)}\" data-label=\"{label}\" style='cursor:pointer' "
                f"onclick=\"{html.escape(SORT_ON_CLICK)}\">{label}{arrow if key == sort_by else ''}</th>")

    head = "".join(heading(key) for key in columns)
    body = "".join(f"<tr>{cells(r, 'td')}</tr>{note(r)}" for r in rows)
    return (f"<table class='fruitapp-counts'><thead><tr>{head}</tr></thead><tbody>{body}</tbody>"
            f"<tfoot><tr class='fruitapp-total'>{cells(totals, 'th')}</tr></tfoot></table>")


def calibre_figure(views: dict[str, TreeView]) -> go.Figure:
    """Fruit per calibre class, one bar segment per tree (the block's distribution), where sizes are known."""
    sized = {t: v.result.calibres for t, v in views.items() if v.result.calibres}
    share = (block_yield(v.result for v in views.values()) or {}).get("calibre_share_pct", {})
    classes = list(share)
    fig = go.Figure(layout=_layout("Fruit per calibre class (mm)", barmode="stack", xaxis=dict(title="diameter (mm)"),
                                   yaxis=dict(title="fruit"), legend=dict(orientation="h", y=-0.3)))
    for tree, calibres in sized.items():
        fig.add_bar(name=tree, x=classes, y=[calibres.get(c, 0) for c in classes],
                    customdata=[share[c] for c in classes],
                    hovertemplate=f"{html.escape(tree)}: %{{y}} fruit of %{{x}} mm "
                                  "(the class holds %{customdata}% of the block's fruit)<extra></extra>")
    return fig


def yield_figure(views: dict[str, TreeView]) -> go.Figure:
    """Kilograms per tree, where sizes are known."""
    sized = {t: v.result for t, v in views.items() if v.result.kg is not None}
    fig = go.Figure(layout=_layout("Yield per tree (kg)", showlegend=False, yaxis=dict(title="kg")))
    fig.add_bar(x=list(sized), y=[r.kg for r in sized.values()], marker_color="#27ae60",
                customdata=[[r.corrected, r.mean_diameter_mm or 0] for r in sized.values()],
                hovertemplate="%{x}: %{y:.1f} kg, %{customdata[0]} fruit, mean %{customdata[1]:.0f} mm<extra></extra>")
    return fig
