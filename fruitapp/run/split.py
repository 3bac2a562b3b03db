"""Long videos into trees: a whole row filmed in one file becomes a dataset, one sequence per tree.

Two ways: a user CSV of frame ranges (``tree,start,end``, 0-based frames of the video, ``end``
exclusive), or automatically at the gaps between trees, where the number of fruit per frame drops.
The automatic split detects fruit on every ``step``-th frame, smooths the counts over about a second,
and cuts in the middle of each stretch where the count stays below ``gap_fraction`` of the row's
typical (median of the non-gap) count for at least ``min_gap`` frames.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..core.atomic import atomic_directory, atomic_write_text
from ..core.errors import InputError
from ..core.files import read_text
from ..core.progress import ProgressEvent, no_progress
from ..inputs.datasets import check_tree_name, csv_rows
from ..inputs.frames import VIDEO_SUFFIXES, VideoSource


@dataclass(frozen=True)
class TreeRange:
    tree: str
    start: int
    end: int
    """Exclusive."""


def read_ranges(path: str | Path, frames: int | None = None) -> list[TreeRange]:
    """``tree,start,end`` rows (a header line is allowed); errors name the file and line."""
    path = Path(path)
    text = read_text(path, lambda why: InputError(f"cannot read the ranges file ({why})", path), encoding="utf-8-sig")
    ranges: list[TreeRange] = []
    for line_no, row in enumerate(csv_rows(text, path), start=1):
        if not row or not "".join(row).strip() or (line_no == 1 and row[0].strip().lower() == "tree"):
            continue
        if len(row) != 3:
            raise InputError(f"expected tree,start,end, got {len(row)} fields", path, line_no)
        tree = row[0].strip()
        try:
            start, end = int(row[1]), int(row[2])
        except ValueError:
            raise InputError(f"start and end must be whole frame numbers, got {row[1]!r}, {row[2]!r}", path, line_no) from None
        check_tree_name(tree, path, line_no)
        if start < 0 or end <= start:
            raise InputError(f"need 0 <= start < end, got {start}, {end}", path, line_no)
        if frames is not None and end > frames:
            raise InputError(f"end {end} is past the video's {frames} frames", path, line_no)
        if any(r.tree == tree for r in ranges):
            raise InputError(f"tree {tree!r} appears twice", path, line_no)
        ranges.append(TreeRange(tree, start, end))
    if not ranges:
        raise InputError("no ranges in the file", path)
    return ranges


def near_row_counts(areas: list[np.ndarray], near_fraction: float = 0.3) -> np.ndarray:
    """Per frame, the blobs big enough to be fruit of the filmed row: at least ``near_fraction`` of the
    90th percentile blob area of the whole video (the row behind shows the same fruit far smaller)."""
    every = np.concatenate([a for a in areas if len(a)] or [np.zeros(0)])
    if not len(every):
        return np.zeros(len(areas))
    limit = near_fraction * np.percentile(every, 90)
    return np.array([int(np.sum(a >= limit)) for a in areas], dtype=np.float64)


def gaps_to_ranges(counts: np.ndarray, *, step: int = 1, frames: int | None = None, smooth: int = 5,
                   gap_fraction: float = 0.35, min_gap: int = 4, trees: int | None = None,
                   prefix: str = "tree_") -> list[TreeRange]:
    """Cut a row at the gaps of its per-frame fruit counts (sampled every ``step`` frames); ``smooth``
    and ``min_gap`` are in video frames. With ``trees`` known, cut at the ``trees - 1`` deepest dips
    instead (for rows whose gaps show the row behind, so the count never drops far)."""
    counts = np.asarray(counts, dtype=np.float64)
    total = frames if frames is not None else len(counts) * step
    if not len(counts):
        return [TreeRange(f"{prefix}01", 0, total)]
    smooth = max(1, round(smooth / step))
    min_gap = max(1, round(min_gap / step))
    kernel = np.ones(smooth) / smooth
    smoothed = np.convolve(np.pad(counts, len(kernel) // 2, mode="edge"), kernel, mode="valid")[:len(counts)]
    if trees is not None and trees > 1:
        return _cut_at_dips(smoothed, trees, step, total, prefix)
    typical = np.median(smoothed[smoothed > 0]) if (smoothed > 0).any() else 0.0
    low = smoothed < gap_fraction * typical
    cuts, k = [], 0
    while k < len(low):
        if low[k]:
            j = k
            while j < len(low) and low[j]:
                j += 1
            if j - k >= min_gap and k > 0 and j < len(low):  # a gap between two trees, not the row's ends
                cuts.append(((k + j) // 2) * step)
            k = j
        else:
            k += 1
    edges = [0, *cuts, total]
    return [TreeRange(f"{prefix}{i + 1:02d}", a, b) for i, (a, b) in enumerate(zip(edges, edges[1:])) if b > a]


def _cut_at_dips(smoothed: np.ndarray, trees: int, step: int, total: int, prefix: str) -> list[TreeRange]:
    spacing = len(smoothed) / trees
    order = np.argsort(smoothed, kind="stable")
    cuts: list[int] = []
    for k in order:  # deepest first, apart from each other and from the row's ends by half a tree
        if len(cuts) == trees - 1:
            break
        if k < spacing / 2 or k > len(smoothed) - spacing / 2 or any(abs(k - c) < spacing / 2 for c in cuts):
            continue
        cuts.append(int(k))
    edges = [0, *sorted(c * step for c in cuts), total]
    return [TreeRange(f"{prefix}{i + 1:02d}", a, b) for i, (a, b) in enumerate(zip(edges, edges[1:])) if b > a]


def write_dataset_from_video(video: str | Path, ranges: list[TreeRange], out: str | Path, *, camera: Path | None = None,
                             quality: int = 92, progress: Callable[[ProgressEvent], None] = no_progress) -> Path:
    """Extract each range's frames to ``out/TREE/frames/`` (JPEG), copying ``camera.json`` if given."""
    source = VideoSource(video)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise InputError("the output folder exists and is not empty", out)
    by_frame = {}
    for r in ranges:
        for k in range(r.start, min(r.end, len(source))):
            by_frame[k] = r.tree
    with atomic_directory(out) as tmp:
        for r in ranges:
            (tmp / r.tree / "frames").mkdir(parents=True)
            if camera is not None:
                (tmp / r.tree / "camera.json").write_bytes(Path(camera).read_bytes())
        for frame in source:
            tree = by_frame.get(frame.index)
            if tree is not None:
                cv2.imwrite(str(tmp / tree / "frames" / f"frame_{frame.index:06d}.jpg"), frame.image,
                            [cv2.IMWRITE_JPEG_QUALITY, quality])
            progress(ProgressEvent("split", frame.index + 1, len(source), unit="frame"))
    return out


