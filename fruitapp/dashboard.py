"""The Voila dashboard: ``build_dashboard()`` returns the widget tree; the callbacks live here so they
can be tested without a browser. app.ipynb only calls it.

An agronomist picks a dataset (the bundled samples, or a folder under the data roots), presses
Count, watches the progress, then tunes three thresholds; every change re-counts from the cached
tracks and 3D fruit in memory and redraws the charts, the summary table and the 3D map. The report
(counts.csv and a self-contained HTML file) is written to the run folder and offered as a download.
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .errors import FruitappError, InputError, RunCancelled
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


AUTO_AGE_HELP = ("auto: a share (1/10 by default) of the frames a fruit stays in view; the paper used 1/3, "
                 "which misses fruit seen only between leaves")
HELP_HTML = (
    "<details><summary><b>How to use this page</b></summary><ol>"
    "<li>Pick a dataset (one folder per tree, each with <code>frames/</code> or a video).</li>"
    "<li>Press <b>Count fruit</b>. The first run finds fruit in every frame, follows them from frame to frame and "
    "builds a 3D model of each tree; it takes a minute or two per tree. Results are kept, so the next time "
    "they open at once.</li>"
    "<li>Move the sliders on the left: the counts, the charts and the 3D map follow at once.</li>"
    "<li>Press <b>Export report</b> for counts.csv and an HTML report you can keep or share.</li></ol></details>")
CSS = """<style>
.fruitapp table.fruitapp-summary, .fruitapp table.fruitapp-trees {border-collapse:collapse;margin:6px 0}
.fruitapp table td, .fruitapp table th {border:1px solid #ccc;padding:3px 10px;text-align:right}
.fruitapp table th:first-child, .fruitapp table td:first-child {text-align:left}
.fruitapp table thead th {background:#f3f3f3}
.fruitapp .bad {color:#b00}
</style>"""


class Dashboard:
    """The widget tree and its callbacks. ``widget`` is what the notebook displays."""

    def __init__(self, roots: list[Path] | None = None, runs_dir: Path | None = None, show_map: bool = True):
        import ipywidgets as w
        import plotly.graph_objects as go

        from .config import CorrectConfig

        self.roots = roots if roots is not None else data_roots()
        self.runs_dir = runs_dir
        self.show_map = show_map
        self.dataset: Dataset | None = None
        self.loaded = None          # session.LoadedRun of the open dataset, once counted
        self.views: dict = {}
        self.selected_tree: str | None = None
        self._worker = None
        self._cancel = False
        self._map = None
        self._quiet = False          # set while widgets are moved by code, so their observers do not re-count
        self._frame: tuple | None = None  # (tree, frame index, image) last drawn: a re-count redraws it
        defaults = CorrectConfig()

        datasets = find_datasets(self.roots)
        self.dataset_picker = w.Dropdown(options=[(self._label(p), str(p)) for p in datasets],
                                         value=str(datasets[0]) if datasets else None,
                                         description="Dataset", layout=w.Layout(width="420px"))
        self.path_box = w.Text(placeholder="or type a folder path under the data roots", layout=w.Layout(width="360px"))
        self.open_button = w.Button(description="Open", tooltip="open the folder typed on the left")
        self.run_button = w.Button(description="Count fruit", button_style="success", icon="play",
                                   tooltip="find, follow and count the fruit of every tree (kept for next time)")
        self.cancel_button = w.Button(description="Cancel", icon="stop", disabled=True,
                                      tooltip="stop after the current step; finished steps are kept")
        self.workers = w.BoundedIntText(value=1, min=1, max=64, description="Trees at once",
                                        tooltip="more than 1 runs trees in parallel on a local Dask cluster",
                                        style={"description_width": "initial"}, layout=w.Layout(width="180px"))
        self.scheduler = w.Text(placeholder="tcp://host:8786 (optional)", description="Dask scheduler",
                                tooltip="send the trees to an existing Dask cluster (the run folder must be shared)",
                                style={"description_width": "initial"}, layout=w.Layout(width="360px"))
        self.tree_progress = w.IntProgress(description="Trees", min=0, max=1, value=0, layout=w.Layout(width="420px"))
        self.stage_progress = w.IntProgress(description="Step", min=0, max=1, value=0, layout=w.Layout(width="420px"))
        self.status = w.HTML()
        self.message = w.HTML()
        self.table = w.HTML()
        self.tree_picker = w.Dropdown(description="Tree", options=[])
        self.preview = w.Image(format="jpeg", layout=w.Layout(width=f"{PREVIEW_WIDTH}px"))

        style = {"description_width": "0px"}
        slider = w.Layout(width="330px")
        self.auto_age = w.Checkbox(value=defaults.track_age is None, description="auto", indent=False,
                                   tooltip=AUTO_AGE_HELP, layout=w.Layout(width="330px"))
        self.track_age = w.IntSlider(value=defaults.track_age or 6, min=1, max=40, disabled=defaults.track_age is None,
                                     description="Frames a fruit must be seen", style=style, layout=slider,
                                     continuous_update=False)
        self.size_range = w.FloatRangeSlider(value=(defaults.size_min, defaults.size_max), min=0.0, max=8.0, step=0.1,
                                             description="Fruit size kept (x average)", style=style, layout=slider,
                                             continuous_update=False, readout_format=".1f")
        self.depth_factor = w.FloatSlider(value=defaults.depth_factor, min=1.0, max=3.0, step=0.05,
                                          description="Row behind starts at (x row distance)", style=style,
                                          layout=slider, continuous_update=False)
        self.depth_rule = w.ToggleButtons(options=[("nearest row", "near_cluster"), ("all fruit (paper)", "paper")],
                                          value=defaults.depth_rule, description="Row distance from",
                                          style=style, tooltips=["the distance of the row being counted",
                                                                 "the mean distance of every fruit, as in the paper"])
        self.duplicate_distance = w.FloatSlider(value=defaults.duplicate_distance, min=0.0, max=4.0, step=0.1,
                                                description="Merge fruit closer than (x radius)", style=style,
                                                layout=slider, continuous_update=False)
        self.threshold_widgets = [self.auto_age, self.track_age, self.size_range, self.depth_factor, self.depth_rule,
                                  self.duplicate_distance]
        self.export_button = w.Button(description="Export report", icon="download", disabled=True,
                                      tooltip="write counts.csv and report.html to the run folder")
        self.download = w.HTML()
        self.summary = w.HTML()
        self.counts_chart = go.FigureWidget()
        self.error_chart = go.FigureWidget()
        self.size_chart = go.FigureWidget()
        self.tree_view = w.Image(format="jpeg", layout=w.Layout(width="640px"))
        self.tree_frame = w.IntSlider(description="Frame", min=1, max=1, value=1, continuous_update=False,
                                      layout=w.Layout(width="640px"))
        self.tree_caption = w.HTML()
        self.map_box = w.HTML("<p>The 3D map appears once the fruit are counted.</p>")

        header = w.HTML(CSS + "<h2>fruitapp: fruit counts per tree</h2>"
                        f"<p>Data roots: {html.escape(', '.join(map(str, self.roots)))}.</p>" + HELP_HTML)
        def labelled(widget, text: str, tip: str):
            widget.description = ""
            return w.VBox([w.HTML(f"<span title='{html.escape(tip)}'>{html.escape(text)}</span>"), widget],
                          layout=w.Layout(margin="0 0 6px 0"))

        thresholds = w.VBox([
            w.HTML("<b>Counting rules</b>"),
            labelled(self.track_age, "Frames a fruit must be followed to count",
                     "A fruit seen in fewer frames is not counted (flicker, leaves, passing glints)."),
            self.auto_age,
            labelled(self.size_range, "Fruit size kept (x the average fruit)",
                     "Smaller or larger blobs are not fruit: specks, tags, clusters of leaves."),
            labelled(self.depth_factor, "Fruit from the row behind: farther than (x the row distance)",
                     "Fruit this much farther than the row you film belong to the next row."),
            labelled(self.depth_rule, "Row distance measured from",
                     "'nearest row' keeps working when the row behind shows as many fruit as yours."),
            labelled(self.duplicate_distance, "One fruit seen twice: closer than (x its radius)",
                     "A fruit lost behind a leaf and found again is counted once."),
            w.HTML("<hr>"), self.export_button, self.download],
            layout=w.Layout(width="360px", min_width="360px", padding="0 12px 0 0"))
        counts_tab = w.VBox([self.summary, self.counts_chart, self.error_chart])
        trees_tab = w.VBox([self.tree_picker, self.tree_caption, self.tree_frame, self.tree_view])
        dataset_tab = w.VBox([self.table, self.preview])
        self.tabs = w.Tab(children=[counts_tab, self.size_chart, trees_tab, self.map_box, dataset_tab],
                          layout=w.Layout(flex="1 1 auto", min_width="600px"))
        for i, title in enumerate(["Counts", "Fruit size", "Tree view", "3D map", "Dataset"]):
            self.tabs.set_title(i, title)
        self.widget = w.VBox([
            header,
            w.HBox([self.dataset_picker, self.path_box, self.open_button]),
            w.HBox([self.run_button, self.cancel_button, self.status]),
            w.Accordion(children=[w.HBox([self.workers, self.scheduler])], titles=("Many trees: parallel runs",)),
            w.HBox([self.tree_progress, self.stage_progress]),
            self.message,
            w.HBox([thresholds, self.tabs]),
        ])
        self.widget.add_class("fruitapp")

        self.dataset_picker.observe(lambda change: self.open(change["new"]), names="value")
        self.open_button.on_click(lambda _: self.open(self.path_box.value))
        self.run_button.on_click(lambda _: self.start_run())
        self.cancel_button.on_click(lambda _: self.cancel())
        self.export_button.on_click(lambda _: self.export())
        self.tree_picker.observe(lambda change: self.select_tree(change["new"]), names="value")
        self.tree_frame.observe(lambda change: self.draw_tree(), names="value")
        self.auto_age.observe(lambda change: self._auto_toggled(), names="value")
        for widget in self.threshold_widgets[1:]:
            widget.observe(lambda change: self.recount(), names="value")
        if datasets:
            self.open(str(datasets[0]))
        else:
            self.message.value = (f"<p>No dataset found under {html.escape(', '.join(map(str, self.roots)))}. "
                                  "Type a folder path above, or start with <code>fruitapp app --data-root DIR</code>.</p>")

    # -- datasets -----------------------------------------------------------------------------------

    def _label(self, path: Path) -> str:
        for root in self.roots:
            if root in path.parents:
                return str(path.relative_to(root))
        return path.name

    def _error(self, text: str) -> None:
        self.message.value = f"<p class='bad' style='color:#b00'>{html.escape(text)}</p>"

    def open(self, path: str | None) -> None:
        """Open a dataset folder; a bad or refused path shows its message and keeps the old one."""
        if not path:
            return
        if self._worker is not None and self._worker.is_alive():
            self._error("A count is running; cancel it or wait before opening another dataset.")
            return
        try:
            dataset = open_dataset(resolve_inside_roots(path, self.roots))
            rows = describe(dataset)
        except FruitappError as exc:
            self._error(str(exc))
            return
        self.dataset = dataset
        self.message.value = (f"<p>{html.escape(str(dataset.root))}: {len(rows)} trees, "
                              f"{sum(r.frames for r in rows)} frames, ground truth for {len(dataset.ground_truth)}.</p>")
        self.table.value = rows_html(rows)
        self.tree_picker.options = dataset.trees
        self.tree_picker.value = dataset.trees[0]
        self.preview.value = preview_jpeg(dataset, dataset.trees[0])
        self.loaded, self.views, self._frame = None, {}, None
        self.export_button.disabled = True
        self.download.value = ""
        self._try_load_cached()

    @property
    def run_path(self) -> Path:
        from .session import run_dir_for

        return run_dir_for(self.dataset.root, self.runs_dir)

    def _try_load_cached(self) -> None:
        """Reopen a finished run of this dataset straight from its cache."""
        from .session import LoadedRun

        self.status.value = "<i>Not counted yet: press Count fruit.</i>"
        from .runfolder import RunFolder

        if not RunFolder(self.run_path).counts_path.is_file():
            return
        try:
            loaded = LoadedRun(self.run_path)
        except FruitappError:
            return
        if sorted(loaded.trees) != sorted(self.dataset.trees):
            return
        self._loaded(loaded, "Opened the saved counts of this dataset.")

    # -- running ------------------------------------------------------------------------------------

    def _progress(self, event) -> None:
        if self._cancel:
            raise RunCancelled("cancelled from the dashboard")
        if event.task == "trees":
            self.tree_progress.max = max(event.total or 1, 1)
            self.tree_progress.value = event.done
            if event.message:  # a batch reports finished trees, not their steps
                self.status.value = f"{event.done} of {event.total} trees done (last: {html.escape(event.message)})"
            return
        if event.total:
            self.stage_progress.max = event.total
            self.stage_progress.value = min(event.done, event.total)
        words = {"detections": "finding fruit", "tracks": "following fruit", "sfm": "building the 3D model",
                 "landmarks": "placing fruit in 3D"}.get(event.task, event.task)
        self.stage_progress.description = "Step"
        self.status.value = f"{html.escape(event.tree or '')}: {words} ({event.done}/{event.total or '?'})"

    def start_run(self, wait: bool = False) -> None:
        """Count the open dataset in a background thread (``wait`` for tests)."""
        import threading

        if self.dataset is None or (self._worker is not None and self._worker.is_alive()):
            return
        self._cancel = False
        self.run_button.disabled, self.cancel_button.disabled = True, False
        self.tree_progress.value = 0
        self.status.value = "Starting..."
        self._worker = threading.Thread(target=self._run, daemon=True)
        self._worker.start()
        if wait:
            self._worker.join()

    def _run(self) -> None:
        from .config import PipelineConfig
        from .pipeline import count_dataset
        from .runfolder import RunFolder
        from .session import LoadedRun

        try:
            run_path = self.run_path
            try:
                config = RunFolder(run_path).read_config(default=PipelineConfig())
            except FruitappError:
                config = PipelineConfig()
            scheduler = self.scheduler.value.strip()
            if self.workers.value > 1 or scheduler:
                from .batch import count_dataset_distributed

                batch = count_dataset_distributed(self.dataset, run_path, config, workers=self.workers.value,
                                                  scheduler=scheduler or None, report=self._progress)
                if batch.failed:
                    self._error("Not counted: " + "; ".join(f"{t} ({e})" for t, e in batch.failed.items()))
            else:
                count_dataset(self.dataset, run_path, config, report=self._progress)
            self._loaded(LoadedRun(run_path, skip_incomplete=True), "Counted.")
        except RunCancelled:
            self.status.value = "<b>Cancelled.</b> Finished steps are kept; Count fruit resumes from there."
        except FruitappError as exc:
            self._error(str(exc))
            self.status.value = "<b>Stopped by an error</b> (see above)."
        except Exception as exc:  # noqa: BLE001 - the page must say what went wrong, not die silently
            self._error(f"Unexpected error: {exc!r}")
            self.status.value = "<b>Stopped by an error</b> (see above)."
        finally:
            self.run_button.disabled, self.cancel_button.disabled = False, True

    def cancel(self) -> None:
        self._cancel = True
        self.status.value = "Cancelling after the current step..."

    def _loaded(self, loaded, note: str) -> None:
        self.loaded = loaded
        correct = loaded.config.correct
        self._set_thresholds(correct)
        self.tree_progress.max = self.tree_progress.value = max(len(loaded.trees), 1)
        self.export_button.disabled = False
        self.status.value = f"<b>{html.escape(note)}</b> Run folder: <code>{html.escape(str(loaded.run.path))}</code>"
        self.select_tree(self.tree_picker.value)  # sets the tree and its frame; draws nothing before the count
        self.recount()

    def _set_thresholds(self, correct) -> None:
        self._quiet = True
        try:
            self.auto_age.value = correct.track_age is None
            self.track_age.disabled = correct.track_age is None
            if correct.track_age is not None:
                self.track_age.value = correct.track_age
            self.size_range.value = (correct.size_min, correct.size_max)
            self.depth_factor.value = correct.depth_factor
            self.depth_rule.value = correct.depth_rule
            self.duplicate_distance.value = correct.duplicate_distance
        finally:
            self._quiet = False

    # -- thresholds, charts, map --------------------------------------------------------------------

    def correct_config(self):
        from .config import CorrectConfig

        low, high = self.size_range.value
        run_config = self.loaded.config.correct if self.loaded else CorrectConfig()  # what has no widget
        return CorrectConfig(track_age=None if self.auto_age.value else int(self.track_age.value),
                             track_age_fraction=run_config.track_age_fraction,
                             duplicate_reprojection=run_config.duplicate_reprojection,
                             size_min=float(low), size_max=float(max(high, low + 0.1)),
                             depth_factor=float(self.depth_factor.value), depth_rule=self.depth_rule.value,
                             duplicate_distance=float(self.duplicate_distance.value))

    def _auto_toggled(self) -> None:
        self.track_age.disabled = self.auto_age.value
        if not self.auto_age.value and self.views:  # start the slider from the auto value in use
            self._quiet = True
            self.track_age.value = next(iter(self.views.values())).min_age
            self._quiet = False
        self.recount()

    def recount(self) -> None:
        """Re-count every tree from the loaded cache and redraw everything (no file is written)."""
        from .charts import counts_figure, error_figure, size_figure, summary_table_html, update_charts

        if self.loaded is None or self._quiet:
            return
        correct = self.correct_config()
        self.views = self.loaded.count(correct)
        if not self.counts_chart.data or list(self.counts_chart.data[0].x) != list(self.views):
            for widget, figure in ((self.counts_chart, counts_figure(self.views)),
                                   (self.error_chart, error_figure(self.views)),
                                   (self.size_chart, size_figure(self.views, correct))):
                with widget.batch_update():
                    widget.data = ()
                    widget.layout = figure.layout
                    for trace in figure.data:
                        widget.add_trace(trace)
            for trace in self.counts_chart.data:
                trace.on_click(lambda trace, points, state: self._bar_clicked(points))
        else:
            update_charts(self.counts_chart, self.error_chart, self.size_chart, self.views, correct)
        self.summary.value = summary_table_html(self.views)
        self.download.value = ""
        self.draw_tree()
        self.update_map()

    def _bar_clicked(self, points) -> None:
        if points.xs:
            self.tree_picker.value = points.xs[0]
            self.tabs.selected_index = 2

    def select_tree(self, tree: str | None) -> None:
        if not tree or self.dataset is None:
            return
        self.selected_tree = tree
        try:
            self.preview.value = preview_jpeg(self.dataset, tree)
        except FruitappError as exc:
            self._error(str(exc))
        if self.loaded is not None and tree in self.loaded.outputs:
            frames = self.loaded.outputs[tree]["tracks"].num_frames
            self._quiet = True
            self.tree_frame.max = max(frames, 1)
            self.tree_frame.value = max(1, (frames + 1) // 2)
            self._quiet = False
            self.draw_tree()
            self.update_map()

    def draw_tree(self) -> None:
        """The selected frame of the selected tree with its tracks (blue new, cyan followed, green counted)."""
        from .draw import draw_frame

        tree = self.selected_tree
        if self.loaded is None or tree not in self.views or self._quiet:
            return
        view = self.views[tree]
        k = self.tree_frame.value - 1
        if self._frame is None or self._frame[:2] != (tree, k):
            source = self.dataset.sequence(tree).open(step=self.loaded.config.input.frame_step)
            self._frame = (tree, k, source.frame(min(k, len(source) - 1)).image)
        drawn = draw_frame(self._frame[2], self.loaded.outputs[tree]["tracks"], k, view.min_age)
        scale = 640 / drawn.shape[1]
        drawn = cv2.resize(drawn, (640, max(1, round(drawn.shape[0] * scale))), interpolation=cv2.INTER_AREA)
        self.tree_view.value = cv2.imencode(".jpg", drawn, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()
        r = view.result
        self.tree_caption.value = (f"<b>{html.escape(tree)}</b>: {r.corrected} fruit after correction "
                                   f"({r.uncorrected} before){'' if r.ground_truth is None else f', {r.ground_truth} counted by hand'}. "
                                   f"Boxes: <span style='color:#0050ff'>blue</span> new, "
                                   f"<span style='color:#00b0b0'>cyan</span> followed, "
                                   f"<span style='color:#00a000'>green</span> counted (seen in {view.min_age}+ frames).")

    def update_map(self) -> None:
        if not self.show_map or self.loaded is None or self.selected_tree not in self.views:
            return
        try:
            from .map3d import FruitMap

            if self._map is None:
                self._map = FruitMap.shared()
            tree = self.selected_tree
            shown = self._map.show(self.views[tree].correction, self.loaded.outputs[tree]["sfm"].full())
        except Exception as exc:  # noqa: BLE001 - a 3D view problem must not break the counts
            self.map_box.value = f"<p class='bad'>The 3D map could not start: {html.escape(repr(exc))}</p>"
            return
        url = self._map.url
        self.map_box.value = (
            f"<p><b>{html.escape(self.selected_tree)}</b>: {shown['kept']} counted fruit (red), {shown['size']} too "
            f"small or large (blue), {shown['depth']} from the row behind (grey), {shown['duplicate']} counted twice "
            f"(orange); cameras in black. Checkboxes in the map's panel hide a group. "
            f"<a href='{url}' target='_blank'>Open the map full-page</a></p>"
            f"<iframe src='{url}' style='width:100%;height:520px;border:1px solid #ccc'></iframe>")

    # -- export -------------------------------------------------------------------------------------

    def export(self) -> None:
        """counts.csv and report.html into the run folder, with the thresholds now set; and a download link."""
        import base64

        from .report_html import write_report

        if self.loaded is None:
            return
        correct = self.correct_config()
        try:
            self.loaded.save(correct)
            path = write_report(self.loaded.run.report_path, self.loaded.count(correct), correct,
                                self.loaded.config, str(self.loaded.dataset))
        except FruitappError as exc:
            self._error(str(exc))
            return
        csv_data = base64.b64encode(self.loaded.run.counts_path.read_bytes()).decode()
        report_data = base64.b64encode(path.read_bytes()).decode()
        self.download.value = (
            f"<p>Saved to <code>{html.escape(str(self.loaded.run.path))}</code>:<br>"
            f"<a download='counts.csv' href='data:text/csv;base64,{csv_data}'>counts.csv</a> &middot; "
            f"<a download='{path.name}' href='data:text/html;base64,{report_data}'>{path.name}</a></p>")


def build_dashboard(roots: list[Path] | None = None):
    """The dashboard's root widget (display it, or let Voila render it)."""
    return Dashboard(roots).widget
