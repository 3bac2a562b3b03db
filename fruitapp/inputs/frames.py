"""Frames of a sequence: image folders and videos streamed one frame at a time, with the checks that
keep a bad frame from becoming a traceback or a memory blow-up (unreadable files skipped and listed,
a video cut short noted, frames over ``MAX_FRAME_PIXELS`` refused before they are decoded, and a
video whose frames change size refused). Every image fruitapp decodes (frames, detect's photos,
labelled images, label masks) goes through :func:`read_image` and its size rule."""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..core.errors import InputError
from ..core.files import is_regular, present, read_bytes
from ..core.imagesize import Declared, UnknownSize, declared_size, declared_size_of_file
from .videosize import coded_sizes

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"})
VIDEO_SUFFIXES = frozenset({".mp4", ".avi", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg", ".webm"})
MAX_FRAME_PIXELS = 40_000_000
"""Larger frames (8K video is 33 MP) are refused before they are decoded: a 12000x9000 frame took
4.8 GB resident through the pipeline, and segmentation shrinks frames to 1280 px anyway. The size is
the one the file's header declares (``core.imagesize``, by its first bytes, whatever its suffix); a
file whose size cannot be read there is not decoded."""
MAX_IMAGE_FILE_BYTES = 512 * 1024 * 1024
"""An image file larger than any ``MAX_FRAME_PIXELS`` frame needs (uncompressed 16-bit RGBA: 320 MB)."""


def natural_key(name: str) -> tuple[tuple, str]:
    """Sort key under which ``frame2`` < ``frame10`` (digit runs compare as numbers)."""
    parts = [p for p in re.split(r"(\d+)", name) if p]
    # Case and leading zeros only break ties, so "F3" sorts between "f2" and "f10".
    return tuple((0, int(p)) if p.isdigit() else (1, p.casefold()) for p in parts), name


@dataclass(frozen=True)
class Frame:
    """One decoded frame: ``image`` is ``(H, W, 3)`` uint8 BGR (OpenCV's order), ``(H, W)`` grey where asked."""

    index: int
    """Position in the (stepped) sequence, 0-based."""
    name: str
    """File name for image folders, ``frame_000123`` (source frame number) for videos."""
    image: np.ndarray


class FrameSource:
    """Streams the frames of a sequence; ``len()`` and ``names`` are known without decoding."""

    path: Path
    names: tuple[str, ...]
    skipped: tuple[str, ...] | list[str] = ()
    """Frames that could not be decoded (image folders skip them; a video stops at the first)."""

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError

    def signature(self) -> list:
        """What identifies the input for caching: names, sizes and modification times."""
        raise NotImplementedError  # pragma: no cover - abstract

    def first_frame(self) -> Frame:
        for frame in self:
            return frame
        raise InputError("the sequence has no frames", self.path)

    def frames_at(self, indices: Iterable[int]) -> list[Frame]:
        """The decodable frames among these positions (0-based, after the step), in one pass."""
        return list(self.iter_at(indices))

    def iter_at(self, indices: Iterable[int], grey: bool = False) -> Iterator[Frame]:
        """:meth:`frames_at` one frame at a time (a long video's frames are not all held at once);
        ``grey``: ``(H, W)`` images (an image folder decodes them so, in half the time)."""
        wanted = set(indices)
        if not wanted:
            return
        last = max(wanted)
        for position, frame in enumerate(self):
            if position in wanted:
                yield Frame(frame.index, frame.name, cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)) if grey else frame
            if position >= last:
                break

    def frame(self, index: int) -> Frame:
        """The ``index``-th frame (0-based, after the step)."""
        if not 0 <= index < len(self):
            raise InputError(f"frame {index} out of range (0..{len(self) - 1})", self.path)
        for frame in self:
            if frame.index == index:
                return frame
        raise InputError(f"frame {index} could not be decoded", self.path)


def read_image(path: Path, flags: int = cv2.IMREAD_COLOR, what: str = "image") -> np.ndarray:
    """Decode an image file (``(H, W, 3)`` uint8 BGR by default); an InputError names a missing or
    unreadable file. ``flags`` are OpenCV's (e.g. ``cv2.IMREAD_GRAYSCALE`` for masks). The size its
    header declares (``core.imagesize``) is checked first: nothing above ``MAX_FRAME_PIXELS``, and
    nothing whose size cannot be known, is decoded."""
    data = np.frombuffer(read_bytes(path, lambda why: InputError(f"cannot read {what}: {why}", path),
                                    limit=MAX_IMAGE_FILE_BYTES), dtype=np.uint8)
    declared = _checked(lambda: declared_size(data), path, what)
    # imdecode over imread: works with any characters in the path and reports unreadable files.
    try:
        image = cv2.imdecode(data, flags)
    except cv2.error:  # OpenCV raises for some headers it refuses (a zero height), returns None for others
        image = None
    if image is None:
        raise InputError(f"not a readable {what} (its {declared.format} data does not decode)", path)
    if image.shape[0] * image.shape[1] > MAX_FRAME_PIXELS:  # a header that said less than the decoder found
        _check_pixels(Declared(declared.format, image.shape[1], image.shape[0]), path, what)
    return image


def image_size(path: Path, what: str = "image") -> tuple[int, int]:
    """``(width, height)`` from the file's header alone; the InputError of :func:`read_image` for a
    file it would refuse (unreadable, of no known format, or above ``MAX_FRAME_PIXELS``)."""
    if not is_regular(path):
        raise InputError(f"cannot read {what}: not a regular file (a pipe, a device, a socket or a folder)", path)
    declared = _checked(lambda: declared_size_of_file(path), path, what)
    return declared.width, declared.height


def _checked(measure: Callable[[], Declared], path: Path, what: str) -> Declared:
    try:
        declared = measure()
    except UnknownSize as exc:
        raise InputError(f"not a readable {what} ({exc})", path) from None
    except OSError as exc:
        raise InputError(f"cannot read {what} ({exc.strerror or exc})", path) from None
    _check_pixels(declared, path, what)
    return declared


class FrameTooLarge(InputError):
    """An image above ``MAX_FRAME_PIXELS``: the sequence is refused, not the frame skipped."""


def _check_pixels(declared: Declared, path: Path, what: str) -> None:
    if declared.pixels <= MAX_FRAME_PIXELS:
        return
    width, height = declared.width, declared.height
    shown = f"{width}x{height} ({width * height / 1e6:.0f} MP)"
    if declared.pixels > width * height:
        shown += f" but decodes as {declared.pixels / 1e6:.0f} MP at once (its tiles or coded frames are larger)"
    raise FrameTooLarge(f"{what} is {shown}, above the {MAX_FRAME_PIXELS // 1_000_000} MP this tool reads; "
                        "downscale the frames first (and camera.json with them)", path)


def image_files(folder: Path) -> list[Path]:
    """The image files of a folder, in natural order (may be empty)."""
    try:
        files = sorted((p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.is_dir()),
                       key=lambda p: natural_key(p.name))
    except OSError as exc:  # an unreadable folder (permissions), a folder gone meanwhile
        raise InputError(f"cannot list the folder ({exc.strerror or exc})", folder) from None
    for path in files:
        if not is_regular(path):  # a pipe would block the read, a device never end it
            raise InputError("not a regular file (a pipe, a device or a broken link): not a frame fruitapp can read", path)
    return files


class ImageFolderSource(FrameSource):
    """The images of a folder in natural order, every ``step``-th one."""

    def __init__(self, folder: str | Path, step: int = 1):
        self.path = Path(folder)
        if step < 1:
            raise InputError(f"frame step must be >= 1, got {step}", self.path)
        if not self.path.is_dir():
            raise InputError("frames folder not found", self.path)
        files = image_files(self.path)
        if not files:
            raise InputError(f"no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in the frames folder", self.path)
        self.files = tuple(files[::step])
        self.names = tuple(p.name for p in self.files)
        self.skipped: list[str] = []
        """Unreadable frames met by the last pass over the folder."""

    def __iter__(self) -> Iterator[Frame]:
        """Decodable frames in order; an unreadable file (a corrupt JPEG mid-sequence) is skipped with a
        warning and listed in ``skipped``, so one bad frame does not stop a whole row."""
        self.skipped = []
        index = 0
        for path in self.files:
            try:
                image = read_image(path)
            except FrameTooLarge:
                raise
            except InputError as exc:
                log.warning("skipping %s", exc)
                self.skipped.append(path.name)
                continue
            yield Frame(index=index, name=path.name, image=image)
            index += 1

    def iter_at(self, indices: Iterable[int], grey: bool = False) -> Iterator[Frame]:
        for index in sorted(set(indices)):
            try:
                image = read_image(self.files[index], cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
            except FrameTooLarge:
                raise
            except InputError:
                continue  # skipped (and reported) by the pass over every frame
            yield Frame(index=index, name=self.files[index].name, image=image)

    def frame(self, index: int) -> Frame:
        if not 0 <= index < len(self.files):
            raise InputError(f"frame {index} out of range (0..{len(self.files) - 1})", self.path)
        if not self.skipped:
            return Frame(index=index, name=self.files[index].name, image=read_image(self.files[index]))
        return FrameSource.frame(self, index)

    def signature(self) -> list:
        out = []
        for p in self.files:
            st = p.stat()
            out.append([p.name, st.st_size, st.st_mtime_ns])
        return out


_CODED_SIZES: dict[tuple, tuple[str, list] | None] = {}
"""The packet scan of each video (by path, size and modification time): a count opens a video once per stage."""


def _check_coded_sizes(path: Path, opened: tuple[int, int]) -> None:
    """Refuse a video whose packets declare frames of another size than its first (OpenCV would scale
    them to it, unsaid) or above ``MAX_FRAME_PIXELS``, before any of them is decoded."""
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns)
    if key not in _CODED_SIZES:
        _CODED_SIZES[key] = coded_sizes(path)
    scan = _CODED_SIZES[key]
    if not scan or not scan[1]:
        return
    codec, changes = scan
    first = changes[0][1]
    if first not in (opened, opened[::-1]):  # rotated by its metadata, or a header not read right
        log.debug("%s: %s headers declare %dx%d, OpenCV opened %dx%d: sizes not checked", path, codec, *first, *opened)
        return
    for position, size in changes:
        _check_pixels(Declared("video", *size), path, f"the video's frame_{position:06d}")
    if len(changes) > 1:
        position, size = changes[1]
        raise InputError(f"the video's frames change size: {first[0]}x{first[1]} at first, {size[0]}x{size[1]} from "
                         f"frame_{position:06d} on; OpenCV would scale them all to the first size, so fruitapp reads "
                         "one frame size per video (one camera): re-encode it at one size, or cut it there", path)


class VideoSource(FrameSource):
    """The frames of a video file (cv2.VideoCapture), every ``step``-th one."""

    def __init__(self, path: str | Path, step: int = 1):
        self.path = Path(path)
        if step < 1:
            raise InputError(f"frame step must be >= 1, got {step}", self.path)
        if not present(self.path):
            raise InputError("video file not found", self.path)
        if not is_regular(self.path):
            raise InputError("not a regular file (a pipe, a device or a broken link): not a video fruitapp can read",
                             self.path)
        self.step = step
        capture = cv2.VideoCapture(str(self.path))
        try:
            if not capture.isOpened():
                raise InputError("cannot open as a video", self.path)
            reported = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            self.fps = float(capture.get(cv2.CAP_PROP_FPS)) or 0.0
            opened = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
            _check_pixels(Declared("video", *opened), self.path, "the video's frame")
        finally:
            capture.release()
        _check_coded_sizes(self.path, opened)
        if reported <= 0:
            # Some containers do not store a frame count: count by decoding once (grab, no decode).
            reported = self._count_frames()
        if reported <= 0:
            raise InputError("the video has no frames", self.path)
        self.names = tuple(f"frame_{i:06d}" for i in range(0, reported, step))

    def _count_frames(self) -> int:
        capture = cv2.VideoCapture(str(self.path))
        count = 0
        while capture.grab():
            count += 1
        capture.release()
        return count

    def __iter__(self) -> Iterator[Frame]:
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            raise InputError("cannot open as a video", self.path)
        self.skipped = []
        try:
            source_index, index = 0, 0
            while index < len(self.names):
                if source_index % self.step == 0:
                    ok, image = capture.read()
                    if not ok:
                        # Damaged mid-stream (or a header that over-reports): the frames not read
                        # are listed, so the count's note says the video was cut short.
                        self.skipped = list(self.names[index:])
                        log.warning("%s: the video stops decoding at %s, %d of its %d frames unread", self.path,
                                    self.names[index], len(self.names) - index, len(self.names))
                        break
                    yield Frame(index=index, name=f"frame_{source_index:06d}", image=image)
                    index += 1
                elif not capture.grab():
                    break
                source_index += 1
        finally:
            capture.release()

    def signature(self) -> list:
        st = self.path.stat()
        return [[self.path.name, st.st_size, st.st_mtime_ns, self.step]]
