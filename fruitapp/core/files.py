"""The one rule for every file fruitapp opens inside a run folder or a dataset.

* No link is followed out of it: a path whose real location (every link on the way resolved) is
  outside its folder is refused, so a ``trees/<tree>`` or a frame linked to ``/etc`` is an error,
  not a place fruitapp reads or writes. Links that stay inside are fine.
* Nothing is written through a link: files are written by rename (``atomic.py``), which replaces a
  link rather than the file it names, and the run's lock is opened without following one.
* Only regular files are read, and only up to a size: a pipe, a device or a socket named like a
  frame or a table is an error that names it, never a read that blocks or never ends.
* A file that unpacks (a cached stage's npz, a model's torch zip) is held to what it declares, read
  from its directory and headers before anything is unpacked (``check_npz``, ``check_torch_file``);
  an image's declared size is ``imagesize``'s.
"""

from __future__ import annotations

import math
import os
import stat
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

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


MAX_NPZ_BYTES = 512 * 1024 * 1024
"""What the arrays of one cached stage may unpack to, all together. A tree's stages hold a few
megabytes per hundred frames; a 4 MB file whose members declared 8.4 GB was read to the end before."""
MAX_NPZ_MEMBERS = 4096


def check_npz(path: Path, limit: int = MAX_NPZ_BYTES) -> None:
    """ValueError (or zipfile.BadZipFile) unless the npz file at ``path`` unpacks to at most ``limit``
    bytes and each member is a .npy array of exactly the bytes its header's shape and dtype declare:
    read from the zip's directory and the arrays' headers alone, before anything is unpacked. (zipfile
    then stops each member at its declared size, and a member that holds more fails its checksum.)"""
    with zipfile.ZipFile(path) as archive:
        members = archive.infolist()
        if len(members) > MAX_NPZ_MEMBERS:
            raise ValueError(f"{len(members)} members, more than the {MAX_NPZ_MEMBERS} a cached stage holds")
        total = sum(m.file_size for m in members)
        if total > limit:
            raise ValueError(f"its arrays unpack to {total:,} bytes, more than the {limit:,} a cached stage may hold")
        for member in members:
            if member.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):  # as numpy writes them
                raise ValueError(f"member {member.filename} is compressed in a way numpy does not write")
            with archive.open(member) as stream:
                version = np.lib.format.read_magic(stream)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(stream)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(stream)
                else:
                    raise ValueError(f"member {member.filename} is a .npy of version {version}, not one numpy "
                                     "writes here")
                declared = math.prod(shape) * dtype.itemsize
                if dtype.hasobject or stream.tell() + declared != member.file_size:
                    raise ValueError(f"member {member.filename} declares {shape} {dtype} ({declared:,} bytes) but "
                                     f"holds {member.file_size - stream.tell():,}")


MAX_MODEL_BYTES = 1024 * 1024 * 1024
"""A model file larger than any network fruitapp builds (the full-width VGG FCN-8s is 540 MB)."""


def check_torch_file(path: Path, error: Error, limit: int = MAX_MODEL_BYTES) -> None:
    """Refuse a ``torch.save`` file that would unpack to more than it holds, before torch reads it:
    torch.save stores each record of its zip as it is, so a compressed record (which may inflate to
    any size) is not one it wrote; nor is a file over ``limit`` bytes."""
    try:
        size = os.stat(path).st_size
        compressed = None
        if size <= limit and zipfile.is_zipfile(path):  # torch's older format holds its storages as they are
            with zipfile.ZipFile(path) as archive:
                compressed = next((m for m in archive.infolist() if m.compress_type != zipfile.ZIP_STORED
                                   or m.file_size != m.compress_size), None)
    except (OSError, zipfile.BadZipFile, ValueError) as exc:
        raise error(f"cannot read it as a torch file ({type(exc).__name__}: {exc})") from None
    if size > limit:
        raise error(f"{size:,} bytes, more than the {limit:,} a model file may hold")
    if compressed is not None:
        raise error(f"its record {compressed.filename} is compressed ({compressed.compress_size:,} bytes that "
                    f"declare {compressed.file_size:,}); torch.save stores every record as it is")