def write_trees_csv(video: str | Path, ranges: list[TreeRange], camera: Path | None = None) -> Path:
    """``trees.csv`` beside ``video`` (ends inclusive, as the row's data contract has them), and the
    camera.json if given: the video becomes a row, counted in one pass. An existing trees.csv is not
    overwritten."""
    folder = Path(video).resolve().parent
    path = folder / "trees.csv"
    if path.exists():
        raise InputError("a trees.csv is already beside the video; move it away to write a new one", path)
    others = [p.name for p in folder.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES and p != Path(video).resolve()]
    if others:
        raise InputError(f"the video's folder holds other videos too ({', '.join(others[:3])}); a row's folder "
                         "holds one video", folder)
    if camera is not None and not (folder / "camera.json").exists():
        atomic_write_text(folder / "camera.json", Path(camera).read_text())
    atomic_write_text(path, "tree,start_frame,end_frame\n" + "".join(f"{r.tree},{r.start},{r.end - 1}\n" for r in ranges))
    return path


def blob_areas_per_frame(video: str | Path, detect: Callable[[np.ndarray], np.ndarray], step: int = 2,
                         progress: Callable[[ProgressEvent], None] = no_progress) -> list[np.ndarray]:
    """The fruit blob areas found on every ``step``-th frame of ``video`` (``detect`` gives them)."""
    source = VideoSource(video, step=step)
    areas = []
    for frame in source:
        areas.append(np.asarray(detect(frame.image), dtype=np.float64))
        progress(ProgressEvent("fruit per frame", frame.index + 1, len(source), unit="frame"))
    return areas
