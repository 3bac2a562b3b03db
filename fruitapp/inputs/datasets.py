"""Reading inputs, following the data contract (README, "Data layout").

* A **sequence** is a folder holding ``frames/`` (images, sorted naturally by name) or one video
  file, with an optional ``camera.json``. A video file path is a sequence too.
* A **dataset** is a folder of sequences, one subfolder per tree, with an optional
  ``ground_truth.csv`` (``tree,count``). A lone sequence folder is a one-tree dataset.
* A **row** is one sequence past several trees, with ``trees.csv`` (``tree,start_frame,end_frame``,
  0-based frames, ends inclusive) in its folder (beside ``frames/`` or the video). A dataset may hold
  rows and single-tree sequences; its trees are the single sequences and every row's trees.

Frames are streamed one at a time: nothing here holds a whole sequence of full frames in memory.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..core.errors import InputError
from ..core.files import inside, is_regular, present, read_text
from ..core.printable import is_printable, printable
from ..core.schema import load
from ..core.types import CameraIntrinsics
from .frames import VIDEO_SUFFIXES, FrameSource, ImageFolderSource, VideoSource, image_files, natural_key

log = logging.getLogger(__name__)

MAX_FRUIT_PER_TREE = 10_000_000
"""A ground-truth count above this is refused as a typo (and would overflow the metrics' integers)."""
FRAMES_DIR = "frames"
CAMERA_FILE = "camera.json"
GROUND_TRUTH_FILE = "ground_truth.csv"
TREES_FILE = "trees.csv"
CALIPERS_FILE = "calipers.csv"
POSITIONS_FILE = "positions.csv"


MAX_TREE_NAME = 100
"""A tree's name becomes file names (``trees/<tree>/``, exported tracks, labels): 100 characters
leave room for what is added to it within a file system's 255 bytes."""


def check_tree_name(name: str, where: Path, line: int | None = None) -> str:
    """The one rule for a tree's name, wherever it comes from (a sequence folder, a video, trees.csv):
    1 to 100 characters, none of them hidden (``core.printable``: NUL, newline, tab, ESC, a bidi
    override), no ``/`` or ``\\``, not starting with ``.`` and without spaces at its ends. Returns
    ``name``; else an InputError naming the file (and line) it came from."""
    shown = printable(name[:40]) + ("..." if len(name) > 40 else "")
    if not name or name != name.strip():
        why = "an empty tree name" if not name.strip() else f"tree name '{shown}' begins or ends with a space"
    elif len(name) > MAX_TREE_NAME:
        why = f"tree name '{shown}' has {len(name):,} characters (at most {MAX_TREE_NAME})"
    elif not is_printable(name):
        why = f"tree name '{shown}' holds a control character (a NUL, a newline, a tab, an escape or a bidi override)"
    elif "/" in name or "\\" in name or name.startswith("."):
        why = f"tree name '{shown}' holds / or \\ or begins with '.'"
    else:
        return name
    raise InputError(f"{why}: a tree name is 1-{MAX_TREE_NAME} printable characters, no / or \\, not "
                     "beginning with '.' (README, \"Data layout\")", where, line)


# --------------------------------------------------------------------------------------------------
# camera.json

def read_camera(path: str | Path) -> CameraIntrinsics:
    """Read and validate a ``camera.json``; errors name the file and the field."""
    path = Path(path)
    text = read_text(path, lambda why: InputError(f"cannot read camera file ({why})", path), limit=1 << 20)
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        line = getattr(exc, "lineno", None)
        raise InputError(f"not valid JSON ({getattr(exc, 'msg', 'nested too deeply')})", path, line) from exc
    return load(CameraIntrinsics, data, name=lambda key: f"field {key!r}", error=lambda why: InputError(why, path))


# --------------------------------------------------------------------------------------------------
# Sequences and datasets


@dataclass(frozen=True)
class TreeSpan:
    """The frames of a row during which the camera passes one tree (``trees.csv``)."""

    tree: str
    start_frame: int
    end_frame: int
    """Inclusive."""


@dataclass(frozen=True)
class Sequence:
    """One tree's images (or a row's: several trees in one pass): where they are and how to read them."""

    name: str
    """The tree's name (the row's, for a row): the sequence folder's name (or the video's stem)."""
    path: Path
    frames_path: Path
    """The ``frames/`` folder or the video file."""
    camera: CameraIntrinsics | None
    spans: tuple[TreeSpan, ...] = ()
    """A row's trees in the order the camera passes them, from its ``trees.csv``; empty for one tree."""

    @property
    def is_row(self) -> bool:
        return bool(self.spans)

    @property
    def trees(self) -> list[str]:
        """The trees this sequence films: a row's from trees.csv, else the sequence itself."""
        return [s.tree for s in self.spans] if self.spans else [self.name]

    @property
    def is_video(self) -> bool:
        return self.frames_path.is_file()

    def open(self, step: int = 1) -> FrameSource:
        if self.is_video:
            return VideoSource(self.frames_path, step=step)
        return ImageFolderSource(self.frames_path, step=step)


def _find_frames(folder: Path) -> Path | None:
    """The sequence's ``frames/`` or its one video; None if the folder holds neither. Both, two videos,
    or a "video" that is a pipe or a device are errors: which frames are counted is never a guess."""
    frames = folder / FRAMES_DIR
    videos = sorted((p for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES and not p.is_dir()),
                    key=lambda p: natural_key(p.name))
    for video in videos:
        if not is_regular(video):
            raise InputError("not a regular file (a pipe, a device or a broken link): not a video fruitapp "
                             "can read", video)
    if frames.is_dir():
        if videos:
            raise InputError(f"holds both {FRAMES_DIR}/ and a video ({', '.join(p.name for p in videos)}); "
                             "keep one, so it is clear which frames are counted", folder)
        return frames
    if len(videos) > 1:
        raise InputError(f"more than one video in a sequence folder ({', '.join(p.name for p in videos)}); "
                         "put one video per tree folder", folder)
    return videos[0] if videos else None


def is_sequence(path: str | Path) -> bool:
    path = Path(path)
    if path.is_dir():
        return _find_frames(path) is not None
    return present(path) and path.suffix.lower() in VIDEO_SUFFIXES


def open_sequence(path: str | Path) -> Sequence:
    """A sequence folder (``frames/`` or one video, optional ``camera.json``) or a video file."""
    path = Path(path)
    if present(path) and not path.is_dir():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise InputError(f"not a video file (expected one of {', '.join(sorted(VIDEO_SUFFIXES))})", path)
        camera_path = path.parent / CAMERA_FILE
        camera = read_camera(camera_path) if present(camera_path) else None
        return _with_spans(Sequence(name=check_tree_name(path.stem, path), path=path, frames_path=path, camera=camera),
                           path.parent)
    if not path.is_dir():
        raise InputError("sequence not found", path)
    frames = _find_frames(path)
    if frames is None:
        raise InputError(f"not a sequence: no {FRAMES_DIR}/ folder and no video file", path)
    camera_path = path / CAMERA_FILE
    camera = read_camera(camera_path) if present(camera_path) else None
    return _with_spans(Sequence(name=check_tree_name(path.name, path), path=path, frames_path=frames, camera=camera),
                       path)


def _with_spans(sequence: Sequence, folder: Path) -> Sequence:
    """The sequence as a row when its folder holds ``trees.csv`` (checked against its frame count)."""
    path = folder / TREES_FILE
    if not present(path):
        return sequence
    spans = read_tree_spans(path, frames=len(sequence.open()))
    if sequence.name in {s.tree for s in spans}:
        raise InputError(f"tree {sequence.name!r} has the row's own name; name the row's trees apart from it", path)
    return dataclasses.replace(sequence, spans=spans)


def read_tree_spans(path: str | Path, frames: int | None = None) -> tuple[TreeSpan, ...]:
    """``trees.csv`` (header ``tree,start_frame,end_frame``): a row's trees in the order the camera
    passes them. Ends are inclusive; a tree starts after the one before it ends (a frame shows one
    tree: a fruit seen in two trees' frames would be either's), frames between two trees are no tree's.
    Errors name the file and line."""
    path = Path(path)
    spans: list[TreeSpan] = []
    for line_no, tree, row in table_rows(path, ("tree", "start_frame", "end_frame"), "the row's trees"):
        start, end = table_number(row[1], whole=True), table_number(row[2], whole=True)
        if start is None or end is None:
            raise InputError(f"start_frame and end_frame of tree {tree!r} must be whole frame numbers, got "
                             f"{row[1][:20]!r}, {row[2][:20]!r}", path, line_no)
        check_tree_name(tree, path, line_no)
        if not 0 <= start <= end:
            raise InputError(f"tree {tree!r}: need 0 <= start_frame <= end_frame, got {start}, {end}", path, line_no)
        if frames is not None and end >= frames:
            raise InputError(f"tree {tree!r} ends at frame {end}, past the row's last frame {frames - 1} "
                             "(frames are 0-based)", path, line_no)
        if any(s.tree == tree for s in spans):
            raise InputError(f"tree {tree!r} is listed twice", path, line_no)
        if spans and start <= spans[-1].start_frame:
            raise InputError(f"tree {tree!r} starts at frame {start}, not after {spans[-1].tree!r} "
                             f"(frame {spans[-1].start_frame}): list the trees in the order the camera passes them",
                             path, line_no)
        if spans and end <= spans[-1].end_frame:
            raise InputError(f"tree {tree!r} (frames {start}-{end}) lies inside {spans[-1].tree!r}'s frames "
                             f"{spans[-1].start_frame}-{spans[-1].end_frame}: a frame shows one tree", path, line_no)
        if spans and start <= spans[-1].end_frame:
            raise InputError(f"tree {tree!r} (frames {start}-{end}) overlaps {spans[-1].tree!r}'s frames "
                             f"{spans[-1].start_frame}-{spans[-1].end_frame}: a frame shows one tree; start "
                             f"{tree!r} after frame {spans[-1].end_frame} (or end {spans[-1].tree!r} before {start})",
                             path, line_no)
        spans.append(TreeSpan(tree, start, end))
    if not spans:
        raise InputError("no trees listed", path)
    return tuple(spans)


@dataclass(frozen=True)
class Dataset:
    """Trees to count: one sequence each, or several trees of a row in one, with ground truth where known."""

    root: Path
    sequences: tuple[Sequence, ...]
    """What the stages run on: single-tree sequences and rows."""
    ground_truth: dict[str, int]
    """Tree name -> true count; trees without a row are absent."""
    calipers: dict[str, list[float]] = field(default_factory=dict)
    """Tree name -> fruit diameters measured by caliper (mm), from ``calipers.csv``."""

    @property
    def trees(self) -> list[str]:
        """Every tree counted: the single sequences and each row's trees, in folder order."""
        return [tree for s in self.sequences for tree in s.trees]

    def sequence(self, tree: str) -> Sequence:
        """The sequence that films ``tree``: its own, or its row (also found by the row's name)."""
        for s in self.sequences:
            if s.name == tree or tree in s.trees:
                return s
        raise InputError(f"no tree named {tree!r}; trees: {', '.join(self.trees)}", self.root)

    def span(self, tree: str) -> TreeSpan | None:
        """The frames of its row that show ``tree`` (None for a tree with a sequence of its own)."""
        return next((span for s in self.sequences for span in s.spans if span.tree == tree), None)


def open_dataset(path: str | Path) -> Dataset:
    """Discover the sequences of a dataset folder (or a lone sequence) and its ground truth."""
    path = Path(path)
    if not path.exists():
        raise InputError("dataset not found", path)
    if is_sequence(path):
        path = path.resolve()  # `.` inside a sequence folder: the tree is named after the folder
        sequence = open_sequence(path)
        root = path if path.is_dir() else path.parent
        return _with_tables(root, (sequence,))
    if not path.is_dir():
        raise InputError("not a dataset folder, a sequence folder or a video file", path)
    sequences = []
    for child in sorted((p for p in path.iterdir() if p.is_dir() and not p.name.startswith(".")),
                        key=lambda p: natural_key(p.name)):
        if is_sequence(child):
            sequences.append(open_sequence(child))
        else:
            log.debug("skipping %s: not a sequence", child)
    if not sequences:
        raise InputError(f"no sequences found: expected one subfolder per tree, each with a {FRAMES_DIR}/ "
                         "folder or a video file", path)
    return _with_tables(path, tuple(sequences))


def _with_tables(root: Path, sequences: tuple[Sequence, ...]) -> Dataset:
    """The dataset with its optional ground_truth.csv and calipers.csv read (and checked) now."""
    trees = [tree for s in sequences for tree in s.trees]
    for s in sequences:
        check_inside(root, s)
    seen: dict[str, str] = {}
    for s in sequences:
        for name in {s.name, *s.trees}:
            if name in seen and seen[name] != s.name:
                raise InputError(f"tree {name!r} is named by both {seen[name]!r} and {s.name!r}; tree names "
                                 "must be unique in a dataset", s.path)
            seen[name] = s.name
    truth_path, calipers_path = root / GROUND_TRUTH_FILE, root / CALIPERS_FILE
    return Dataset(root=root, sequences=sequences,
                   ground_truth=read_ground_truth(inside(root, truth_path, _outside(truth_path)), trees)
                   if present(truth_path) else {},
                   calipers=read_calipers(inside(root, calipers_path, _outside(calipers_path)), trees)
                   if present(calipers_path) else {})


def _outside(path: Path):
    return lambda why: InputError(why, path)


def check_inside(root: Path, sequence: Sequence) -> None:
    """Every file of the sequence (its folder, frames, video, camera.json, trees.csv) is in the dataset's
    folder: a link out of it is refused (core.files), so a dataset handed over cannot make fruitapp read
    files elsewhere on the machine."""
    folder = sequence.path if sequence.path.is_dir() else sequence.path.parent
    paths = [sequence.path, sequence.frames_path, folder / CAMERA_FILE, folder / TREES_FILE]
    if not sequence.is_video:
        paths += image_files(sequence.frames_path)
    for path in paths:
        if present(path):
            inside(root, path, _outside(path))


_DECIMAL = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d{1,3})?")
_WHOLE = re.compile(r"[+-]?\d{1,18}")


