"""Per-tree count reports: ``counts.csv`` text (read and written), the summary for the terminal, the paper's table."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from ..core.config import CorrectConfig
from ..core.errors import InputError
from ..core.files import read_text
from ..core.rules import COLUMNS, column_values
from ..core.types import Reason, TreeResult
from ..inputs.datasets import csv_rows
from .counts import error_pct

REJECTION_COLUMNS = tuple(r.label for r in Reason if r not in (Reason.KEPT, Reason.UNLOCALIZED))
RULE_COLUMNS = COLUMNS
"""The counting rules of the run (core.rules), repeated on every row so that a row pasted elsewhere keeps them."""
COUNT_COLUMNS = ("tree", "uncorrected", "corrected", "ground_truth", "error_pct", *REJECTION_COLUMNS,
                 "track_age_used", "mean_diameter_mm", "kg", "size_source", "sfm_mode", *RULE_COLUMNS, "note")


FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
"""What a spreadsheet may read as the start of a formula (OWASP, CSV injection)."""


def text_cell(text: str) -> str:
    """A free-text cell (a tree's name, a note) as a spreadsheet must read it: text, never a formula. One
    that starts with ``= + - @``, a tab or a carriage return, or with the quote itself, gets a leading
    quote, which :func:`read_text_cell` takes off again."""
    return "'" + text if text.startswith((*FORMULA_STARTS, "'")) else text


def read_text_cell(text: str) -> str:
    return text[1:] if text.startswith("'") else text


def rule_values(correct: CorrectConfig | None) -> list:
    return column_values(correct)


def _blank(value) -> str:
    return "" if value is None else f"{value:g}"


def _number(row: dict, key: str) -> float | None:
    text = (row.get(key) or "").strip()
    if not text:
        return None
    value = float(text)
    if value != value or value in (float("inf"), float("-inf")) or value < 0:
        raise ValueError(f"{key} must be a finite number >= 0")
    return value


def row_totals(results: Iterable[TreeResult], rows: Mapping[str, Sequence[str]]) -> dict[str, TreeResult]:
    """Each row's total over its trees counted (ground truth summed where every tree has one)."""
    by_tree = {r.tree: r for r in results}
    totals = {}
    for row, trees in rows.items():
        mine = [by_tree[t] for t in trees if t in by_tree]
        if not mine:
            continue
        truths = [r.ground_truth for r in mine]
        rejected = {c: sum(r.rejected.get(c, 0) for r in mine) for c in REJECTION_COLUMNS}
        kgs = [r.kg for r in mine]
        totals[row] = TreeResult(
            row, sum(r.uncorrected for r in mine), sum(r.corrected for r in mine),
            None if None in truths else sum(truths), rejected=rejected,
            kg=None if None in kgs else sum(kgs), sfm_mode=mine[0].sfm_mode,
            note=f"row total: the sum of its {len(mine)} trees ({', '.join(r.tree for r in mine)})")
    return totals


def counts_csv_text(results: Iterable[TreeResult], correct: CorrectConfig | None = None,
                    rows: Mapping[str, Sequence[str]] | None = None, made_with: Mapping[str, str] | None = None) -> str:
    """counts.csv: one row per tree; ``error_pct`` of the corrected count; the rules it was counted with.
    With ``rows`` (row -> its trees), a ``row`` column after ``tree`` names each tree's row, and each
    row's total follows its last tree, on a line whose ``tree`` and ``row`` are both the row's name.
    ``made_with`` (an export's provenance: model, checksum, version, when): a ``made_with_<key>`` column
    each, the same on every row, so a row pasted elsewhere keeps it."""
    results = list(results)
    rows = dict(rows or {})
    row_of = {tree: row for row, trees in rows.items() for tree in trees}
    totals = row_totals(results, rows)
    last_of = {}  # the last counted tree of each row -> the row (its total goes right after it)
    for r in results:
        if r.tree in row_of:
            last_of = {t: row for t, row in last_of.items() if row != row_of[r.tree]} | {r.tree: row_of[r.tree]}
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    made_with = dict(made_with or {})
    writer.writerow(COUNT_COLUMNS[:1] + (("row",) if rows else ()) + COUNT_COLUMNS[1:]
                    + tuple(f"made_with_{k}" for k in made_with))
    rules = rule_values(correct)
    made = [text_cell(str(v)) for v in made_with.values()]

    def write(r: TreeResult, row: str | None) -> None:
        note = "; ".join(part for part in (f"WARNING: {r.warning}" if r.warning else "", r.note) if part)
        error = error_pct(r.corrected, r.ground_truth)
        writer.writerow([text_cell(r.tree), *([text_cell(row or "")] if rows else []), r.uncorrected, r.corrected,
                         "" if r.ground_truth is None else r.ground_truth,
                         "" if error is None else f"{error:.1f}", *(r.rejected.get(c, 0) for c in REJECTION_COLUMNS),
                         "" if r.min_age is None else r.min_age, _blank(r.mean_diameter_mm), _blank(r.kg),
                         text_cell(r.size_source), text_cell(r.sfm_mode), *rules, text_cell(note), *made])

    for r in results:
        write(r, row_of.get(r.tree))
        if r.tree in last_of and last_of[r.tree] in totals:
            write(totals[last_of[r.tree]], last_of[r.tree])
    return buffer.getvalue()


def read_counts(path: Path) -> list[TreeResult]:
    """Read a ``counts.csv``; errors name the file and line."""
    path = Path(path)
    text = read_text(path, lambda why: InputError(f"cannot read counts ({why})", path))
    lines = csv_rows(text, path)
    header = lines[0] if lines else []
    missing = {"tree", "uncorrected", "corrected", "ground_truth"} - set(header)
    if missing:
        raise InputError(f"missing columns: {', '.join(sorted(missing))}", path, 1)
    results = []
    for line_no, cells in enumerate(lines[1:], start=2):
        if not cells:
            continue
        row = dict(zip(header, cells + [None] * (len(header) - len(cells))))
        if row.get("row") and row.get("tree") == row.get("row"):
            continue  # a row's total: the sum of the trees above it
        try:
            if any(row.get(c) is None for c in ("tree", "uncorrected", "corrected", "ground_truth")):
                raise ValueError("fewer fields than the header's columns")
            gt = row["ground_truth"].strip()
            numbers = ([row["uncorrected"], row["corrected"], gt, row.get("track_age_used") or ""]
                       + [row[c] for c in REJECTION_COLUMNS if row.get(c)])
            if any(len(str(n).strip()) > 12 for n in numbers):
                raise ValueError("a count has more than 12 digits")
            results.append(TreeResult(
                tree=read_text_cell(row["tree"]),
                uncorrected=int(row["uncorrected"]),
                corrected=int(row["corrected"]),
                ground_truth=int(gt) if gt else None,
                rejected={c: int(row[c]) for c in REJECTION_COLUMNS if row.get(c)},
                sfm_mode=read_text_cell(row.get("sfm_mode") or ""),
                note=read_text_cell(row.get("note") or ""),
                min_age=int(row["track_age_used"]) if (row.get("track_age_used") or "").strip() else None,
                mean_diameter_mm=_number(row, "mean_diameter_mm"), kg=_number(row, "kg"),
                size_source=read_text_cell(row.get("size_source") or ""),
            ))
        except (ValueError, TypeError) as exc:
            raise InputError(f"bad row ({exc})", path, line_no) from None
    return results


def summary_text(summary: dict) -> str:
    """A few human lines for the terminal."""
    lines = [f"trees: {summary['trees']} ({summary['trees_with_ground_truth']} with ground truth)"]
    counted = summary.get("counted")  # absent from the summaries of older runs
    with_truth = summary["trees_with_ground_truth"]
    if counted and with_truth < summary["trees"]:  # with truth for all, the totals below say it
        lines.append(f"{'counted':>11}: {counted['corrected']} fruit (uncorrected {counted['uncorrected']})")
    scored = "" if with_truth == summary["trees"] else \
        f" on {with_truth} tree{'s' if with_truth != 1 else ''} with ground truth"
    for stage in ("uncorrected", "corrected"):
        m = summary[stage]
        if m["trees"]:
            mean = "n/a" if m["error_mean_pct"] is None else f"{m['error_mean_pct']:+.1f}%"
            std = "n/a" if m["error_std_pct"] is None else f"{m['error_std_pct']:.1f}%"
            lines.append(f"{stage:>11}: total {m['total']} / truth {m['ground_truth_total']}{scored}, "
                         f"L1 {m['l1']}, error mean {mean}, std {std}")
        elif not counted:  # an older run's summary: nothing else to show
            lines.append(f"{stage:>11}: total {m['total']} (no ground truth)")
    for row, total in summary.get("rows", {}).items():
        truth = "" if total["ground_truth"] is None else (f" / truth {total['ground_truth']} "
                                                          f"({total['error_pct']:+.1f}%)")
        lines.append(f"{'row':>11}: {row}, {len(total['trees'])} trees: total {total['corrected']}{truth} "
                     f"(uncorrected {total['uncorrected']})")
    harvest = summary.get("harvest")
    if harvest:
        mean = "" if harvest["mean_diameter_mm"] is None else f", mean diameter {harvest['mean_diameter_mm']:g} mm"
        lines.append(f"{'yield':>11}: {harvest['kg']:g} kg on {harvest['trees']} trees{mean}")
    return "\n".join(lines)


def paper_table_markdown(summary: dict, results: list[TreeResult], tracking: dict[str, dict] | None = None) -> str:
    """The paper's table (count / ground truth, L1, error mean, error std; before and after correction),
    then one row per tree, then tracking metrics per tree where the dataset has truth boxes."""
    def pct(value) -> str:
        return "n/a" if value is None else f"{value:.1f}%"

    u, c = summary["uncorrected"], summary["corrected"]
    lines = ["| measure | uncorrected | corrected |", "| --- | ---: | ---: |",
             f"| count / ground truth | {u['total']} / {u['ground_truth_total']} | {c['total']} / {c['ground_truth_total']} |",
             f"| L1 loss | {u['l1']} | {c['l1']} |",
             f"| error mean | {pct(u['error_mean_pct'])} | {pct(c['error_mean_pct'])} |",
             f"| error std dev | {pct(u['error_std_pct'])} | {pct(c['error_std_pct'])} |", "",
             "| tree | uncorrected | corrected | ground truth | error before | error after | 3D model | notes |",
             "| --- | ---: | ---: | ---: | ---: | ---: | --- | --- |"]
    for r in results:
        truth = r.ground_truth
        before, after = ("" if (e := error_pct(n, truth)) is None else f"{e:+.1f}%" for n in (r.uncorrected, r.corrected))
        lines.append(f"| {r.tree} | {r.uncorrected} | {r.corrected} | {'' if truth is None else truth} | {before} | "
                     f"{after} | {r.sfm_mode} | {r.note.replace('|', '/')} |")
    if tracking:
        lines += ["", "| tree | MOTA | IDF1 | HOTA | ID switches | precision | recall |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for tree, m in tracking.items():
            lines.append(f"| {tree} | {m['mota']:.3f} | {m['idf1']:.3f} | {m['hota']:.3f} | {m['id_switches']} | "
                         f"{m['precision']:.3f} | {m['recall']:.3f} |")
    return "\n".join(lines) + "\n"
