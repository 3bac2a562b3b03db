"""The dashboard's parts: the tabs (each a :class:`Tab`: a title, a widget, a ``refresh`` from the
controller) and ``dashboard.Dashboard`` lays them out; a new tab is one more
:class:`Tab` subclass in its list."""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Any, Protocol

import numpy as np

from ..core.errors import FruitappError
from ..core.hosts import map_address
from ..core.progress import SFM_CHUNKS_TASK, STAGES, RunClock, clock_text
from ..views.review import FATE_COLOURS, tree_colour
from ..views.rowview import row_map, row_trees
from .browse import PREVIEW_WIDTH, preview_jpeg
from .controller import Controller
from .plotlywidget import figure_widget
from .speeds import DEFAULT_SPEED, SPEEDS


class Board(Protocol):
    """What a tab or panel may use of the dashboard that holds it."""

    controller: Controller
    selected_tree: str | None
    tree_picker: Any

    @property
    def is_quiet(self) -> bool: ...

    def quiet(self) -> AbstractContextManager: ...

    def show_tree(self, tree: str) -> None: ...

    def show_track(self, track_id: int) -> None: ...

    def on_error(self, text: str) -> None: ...

    def recount(self) -> None: ...

    def start_run(self, wait: bool = False) -> None: ...

EMPTY_COUNTS = ("<p><i>The counts, their charts and the paper's summary table appear here once the fruit are "
                "counted.</i></p>")
EMPTY_MAP = "<p>The 3D map appears once the fruit are counted.</p>"
EMPTY_SIZES = "<p><i>The relative fruit sizes appear here once the fruit are counted.</i></p>"


class Tab:
    """One tab of the dashboard: ``widget`` under ``title``; ``refresh`` redraws it from the controller."""

    title = ""
    lazy = False
    """A lazy tab redraws only while it is shown (and once when it is picked after a change): its
    redraw costs more than a slider change should wait for."""

    def __init__(self, board: Board):
        self.board = board
        self.widget = None

    def refresh(self) -> None:
        """After a count or re-count, or another tree picked."""

    def clear(self) -> None:
        """Another dataset was opened: nothing of the old one may stay on screen."""

    def loaded(self) -> None:
        """A run was loaded (counted or reopened): the next refresh draws it from scratch."""

    def picked(self) -> None:
        """The tab was picked."""


class CountsTab(Tab):
    title = "Counts"

    def __init__(self, board: Board):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        from ..views.charts import TABLE_COLUMNS  # lazy: plotly is slow to import

        super().__init__(board)
        self.provenance = w.HTML()
        self.summary = w.HTML(EMPTY_COUNTS)
        self.sort_by = w.Dropdown(options=[(label, key) for key, label in TABLE_COLUMNS.items()], value="tree",
                                  description="Sort trees by", style={"description_width": "initial"},
                                  layout=w.Layout(width="260px"))
        self.descending = w.ToggleButton(value=False, description="smallest first", icon="sort-amount-asc",
                                         tooltip="press to sort the other way", layout=w.Layout(width="140px"))
        # its own horizontal scroll bar, under the table: on a 1024 px screen the columns from "merged tracks" on
        # were cut, with the only scroll bar at the foot of the long panel
        self.trees_table = w.HTML(layout=w.Layout(overflow="auto", max_width="100%"))
        self.counts_chart, self.error_chart = figure_widget(), figure_widget()
        self.charts = w.VBox([self.counts_chart, self.error_chart], layout=w.Layout(display="none"))
        self.table_box = w.VBox([w.HBox([self.sort_by, self.descending]), self.trees_table],
                                layout=w.Layout(display="none"))
        self.widget = w.VBox([self.provenance, self.summary, self.table_box, self.charts])
        self._rebuild = True
        for widget in (self.sort_by, self.descending):
            widget.observe(lambda change: self._draw_table(), names="value")
        self.descending.observe(lambda change: self._say_the_order(), names="value")

    def _say_the_order(self) -> None:
        """The button says the order the table is in, and changes with it."""
        self.descending.description = "largest first" if self.descending.value else "smallest first"
        self.descending.icon = "sort-amount-desc" if self.descending.value else "sort-amount-asc"

    def loaded(self) -> None:
        self._rebuild = True  # a new run: fresh figures, never old bars moved into place

    def refresh(self) -> None:
        from ..views.charts import (  # lazy: plotly is slow to import
            counts_figure,
            error_figure,
            summary_table_html,
            update_charts,
        )

        views = self.board.controller.views
        if not views:
            return
        self.charts.layout.display = self.table_box.layout.display = None  # empty axes before a count say nothing
        if self._rebuild or not self.counts_chart.data or list(self.counts_chart.data[0].x) != list(views):
            self._rebuild = False
            self.counts_chart, self.error_chart = new_figures(self.charts, counts_figure(views), error_figure(views))
            for trace in self.counts_chart.data:
                trace.on_click(lambda trace, points, state: self.board.show_tree(points.xs[0]) if points.xs else None)
        else:
            update_charts(self.counts_chart, self.error_chart, views)
        self.provenance.value = self.board.controller.provenance_html()
        self.summary.value = summary_table_html(views)
        self._draw_table()

    def _draw_table(self) -> None:
        from ..views.charts import tree_table_html  # lazy: plotly is slow to import

        views = self.board.controller.views
        if views:
            self.trees_table.value = tree_table_html(views, self.sort_by.value, self.descending.value, clickable=True)

    def clear(self) -> None:
        self.provenance.value = ""
        self.summary.value = EMPTY_COUNTS
        self.charts.layout.display = self.table_box.layout.display = "none"
        self.trees_table.value = ""
        self.counts_chart, self.error_chart = new_figures(self.charts, go_figure(), go_figure())