def table_number(text: str, whole: bool = False) -> float | int | None:
    """A number as a person writes it in a table (``70``, ``70.5``, ``7.05e1``), or None. Stricter than
    Python's ``float``/``int``: ``7_0`` (which Python reads as 70), ``nan``, ``inf``, ``0x1F`` and
    full-width digits are not numbers here; ``whole`` wants an integer of at most 18 digits."""
    text = text.strip()
    if whole:
        return int(text) if _WHOLE.fullmatch(text) and text.isascii() else None
    value = float(text) if _DECIMAL.fullmatch(text) and text.isascii() else None
    return value if value is not None and math.isfinite(value) else None


MAX_CSV_FIELD = 4096
"""The longest field a CSV of ours may hold (a tree name, a count); a longer one is an error naming
its line, not a csv.Error from deep inside the reader."""


def csv_rows(text: str, path: Path) -> list[list[str]]:
    """Every row of a CSV text; a field over ``MAX_CSV_FIELD`` characters, or text the csv module cannot
    read, is an InputError naming the file and line. The one CSV reader of every table fruitapp reads."""
    reader = csv.reader(io.StringIO(text, newline=""))
    rows: list[list[str]] = []
    try:
        for row in reader:
            longest = max((len(c) for c in row), default=0)
            if longest > MAX_CSV_FIELD:
                raise InputError(f"a field of {longest:,} characters (at most {MAX_CSV_FIELD:,})", path, reader.line_num)
            rows.append(row)
    except csv.Error as exc:
        why = (f"a field over {csv.field_size_limit():,} characters (at most {MAX_CSV_FIELD:,})"
               if "field limit" in str(exc) else f"not a readable CSV table ({exc})")
        raise InputError(why, path, reader.line_num) from None
    return rows


