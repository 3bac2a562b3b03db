"""The Tree view tab: review what the count did, frame by frame and fruit by fruit.

Each track is boxed in the colour of its final fate (``review.FATE_COLOURS``); the legend doubles as
the filter and its numbers are the table's. A slider and a play button browse the frames; below, a
grid shows every fruit at its best view, grouped by fate, so a user scans a tree's 200 fruit in a
minute and sees what the rules threw away.
"""

from __future__ import annotations

import base64
import html

from ..core.types import Fate
from ..views.review import FATE_COLOURS, FATE_HELP, PREDICTED_HELP, best_views, fate_counts
from ..views.rowview import middle_frame
from .panels import Board, Tab

EMPTY_TREE = "<p><i>A frame of the picked tree, with its tracks, appears here once the fruit are counted.</i></p>"
GRID_LIMIT = 400
"""Crops drawn per fate at most (a page of thousands of images would stall the browser)."""
DEFAULT_SHOWN = tuple(f for f in Fate if f not in (Fate.TOO_SHORT, Fate.MERGED))
"""The fates shown at first: one box and one crop per fruit (its other tracks, merged into it, and the
tracks too short to count, mostly flicker, are a tick away)."""
CROP_ON_CLICK = ("const box = (this.closest('.fruitapp') || document).querySelector('.fruitapp-crop-pick input');"
                 " if (!box) return; box.value = this.dataset.track + ':' + Date.now();"
                 " box.dispatchEvent(new Event('input', {bubbles: true}));"
                 " box.dispatchEvent(new Event('change', {bubbles: true}));")
"""A crop's click on the page: its fruit into the hidden picker, which the kernel watches (then the
frame of its best view, the fruit marked)."""



