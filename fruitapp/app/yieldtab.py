"""The Yield tab: fruit size in millimetres, kilograms per tree and for the block, the calibre
classes, and the block on a map (when the dataset says where its trees stand).

The unit of the 3D model is typed here (a caliper mean, or the camera's distance to the canopy), or
comes from ``calipers.csv`` in the dataset folder; everything follows at once, from memory.
"""

from __future__ import annotations

import html

from ..core.errors import FruitappError
from ..count.harvest import SOURCE_CALIPER, UNCERTAINTY
from ..inputs.datasets import table_number
from ..metrics.yields import block_yield
from .panels import Board, Tab, new_figures
from .plotlywidget import figure_widget

EMPTY_YIELD = "<p><i>Sizes and yield appear here once the fruit are counted.</i></p>"
NO_UNIT = ("<p>The 3D model has no unit yet. Type the <b>mean diameter</b> of a caliper sample of the fruit "
           "(or add <code>calipers.csv</code>, <code>tree,diameter_mm</code>, to the dataset folder for one sample "
           "per tree), or, less exact, the camera's distance to the canopy.</p>")


class YieldTab(Tab):
    title = "Yield"
    lazy = True  # its charts cost most of a threshold change: drawn only while shown

    def __init__(self, board: Board):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        super().__init__(board)
        number = dict(style={"description_width": "initial"}, layout=w.Layout(width="260px"))
        # Text boxes, not number boxes: "not known" is an empty box, never a 0 that reads as a measurement.
        self.diameter = w.Text(value="", placeholder="not known", description="Caliper mean (mm)",
                               tooltip="the mean diameter of fruit measured by caliper (5-500 mm); empty = not known",
                               continuous_update=False, **number)
        self.distance = w.Text(value="", placeholder="not known", description="Camera distance (m)",
                               tooltip="the camera's distance to the canopy (0.1-100 m); used without a caliper mean",
                               continuous_update=False, **number)
        self.density = w.Text(value="0.85", description="Density (g/cm³)", continuous_update=False,
                              tooltip="the fruit's density (0.1-3 g/cm³); apples about 0.85", **number)
        self.colour_by = w.ToggleButtons(options=[("fruit", "corrected"), ("kg", "kg")], value="corrected",
                                         description="Map colour", style={"description_width": "initial"})
        self.caliper_note = w.HTML()
        self.box_error = w.HTML()  # a bad number, beside its box (the page's message is far above)
        self.yield_summary = w.HTML(EMPTY_YIELD)
        self.yield_charts = w.VBox([figure_widget(), figure_widget()])
        self.block_box = w.VBox([])
        self.widget = w.VBox([w.HBox([self.diameter, self.distance, self.density]).add_class("fruitapp-buttons"),
                              self.box_error, self.caliper_note,
                              self.yield_summary, self.yield_charts,
                              self.colour_by, self.block_box])
        for widget in (self.diameter, self.distance, self.density):
            widget.observe(lambda change: self._settings_changed(), names="value")
        self.colour_by.observe(lambda change: self.refresh(), names="value")

    def loaded(self) -> None:
        harvest = self.board.controller.harvest
        with self.board.quiet():
            self.diameter.value = _shown(harvest.fruit_diameter_mm)
            self.distance.value = _shown(harvest.camera_distance_m)
            self.density.value = f"{harvest.density_g_cm3:g}"
        self.box_error.value = ""
        self._say_what_the_calipers_cover()

    def _say_what_the_calipers_cover(self) -> None:
        """A tree's own sample in calipers.csv wins over the mean typed here: the box says which trees
        the typed mean sizes, and is off when calipers.csv covers them all."""
        loaded = self.board.controller.loaded
        trees = list(self.board.controller.views) or (loaded.trees if loaded else [])
        covered = [t for t in trees if loaded is not None and loaded.calipers.get(t)]
        self.diameter.disabled = self.distance.disabled = bool(trees) and len(covered) == len(trees)
        for box in (self.diameter, self.distance):  # "not known" would read as if no calipers were measured
            box.placeholder = "from calipers.csv" if box.disabled else "not known"
        if not covered:
            self.caliper_note.value = ""
        elif self.diameter.disabled:
            self.caliper_note.value = ("<p class='muted'>Every tree has its own caliper sample in <code>calipers.csv</code>, "
                                       "which gives its sizes: a mean or a camera distance typed here would change "
                                       "nothing (remove the file to use one mean).</p>")
        else:
            others = [t for t in trees if t not in covered]
            self.caliper_note.value = (f"<p class='muted'>{len(covered)} of {len(trees)} trees have their own caliper "
                                       "sample in <code>calipers.csv</code>, which gives their sizes; a mean typed here "
                                       f"sizes only the other {len(others)} ({html.escape(', '.join(others[:6]))}"
                                       f"{', ...' if len(others) > 6 else ''}).</p>")

    def _settings_changed(self) -> None:
        if self.board.is_quiet or self.board.controller.loaded is None:
            return
        try:
            density = _typed(self.density, 0.1, 3.0)
            if density is None:
                raise FruitappError(f"{self.density.description}: give the fruit's density (apples about 0.85)")
            self.board.controller.set_harvest(fruit_diameter_mm=_typed(self.diameter, 5.0, 500.0),
                                              camera_distance_m=_typed(self.distance, 0.1, 100.0),
                                              density_g_cm3=density)
        except FruitappError as exc:
            # nothing changes until every box holds a good number; the sizes shown are the last good ones
            self.box_error.value = (f"<p class='bad'>{html.escape(str(exc))}. The sizes below are from the "
                                    "numbers before.</p>")
            self.board.on_error(str(exc))
            return
        self.box_error.value = ""
        self.board.message.value = ""
        self.board.refresh()

    def refresh(self) -> None:
        from ..views.charts import calibre_figure, yield_figure  # lazy: plotly is slow to import

        controller = self.board.controller
        views = controller.views
        if not views:
            return
        sized = [v.result for v in views.values() if v.result.kg is not None]
        if not sized:
            self.yield_summary.value = NO_UNIT
            self.yield_charts.layout.display = "none"
        else:
            block = block_yield(sized)
            total, fruit = block["kg"], block["fruit"]
            sources = ", ".join(sorted({r.size_source for r in sized}))
            worth = "; ".join(sorted({UNCERTAINTY[r.size_source] for r in sized}))
            in_classes = sum(sum(r.calibres.values()) for r in sized)
            unsized = (f" The calibre classes hold the {in_classes} fruit placed in 3D; the other {fruit - in_classes} "
                       "counted fruit have no size of their own and weigh in at their tree's mean."
                       if in_classes < fruit else "")
            if SOURCE_CALIPER in {r.size_source for r in sized}:
                # the unit comes from that mean: each such tree's mean is it by construction, not a measure
                unsized += (" With one caliper mean for every tree, each tree's mean diameter is that mean; what the "
                            "3D model measures is the spread of sizes within the tree, so the calibre classes and kg.")
            self.yield_summary.value = (f"<p class='fruitapp-yield'><b>{total:.1f} kg</b> on {len(sized)} trees ({fruit} fruit, "
                                  f"{1000 * total / fruit if fruit else 0:.0f} g each on average); sizes from "
                                  f"{html.escape(sources)}.{unsized}</p><p class='muted' style='color:#666'>Measured on "
                                  f"rendered orchards: {html.escape(worth)}.</p>")
            new_figures(self.yield_charts, yield_figure(views), calibre_figure(views))
            self.yield_charts.layout.display = None
        self._draw_map(views)

    def _draw_map(self, views) -> None:
        from ..views.blockmap import block_figure  # lazy: plotly is slow to import

        try:
            positions = self.board.controller.tree_positions()
        except FruitappError as exc:
            self.board.on_error(str(exc))
            positions = None
        if positions is None or not positions.metres:
            self.colour_by.layout.display = "none"
            import ipywidgets as w  # lazy: ipywidgets is slow to import

            self.block_box.children = (w.HTML("<p class='muted'>Add <code>positions.csv</code> (<code>tree,lat,lon</code> or "
                                            "<code>tree,row,position_m</code>) to the dataset folder, or film with GPS in "
                                            "the frames' EXIF, to see the block on a map.</p>"),)
            return
        self.colour_by.layout.display = None
        colour = self.colour_by.value if any(v.result.kg is not None for v in views.values()) else "corrected"
        new_figures(self.block_box, block_figure(views, positions, colour))

    def clear(self) -> None:
        import plotly.graph_objects as go  # lazy: plotly is slow to import

        self.caliper_note.value = self.box_error.value = ""
        self.diameter.disabled = self.distance.disabled = False
        self.diameter.placeholder = self.distance.placeholder = "not known"
        self.colour_by.layout.display = "none"  # nothing to colour before a count
        self.yield_summary.value = EMPTY_YIELD
        self.yield_charts.layout.display = "none"
        new_figures(self.yield_charts, go.Figure(), go.Figure())
        self.block_box.children = ()


def _shown(value: float | None) -> str:
    return "" if value is None else f"{value:g}"


def _typed(box, low: float, high: float) -> float | None:
    """A number typed in a text box (empty: not known); anything else is an error naming the box."""
    text = box.value.strip().replace(",", ".")  # a decimal comma, as many growers type it
    if not text:
        return None
    value = table_number(text)
    if value is None or not low <= value <= high:
        raise FruitappError(f"{box.description}: {text[:20]!r} is not a number from {low:g} to {high:g}; "
                            "leave the box empty when it is not known")
    return value
