"""Progress reporting: one callback interface for the CLI (tqdm bars) and the dashboard (widgets).

A long step calls ``report(ProgressEvent(...))`` as it goes. A reporter may raise
:class:`~fruitapp.core.errors.RunCancelled` from the callback to stop a run; finished stages stay cached.
"""

from __future__ import annotations

import time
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



@dataclass(frozen=True)
class StageInfo:
    """What the progress display knows of a pipeline stage (run.stages defines the stages by these names)."""

    name: str
    share: float
    """Its share of a tree's time, measured on rendered 1280x960 day trees counted one after the other
    (docs/BENCHMARKS.md, real time); the estimate of the time left only needs the proportions."""
    words: str
    """What the page says while it runs."""
    behind: bool = False
    """Runs behind the next tree's segmentation in an overlapped count."""


STAGES = (StageInfo("detections", 0.41, "finding fruit"), StageInfo("tracks", 0.04, "following fruit"),
          StageInfo("sfm", 0.53, "building the 3D model", behind=True),
          StageInfo("landmarks", 0.01, "placing fruit in 3D", behind=True),
          StageInfo("fruit", 0.01, "following each fruit in 3D", behind=True))
"""The pipeline's stages in order: the one list of their names."""
STAGE_NAMES = tuple(s.name for s in STAGES)
STAGE_SHARE = {s.name: s.share for s in STAGES}
SFM_CHUNKS_TASK = "sfm chunks"
"""The progress task of a long pass's SfM in chunks, part of the sfm stage."""


def clock_text(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else \
        f"{seconds // 60}:{seconds % 60:02d}"


class RunClock:
    """Elapsed time and an estimate of the time left, from a run's progress events: the trees done,
    and within each tree under way the stages done weighted by :data:`STAGE_SHARE`. Two trees can
    be under way at once (an overlapped count: one tree's SfM beside the next one's segmentation);
    trees finish in the order they started."""

    def __init__(self, now=None):
        self._now = now or time.monotonic
        self.start = self._now()
        self.trees_total = 1
        self.trees_done = 0
        self._stage_done: dict[str | None, dict[str, float]] = {}  # tree under way -> stage -> fraction

    def update(self, event: ProgressEvent) -> None:
        if event.task == "trees":
            self.trees_total = max(event.total or 1, 1)
            for tree in list(self._stage_done)[:max(event.done - self.trees_done, 0)]:
                del self._stage_done[tree]  # the oldest trees under way are the ones that finished
            self.trees_done = event.done
        elif event.task in STAGE_SHARE and event.fraction is not None:
            self._stage_done.setdefault(event.tree, {})[event.task] = event.fraction

    def fraction(self) -> float:
        within = sum(min(sum(STAGE_SHARE[s] * f for s, f in stages.items()), 1.0)
                     for stages in self._stage_done.values())
        return min(1.0, (self.trees_done + within) / self.trees_total)

    def elapsed(self) -> float:
        return self._now() - self.start

    def remaining(self) -> float | None:
        """Seconds left, or None until there is enough done to say (5% and 3 s)."""
        f, elapsed = self.fraction(), self.elapsed()
        if f < 0.05 or elapsed < 3:
            return None
        return elapsed * (1 - f) / f

    def text(self) -> str:
        left = self.remaining()
        estimate = "estimating the time left" if left is None else f"about {clock_text(left)} left"
        return f"{clock_text(self.elapsed())} elapsed, {estimate}"
