"""The shipped detectors side by side, read from the recorded results: F1 on held-out red and green
apple trees out of the box, green apples and pears after 10 and 30 labelled tiles, frames/s at
1280x960, training time, the time of a 10-frame fine-tune, and the count of the rendered validation
orchards with each. Every number is copied from a result file named under the table (or the model's
card); a number never measured says so.

    python -m bench detectors

It runs nothing itself: re-run the benchmarks it names to change a number, then this.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass

from bench.common import ACCURATE_MODEL, APPLES_MODEL, FAST_MODEL, RESULTS

NOT_MEASURED = "not measured"
TARGETS = {"red": ">= 0.88", "green": ">= 0.85", "green 30": ">= 0.88", "pears 10": ">= 0.75", "pears 30": ">= 0.80",
           "frames/s": ">= 10 (default)", "fine-tune": "< 1.5 (90 s)"}
"""#45's targets, on trees and fruit the project never saw."""


@dataclass(frozen=True)
class Detector:
    name: str
    weights: str
    green_finetune: str | None
    """Result key of its fine-tune to green apples (None: never run)."""
    pear_finetune: str
    orchards: str
    """Result key of its count of the validation orchards (seeds 11-12)."""


DETECTORS = (
    Detector("fast (default)", FAST_MODEL.name, "finetune_green", "finetune", "fruit_errors_choice"),
    Detector("red-and-green", APPLES_MODEL.name, None, "finetune_apples", "fruit_errors_apples"),
    Detector("accurate", ACCURATE_MODEL.name, "finetune_green_accurate", "finetune_accurate", "fruit_errors_accurate"),
)


def tables(text: str) -> list[list[dict[str, str]]]:
    """The markdown tables of a result file, each a list of rows keyed by its header."""
    found, header, table = [], None, []
    for line in [*text.splitlines(), ""]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("|") else None
        if cells is None:
            if header is not None:
                found.append(table)
            header, table = None, []
        elif header is None:
            header = cells
        elif not all(set(c) <= set("-: ") for c in cells):
            table.append(dict(zip(header, cells)))
    return found


def rows(text: str):
    """Every row of every table of a result file."""
    return (row for table in tables(text) for row in table)


def bold(cell: str) -> str:
    """The **bold** number of a cell (the F1 of a ``P, R, F1`` cell)."""
    found = re.search(r"\*\*([^*]+)\*\*", cell)
    return found.group(1) if found else cell


def result(key: str | None) -> str | None:
    path = RESULTS / f"{key}.md" if key else None
    return path.read_text(encoding="utf-8") if path and path.is_file() else None


def model_scores(text: str, weights: str) -> dict[str, str]:
    """F1 at the automatic scale on red and green apples, and full-frame frames/s (bench models)."""
    scores = {}
    for row in rows(text):
        if row.get("model") == weights:
            scores[row["apples"]] = bold(row["P / R / F1 at auto"])
            scores["frames/s"] = row["frames/s 1280x960 full"]
    return scores


def finetune_scores(text: str | None) -> dict[str, str]:
    """F1 at the automatic scale out of the box and after 10 and 30 tiles, and a 10-frame fine-tune's minutes."""
    if text is None:
        return {}
    scores = {}
    for row in rows(text):
        cell = row.get("test P, R, F1 (automatic scale, as fruitapp detect)")
        if cell and row.get("training", "").startswith(("apple model as shipped", "fine-tuned (defaults)")):
            scores[row["tiles"]] = bold(cell)
    timed = re.search(r"on 10 labelled 1280x960 frames: ([\d.]+) minutes", text)
    if timed:
        scores["fine-tune"] = timed.group(1)
    return scores


def orchard_counts(text: str | None) -> dict[str, str]:
    """Day and night: the count's error and its mistakes, the rules as they are."""
    if text is None:
        return {}
    counts = {}
    for row in rows(text):
        preset = (row.get("preset") or row.get("preset, rules changed", "")).removesuffix(", as they are")
        if preset in ("day", "night") and "mistakes" in row:
            counts.setdefault(preset, f"{row['error']}, {row['mistakes']}")
    return counts


def training_minutes(weights: str) -> str:
    card = FAST_MODEL.parent / f"{weights}.card.md"
    found = re.search(r"training time ([\d.]+) s", card.read_text(encoding="utf-8")) if card.is_file() else None
    return f"{float(found.group(1)) / 60:.0f}" if found else NOT_MEASURED


def side_by_side(models_text: str) -> list[list[str]]:
    lines = []
    for d in DETECTORS:
        scores = model_scores(models_text, d.weights)
        green, pears, counts = finetune_scores(result(d.green_finetune)), finetune_scores(result(d.pear_finetune)), \
            orchard_counts(result(d.orchards))
        lines.append([d.name, d.weights, scores.get("red", NOT_MEASURED), scores.get("green", NOT_MEASURED),
                      green.get("30", NOT_MEASURED), " / ".join(pears.get(t, "-") for t in ("0", "10", "30")),
                      scores.get("frames/s", NOT_MEASURED), training_minutes(d.weights),
                      pears.get("fine-tune", NOT_MEASURED), counts.get("day", NOT_MEASURED),
                      counts.get("night", NOT_MEASURED)])
    return lines


HEADER = ["model", "weights", "red F1", "green F1", "green F1 after 30 tiles", "pears F1: 0 / 10 / 30 tiles",
          "frames/s 1280x960", "training (min)", "10-frame fine-tune (min)", "validation orchards by day: error, mistakes",
          "by night"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args()
    models_text = result("models")
    if models_text is None:
        raise SystemExit(f"no {RESULTS / 'models.md'}: run python -m bench models first")
    lines = side_by_side(models_text)
    targets = ["target (#45)", "", TARGETS["red"], TARGETS["green"], TARGETS["green 30"],
               f"- / {TARGETS['pears 10']} / {TARGETS['pears 30']}", TARGETS["frames/s"], "", TARGETS["fine-tune"], "", ""]
    print("F1: blob F1 at the automatic scale on held-out trees, each model at its own calibrated threshold; "
          "float32, 2 threads. Mistakes: extra counts, missed fruit and counted things not in the renderer's "
          "truth together (seeds 11-12, the rules as they are).\n")
    print("| " + " | ".join(HEADER) + " |")
    print("| " + " | ".join(["---"] * 2 + ["---:"] * (len(HEADER) - 2)) + " |")
    for line in [*lines, targets]:
        print("| " + " | ".join(line) + " |")
    sources = ["models", *{k for d in DETECTORS for k in (d.green_finetune, d.pear_finetune, d.orchards) if k}]
    never = [d.name for d in DETECTORS if result(d.green_finetune) is None]
    print("\nFrom the result files " + ", ".join(f"`{k}.md`" for k in sorted(sources) if result(k))
          + " (docs/benchmarks/) and the models' cards (training time); the 10-frame fine-tune is timed in the "
          "pears run." + (f" Never fine-tuned to green apples: {', '.join(never)}." if never else ""))