class SizeTab(Tab):
    title = "Fruit size"

    def __init__(self, board: Board):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        super().__init__(board)
        self.size_chart = figure_widget()
        self.empty = w.HTML(EMPTY_SIZES)
        self.chart_box = w.VBox([self.size_chart], layout=w.Layout(display="none"))
        self.widget = w.VBox([self.empty, self.chart_box])
        self._rebuild = True

    def loaded(self) -> None:
        self._rebuild = True

    def refresh(self) -> None:
        from ..views.charts import size_figure, update_size_chart  # lazy: plotly is slow to import

        views, correct = self.board.controller.views, self.board.controller.correct
        if not views:
            return
        self.empty.value = ""
        self.chart_box.layout.display = None
        if self._rebuild or not self.size_chart.data:
            self._rebuild = False
            self.size_chart, = new_figures(self.chart_box, size_figure(views, correct))
        else:
            update_size_chart(self.size_chart, views, correct)

    def clear(self) -> None:
        self.empty.value = EMPTY_SIZES
        self.chart_box.layout.display = "none"
        self.size_chart, = new_figures(self.chart_box, go_figure())


class MapTab(Tab):
    title = "3D map"
    lazy = True

    def __init__(self, board: Board, show_map: bool = True):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        super().__init__(board)
        self.show_map = show_map
        self._map = None
        self.map_caption = w.HTML(EMPTY_MAP)
        self.map_box = w.HTML()
        """The iframe, written once per server: a threshold change updates the scene, not the page."""
        self.widget = w.VBox([self.map_caption, self.map_box])

    def clear(self) -> None:
        self.map_caption.value = EMPTY_MAP

    def refresh(self) -> None:
        controller, tree = self.board.controller, self.board.selected_tree
        if not self.show_map or controller.loaded is None or tree not in controller.views:
            return
        try:
            from ..views.map3d import GROUPS, FruitMap  # lazy: scipy is slow to import

            if self._map is None:
                self._map = FruitMap.shared()
                self._map.on_pick = self._picked
            row = row_map(controller.loaded, controller.views, tree)
            shown = self._map.show(controller.views[tree].correction, controller.loaded.outputs[tree]["sfm"].full(), row)
        except Exception as exc:  # noqa: BLE001 - a 3D view problem must not break the counts
            self.map_caption.value = f"<p class='bad'>The 3D map could not start: {html.escape(repr(exc))}</p>"
            return
        url = map_address(self._map.port, self._map.url)
        unplaced = _not_placed(controller.views[tree].correction)
        legend = ", ".join(f"<span style='color:{FATE_COLOURS[fate]};font-size:140%'>&#9679;</span> "
                           f"{shown[key]} {html.escape(fate.value)}"
                           + (f" (and {unplaced[key]} not placed in 3D)" if unplaced.get(key) else "")
                           + (" (hidden at first: each fruit shows once)" if key == "merged" else "")
                           for key, (fate, _) in GROUPS.items() if key in shown)
        what = f"<b>{html.escape(tree)}</b> in 3D: {legend}"
        if row is not None:
            trees = ", ".join(f"<span style='color:{tree_colour(i)};font-size:140%'>&#9679;</span> "
                              f"{shown.get('kept/' + t, 0)} counted on {html.escape(t)}" for i, t in enumerate(row.trees))
            what = (f"The whole row <b>{html.escape(row.row)}</b> in 3D, cut into its trees' sections (grey frames): "
                    f"{trees}; rejected fruit in their fates' colours: {legend}")
        self.map_caption.value = (
            f"<p class='fruitapp-map-legend'>{what}; cameras in dark grey. "
            f"Drag to turn, scroll to zoom; click a fruit to see it in the Tree view; the map panel's <i>Groups shown</i> "
            f"hides a group. <a href='{url}' target='_blank'>Open the map full-page</a></p>")
        frame = f"<iframe src='{url}' style='width:100%;height:520px;border:1px solid #ccc'></iframe>"
        if self.map_box.value != frame:
            self.map_box.value = frame


    def _picked(self, track_id: int) -> None:
        """A fruit clicked in the map: in a row it may be a neighbour's, whose tree is picked first."""
        controller = self.board.controller
        for tree in row_trees(controller.loaded, self.board.selected_tree) if controller.loaded else []:
            if tree != self.board.selected_tree and int(track_id) in controller.fates(tree):
                self.board.tree_picker.value = tree
                break
        self.board.show_track(track_id)


