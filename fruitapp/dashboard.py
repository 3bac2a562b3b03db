"""The Voila dashboard: widgets and layout over a :class:`~fruitapp.controller.Controller`.

An agronomist picks a dataset (the bundled samples, or a folder under the data roots), presses
Count, watches the progress, then tunes the thresholds; every change re-counts from the cached
tracks and 3D fruit in memory and redraws the tabs. The report (counts.csv and a self-contained HTML
file) is written to the run folder and offered as a download. app.ipynb only calls
:func:`build_dashboard`.

State, the background run and the export live in the controller; this module only shows them.
Each tab is a :class:`Tab` (a title, a widget, a ``refresh``), so a new tab plugs in by adding one
to ``Dashboard.tabs_list``.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from .browse import PREVIEW_WIDTH, data_roots, preview_jpeg, rows_html
from .config import PAPER_TRACK_AGE_FRACTION, CorrectConfig
from .controller import Controller, Listener
from .errors import FruitappError
from .io import Dataset
from .progress import ProgressEvent

STAGE_WORDS = {"detections": "finding fruit", "tracks": "following fruit", "sfm": "building the 3D model",
               "landmarks": "placing fruit in 3D"}
SLIDER_LAYOUT = {"width": "330px"}


AUTO_AGE_HELP = (f"auto: a share ({CorrectConfig.track_age_fraction:g} by default) of the frames a fruit stays in view; "
                 f"the paper used {PAPER_TRACK_AGE_FRACTION:.2f}, which misses fruit seen only between leaves")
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




class Tab:
    """One tab of the dashboard: ``widget`` under ``title``; ``refresh`` redraws it from the controller."""

    title = ""

    def __init__(self, board: "Dashboard"):
        self.board = board
        self.widget = None

    def refresh(self) -> None:
        """After a count or re-count, or another tree picked."""


class CountsTab(Tab):
    title = "Counts"

    def __init__(self, board: "Dashboard"):
        import ipywidgets as w
        import plotly.graph_objects as go

        super().__init__(board)
        self.summary = w.HTML()
        self.counts_chart = go.FigureWidget()
        self.error_chart = go.FigureWidget()
        self.widget = w.VBox([self.summary, self.counts_chart, self.error_chart])

    def refresh(self) -> None:
        from .charts import counts_figure, error_figure, summary_table_html, update_charts

        views = self.board.controller.views
        if not views:
            return
        if not self.counts_chart.data or list(self.counts_chart.data[0].x) != list(views):
            for widget, figure in ((self.counts_chart, counts_figure(views)), (self.error_chart, error_figure(views))):
                _replace_figure(widget, figure)
            for trace in self.counts_chart.data:
                trace.on_click(lambda trace, points, state: self.board.show_tree(points.xs[0]) if points.xs else None)
        else:
            update_charts(self.counts_chart, self.error_chart, views)
        self.summary.value = summary_table_html(views)


class SizeTab(Tab):
    title = "Fruit size"

    def __init__(self, board: "Dashboard"):
        import plotly.graph_objects as go

        super().__init__(board)
        self.size_chart = go.FigureWidget()
        self.widget = self.size_chart

    def refresh(self) -> None:
        from .charts import size_figure, update_size_chart

        views, correct = self.board.controller.views, self.board.controller.correct
        if not views:
            return
        if not self.size_chart.data:
            _replace_figure(self.size_chart, size_figure(views, correct))
        else:
            update_size_chart(self.size_chart, views, correct)


class TreeViewTab(Tab):
    title = "Tree view"

    def __init__(self, board: "Dashboard"):
        import ipywidgets as w

        super().__init__(board)
        self.tree_view = w.Image(format="jpeg", layout=w.Layout(width="640px"))
        self.tree_frame = w.IntSlider(description="Frame", min=1, max=1, value=1, continuous_update=False,
                                      layout=w.Layout(width="640px"))
        self.tree_caption = w.HTML()
        self.tree_frame.observe(lambda change: self.refresh(), names="value")
        self.widget = w.VBox([board.tree_picker, self.tree_caption, self.tree_frame, self.tree_view])

    def tree_changed(self, tree: str) -> None:
        frames = self.board.controller.frame_count(tree)
        if frames:
            with self.board.quiet():
                self.tree_frame.max = max(frames, 1)
                self.tree_frame.value = max(1, (frames + 1) // 2)

    def refresh(self) -> None:
        if self.board.is_quiet:
            return
        controller, tree = self.board.controller, self.board.selected_tree
        image = controller.tree_frame_jpeg(tree, self.tree_frame.value - 1) if tree else None
        if image is None:
            return
        self.tree_view.value = image
        view = controller.views[tree]
        r = view.result
        truth = "" if r.ground_truth is None else f", {r.ground_truth} counted by hand"
        self.tree_caption.value = (f"<b>{html.escape(tree)}</b>: {r.corrected} fruit after correction "
                                   f"({r.uncorrected} before){truth}. "
                                   f"Boxes: <span style='color:#0050ff'>blue</span> new, "
                                   f"<span style='color:#00b0b0'>cyan</span> followed, "
                                   f"<span style='color:#00a000'>green</span> counted (seen in {view.min_age}+ frames).")


class MapTab(Tab):
    title = "3D map"

    def __init__(self, board: "Dashboard", show_map: bool = True):
        import ipywidgets as w

        super().__init__(board)
        self.show_map = show_map
        self._map = None
        self.map_box = w.HTML("<p>The 3D map appears once the fruit are counted.</p>")
        self.widget = self.map_box

    def refresh(self) -> None:
        controller, tree = self.board.controller, self.board.selected_tree
        if not self.show_map or controller.loaded is None or tree not in controller.views:
            return
        try:
            from .map3d import FruitMap

            if self._map is None:
                self._map = FruitMap.shared()
            shown = self._map.show(controller.views[tree].correction, controller.loaded.outputs[tree]["sfm"].full())
        except Exception as exc:  # noqa: BLE001 - a 3D view problem must not break the counts
            self.map_box.value = f"<p class='bad'>The 3D map could not start: {html.escape(repr(exc))}</p>"
            return
        url = self._map.url
        self.map_box.value = (
            f"<p><b>{html.escape(tree)}</b>: {shown['kept']} counted fruit (red), {shown['size']} too "
            f"small or large (blue), {shown['depth']} from the row behind (grey), {shown['duplicate']} counted twice "
            f"(orange); cameras in black. Checkboxes in the map's panel hide a group. "
            f"<a href='{url}' target='_blank'>Open the map full-page</a></p>"
            f"<iframe src='{url}' style='width:100%;height:520px;border:1px solid #ccc'></iframe>")


class DatasetTab(Tab):
    title = "Dataset"

    def __init__(self, board: "Dashboard"):
        import ipywidgets as w

        super().__init__(board)
        self.table = w.HTML()
        self.preview = w.Image(format="jpeg", layout=w.Layout(width=f"{PREVIEW_WIDTH}px"))
        self.widget = w.VBox([self.table, self.preview])

    def tree_changed(self, tree: str) -> None:
        try:
            self.preview.value = preview_jpeg(self.board.controller.dataset, tree)
        except FruitappError as exc:
            self.board.on_error(str(exc))


def _replace_figure(widget, figure) -> None:
    with widget.batch_update():
        widget.data = ()
        widget.layout = figure.layout
        for trace in figure.data:
            widget.add_trace(trace)


class ThresholdPanel:
    """The counting rules on the left: one widget per ``CorrectConfig`` field a user tunes."""

    def __init__(self, board: "Dashboard"):
        import ipywidgets as w

        self.board = board
        defaults = CorrectConfig()
        style = {"description_width": "0px"}
        slider = w.Layout(**SLIDER_LAYOUT)
        self.auto_age = w.Checkbox(value=defaults.track_age is None, description="auto", indent=False,
                                   tooltip=AUTO_AGE_HELP, layout=w.Layout(**SLIDER_LAYOUT))
        self.track_age = w.IntSlider(value=defaults.track_age or 6, min=1, max=40, disabled=defaults.track_age is None,
                                     style=style, layout=slider, continuous_update=False)
        self.size_range = w.FloatRangeSlider(value=(defaults.size_min, defaults.size_max), min=0.0, max=8.0, step=0.1,
                                             style=style, layout=slider, continuous_update=False, readout_format=".1f")
        self.depth_factor = w.FloatSlider(value=defaults.depth_factor, min=1.0, max=3.0, step=0.05, style=style,
                                          layout=slider, continuous_update=False)
        self.depth_rule = w.ToggleButtons(options=[("nearest row", "near_cluster"), ("all fruit (paper)", "paper")],
                                          value=defaults.depth_rule, style=style,
                                          tooltips=["the distance of the row being counted",
                                                    "the mean distance of every fruit, as in the paper"])
        self.duplicate_distance = w.FloatSlider(value=defaults.duplicate_distance, min=0.0, max=4.0, step=0.1,
                                                style=style, layout=slider, continuous_update=False)

        def labelled(widget, text: str, tip: str):
            return w.VBox([w.HTML(f"<span title='{html.escape(tip)}'>{html.escape(text)}</span>"), widget],
                          layout=w.Layout(margin="0 0 6px 0"))

        self.rows = [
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
        ]
        self.auto_age.observe(lambda change: self._auto_toggled(), names="value")
        for widget in (self.track_age, self.size_range, self.depth_factor, self.depth_rule, self.duplicate_distance):
            widget.observe(lambda change: self.changed(), names="value")

    def values(self) -> dict:
        """The widgets as ``CorrectConfig`` field changes (the fields without a widget keep the run's)."""
        low, high = self.size_range.value
        return {"track_age": None if self.auto_age.value else int(self.track_age.value),
                "size_min": float(low), "size_max": float(max(high, low + 0.1)),
                "depth_factor": float(self.depth_factor.value), "depth_rule": self.depth_rule.value,
                "duplicate_distance": float(self.duplicate_distance.value)}

    def show(self, correct: CorrectConfig) -> None:
        """Move the widgets to ``correct`` without re-counting."""
        with self.board.quiet():
            self.auto_age.value = correct.track_age is None
            self.track_age.disabled = correct.track_age is None
            if correct.track_age is not None:
                self.track_age.value = correct.track_age
            self.size_range.value = (correct.size_min, correct.size_max)
            self.depth_factor.value = correct.depth_factor
            self.depth_rule.value = correct.depth_rule
            self.duplicate_distance.value = correct.duplicate_distance

    def _auto_toggled(self) -> None:
        self.track_age.disabled = self.auto_age.value
        views = self.board.controller.views
        if not self.auto_age.value and views:  # start the slider from the auto value in use
            with self.board.quiet():
                self.track_age.value = next(iter(views.values())).min_age
        self.changed()

    def changed(self) -> None:
        if not self.board.is_quiet:
            self.board.recount()


class Dashboard(Listener):
    """The widget tree over a :class:`Controller`. ``widget`` is what the notebook displays."""

    def __init__(self, roots: list[Path] | None = None, runs_dir: Path | None = None, show_map: bool = True):
        import ipywidgets as w

        from .browse import find_datasets

        self.controller = Controller(roots if roots is not None else data_roots(), runs_dir, listener=self)
        self.selected_tree: str | None = None
        self._quiet = 0  # > 0 while widgets are moved by code, so their observers do not re-count

        datasets = find_datasets(self.controller.roots)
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
        self.tree_picker = w.Dropdown(description="Tree", options=[])
        self.export_button = w.Button(description="Export report", icon="download", disabled=True,
                                      tooltip="write counts.csv and report.html to the run folder")
        self.download = w.HTML()
        self.thresholds = ThresholdPanel(self)

        self.counts_tab, self.size_tab = CountsTab(self), SizeTab(self)
        self.tree_tab, self.map_tab, self.dataset_tab = TreeViewTab(self), MapTab(self, show_map), DatasetTab(self)
        self.tabs_list: list[Tab] = [self.counts_tab, self.size_tab, self.tree_tab, self.map_tab, self.dataset_tab]
        self.tabs = w.Tab(children=[t.widget for t in self.tabs_list], layout=w.Layout(flex="1 1 auto", min_width="600px"))
        for i, tab in enumerate(self.tabs_list):
            self.tabs.set_title(i, tab.title)

        header = w.HTML(CSS + "<h2>fruitapp: fruit counts per tree</h2>"
                        f"<p>Data roots: {html.escape(', '.join(map(str, self.controller.roots)))}.</p>" + HELP_HTML)
        panel = w.VBox([w.HTML("<b>Counting rules</b>"), *self.thresholds.rows, w.HTML("<hr>"), self.export_button,
                        self.download], layout=w.Layout(width="360px", min_width="360px", padding="0 12px 0 0"))
        self.widget = w.VBox([
            header,
            w.HBox([self.dataset_picker, self.path_box, self.open_button]),
            w.HBox([self.run_button, self.cancel_button, self.status]),
            w.Accordion(children=[w.HBox([self.workers, self.scheduler])], titles=("Many trees: parallel runs",)),
            w.HBox([self.tree_progress, self.stage_progress]),
            self.message,
            w.HBox([panel, self.tabs]),
        ])
        self.widget.add_class("fruitapp")

        self.dataset_picker.observe(lambda change: self.open(change["new"]), names="value")
        self.open_button.on_click(lambda _: self.open(self.path_box.value))
        self.run_button.on_click(lambda _: self.start_run())
        self.cancel_button.on_click(lambda _: self.controller.cancel())
        self.export_button.on_click(lambda _: self.export())
        self.tree_picker.observe(lambda change: self.select_tree(change["new"]), names="value")
        if datasets:
            self.open(str(datasets[0]))
        else:
            self.message.value = (f"<p>No dataset found under {html.escape(', '.join(map(str, self.controller.roots)))}. "
                                  "Type a folder path above, or start with <code>fruitapp app --data-root DIR</code>.</p>")

    # -- quiet updates ------------------------------------------------------------------------------

    class _Quiet:
        def __init__(self, board: "Dashboard"):
            self.board = board

        def __enter__(self):
            self.board._quiet += 1

        def __exit__(self, *exc):
            self.board._quiet -= 1

    def quiet(self) -> "Dashboard._Quiet":
        """Widgets moved inside this block do not re-count."""
        return Dashboard._Quiet(self)

    @property
    def is_quiet(self) -> bool:
        return self._quiet > 0

    # -- what the tests and the notebook reach -------------------------------------------------------

    @property
    def dataset(self) -> Dataset | None:
        return self.controller.dataset

    @property
    def loaded(self):
        return self.controller.loaded

    @property
    def views(self):
        return self.controller.views

    def __getattr__(self, name: str):
        # the tabs' widgets (summary, size_chart, tree_view, ...) read as the board's own
        if name.startswith("_") or name in ("tabs_list", "thresholds"):
            raise AttributeError(name)
        for owner in [*self.__dict__.get("tabs_list", []), self.__dict__.get("thresholds")]:
            if owner is not None and name in vars(owner):
                return vars(owner)[name]
        raise AttributeError(name)

    # -- actions ------------------------------------------------------------------------------------

    def _label(self, path: Path) -> str:
        for root in self.controller.roots:
            if root in path.parents:
                return str(path.relative_to(root))
        return path.name

    def open(self, path: str | None) -> None:
        self.controller.open(path)

    def start_run(self, wait: bool = False) -> None:
        """Count the open dataset in the background (``wait`` for tests)."""
        if self.controller.running or self.controller.dataset is None:
            return
        self.run_button.disabled, self.cancel_button.disabled = True, False
        self.tree_progress.value = 0
        self.controller.start_run(self.workers.value, self.scheduler.value, wait=wait)

    def cancel(self) -> None:
        self.controller.cancel()

    def recount(self) -> None:
        """Re-count every tree from memory at the widgets' thresholds and redraw every tab."""
        if self.controller.loaded is None or self.is_quiet:
            return
        try:
            self.controller.recount(**self.thresholds.values())
        except FruitappError as exc:
            self.on_error(str(exc))
            return
        self.download.value = ""
        self.refresh()

    def refresh(self) -> None:
        for tab in self.tabs_list:
            tab.refresh()

    def show_tree(self, tree: str) -> None:
        """A bar clicked: that tree in the tree view."""
        self.tree_picker.value = tree
        self.tabs.selected_index = self.tabs_list.index(self.tree_tab)

    def select_tree(self, tree: str | None) -> None:
        if not tree or self.controller.dataset is None:
            return
        self.selected_tree = tree
        self.dataset_tab.tree_changed(tree)
        self.tree_tab.tree_changed(tree)
        if self.controller.loaded is not None:
            self.tree_tab.refresh()
            self.map_tab.refresh()

    def export(self) -> None:
        """counts.csv and report.html into the run folder, with the thresholds now set; and download links."""
        try:
            exported = self.controller.export()
        except FruitappError as exc:
            self.on_error(str(exc))
            return
        if exported is None:
            return
        csv_data = base64.b64encode(exported.counts.read_bytes()).decode()
        report_data = base64.b64encode(exported.report.read_bytes()).decode()
        name = exported.report.name
        self.download.value = (
            f"<p>Saved to <code>{html.escape(str(exported.report.parent))}</code>:<br>"
            f"<a download='{exported.counts.name}' href='data:text/csv;base64,{csv_data}'>{exported.counts.name}</a> &middot; "
            f"<a download='{name}' href='data:text/html;base64,{report_data}'>{name}</a></p>")

    # -- Listener: what the controller says ---------------------------------------------------------

    def on_error(self, text: str) -> None:
        self.message.value = f"<p class='bad' style='color:#b00'>{html.escape(text)}</p>"

    def on_status(self, text: str) -> None:
        if text.startswith("Not counted yet"):
            self.status.value = f"<i>{html.escape(text)}</i>"
        elif text.startswith(("Cancelled.", "Stopped by an error")):
            head, _, rest = text.partition(".")
            self.status.value = f"<b>{html.escape(head)}.</b>{html.escape(rest)}"
        else:
            self.status.value = html.escape(text)

    def on_progress(self, event: ProgressEvent) -> None:
        if event.task == "trees":
            self.tree_progress.max = max(event.total or 1, 1)
            self.tree_progress.value = event.done
            if event.message:  # a batch reports finished trees, not their steps
                self.status.value = f"{event.done} of {event.total} trees done (last: {html.escape(event.message)})"
            return
        if event.total:
            self.stage_progress.max = event.total
            self.stage_progress.value = min(event.done, event.total)
        words = STAGE_WORDS.get(event.task, event.task)
        self.status.value = f"{html.escape(event.tree or '')}: {words} ({event.done}/{event.total or '?'})"

    def on_opened(self, dataset: Dataset, rows) -> None:
        self.message.value = (f"<p>{html.escape(str(dataset.root))}: {len(rows)} trees, "
                              f"{sum(r.frames for r in rows)} frames, ground truth for {len(dataset.ground_truth)}.</p>")
        self.dataset_tab.table.value = rows_html(rows)
        with self.quiet():
            self.tree_picker.options = dataset.trees
            self.tree_picker.value = dataset.trees[0]
        self.select_tree(dataset.trees[0])
        self.export_button.disabled = True
        self.download.value = ""

    def on_loaded(self, note: str) -> None:
        loaded = self.controller.loaded
        self.thresholds.show(self.controller.correct)
        self.tree_progress.max = self.tree_progress.value = max(len(loaded.trees), 1)
        self.export_button.disabled = False
        self.status.value = f"<b>{html.escape(note)}</b> Run folder: <code>{html.escape(str(loaded.run.path))}</code>"
        self.select_tree(self.tree_picker.value)
        self.refresh()

    def on_run_finished(self) -> None:
        self.run_button.disabled, self.cancel_button.disabled = False, True


def build_dashboard(roots: list[Path] | None = None):
    """The dashboard's root widget (display it, or let Voila render it)."""
    return Dashboard(roots).widget