def table_rows(path: str | Path, header: tuple[str, ...], what: str, known_trees: list[str] | None = None):
    """(line number, tree, row) of a small per-tree CSV whose first line is ``header`` (its first
    column the tree). Blank lines are skipped; a row with too few fields, an empty tree name or one
    that is not in ``known_trees`` (a typo would silently drop that tree) is an error naming the
    file and line."""
    path = Path(path)
    text = read_text(path, lambda why: InputError(f"cannot read {what} ({why})", path), encoding="utf-8-sig")
    rows = csv_rows(text, path)
    if not rows or [c.strip().lower() for c in rows[0]][:len(header)] != list(header):
        raise InputError(f"the first line must be the header '{','.join(header)}'", path, 1)
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise InputError(f"expected '{','.join(header)}', got {','.join(row)!r}", path, line_no)
        tree = row[0].strip()
        if not tree:
            raise InputError("empty tree name", path, line_no)
        if known_trees is not None and tree not in known_trees:
            raise InputError(f"tree {tree!r} has no sequence folder in the dataset and is in no row's "
                             f"trees.csv (trees: {', '.join(known_trees)})", path, line_no)
        yield line_no, tree, row


MAX_DIAMETER_MM = 500.0
"""No fruit grown in an orchard is half a metre across: a larger number is a unit mistake."""
MIN_DIAMETER_MM = 5.0
"""Nor is one smaller than 5 mm (a currant is about 8): a smaller number is a unit mistake too."""


