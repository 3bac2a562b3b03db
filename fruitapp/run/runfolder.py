"""The run folder: every output of ``fruitapp count`` and the cache that makes re-runs cheap.

Layout::

    RUN/
      run.json                 the dataset and trees counted (RunInfo)
      config.json              the PipelineConfig of the last run
      counts.csv               one row per tree
      summary.json             L1, error mean and std (%), before and after correction
      report.html              written by the dashboard's export
      history.json             the last counts: totals, when, the config each ran with
      .lock                    held while a run writes here
      trees/<tree>/
        <stage>.npz | <stage>/ the cached output of a stage (detections, tracks, sfm, landmarks)
        <stage>.done.json      written last: the fingerprint the output was made with

:class:`RunFolder` is the one place that knows these names: the pipeline, the session, batch runs,
the CLI and the dashboard read and write them through it. Every file is written atomically
(``atomic.py``). A stage's ``.done.json`` marker is renamed in only after its output, so an output
without a matching marker is never trusted.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import stat
import time
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

from ..core.atomic import atomic_write_json, atomic_write_text, remove_stale_temporaries
from ..core.config import PipelineConfig
from ..core.errors import FruitappError, InputError, RunFolderError
from ..core.files import inside, is_regular, open_lock, read_text
from ..core.types import TreeResult
from ..inputs.datasets import check_tree_name
from ..metrics.counts import error_pct, summarize
from ..metrics.tables import counts_csv_text, read_counts, row_totals
from .runinfo import RunInfo

TREES_DIR = "trees"
RUN_INFO = "run.json"
CONFIG = "config.json"
COUNTS = "counts.csv"
SUMMARY = "summary.json"
REPORT = "report.html"
LOCK = ".lock"
HISTORY = "history.json"
HISTORY_LENGTH = 20
PAGE = "page.json"
"""What the dashboard's user set for this run: the rules, the yield settings, the tree and tab shown."""
"""The counts kept in history.json: what each of the last counts gave, and with what settings."""


class StageFile(Protocol):
    """What the run folder needs to know of a pipeline stage to find and read its cached output."""

    name: str
    suffix: str
    load: Callable[[Path], Any]


class LazyOutputs(Mapping[str, Any]):
    """One tree's stage outputs, each read from the cache the first time something reads it; a
    damaged cache file is a RunFolderError that names it."""

    def __init__(self) -> None:
        self._values: dict[str, Any] = {}
        self._loaders: dict[str, Callable[[], Any]] = {}

    def set_loader(self, name: str, loader: Callable[[], Any]) -> None:
        self._values.pop(name, None)
        self._loaders[name] = loader

    def set(self, name: str, value: Any) -> None:
        self._values[name] = value

    def in_memory(self, name: str) -> Any | None:
        """The output if it is already in memory (computed or read), else None: nothing is read."""
        return self._values.get(name)

    def __getitem__(self, name: str) -> Any:
        if name not in self._values:
            self._values[name] = self._loaders[name]()
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter({**self._loaders, **self._values})

    def __len__(self) -> int:
        return len({**self._loaders, **self._values})


def load_cached(stage: StageFile, path: Path) -> Any:
    """``stage.load(path)``, with a damaged file (truncated, foreign, wrong arrays) as a RunFolderError;
    a pipe or a device in a file's place is one too, refused before it is read (it would block or never end)."""
    if not (path.is_dir() if stage.suffix == "" else is_regular(path)):
        raise RunFolderError(f"{path}: the cached {stage.name} is not a regular {'folder' if stage.suffix == '' else 'file'}; "
                             "run `fruitapp count --force` on this tree to rebuild it")
    try:
        return stage.load(path)
    except FruitappError:
        raise
    except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as exc:
        raise RunFolderError(f"{path}: damaged cached {stage.name} ({type(exc).__name__}: {exc}); "
                             "run `fruitapp count --force` on this tree to rebuild it") from None


def _run_file(root: Path, path: Path) -> Path:
    """``path``, checked to stay in the run folder ``root`` (core.files: no link followed out of it)."""
    return inside(root, path, lambda why: RunFolderError(f"{path}: {why}"))


KEPT_DIR = "kept"
KEPT_PER_STAGE = 3
"""Outputs of other settings kept per stage and tree: a few models or speeds to switch between."""


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


