"""``run.json``: which dataset and trees a run counted, and what binds it to that dataset."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..core.errors import RunFolderError
from ..core.schema import load
from ..inputs.fingerprint import SIDE_TABLES, SequenceFingerprint


@dataclass(frozen=True)
class RunInfo:
    """``run.json``: which dataset and trees a run counted, with the ground truth it had then."""

    dataset: str
    """The dataset folder's absolute path."""
    trees: tuple[str, ...]
    """The sequences counted: a tree each, or a row (whose trees are in ``rows``)."""
    ground_truth: dict[str, int] = field(default_factory=dict)
    fruitapp_version: str = __version__
    rows: dict[str, tuple[tuple[str, int, int], ...]] = field(default_factory=dict)
    """Row -> its trees as (tree, first frame, last frame), from its trees.csv when counted."""
    inputs: dict[str, SequenceFingerprint] = field(default_factory=dict)
    """Each counted sequence's fingerprint (its frame files, camera, spans): what binds the run to its
    dataset. Empty in run folders written before it was kept."""
    tables: dict[str, str] = field(default_factory=dict)
    """The dataset's side tables (``fingerprint.table_fingerprints``) at the count."""

    def to_dict(self) -> dict[str, Any]:
        return {"dataset": self.dataset, "trees": list(self.trees), "ground_truth": dict(self.ground_truth),
                "fruitapp_version": self.fruitapp_version,
                **({"rows": {row: [list(s) for s in spans] for row, spans in self.rows.items()}} if self.rows else {}),
                **({"inputs": {unit: dataclasses.asdict(f) for unit, f in self.inputs.items()}} if self.inputs else {}),
                **({"tables": dict(self.tables)} if self.tables else {})}

    def row_trees(self) -> dict[str, list[str]]:
        """Each row's trees, in their order along it."""
        return {row: [s[0] for s in spans] for row, spans in self.rows.items()}

    def counted_trees(self) -> list[str]:
        """Every tree counted, a row's in its place."""
        return [tree for unit in self.trees for tree in ([s[0] for s in self.rows[unit]] if unit in self.rows else [unit])]

    @classmethod
    def from_dict(cls, data: Any, where: Path) -> RunInfo:
        """Checked: a damaged run.json is a RunFolderError naming it, never a KeyError later."""
        def bad(why: str) -> RunFolderError:
            return RunFolderError(f"{where}: damaged run file ({why}); count the dataset again into a new --out")

        if not isinstance(data, dict):
            raise bad("not a JSON object")
        info = load(cls, data, error=bad)
        if not info.dataset:
            raise bad("no dataset path")
        if not Path(info.dataset).is_absolute():  # a count writes it resolved: a relative one is made up
            raise bad(f"the dataset path {info.dataset[:80]!r} is not absolute")
        if not all(info.trees):
            raise bad("trees must be a list of names")
        if not all(0 <= v < 2 ** 53 for v in info.ground_truth.values()):
            raise bad("ground_truth must map trees to counts")
        if not all(r in info.trees and spans and all(s[0] and s[1] >= 0 and s[2] >= 0 for s in spans)
                   for r, spans in info.rows.items()):
            raise bad("rows must map counted rows to lists of [tree, first frame, last frame]")
        if info.inputs and set(info.inputs) != set(info.trees):
            raise bad("inputs must fingerprint every counted tree and nothing else")
        if not set(info.tables) <= set(SIDE_TABLES):
            raise bad(f"tables may name only {', '.join(SIDE_TABLES)}")
        return info
