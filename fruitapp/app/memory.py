"""What the page's user set, kept for the next visit: the dataset opened last (in the runs folder), and
with each run its rules, yield settings, tree and tab (``page.json`` in the run folder, through the one
safe writer). A reload, or a switch to another orchard and back, shows them again and says so."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from ..core.atomic import atomic_write_json
from ..core.config import CorrectConfig, HarvestConfig
from ..core.errors import FruitappError
from ..core.files import read_text
from ..core.schema import load
from ..run.session import LoadedRun, default_runs_dir
from .browse import resolve_inside_roots

LAST_DATASET = "last_dataset.json"
"""In the runs folder: the dataset the page opened last, which a reload opens again."""


class PageMemory:
    def __init__(self, runs_dir: Path | None, roots: list[Path]):
        self.file = (runs_dir or default_runs_dir()) / LAST_DATASET
        self.roots = roots

    def remember_dataset(self, root: Path) -> None:
        try:
            atomic_write_json(self.file, {"dataset": str(root)}, self.file.parent)
        except OSError:  # a read-only runs folder costs the next page its start here, nothing else
            pass

    def last_dataset(self) -> Path | None:
        """The dataset opened last, if it is still a folder under the roots (else None: the first one)."""
        try:
            state = json.loads(read_text(self.file, lambda why: FruitappError(why), limit=1 << 16))
            path = resolve_inside_roots(str(state["dataset"]), self.roots)
        except (FruitappError, OSError, ValueError, KeyError, TypeError):
            return None
        return path if path.is_dir() else None

    @staticmethod
    def restore(loaded: LoadedRun, correct: CorrectConfig, harvest: HarvestConfig
                ) -> tuple[CorrectConfig, HarvestConfig, dict[str, str], str]:
        """The rules, yield settings, tree and tab the run was left with (``correct``/``harvest``: the
        run's own), and a note saying so; a damaged or out-of-range page.json is ignored."""
        state = loaded.run.read_page()
        page = {k: state[k] for k in ("tree", "tab") if isinstance(state.get(k), str)}
        try:
            kept_correct = load(CorrectConfig, state.get("correct", dataclasses.asdict(correct)))
            kept_harvest = load(HarvestConfig, state.get("harvest", dataclasses.asdict(harvest)))
        except (FruitappError, TypeError, ValueError):
            return correct, harvest, page, ""
        if (kept_correct, kept_harvest) == (correct, harvest):
            return correct, harvest, page, ""
        when = str(state.get("saved", ""))[:16].replace("T", " ") or "an earlier visit"
        return kept_correct, kept_harvest, page, f"Rules as you left them on {when}; Reset to defaults brings back the usual ones."

    @staticmethod
    def save(loaded: LoadedRun, correct: CorrectConfig, harvest: HarvestConfig, page: dict[str, str]) -> str:
        """Keep them with the run; why not, in words, when the run folder cannot be written ("" when kept)."""
        state = {"correct": dataclasses.asdict(correct), "harvest": dataclasses.asdict(harvest), **page,
                 "saved": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        try:
            loaded.run.write_page(state)
        except OSError as exc:  # the page still counts; it only cannot keep the rules for next time
            return f"{exc} (the rules set here are not kept for the next visit)"
        return ""
