"""The block's yield from the trees' sizes: fruit, kg, mean diameter and calibre classes (the one
computation the summary, the Yield tab, the report and the spreadsheet show)."""

from __future__ import annotations

from collections.abc import Iterable

from ..core.types import TreeResult


def block_yield(results: Iterable[TreeResult]) -> dict | None:
    """The block's yield over the trees that have sizes (None where none has): trees, fruit, kg, the
    mean diameter weighted by the fruit sized, and the fruit per calibre class with each class's share.
    The one computation the summary, the Yield tab, the report and the spreadsheet show."""
    sized = [r for r in results if r.kg is not None]
    if not sized:
        return None
    classes: dict[str, int] = {}
    for r in sized:
        for name, n in r.calibres.items():
            classes[name] = classes.get(name, 0) + n
    classes = dict(sorted(classes.items(), key=lambda item: calibre_lower_mm(item[0])))
    measured = [(r.mean_diameter_mm, sum(r.calibres.values()) or r.corrected) for r in sized
                if r.mean_diameter_mm is not None]
    weight = sum(n for _, n in measured)
    total = sum(classes.values())
    return {"trees": len(sized), "fruit": sum(r.corrected for r in sized), "kg": round(sum(r.kg for r in sized), 2),
            "mean_diameter_mm": round(sum(d * n for d, n in measured) / weight, 1) if weight else None,
            "calibres": classes,
            "calibre_share_pct": {name: round(100 * n / total, 1) for name, n in classes.items()} if total else {}}


def calibre_lower_mm(name: str) -> float:
    """A calibre class's lower bound: "70-75" -> 70 (the classes' order)."""
    return float(name.split("-")[0])


def harvest_summary(results: list[TreeResult]) -> dict:
    """Sizes and yield of the trees that have them: the block's totals and each tree's."""
    sized = [r for r in results if r.kg is not None]
    return {**(block_yield(sized) or {}),
            "per_tree": {r.tree: {"kg": r.kg, "mean_diameter_mm": r.mean_diameter_mm, "calibres": r.calibres,
                                  "size_source": r.size_source} for r in sized}}
