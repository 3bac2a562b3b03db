"""The one rule for every file fruitapp opens inside a run folder or a dataset.

* No link is followed out of it: a path whose real location (every link on the way resolved) is
  outside its folder is refused, so a ``trees/<tree>`` or a frame linked to ``/etc`` is an error,
  not a place fruitapp reads or writes. Links that stay inside are fine.
* Nothing is written through a link: files are written by rename (``atomic.py``), which replaces a
  link rather than the file it names, and the run's lock is opened without following one.
* Only regular files are read, and only up to a size: a pipe, a device or a socket named like a
  frame or a table is an error that names it, never a read that blocks or never ends.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path

Error = Callable[[str], Exception]
"""Makes the error to raise from a reason (the caller's type, naming the file)."""

MAX_TABLE_BYTES = 64 * 1024 * 1024
"""A CSV or JSON file of ours is small (a line per tree or per fruit); more is not one of ours."""


def present(path: Path) -> bool:
    """Whether something is at ``path``: a file, a folder, a pipe, or a link (even a broken one).
    An optional input that is present is read (and refused if it is not a regular file), never skipped."""
    return path.exists() or path.is_symlink()


def inside(root: Path, path: Path, error: Error) -> Path:
    """``path`` itself, once its real location is checked to be ``root`` or under it."""
    real_root = Path(os.path.realpath(root))
    real = Path(os.path.realpath(path))
    if real != real_root and real_root not in real.parents:
        raise error(f"links out of {root} (to {real}); fruitapp follows no link out of a dataset or run folder")
    return path


def read_bytes(path: Path, error: Error, *, limit: int = MAX_TABLE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise error(f"cannot read the file ({exc.strerror or exc})") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise error("not a regular file (a pipe, a device, a socket or a folder)")
    if info.st_size > limit:
        os.close(fd)
        raise error(f"{info.st_size:,} bytes, more than the {limit:,} such a file may hold")
    with os.fdopen(fd, "rb") as handle:
        data = handle.read(limit + 1)
    if len(data) > limit:  # grew while read
        raise error(f"more than the {limit:,} bytes such a file may hold")
    return data


def read_text(path: Path, error: Error, *, limit: int = MAX_TABLE_BYTES, encoding: str = "utf-8") -> str:
    """A regular text file's text (``utf-8-sig`` drops a spreadsheet's byte-order mark)."""
    try:
        return read_bytes(path, error, limit=limit).decode(encoding)
    except UnicodeDecodeError:
        raise error("not UTF-8 text") from None


def is_regular(path: Path) -> bool:
    """A regular file (following links), without opening it: a pipe or device is not."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return False


def open_lock(path: Path, error: Error) -> int:
    """A lock file's descriptor, opened for writing without following a link (O_NOFOLLOW), refused
    unless it is a regular file: the lock is truncated, so a lock linked to a file would empty it."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o644)
    except OSError:
        if path.is_symlink():
            raise error(f"{path.name} is a link; a run folder's lock must be its own file (delete the link)") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise error(f"{path.name} is not a regular file; delete it")
    return fd
