"""Finding and describing datasets for the dashboard: its data roots, the datasets under them, a
table of a dataset's trees and a preview of a tree's first frame. No widgets here."""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..core.errors import FruitappError, InputError
from ..core.printable import printable
from ..inputs.datasets import Dataset, is_sequence

REPO_ROOT = Path(__file__).resolve().parents[2]
DATA_ROOTS_ENV = "FRUITAPP_DATA_ROOTS"
SCHEDULER_ENV = "FRUITAPP_SCHEDULER"
DEVICE_ENV = "FRUITAPP_DEVICE"
PREVIEW_WIDTH = 480


def data_roots() -> list[Path]:
    """Folders the dashboard may open: ``$FRUITAPP_DATA_ROOTS`` (os.pathsep-separated) or data_samples/."""
    value = os.environ.get(DATA_ROOTS_ENV, "")
    roots = [Path(p) for p in value.split(os.pathsep) if p] or [REPO_ROOT / "data_samples"]
    return [r.resolve() for r in roots]


MAX_PATH_CHARS = 4096
"""Linux's PATH_MAX: a longer path typed into the page is refused before the file system sees it."""


def configured_scheduler() -> str:
    """The Dask scheduler the dashboard was started with (``fruitapp app --scheduler``), or ""."""
    return os.environ.get(SCHEDULER_ENV, "").strip()


def configured_device() -> str | None:
    """Where the page's counts run the network (``fruitapp app --device``), or None (the config's)."""
    value = os.environ.get(DEVICE_ENV, "").strip()
    return value if value in ("cpu", "cuda", "auto") else None


def resolve_inside_roots(path: str | Path, roots: list[Path]) -> Path:
    """The resolved path (links followed), if it lies under one of ``roots``; otherwise an InputError."""
    text = str(path)
    shown = _shortened(text)
    if "\0" in text:
        raise InputError("refused: a path with a NUL character", shown)
    if len(text) > MAX_PATH_CHARS:
        raise InputError(f"refused: a path of {len(text)} characters (at most {MAX_PATH_CHARS})", shown)
    try:
        resolved = Path(path).expanduser().resolve()
    except (OSError, RuntimeError, ValueError) as exc:  # a link loop, a name too long for the file system
        raise InputError(f"refused: the path cannot be resolved ({exc})", shown) from None
    for root in roots:
        if resolved == root or root in resolved.parents:
            return resolved
    raise InputError("refused: the dashboard only opens folders under its data roots "
                     f"({', '.join(map(str, roots))}); start it with --data-root to add one", _shortened(str(resolved)))


def _shortened(text: str) -> str:
    """A path fit for a one-line message: control characters escaped, a long one cut."""
    text = printable(text)
    return text if len(text) <= 160 else text[:80] + f"... ({len(text)} characters)"


def find_datasets(roots: list[Path], max_depth: int = 2) -> list[Path]:
    """Dataset folders under the roots: folders with sequence subfolders, or lone sequences."""
    found: list[Path] = []

    def visit(folder: Path, depth: int) -> None:
        try:
            children = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
        except OSError:
            return
        if is_sequence(folder) or any(is_sequence(c) for c in children):
            found.append(folder)
            return
        if depth < max_depth:
            for child in children:
                visit(child, depth + 1)

    for root in roots:
        if root.is_dir():
            visit(root, 0)
    return found


@dataclass(frozen=True)
class TreeRow:
    tree: str
    frames: int
    source: str
    camera: str
    ground_truth: int | None
    problem: str = ""
    """Why the tree cannot be counted (none of its frames decodes), or ""."""


def describe(dataset: Dataset) -> list[TreeRow]:
    """One line per tree; a row's trees each with their frames of the row."""
    rows = []
    for s in dataset.sequences:
        opened = s.open()
        frames = len(opened)
        problem = _unreadable(opened)
        camera = (f"{s.camera.width}x{s.camera.height}, focal length {s.camera.fx:.0f} px" if s.camera
                  else "none (a guess from the image size will be used)")
        source = "video" if s.is_video else "frames/"
        if not s.is_row:
            rows.append(TreeRow(tree=s.name, frames=frames, source=source, camera=camera,
                                ground_truth=dataset.ground_truth.get(s.name), problem=problem))
        for span in s.spans:
            rows.append(TreeRow(tree=span.tree, frames=span.end_frame - span.start_frame + 1,
                                source=f"row {s.name} ({source}), frames {span.start_frame + 1}-{span.end_frame + 1} of "
                                       f"{frames} (trees.csv, counting from 0: {span.start_frame}-{span.end_frame})",
                                camera=camera, ground_truth=dataset.ground_truth.get(span.tree), problem=problem))
    return rows


def _unreadable(source) -> str:
    """Why a sequence has nothing to count (no frame of it decodes), or "": a folder of files named like
    images that are none is refused here, where the user looks, not after Count fruit."""
    try:
        source.first_frame()
    except FruitappError:
        return "no frame of it can be read as an image" if len(source) else "it has no frames"
    return ""


def problems(rows: list[TreeRow]) -> str:
    """The trees that cannot be counted and why, in one sentence, or ""."""
    bad = [r for r in rows if r.problem]
    if not bad:
        return ""
    listed = "; ".join(f"{r.tree}: {r.problem}" for r in bad[:5]) + (f"; and {len(bad) - 5} more" if len(bad) > 5 else "")
    return (("Nothing here can be counted" if len(bad) == len(rows) else f"{len(bad)} of {len(rows)} trees cannot be "
             "counted") + f" ({listed}).")


def rows_html(rows: list[TreeRow]) -> str:
    any_problem = any(r.problem for r in rows)
    head = ("<tr><th>tree</th><th>frames</th><th>source</th><th>camera</th><th>ground truth</th>"
            + ("<th>problem</th>" if any_problem else "") + "</tr>")
    body = "".join(
        f"<tr><td>{html.escape(r.tree)}</td><td>{r.frames}</td><td>{r.source}</td><td>{html.escape(r.camera)}</td>"
        f"<td>{'' if r.ground_truth is None else r.ground_truth}</td>"
        + (f"<td class='bad'>{html.escape(r.problem)}</td>" if any_problem else "") + "</tr>" for r in rows)
    style = ("<style>table.fruitapp-trees{border-collapse:collapse;margin:6px 0}"
             "table.fruitapp-trees td,table.fruitapp-trees th{border:1px solid #ccc;padding:3px 10px;text-align:left}"
             "table.fruitapp-trees th{background:#f3f3f3}</style>")
    return f"{style}<table class='fruitapp-trees'>{head}{body}</table>"


def preview_jpeg(dataset: Dataset, tree: str, width: int = PREVIEW_WIDTH) -> bytes:
    """The first frame of a tree (a row's tree: the middle of its frames), resized to ``width``, as JPEG bytes."""
    span = dataset.span(tree)
    source = dataset.sequence(tree).open()
    frame = (source.frame((span.start_frame + span.end_frame) // 2) if span else source.first_frame()).image
    scale = width / frame.shape[1]
    small = cv2.resize(frame, (width, max(1, int(round(frame.shape[0] * scale)))), interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return np.asarray(data).tobytes()