def read_calipers(path: str | Path, known_trees: list[str] | None = None) -> dict[str, list[float]]:
    """Parse ``calipers.csv`` (header ``tree,diameter_mm``): one row per fruit measured, or one row
    per tree with the mean of its sample. Returns tree -> the diameters given."""
    path = Path(path)
    found: dict[str, list[float]] = {}
    for line_no, tree, row in table_rows(path, ("tree", "diameter_mm"), "calipers", known_trees):
        text = row[1].strip()
        diameter = table_number(text)
        if diameter is None:
            raise InputError(f"diameter of a fruit of tree {tree!r} must be a number of millimetres, got "
                             f"{text[:30]!r}", path, line_no)
        if not MIN_DIAMETER_MM <= diameter <= MAX_DIAMETER_MM:
            raise InputError(f"diameter {text[:30]} mm of a fruit of tree {tree!r} is not a fruit's "
                             f"({MIN_DIAMETER_MM:g} to {MAX_DIAMETER_MM:g} mm)", path, line_no)
        found.setdefault(tree, []).append(diameter)
    return found


def read_ground_truth(path: str | Path, known_trees: list[str] | None = None) -> dict[str, int]:
    """Parse ``ground_truth.csv`` (header ``tree,count``); errors name the file and the line.

    Rows naming a tree that is not in ``known_trees`` are an error too: a typo in a tree name would
    otherwise silently drop that tree from the evaluation.
    """
    path = Path(path)
    truth: dict[str, int] = {}
    for line_no, tree, row in table_rows(path, ("tree", "count"), "ground truth", known_trees):
        count_text = row[1].strip()
        count = table_number(count_text, whole=True)
        if count is None:
            if count_text.isdigit() and count_text.isascii():  # digits, just too many
                raise InputError(f"count of tree {tree!r} is {count_text[:30]}{'...' if len(count_text) > 30 else ''}: "
                                 f"more than {MAX_FRUIT_PER_TREE:,} fruit on one tree is not a count", path, line_no)
            raise InputError(f"count of tree {tree!r} must be a whole number, got {count_text[:30]!r}", path, line_no)
        if count < 0:
            raise InputError(f"count of tree {tree!r} must be >= 0, got {count}", path, line_no)
        if count > MAX_FRUIT_PER_TREE:
            raise InputError(f"count of tree {tree!r} is {count_text[:30]}{'...' if len(count_text) > 30 else ''}: "
                             f"more than {MAX_FRUIT_PER_TREE:,} fruit on one tree is not a count", path, line_no)
        if tree in truth:
            raise InputError(f"tree {tree!r} is listed twice", path, line_no)
        truth[tree] = count
    return truth
