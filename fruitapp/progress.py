"""Progress reporting: one callback interface for the CLI (tqdm bars) and the dashboard (widgets).

A long step calls ``report(ProgressEvent(...))`` as it goes. A reporter may raise
:class:`~fruitapp.errors.RunCancelled` from the callback to stop a run; finished stages stay cached.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Protocol, TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")


@dataclass(frozen=True)
class ProgressEvent:
    """``done`` of ``total`` units of ``task`` (e.g. frames of ``detections`` for tree ``t03``)."""

    task: str
    """``trees`` for the outer loop, otherwise the stage name."""
    done: int
    total: int | None
    tree: str | None = None
    unit: str = "it"
    message: str = ""

    @property
    def fraction(self) -> float | None:
        if not self.total:
            return None
        return min(1.0, self.done / self.total)


class ProgressCallback(Protocol):
    def __call__(self, event: ProgressEvent) -> None: ...


def no_progress(event: ProgressEvent) -> None:
    """The silent reporter."""


class TqdmProgress:
    """Draws one tqdm bar per task; the bar of a task restarts when its tree changes."""

    def __init__(self, disable: bool = False):
        self.disable = disable
        self._bars: dict[str, tuple[str | None, tqdm]] = {}

    def __call__(self, event: ProgressEvent) -> None:
        current = self._bars.get(event.task)
        if current is None or current[0] != event.tree or (event.done == 0 and current[1].n > 0):
            if current is not None:
                current[1].close()
            label = event.task if event.tree is None else f"{event.tree} {event.task}"
            bar = tqdm(total=event.total, desc=label, unit=event.unit, disable=self.disable,
                       leave=event.task == "trees", dynamic_ncols=True)
            self._bars[event.task] = (event.tree, bar)
            current = self._bars[event.task]
        bar = current[1]
        if event.total is not None and bar.total != event.total:
            bar.total = event.total
        bar.update(event.done - bar.n)
        if event.message:
            bar.set_postfix_str(event.message, refresh=False)
        if event.total is not None and event.done >= event.total and event.task != "trees":
            bar.close()
            del self._bars[event.task]

    def close(self) -> None:
        for _, bar in self._bars.values():
            bar.close()
        self._bars.clear()


def iterate(items: Iterable[T], report: ProgressCallback, task: str, total: int | None = None,
            tree: str | None = None, unit: str = "it") -> Iterator[T]:
    """Yield ``items`` while reporting progress before the first and after each item."""
    if total is None:
        try:
            total = len(items)  # type: ignore[arg-type]
        except TypeError:
            total = None
    report(ProgressEvent(task=task, done=0, total=total, tree=tree, unit=unit))
    for done, item in enumerate(items, start=1):
        yield item
        report(ProgressEvent(task=task, done=done, total=total, tree=tree, unit=unit))