class TreeCache:
    """The cached stage outputs of one tree, each valid only for the fingerprint it was made with."""

    def __init__(self, folder: Path, root: Path | None = None):
        self.folder = Path(folder)
        self.root = Path(root) if root is not None else self.folder
        """The run folder: no path of this cache may lead out of it."""
        _run_file(self.root, self.folder)

    def path(self, stage: str, suffix: str = ".npz") -> Path:
        """Where ``stage``'s output lives (``suffix=""`` for a folder)."""
        return _run_file(self.root, self.folder / f"{stage}{suffix}")

    def _marker(self, stage: str) -> Path:
        return _run_file(self.root, self.folder / f"{stage}.done.json")

    def record(self, stage: str) -> dict[str, Any] | None:
        """The marker of a finished stage (fingerprint, time, seconds, info), or None."""
        marker = self._marker(stage)
        if not marker.exists():
            return None
        try:
            record = json.loads(read_text(marker, lambda why: RunFolderError(f"{marker}: {why}"), limit=1 << 20))
        except (json.JSONDecodeError, RecursionError, RunFolderError):
            return None  # damaged: the stage runs again
        return record if isinstance(record, dict) else None

    def is_fresh(self, stage: str, fingerprint: str, output: Path) -> bool:
        record = self.record(stage)
        return record is not None and record.get("fingerprint") == fingerprint and output.exists()

    def mark_done(self, stage: str, fingerprint: str, seconds: float) -> None:
        atomic_write_json(self._marker(stage), {
            "stage": stage, "fingerprint": fingerprint, "seconds": round(seconds, 3),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }, self.root)

    def invalidate(self, stage: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            self._marker(stage).unlink()

    # -- outputs of other settings, kept so that switching back is instant ---------------------------

    def _kept(self, stage: str, fingerprint: str, suffix: str) -> tuple[Path, Path]:
        folder = _run_file(self.root, self.folder / KEPT_DIR)
        return folder / f"{stage}-{fingerprint}{suffix}", folder / f"{stage}-{fingerprint}.done.json"

    def keep(self, stage: str, suffix: str, replacing: str | None = None) -> None:
        """Move the stage's finished output aside (under ``kept/``, named by its fingerprint) before
        another fingerprint's replaces it: counting with another model and back reuses it. At most
        :data:`KEPT_PER_STAGE` are kept per stage, the oldest dropped."""
        record, output = self.record(stage), self.path(stage, suffix)
        if (record is None or not isinstance(record.get("fingerprint"), str) or record["fingerprint"] == replacing
                or not output.exists()):
            return  # nothing finished, or the same setting computed again (--force, a damaged file)
        kept_output, kept_marker = self._kept(stage, record["fingerprint"], suffix)
        kept_output.parent.mkdir(exist_ok=True)
        if kept_output.exists():
            _remove(kept_output)
        os.replace(output, kept_output)
        os.replace(self._marker(stage), kept_marker)
        older = sorted(kept_output.parent.glob(f"{stage}-*.done.json"), key=lambda p: p.stat().st_mtime_ns)
        for marker in older[:-KEPT_PER_STAGE]:
            _remove(marker.with_name(marker.name.removesuffix(".done.json") + suffix))
            marker.unlink()

    def restore(self, stage: str, fingerprint: str, suffix: str) -> bool:
        """Bring back the output kept for ``fingerprint`` (the current one kept in its stead); False
        when none was kept."""
        kept_output, kept_marker = self._kept(stage, fingerprint, suffix)
        if not (kept_output.exists() and kept_marker.is_file()):
            return False
        self.keep(stage, suffix)
        output = self.path(stage, suffix)
        if output.exists():
            _remove(output)
        os.replace(kept_output, output)
        os.replace(kept_marker, self._marker(stage))
        return True


def _holder(handle: Any) -> str:
    """What a held lock file says of its holder ("pid N"), kept short and printable."""
    handle.seek(0)
    text = handle.read(64).strip()
    return text if text and text.isprintable() else "another process"


class RunFolder:
    """A run's folder. Use :meth:`lock` around anything that writes to it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"{self.path}: exists and is not a folder")
        self._lock_file: Any = None

    @property
    def info_path(self) -> Path:
        return self.path / RUN_INFO

    @property
    def config_path(self) -> Path:
        return self.path / CONFIG

    @property
    def counts_path(self) -> Path:
        return self.path / COUNTS

    @property
    def summary_path(self) -> Path:
        return self.path / SUMMARY

    @property
    def report_path(self) -> Path:
        return self.path / REPORT

    def tree(self, name: str) -> TreeCache:
        try:
            check_tree_name(name, self.info_path)
        except InputError as exc:
            raise RunFolderError(str(exc)) from None
        return TreeCache(self.path / TREES_DIR / name, self.path)

    def _read(self, path: Path, what: str) -> str:
        """A run file's text: a regular file inside the run folder, of a sane size."""
        return read_text(_run_file(self.path, path), lambda why: RunFolderError(f"{path}: cannot read the {what} ({why})"))

    # -- the run's own files ------------------------------------------------------------------------

    def start(self, info: RunInfo, config: PipelineConfig) -> None:
        """A run begins (under :meth:`lock`): its config and which trees it counts."""
        self.write_config(config)
        self.write_info(info)

    def write_info(self, info: RunInfo) -> None:
        atomic_write_json(self.info_path, info.to_dict(), self.path)

    def read_info(self) -> RunInfo:
        if not (self.info_path.exists() or self.info_path.is_symlink()):
            holder = self.writer()
            if holder is not None:
                raise self.busy(holder, f"no {RUN_INFO} yet", "wait for it to finish")
            raise RunFolderError(f"{self.path}: not a run folder (no {RUN_INFO}); run `fruitapp count` first")
        text = self._read(self.info_path, "run file")
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise RunFolderError(f"{self.info_path}: damaged run file (not JSON: {getattr(exc, 'msg', 'nested too deeply')}); "
                                 "count the dataset again into a new --out") from None
        return RunInfo.from_dict(data, self.info_path)

    def is_run(self) -> bool:
        return self.info_path.is_file()

    def read_config(self, default: PipelineConfig | None = None) -> PipelineConfig:
        """The run's config.json; ``default`` when there is none yet (an error when there is none and no default)."""
        if default is not None and not self.config_path.is_file():
            return default
        return PipelineConfig.from_json(_run_file(self.path, self.config_path))

    def write_config(self, config: PipelineConfig) -> None:
        atomic_write_text(self.config_path, config.to_json(), self.path)

    def write_counts(self, results: Sequence[TreeResult], failed: Mapping[str, str] | None = None, *,
                     config: PipelineConfig | None = None, info: RunInfo | None = None) -> None:
        """counts.csv and summary.json (with the trees that failed, if any), each atomically. ``config``
        and ``info``: the run's, where the caller holds them (else read from config.json and run.json)."""
        summary = summarize(list(results))
        if failed:
            summary["failed_trees"] = dict(failed)
        try:
            rules = (config or self.read_config()).correct if config or self.config_path.is_file() else None
        except FruitappError:  # a damaged config.json: the counts still go out, without their rules
            rules = None
        try:
            rows = (info or self.read_info()).row_trees()
        except FruitappError:
            rows = {}
        if rows:
            summary["rows"] = {row: {"trees": trees, "uncorrected": total.uncorrected, "corrected": total.corrected,
                                     "ground_truth": total.ground_truth,
                                     "error_pct": None if (e := error_pct(total.corrected, total.ground_truth)) is None
                                     else round(e, 2)}
                               for row, trees in rows.items()
                               if (total := row_totals(results, {row: trees}).get(row)) is not None}
        atomic_write_text(self.counts_path, counts_csv_text(results, rules, rows), self.path)
        atomic_write_json(self.summary_path, summary, self.path)

    def record_count(self, results: Sequence[TreeResult], config: PipelineConfig, model_sha256: str = "") -> None:
        """Add a finished count to ``history.json`` (its totals, when, the whole config): the page says
        what made its numbers and how they changed since the count before."""
        entry = {"finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "trees": len(results),
                 "corrected": sum(r.corrected for r in results), "uncorrected": sum(r.uncorrected for r in results),
                 "config": config.to_dict(), **({"model_sha256": model_sha256} if model_sha256 else {})}
        atomic_write_json(self.path / HISTORY, [*self.read_history()[-(HISTORY_LENGTH - 1):], entry], self.path)

    def note_baseline(self, total: int) -> None:
        """Add to the latest count the total the count before gave at its rules (the page knew it when
        the count started): the page then compares like with like."""
        history = self.read_history()
        if history:
            history[-1]["before_at_these_rules"] = int(total)
            atomic_write_json(self.path / HISTORY, history, self.path)

    def read_history(self) -> list[dict[str, Any]]:
        """The counts recorded by :meth:`record_count`, oldest first; a damaged history is an empty one."""
        path = self.path / HISTORY
        if not path.exists():
            return []
        try:
            history = json.loads(self._read(path, "count history"))
        except (RunFolderError, json.JSONDecodeError, RecursionError):
            return []
        return [e for e in history if isinstance(e, dict)] if isinstance(history, list) else []

    def write_page(self, state: dict[str, Any]) -> None:
        """Keep what the page's user set (rules, tree, tab) with the run, through the one safe writer."""
        atomic_write_json(self.path / PAGE, state, self.path)

    def read_page(self) -> dict[str, Any]:
        """What :meth:`write_page` kept; empty when there is none or it is damaged (the page then starts
        from the run's own rules)."""
        path = self.path / PAGE
        if not path.exists():
            return {}
        try:
            state = json.loads(self._read(path, "page settings"))
        except (RunFolderError, json.JSONDecodeError, RecursionError):
            return {}
        return state if isinstance(state, dict) else {}

    def read_counts(self) -> list[TreeResult]:
        return read_counts(_run_file(self.path, self.counts_path))

    def read_summary(self) -> dict[str, Any]:
        try:
            summary = json.loads(self._read(self.summary_path, "summary"))
        except (json.JSONDecodeError, RecursionError) as exc:
            raise RunFolderError(f"{self.summary_path}: cannot read the summary ({exc})") from None
        if not isinstance(summary, dict):
            raise RunFolderError(f"{self.summary_path}: damaged summary (not a JSON object)")
        return summary

    def cached_outputs(self, tree: str, stages: Sequence[StageFile]) -> LazyOutputs | str:
        """The tree's cached outputs (read lazily), or the name of the first stage it lacks."""
        cache = self.tree(tree)
        outputs = LazyOutputs()
        for stage in stages:
            path = cache.path(stage.name, stage.suffix)
            if cache.record(stage.name) is None or not path.exists():
                return stage.name
            outputs.set_loader(stage.name, lambda s=stage, p=path: load_cached(s, p))
        return outputs

    def busy(self, holder: str, why: str = "", advice: str = "wait for it or choose another --out") -> RunFolderError:
        """The one error for a run folder another run is writing (``holder``: "pid N", from its lock)."""
        return RunFolderError(f"{self.path}: another fruitapp run is writing this run folder ({holder})"
                              f"{': ' + why if why else ''}; {advice}")

    def writer(self) -> str | None:
        """Who holds this run folder's lock now ("pid N"), None when no other process does: a reader
        that finds a stage missing says a count is under way instead of "run fruitapp count"."""
        try:
            fd = os.open(self.path / LOCK, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError:
            return None
        with os.fdopen(fd) as handle:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                return None
            try:
                fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    return None
                holder = _holder(handle)
                return None if holder == f"pid {os.getpid()}" else holder  # this process's own lock
            fcntl.flock(handle, fcntl.LOCK_UN)
        return None

    @contextlib.contextmanager
    def lock(self) -> Iterator[RunFolder]:
        """Hold the run's lock; a second writer gets a RunFolderError instead of interleaving."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            _run_file(self.path, self.path / LOCK)
            handle = os.fdopen(open_lock(self.path / LOCK, lambda why: RunFolderError(f"{self.path}: {why}")), "r+")
        except OSError as exc:
            raise RunFolderError(f"{self.path}: cannot write the run folder here ({exc.strerror or exc}); "
                                 "choose another --out") from None
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _holder(handle)
            handle.close()
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise self.busy(holder) from None
            raise
        try:
            handle.seek(0)
            handle.truncate()
            handle.write(f"pid {os.getpid()}")
            handle.flush()
            remove_stale_temporaries(self.path)
            yield self
        finally:
            handle.seek(0)
            handle.truncate()
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