class TreeViewTab(Tab):
    title = "Tree view"
    lazy = True

    def __init__(self, board: Board):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        super().__init__(board)
        self.highlight: int | None = None
        self._grid_key = None
        self.tree_view = w.Image(format="jpeg", layout=w.Layout(width="640px"))
        self.tree_frame = w.IntSlider(description="Frame", min=1, max=1, value=1, continuous_update=False,
                                      layout=w.Layout(width="520px"))
        self.play = w.Play(min=1, max=1, value=1, interval=400, description="play the frames", show_repeat=False,
                           tooltip="play or pause the frames", layout=w.Layout(width="90px"))
        self.play.add_class("fruitapp-play")
        w.jslink((self.play, "value"), (self.tree_frame, "value"))
        self.tree_caption = w.HTML()
        self.fate_boxes = {fate: w.Checkbox(value=fate in DEFAULT_SHOWN, description=fate.value, indent=False,
                                            tooltip=FATE_HELP[fate], layout=w.Layout(width="auto"))
                           for fate in Fate}
        self.legend = w.HBox([w.HBox([w.HTML(_swatch(fate)), box], layout=w.Layout(margin="0 10px 0 0"))
                              for fate, box in self.fate_boxes.items()]
                             + [w.HTML(f"<span class='fruitapp-predicted' title='{html.escape(PREDICTED_HELP)}'>"
                                       "&#9711; thin circle: predicted from its 3D place</span>")],
                             layout=w.Layout(flex_flow="row wrap"))
        self.grid = w.HTML()
        # a crop's click writes its fruit here (CROP_ON_CLICK): the HTML grid cannot call the kernel itself
        self.crop_pick = w.Text(layout=w.Layout(display="none"))
        self.crop_pick.add_class("fruitapp-crop-pick")
        self.crop_pick.observe(lambda change: self._crop_clicked(change["new"]), names="value")
        self.grid_title = w.HTML("<h4>Every fruit at its best view</h4>")
        self.tree_frame.observe(lambda change: self.refresh_frame(), names="value")
        for box in self.fate_boxes.values():
            box.observe(lambda change: self.refresh(), names="value")
        self.back = w.Button(icon="step-backward", tooltip="the frame before", layout=w.Layout(width="36px"))
        self.forward = w.Button(icon="step-forward", tooltip="the next frame", layout=w.Layout(width="36px"))
        self.back.on_click(lambda _: self.step(-1))
        self.forward.on_click(lambda _: self.step(1))
        self.player = w.HBox([self.play, self.back, self.forward, self.tree_frame])
        self.widget = w.VBox([board.tree_picker, self.tree_caption, self.legend, self.player, self.tree_view,
                              self.grid_title, self.grid, self.crop_pick])

    @property
    def shown(self) -> tuple[Fate, ...]:
        return tuple(fate for fate, box in self.fate_boxes.items() if box.value)

    def tree_changed(self, tree: str) -> None:
        controller = self.board.controller
        frames = controller.frame_count(tree)
        self.highlight = None
        if frames:
            with self.board.quiet():
                self.tree_frame.max = self.play.max = max(frames, 1)
                # a row's tree opens at the middle of its own frames; the slider still runs the whole row
                self.tree_frame.value = middle_frame(controller.loaded, tree) + 1

    def step(self, by: int) -> None:
        """One frame back or on."""
        self.tree_frame.value = min(self.tree_frame.max, max(self.tree_frame.min, self.tree_frame.value + by))

    def _crop_clicked(self, value: str) -> None:
        track, _, _ = value.partition(":")
        if track.isdigit():
            self.show_track(int(track))

    def show_track(self, track_id: int) -> None:
        """Jump to one fruit's best view and mark it (a fruit clicked in the 3D map or the grid)."""
        tree = self.board.selected_tree
        tracks = self.board.controller.tracks(tree) if tree else None
        view = best_views(tracks).get(int(track_id)) if tracks is not None else None
        if view is None:
            return
        self.highlight = int(track_id)
        fate = self.board.controller.fates(tree).get(int(track_id))
        if fate is not None and not self.fate_boxes[fate.fate].value:
            with self.board.quiet():
                self.fate_boxes[fate.fate].value = True
        with self.board.quiet():
            self.tree_frame.value = view[0] + 1
        self.refresh()

    def refresh(self) -> None:
        if self.board.is_quiet:
            return
        tree = self.board.selected_tree
        fates = self.board.controller.fates(tree) if tree else {}
        if not fates or not self.refresh_frame():
            return
        view = self.board.controller.views[tree]
        counts = fate_counts(fates)
        for fate, box in self.fate_boxes.items():
            box.description = f"{fate.value} ({counts[fate]})"
        r = view.result
        truth = "" if r.ground_truth is None else f", {r.ground_truth} counted by hand"
        warning = f"<p class='bad' style='color:#b00'>Warning: {html.escape(r.warning)}</p>" if r.warning else ""
        picked = ""
        if self.highlight is not None and self.highlight in fates:
            picked = f"<br>Marked in white: {html.escape(fates[self.highlight].describe())}."
        span, row = self.board.controller.loaded.span(tree), self.board.controller.loaded.row_of(tree)
        in_row = (f" It is a tree of the row {html.escape(row)}, passed in frames {span[0] + 1}-{span[1] + 1}; the "
                  "counted fruit of the trees beside it are outlined thinly in their tree's colour, with its name."
                  if span else "")
        self.tree_caption.value = warning + (
            f"<b>{html.escape(tree)}</b>: {r.corrected} fruit after correction ({r.uncorrected} before){truth}.{in_row} "
            f"A fruit is boxed in the colour of its fate at these thresholds; {view.min_age} frames make a track "
            f"count. Tick a fate to show it.{picked}")
        key = (tree, self.shown, tuple((f.track_id, f.label) for f in fates.values()))
        if key != self._grid_key:  # the grid is the heavy part: redrawn only when a fate changed
            self._grid_key = key
            self.grid.value = self._grid_html(tree, fates)

    def refresh_frame(self) -> bool:
        if self.board.is_quiet:
            return False
        tree = self.board.selected_tree
        image = (self.board.controller.tree_frame_jpeg(tree, self.tree_frame.value - 1, shown=self.shown,
                                                       highlight=self.highlight) if tree else None)
        if image is None:
            return False
        self.tree_view.value = image
        self._show_frame(True)
        return True

    def _grid_html(self, tree: str, fates: dict) -> str:
        crops = self.board.controller.fruit_crops(tree)
        parts = []
        for fate in self.shown:
            members = sorted((f for f in fates.values() if f.fate is fate), key=lambda f: f.track_id)
            if not members:
                continue
            cells = []
            for f in members[:GRID_LIMIT]:
                jpeg = crops.get(f.track_id)
                if jpeg is None:
                    continue
                cells.append(f"<img src='data:image/jpeg;base64,{base64.b64encode(jpeg).decode()}' "
                             f"title='{html.escape(f.describe() + ' (click: its best view above)', quote=True)}' "
                             f"class='fruitapp-crop' data-track='{int(f.track_id)}' "
                             f"onclick=\"{html.escape(CROP_ON_CLICK)}\" style='width:64px;height:64px;cursor:pointer;"
                             f"border:3px solid {FATE_COLOURS[fate]};margin:1px'>")
            more = f" (the first {GRID_LIMIT} shown)" if len(members) > GRID_LIMIT else ""
            parts.append(f"<div class='fruitapp-fate'><b>{_swatch(fate)} {html.escape(fate.value)}: "
                         f"{len(members)}</b>{more}<div style='display:flex;flex-wrap:wrap'>{''.join(cells)}</div></div>")
        return "".join(parts) or "<p><i>No fruit of the ticked fates.</i></p>"

    def clear(self) -> None:
        """Nothing of a dataset shown before: no frame (nor a broken image), no legend numbers, the
        player back to one frame; the legend, player and frame come back with the next count."""
        self.tree_view.value = b""
        self.grid.value = ""
        self._grid_key = self.highlight = None
        self.tree_caption.value = EMPTY_TREE
        for fate, box in self.fate_boxes.items():
            box.description = fate.value
        with self.board.quiet():
            self.tree_frame.value = self.play.value = 1
            self.tree_frame.max = self.play.max = 1
        self._show_frame(False)

    def _show_frame(self, shown: bool) -> None:
        for widget in (self.legend, self.player, self.tree_view, self.grid_title):
            widget.layout.display = None if shown else "none"


def _swatch(fate: Fate) -> str:
    return (f"<span style='display:inline-block;width:12px;height:12px;background:{FATE_COLOURS[fate]};"
            f"border:1px solid #555;vertical-align:middle' title='{html.escape(FATE_HELP[fate])}'></span>")