class DatasetTab(Tab):
    title = "Dataset"

    def __init__(self, board: Board):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        super().__init__(board)
        self.table = w.HTML()
        self.preview = w.Image(format="jpeg", layout=w.Layout(width=f"{PREVIEW_WIDTH}px"))
        self.widget = w.VBox([self.table, self.preview])

    def tree_changed(self, tree: str) -> None:
        try:
            self.preview.value = preview_jpeg(self.board.controller.dataset, tree)
            self.preview.layout.display = None
        except FruitappError:
            # no frame of another tree or dataset stays shown as if it were this one's; the table and the
            # message above say why (browse.problems)
            self.preview.value = b""
            self.preview.layout.display = "none"


def go_figure():
    import plotly.graph_objects as go  # lazy: plotly is slow to import

    return go.Figure()


def new_figures(box, *figures) -> tuple:
    """Fresh FigureWidgets built with their data, put into ``box`` in place of the old ones. Filling an
    existing FigureWidget before the page has drawn it leaves it blank in a reopened run;
    a widget that carries its data from the start draws it."""
    widgets = tuple(figure_widget(figure) for figure in figures)
    box.children = widgets
    return widgets



def _not_placed(correction) -> dict[str, int]:
    """Per 3D-map group, the tracks of that fate that SfM could not place (in the table and the
    tree view, absent from the map): the map's legend says so, so its numbers agree with theirs."""
    from ..views.map3d import GROUPS  # lazy: scipy is slow to import

    unplaced = ~correction.landmarks.localized
    return {key: int((unplaced & np.isin(correction.reasons, [int(r) for r in reasons])).sum())
            for key, (_, reasons) in GROUPS.items()}


BACKGROUND_TASKS = (*(s.name for s in STAGES if s.behind), SFM_CHUNKS_TASK)
"""The stages an overlapped count runs behind the next tree's segmentation (pipeline.count_dataset)."""
STAGE_WORDS = {s.name: s.words for s in STAGES}


