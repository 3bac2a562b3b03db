"""The one writer of every file fruitapp makes: whole or not at all, and only where it should.

A file is written to a fresh temporary name in the same folder (created exclusively, so a link
planted under a predictable name is never followed), fsync'd, then renamed into place (a rename
replaces a link at the target, never the file it names). With ``root`` (a run folder, a dataset),
the folder written into must really be inside it, every link on the way resolved, checked just
before the temporary file is made: an ``exports/`` or ``trees/<tree>`` linked elsewhere is an error.

A killed process leaves either the old file or the new one, never half of one; its temporaries
(names starting with ``TMP_MARK``) are removed by the next run that takes the run folder's lock.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import stat
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .errors import WriteError
from .files import check_npz, inside

TMP_MARK = ".tmp-"
# mkstemp makes files readable by their owner only; results are meant to be shared like any file.
FILE_MODE = 0o644


def _tmp_name(path: Path) -> str:
    return f"{TMP_MARK}{path.name}-"


def _refuse_outside(root: Path, path: Path) -> None:
    def error(why: str) -> WriteError:
        return WriteError(path, OSError(errno.EPERM, f"not written: the folder {why}"))

    inside(root, path.parent, error)


@contextlib.contextmanager
def atomic_writer(path: Path, root: Path | None = None) -> Iterator[Any]:
    """A binary file that replaces ``path`` (fsync'd, renamed into place) only if the block succeeds;
    with ``root``, only when ``path``'s folder is really inside ``root``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if root is not None:
            _refuse_outside(Path(root), path)
        fd, tmp = tempfile.mkstemp(prefix=_tmp_name(path), dir=path.parent)
    except OSError as exc:
        raise WriteError(path, exc) from None
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        if path.is_dir() and not path.is_symlink():
            raise IsADirectoryError(errno.EISDIR, "a folder is in its place")
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, WriteError):
            raise WriteError(path, exc) from None
        raise


def atomic_write_bytes(path: Path, data: bytes, root: Path | None = None) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (see :func:`atomic_writer`)."""
    with atomic_writer(path, root) as f:
        f.write(data)


def atomic_write_text(path: Path, text: str, root: Path | None = None) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), root)


def atomic_write_json(path: Path, obj: Any, root: Path | None = None) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, ensure_ascii=False) + "\n", root)


def atomic_save_npz(path: Path, arrays: dict[str, np.ndarray], root: Path | None = None) -> None:
    """``np.savez_compressed`` through a temporary file; loading never needs pickle."""
    with atomic_writer(path, root) as f:
        np.savez_compressed(f, **arrays)


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an npz file; ValueError (or zipfile.BadZipFile) for one whose declared sizes are
    too large or do not add up (``files.check_npz``), found before any array is unpacked."""
    check_npz(path)
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


def npz_damage(path: Path) -> str | None:
    """Why the npz file at ``path`` cannot be read back whole (its declared sizes, then every member's
    CRC, are checked), or None."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return "not a regular file"
    except OSError as exc:
        return f"{type(exc).__name__}: {exc}"
    try:
        check_npz(path)  # the sizes first: testing an 8 GB member's checksum took 48 s
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (OSError, EOFError, zipfile.BadZipFile, ValueError) as exc:
        return f"{type(exc).__name__}: {exc}"
    return f"member {bad} fails its checksum" if bad else None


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
