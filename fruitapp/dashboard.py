"""The Voila dashboard: ``build_dashboard()`` returns the widget tree; the callbacks live here so they
can be tested without a browser. app.ipynb only calls it.

So far the page opens a dataset under the configured data roots and shows its trees (frames,
camera, ground truth) and a preview frame. Running, thresholds, charts and the 3D map come with the
dashboard issue (#7).
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .errors import FruitappError, InputError
from .io import Dataset, is_sequence, open_dataset

REPO_ROOT = Path(__file__).resolve().parents[1]
DATA_ROOTS_ENV = "FRUITAPP_DATA_ROOTS"
PREVIEW_WIDTH = 480


def data_roots() -> list[Path]:
    """Folders the dashboard may open: ``$FRUITAPP_DATA_ROOTS`` (os.pathsep-separated) or data_samples/."""
    value = os.environ.get(DATA_ROOTS_ENV, "")
    roots = [Path(p) for p in value.split(os.pathsep) if p] or [REPO_ROOT / "data_samples"]
    return [r.resolve() for r in roots]


def resolve_inside_roots(path: str | Path, roots: list[Path]) -> Path:
    """The resolved path, if it lies under one of ``roots``; otherwise an InputError naming it."""
    resolved = Path(path).expanduser().resolve()
    for root in roots:
        if resolved == root or root in resolved.parents:
            return resolved
    raise InputError("refused: the dashboard only opens folders under its data roots "
                     f"({', '.join(map(str, roots))}); start it with --data-root to add one", resolved)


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


def describe(dataset: Dataset) -> list[TreeRow]:
    rows = []
    for s in dataset.sequences:
        frames = len(s.open())
        camera = (f"{s.camera.width}x{s.camera.height}, f={s.camera.fx:.0f}px" if s.camera
                  else "none (a guess from the image size will be used)")
        rows.append(TreeRow(tree=s.name, frames=frames, source="video" if s.is_video else "frames/",
                            camera=camera, ground_truth=dataset.ground_truth.get(s.name)))
    return rows


def rows_html(rows: list[TreeRow]) -> str:
    head = "<tr><th>tree</th><th>frames</th><th>source</th><th>camera</th><th>ground truth</th></tr>"
    body = "".join(
        f"<tr><td>{html.escape(r.tree)}</td><td>{r.frames}</td><td>{r.source}</td><td>{html.escape(r.camera)}</td>"
        f"<td>{'' if r.ground_truth is None else r.ground_truth}</td></tr>" for r in rows)
    style = ("<style>table.fruitapp-trees{border-collapse:collapse;margin:6px 0}"
             "table.fruitapp-trees td,table.fruitapp-trees th{border:1px solid #ccc;padding:3px 10px;text-align:left}"
             "table.fruitapp-trees th{background:#f3f3f3}</style>")
    return f"{style}<table class='fruitapp-trees'>{head}{body}</table>"


def preview_jpeg(dataset: Dataset, tree: str, width: int = PREVIEW_WIDTH) -> bytes:
    """The first frame of a tree, resized to ``width``, as JPEG bytes."""
    frame = dataset.sequence(tree).open().first_frame().image
    scale = width / frame.shape[1]
    small = cv2.resize(frame, (width, max(1, int(round(frame.shape[0] * scale)))), interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return np.asarray(data).tobytes()


class Dashboard:
    """The widget tree and its callbacks. ``widget`` is what the notebook displays."""

    def __init__(self, roots: list[Path] | None = None):
        import ipywidgets as w

        self.roots = roots if roots is not None else data_roots()
        self.dataset: Dataset | None = None
        datasets = find_datasets(self.roots)
        self.dataset_picker = w.Dropdown(options=[(self._label(p), str(p)) for p in datasets],
                                         value=str(datasets[0]) if datasets else None,
                                         description="Dataset", layout=w.Layout(width="480px"))
        self.path_box = w.Text(placeholder="or a folder path under the data roots",
                               layout=w.Layout(width="480px"))
        self.open_button = w.Button(description="Open", tooltip="open the folder typed on the left")
        self.tree_picker = w.Dropdown(description="Tree", options=[])
        self.message = w.HTML()
        self.table = w.HTML()
        self.preview = w.Image(format="jpeg", layout=w.Layout(width=f"{PREVIEW_WIDTH}px"))
        header = w.HTML(
            "<h2>fruitapp: fruit counts per tree</h2>"
            "<p>Open a dataset (one folder per tree, each with <code>frames/</code> or a video). "
            f"Data roots: {html.escape(', '.join(map(str, self.roots)))}.</p>"
            "<p><i>Counting from the dashboard (run, thresholds, charts, 3D map, export) arrives with the "
            "pipeline stages; for now this page shows what a dataset holds.</i></p>")
        self.widget = w.VBox([
            header,
            w.HBox([self.dataset_picker]),
            w.HBox([self.path_box, self.open_button]),
            self.message, self.table, self.tree_picker, self.preview,
        ])
        self.dataset_picker.observe(lambda change: self.open(change["new"]), names="value")
        self.open_button.on_click(lambda _: self.open(self.path_box.value))
        self.tree_picker.observe(lambda change: self.show_tree(change["new"]), names="value")
        if datasets:
            self.open(str(datasets[0]))
        else:
            self.message.value = (f"<p>No dataset found under {html.escape(', '.join(map(str, self.roots)))}. "
                                  "Type a folder path above, or start with <code>fruitapp app --data-root DIR</code>.</p>")

    def _label(self, path: Path) -> str:
        for root in self.roots:
            if root in path.parents:
                return str(path.relative_to(root))
        return path.name

    def open(self, path: str | None) -> None:
        """Open a dataset folder; a bad or refused path shows its message and keeps the old one."""
        if not path:
            return
        try:
            dataset = open_dataset(resolve_inside_roots(path, self.roots))
            rows = describe(dataset)
        except FruitappError as exc:
            self.message.value = f"<p style='color:#b00'>{html.escape(str(exc))}</p>"
            return
        self.dataset = dataset
        self.message.value = (f"<p>{html.escape(str(dataset.root))}: {len(rows)} trees, "
                              f"{sum(r.frames for r in rows)} frames, ground truth for {len(dataset.ground_truth)}.</p>")
        self.table.value = rows_html(rows)
        self.tree_picker.options = dataset.trees
        self.tree_picker.value = dataset.trees[0]
        self.show_tree(dataset.trees[0])

    def show_tree(self, tree: str | None) -> None:
        if not tree or self.dataset is None:
            return
        try:
            self.preview.value = preview_jpeg(self.dataset, tree)
        except FruitappError as exc:
            self.message.value = f"<p style='color:#b00'>{html.escape(str(exc))}</p>"


def build_dashboard(roots: list[Path] | None = None):
    """The dashboard's root widget (display it, or let Voila render it)."""
    return Dashboard(roots).widget
