"""The run folder: every output of ``fruitapp count`` and the cache that makes re-runs cheap.

Layout::

    RUN/
      config.json              the PipelineConfig of the last run
      counts.csv               one row per tree
      summary.json             L1, error mean and std (%), before and after correction
      .lock                    held while a run writes here
      trees/<tree>/
        <stage>.npz | <stage>/ the cached output of a stage (detections, tracks, sfm, landmarks)
        <stage>.done.json      written last: the fingerprint the output was made with

Every file is written to a temporary name in the same folder and renamed into place, so a killed
run leaves either the old file or the new one, never half of one. A stage's ``.done.json`` marker
is renamed in only after its output, so an output without a matching marker is never trusted.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RunFolderError

TMP_MARK = ".tmp-"
TREES_DIR = "trees"
# mkstemp makes files readable by their owner only; results are meant to be shared like any file.
FILE_MODE = 0o644


def _tmp_name(path: Path) -> str:
    return f"{TMP_MARK}{path.name}-"


@contextlib.contextmanager
def _atomic_file(path: Path) -> Iterator[Any]:
    """A binary file that replaces ``path`` (fsync'd, renamed into place) only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_name(path), dir=path.parent)
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    with _atomic_file(path) as f:
        f.write(data)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, ensure_ascii=False) + "\n")


def atomic_save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez_compressed`` through a temporary file; loading never needs pickle."""
    with _atomic_file(path) as f:
        np.savez_compressed(f, **arrays)


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


@contextlib.contextmanager
def atomic_directory(path: Path) -> Iterator[Path]:
    """Fill a temporary folder, then swap it in for ``path`` (for multi-file outputs like an SfM model)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=_tmp_name(path), dir=path.parent))
    try:
        yield tmp
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=_tmp_name(path) + "old-", dir=path.parent))
            os.replace(path, old / "x")
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def remove_stale_temporaries(folder: Path) -> int:
    """Delete temporaries left by a killed run (only names this module makes); returns how many."""
    removed = 0
    if not folder.is_dir():
        return 0
    for p in folder.rglob(f"{TMP_MARK}*"):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        removed += 1
    return removed


class TreeCache:
    """The cached stage outputs of one tree, each valid only for the fingerprint it was made with."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)

    def path(self, stage: str, suffix: str = ".npz") -> Path:
        """Where ``stage``'s output lives (``suffix=""`` for a folder)."""
        return self.folder / f"{stage}{suffix}"

    def _marker(self, stage: str) -> Path:
        return self.folder / f"{stage}.done.json"

    def record(self, stage: str) -> dict[str, Any] | None:
        """The marker of a finished stage (fingerprint, time, seconds, info), or None."""
        try:
            return json.loads(self._marker(stage).read_text(encoding="utf-8"))
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def is_fresh(self, stage: str, fingerprint: str, output: Path) -> bool:
        record = self.record(stage)
        return record is not None and record.get("fingerprint") == fingerprint and output.exists()

    def mark_done(self, stage: str, fingerprint: str, seconds: float, info: dict[str, Any] | None = None) -> None:
        atomic_write_json(self._marker(stage), {
            "stage": stage, "fingerprint": fingerprint, "seconds": round(seconds, 3),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "info": info or {},
        })

    def invalidate(self, stage: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            self._marker(stage).unlink()


class RunFolder:
    """A run's folder. Use :meth:`lock` around anything that writes to it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"{self.path}: exists and is not a folder")
        self._lock_file: Any = None

    @property
    def config_path(self) -> Path:
        return self.path / "config.json"

    @property
    def counts_path(self) -> Path:
        return self.path / "counts.csv"

    @property
    def summary_path(self) -> Path:
        return self.path / "summary.json"

    def tree(self, name: str) -> TreeCache:
        if not name or name in (".", "..") or "/" in name or "\\" in name:
            raise RunFolderError(f"{name!r} cannot be used as a tree folder name")
        return TreeCache(self.path / TREES_DIR / name)

    def exists(self) -> bool:
        return self.config_path.is_file()

    @contextlib.contextmanager
    def lock(self) -> Iterator[RunFolder]:
        """Hold the run's lock; a second writer gets a RunFolderError instead of interleaving."""
        self.path.mkdir(parents=True, exist_ok=True)
        handle = open(self.path / ".lock", "a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            handle.close()
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise RunFolderError(f"{self.path}: another fruitapp run is writing this run folder "
                                     f"({holder}); wait for it or choose another --out") from None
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