class ProgressPanel:
    """The run's progress: trees done, the current tree's step in words, the time taken and an
    estimate of the time left (ticking every second, also through a long step's silence)."""

    def __init__(self, status, running):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        self.status, self._running = status, running
        bar = dict(min=0, max=1, value=0, layout=w.Layout(width="190px"), style={"description_width": "80px"})
        self.tree_progress = w.IntProgress(description="Trees", **bar)
        self.stage_progress = w.IntProgress(description="This tree", **bar)
        self.clock_text = w.HTML()
        self.clock = None
        self._doing: dict[str | None, str] = {}  # tree -> its step in words, the tree in front first
        # shown from a count's start on: a dataset only opened takes no header row for empty bars
        self.widget = w.HBox([self.tree_progress, self.stage_progress, self.clock_text],
                             layout=w.Layout(display="none"))

    def start(self) -> None:
        self.widget.layout.display = None
        self.tree_progress.value = 0
        self._doing = {}
        self.clock = clock = RunClock()

        def tick() -> None:
            time.sleep(0.5)
            while self.clock is clock and self._running():
                self.clock_text.value = html.escape(f"the whole count: {clock.text()}")
                time.sleep(1.0)

        threading.Thread(target=tick, daemon=True).start()

    def update(self, event) -> None:
        if self.clock is not None:
            self.clock.update(event)
        if event.task == "trees":
            self.tree_progress.max = max(event.total or 1, 1)
            self.tree_progress.value = event.done
            noun = "Trees" if event.unit == "tree" else "Sequences"  # a row's pass is one sequence of trees
            self.tree_progress.description = f"{noun} {event.done}/{event.total or '?'}"
            if event.message:  # a batch reports finished trees, not their steps
                self.status.value = f"{event.done} of {event.total} trees done (last: {html.escape(event.message)})"
            return
        words = STAGE_WORDS.get(event.task, event.task)
        step = f", {event.message}" if event.message and event.task == "sfm" else ""
        unit = {"sfm": "steps", SFM_CHUNKS_TASK: "chunks"}.get(event.task, "frames")
        text = f"{event.tree or ''}: {words}{step} ({event.done} of {event.total or '?'} {unit})"
        # An overlapped count builds one tree's 3D model behind the next tree's segmentation: the
        # bar follows the tree in front, the line says what both are doing.
        front = next(iter(self._doing), None)
        if event.task in BACKGROUND_TASKS and front not in (None, event.tree):
            self._doing = {front: self._doing[front], event.tree: text}
        else:
            # a new tree in front: the ones before are done, or say so at their next step
            behind = {t: v for t, v in self._doing.items() if t != front} if event.tree == front else {}
            self._doing = {event.tree: text, **behind}
            if event.total:
                self.stage_progress.max = event.total
                self.stage_progress.value = min(event.done, event.total)
        self.status.value = " &middot; ".join(html.escape(line) for line in self._doing.values())

    def reset(self) -> None:
        self.widget.layout.display = "none"
        self.tree_progress.value = self.stage_progress.value = 0
        self.tree_progress.description = "Trees"  # not the last dataset's "Trees 2/2"
        self.clock_text.value = ""

    def done(self, trees: int) -> None:
        """A counted run on screen (at the end of a count, or opened again after a reload): both bars
        full, not the last tree's bar left empty."""
        self.tree_progress.max = self.tree_progress.value = max(trees, 1)
        self.tree_progress.description = f"Trees {trees}/{trees}"
        self.stage_progress.value = self.stage_progress.max

    def finished(self) -> None:
        if self.clock is not None:
            self.clock_text.value = f"the whole count took {html.escape(clock_text(self.clock.elapsed()))}"
            self.clock = None


OWN_SETTINGS = "own"
"""The speed picker's value for a run counted with settings of its own (a config file's): kept as they are."""


class SpeedPicker:
    """The next count's speed (``speeds.SPEEDS``) and a line on what it does; a run counted with
    settings of its own shows them as such, and the next count keeps them."""

    def __init__(self):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        self.dropdown = w.Dropdown(options=self._options(False), value=DEFAULT_SPEED, description="Speed",
                                   tooltip="how the next count builds the 3D model", layout=w.Layout(width="380px"))
        self.help = w.HTML()
        self.dropdown.observe(lambda change: self._show_help(), names="value")
        self._show_help()

    @property
    def speed(self) -> str | None:
        """The chosen speed's name, None for the run's own settings."""
        return None if self.dropdown.value == OWN_SETTINGS else self.dropdown.value

    def show(self, speed: str | None) -> None:
        """Show ``speed``; None adds and picks the run's own settings."""
        self.dropdown.options = self._options(speed is None)
        self.dropdown.value = speed or OWN_SETTINGS

    @staticmethod
    def _options(own: bool) -> list[tuple[str, str]]:
        return [(s.label, name) for name, s in SPEEDS.items()] + ([("As in this run's config file", OWN_SETTINGS)]
                                                                   if own else [])

    def _show_help(self) -> None:
        speed = SPEEDS.get(self.dropdown.value)
        text = (f"{speed.label}: {speed.help}." if speed else
                "The run folder's config.json has settings of its own: the next count keeps them.")
        self.help.value = f"<small style='color:#555'>{html.escape(text)}</small>"


class Quiet:
    """``with board.quiet():`` widgets moved by code inside do not re-count (observers check ``is_quiet``)."""

    _quiet = 0

    @contextmanager
    def quiet(self) -> Iterator[None]:
        self._quiet += 1
        try:
            yield
        finally:
            self._quiet -= 1

    @property
    def is_quiet(self) -> bool:
        return self._quiet > 0
