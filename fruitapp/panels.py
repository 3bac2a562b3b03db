"""The dashboard's parts: the tabs (each a :class:`Tab`: a title, a widget, a ``refresh`` from the
controller) and the threshold panel. ``dashboard.Dashboard`` lays them out; a new tab is one more
:class:`Tab` subclass in its list."""

from __future__ import annotations

import html
from contextlib import AbstractContextManager
from typing import Any, Protocol

from .browse import PREVIEW_WIDTH, preview_jpeg
from .config import PAPER_TRACK_AGE_FRACTION, CorrectConfig
from .controller import Controller
from .errors import FruitappError


class Board(Protocol):
    """What a tab or panel may use of the dashboard that holds it."""

    controller: Controller
    selected_tree: str | None
    tree_picker: Any

    @property
    def is_quiet(self) -> bool: ...

    def quiet(self) -> AbstractContextManager: ...

    def show_tree(self, tree: str) -> None: ...

    def on_error(self, text: str) -> None: ...

    def recount(self) -> None: ...

SLIDER_LAYOUT = {"width": "330px"}
EMPTY_COUNTS = ("<p><i>The counts, their charts and the paper's summary table appear here once the fruit are "
                "counted.</i></p>")
EMPTY_MAP = "<p>The 3D map appears once the fruit are counted.</p>"
EMPTY_SIZES = "<p><i>The relative fruit sizes appear here once the fruit are counted.</i></p>"
AUTO_AGE_HELP = (f"auto: a share ({CorrectConfig.track_age_fraction:g} by default) of the frames a fruit stays in view; "
                 f"the paper used {PAPER_TRACK_AGE_FRACTION:.2f}, which misses fruit seen only between leaves")
class Tab:
    """One tab of the dashboard: ``widget`` under ``title``; ``refresh`` redraws it from the controller."""

    title = ""

    def __init__(self, board: "Board"):
        self.board = board
        self.widget = None

    def refresh(self) -> None:
        """After a count or re-count, or another tree picked."""

    def clear(self) -> None:
        """Another dataset was opened: nothing of the old one may stay on screen."""


class CountsTab(Tab):
    title = "Counts"

    def __init__(self, board: "Board"):
        import ipywidgets as w
        import plotly.graph_objects as go

        super().__init__(board)
        self.summary = w.HTML(EMPTY_COUNTS)
        self.counts_chart = go.FigureWidget()
        self.error_chart = go.FigureWidget()
        self.charts = w.VBox([self.counts_chart, self.error_chart], layout=w.Layout(display="none"))
        self.widget = w.VBox([self.summary, self.charts])

    def refresh(self) -> None:
        from .charts import counts_figure, error_figure, summary_table_html, update_charts

        views = self.board.controller.views
        if not views:
            return
        self.charts.layout.display = None  # empty axes before a count say nothing
        if not self.counts_chart.data or list(self.counts_chart.data[0].x) != list(views):
            self.counts_chart, self.error_chart = _new_figures(self.charts, counts_figure(views), error_figure(views))
            for trace in self.counts_chart.data:
                trace.on_click(lambda trace, points, state: self.board.show_tree(points.xs[0]) if points.xs else None)
        else:
            update_charts(self.counts_chart, self.error_chart, views)
        self.summary.value = summary_table_html(views)

    def clear(self) -> None:
        self.summary.value = EMPTY_COUNTS
        self.charts.layout.display = "none"
        self.counts_chart, self.error_chart = _new_figures(self.charts, go_figure(), go_figure())


class SizeTab(Tab):
    title = "Fruit size"

    def __init__(self, board: "Board"):
        import plotly.graph_objects as go

        import ipywidgets as w

        super().__init__(board)
        self.size_chart = go.FigureWidget()
        self.empty = w.HTML(EMPTY_SIZES)
        self.chart_box = w.VBox([self.size_chart], layout=w.Layout(display="none"))
        self.widget = w.VBox([self.empty, self.chart_box])

    def refresh(self) -> None:
        from .charts import size_figure, update_size_chart

        views, correct = self.board.controller.views, self.board.controller.correct
        if not views:
            return
        self.empty.value = ""
        self.chart_box.layout.display = None
        if not self.size_chart.data:
            self.size_chart, = _new_figures(self.chart_box, size_figure(views, correct))
        else:
            update_size_chart(self.size_chart, views, correct)

    def clear(self) -> None:
        self.empty.value = EMPTY_SIZES
        self.chart_box.layout.display = "none"
        self.size_chart, = _new_figures(self.chart_box, go_figure())


class TreeViewTab(Tab):
    title = "Tree view"

    def __init__(self, board: "Board"):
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
        warning = f"<p class='bad' style='color:#b00'>Warning: {html.escape(r.warning)}</p>" if r.warning else ""
        self.tree_caption.value = warning + (f"<b>{html.escape(tree)}</b>: {r.corrected} fruit after correction "
                                   f"({r.uncorrected} before){truth}. "
                                   f"Boxes: <span style='color:#0050ff'>blue</span> new, "
                                   f"<span style='color:#00b0b0'>cyan</span> followed, "
                                   f"<span style='color:#00a000'>green</span> counted (seen in {view.min_age}+ frames).")

    def clear(self) -> None:
        self.tree_view.value = b""
        self.tree_caption.value = "<p><i>A frame of the picked tree, with its tracks, appears here once the fruit are counted.</i></p>"


class MapTab(Tab):
    title = "3D map"

    def __init__(self, board: "Board", show_map: bool = True):
        import ipywidgets as w

        super().__init__(board)
        self.show_map = show_map
        self._map = None
        self.map_box = w.HTML(EMPTY_MAP)
        self.widget = self.map_box

    def clear(self) -> None:
        self.map_box.value = EMPTY_MAP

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

    def __init__(self, board: "Board"):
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


def go_figure():
    import plotly.graph_objects as go

    return go.Figure()


def _new_figures(box, *figures) -> tuple:
    """Fresh FigureWidgets built with their data, put into ``box`` in place of the old ones. Filling an
    existing FigureWidget before the page has drawn it left it blank in a reopened run (issue #17);
    a widget that carries its data from the start draws it."""
    import plotly.graph_objects as go

    widgets = tuple(go.FigureWidget(figure) for figure in figures)
    box.children = widgets
    return widgets


class ThresholdPanel:
    """The counting rules on the left: one widget per ``CorrectConfig`` field a user tunes."""

    def __init__(self, board: "Board"):
        import ipywidgets as w

        self.board = board
        defaults = CorrectConfig()
        style = {"description_width": "0px"}
        slider = w.Layout(**SLIDER_LAYOUT)
        self.auto_age = w.Checkbox(value=defaults.track_age is None, description="auto", indent=False,
                                   tooltip=AUTO_AGE_HELP, layout=w.Layout(width="80px"))
        self.auto_age_in_use = w.HTML(layout=w.Layout(width="250px"))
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
            w.HBox([self.auto_age, self.auto_age_in_use]),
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

    def show_ages(self, views) -> None:
        """With auto on, the slider shows the age in use (the range when trees differ); off, nothing."""
        if not self.auto_age.value or not views:
            self.auto_age_in_use.value = ""
            return
        ages = sorted({v.min_age for v in views.values()})
        with self.board.quiet():
            self.track_age.value = ages[0]
        text = f"{ages[0]}" if len(ages) == 1 else f"{ages[0]}-{ages[-1]} by tree"
        self.auto_age_in_use.value = f"<span title='the automatic threshold per tree'>in use: {text} frames</span>"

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
