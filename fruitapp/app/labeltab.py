"""The Label tab: label a few frames of the grower's own orchard, fine-tune the detector on them in
the background, and count the dataset again with the new model.

The work is in ``tuning.LabelSession`` / ``tuning.FineTuneJob`` and ``labelstore``; this module is
the widgets. Labels go to ``DATASET/labels/`` (SVG circles), models to ``DATASET/models/``.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import cv2
import numpy as np

from ..adapt.labelstore import labelled_frames
from ..adapt.tuning import LabelSession
from ..core.errors import FruitappError
from .panels import Board, Tab
from .tunepanel import TunePanel

LABEL_HELP = (
    "<details><summary><b>How to label</b> (about a minute a frame)</summary><ul>"
    "<li>The model's guesses are <b style='color:#b89900'>dashed yellow</b>; your labels are "
    "<b style='color:#00a0b4'>solid blue</b>. Only labels are saved.</li>"
    "<li><b>Click</b> a guess to accept it; <b>drag</b> a circle to move it, drag its <b>rim</b> to resize it "
    "(or <b>[</b> and <b>]</b>); <b>click</b> empty ground to add a fruit (drag to size it); "
    "<b>right-click</b> a circle, or select it and press <b>Delete</b>, to remove it.</li>"
    "<li>Keys, with the pointer on the frame: <b>A</b> accept every guess, <b>N</b> / &rarr; save and go to the "
    "next frame, <b>P</b> / &larr; the previous one, <b>S</b> save.</li>"
    "<li>Label every fruit of the tree in front that you can see; leave the row behind unlabelled. "
    "Frames of two or more trees let the fine-tune hold one tree back to measure itself.</li></ul></details>")
DISPLAY_WIDTH = 880
MORE_FRAMES = 6


class LabelTab(Tab):
    title = "Label"

    def __init__(self, board: Board):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        from .annotator import CircleAnnotator  # lazy: traitlets is slow to import

        super().__init__(board)
        self.session = None
        self.frames: list[tuple[str, int]] = []
        self.position = -1
        self._loading = False
        self.dirty = False
        self.hidden = 0  # small guesses not proposed on the frame shown
        self.frame_picker = w.Dropdown(description="Frame", options=[], layout=w.Layout(width="360px"))
        self.previous_button = w.Button(description="Previous", icon="arrow-left", tooltip="P or ←",
                                        layout=w.Layout(width="110px"))
        self.next_button = w.Button(description="Save, next", icon="arrow-right", tooltip="N or →: save this frame's "
                                    "labels and go to the next", button_style="primary", layout=w.Layout(width="130px"))
        self.accept_button = w.Button(description="Accept all", icon="check", tooltip="A: every guess becomes a label",
                                      layout=w.Layout(width="120px"))
        self.save_button = w.Button(description="Save", icon="save", tooltip="S", layout=w.Layout(width="90px"))
        self.more_button = w.Button(description="More frames", tooltip=f"suggest {MORE_FRAMES} more frames to label",
                                    layout=w.Layout(width="120px"))
        self.annotator = CircleAnnotator(display_width=DISPLAY_WIDTH)
        self.frame_status = w.HTML()
        self.label_summary = w.HTML()

        self.tune = TunePanel(board, self)
        self.widget = w.VBox([
            w.HTML(LABEL_HELP),
            w.HBox([self.frame_picker, self.previous_button, self.next_button, self.accept_button, self.save_button,
                    self.more_button]).add_class("fruitapp-buttons"),
            self.annotator, self.frame_status, self.label_summary,
            self.tune.widget,
        ])
        self.frame_picker.observe(lambda change: self._picked(change["new"]), names="value")
        self.previous_button.on_click(lambda _: self.step(-1))
        self.next_button.on_click(lambda _: self.step(+1))
        self.accept_button.on_click(lambda _: self.annotator.accept_all())
        self.save_button.on_click(lambda _: self.save())
        self.more_button.on_click(lambda _: self.more_frames())
        self.annotator.on_command("next", lambda: self.step(+1))
        self.annotator.on_command("previous", lambda: self.step(-1))
        self.annotator.on_command("save", self.save)
        self.annotator.observe(lambda change: self._edited(), names="circles")

    # -- the tab's life -----------------------------------------------------------------------------

    @property
    def tuning(self) -> bool:
        return self.tune.tuning

    def clear(self) -> None:
        """Another dataset: its own labels and models; the first frame is read when the tab is shown."""
        dataset = self.board.controller.dataset
        self.session = LabelSession(dataset, None) if dataset is not None else None
        self.frames, self.position, self.dirty = [], -1, False
        with self.board.quiet():
            self.frame_picker.options = []
        self._set_circles([])
        self.annotator.image = ""
        self.frame_status.value = ""
        self.tune.clear()

    def loaded(self) -> None:
        if self.session is not None:
            self.session.loaded = self.board.controller.loaded  # suggestions from the counted blobs

    def picked(self) -> None:
        """The tab was picked: the first time for this dataset, suggest frames and show the first."""
        if self.session is not None and not self.frames:
            self.more_frames()

    # -- frames -------------------------------------------------------------------------------------

    def more_frames(self) -> None:
        if self.session is None:
            return
        try:
            if not self.frames:
                done = labelled_frames(self.session.dataset.root)
                self.frames = [(tree, i) for tree, indices in done.items() for i in indices]
            known = set(self.frames)
            suggested = [f for f in self.session.suggestions(len(self.frames) + MORE_FRAMES) if f not in known]
        except FruitappError as exc:
            self.board.on_error(str(exc))
            return
        first_new = len(self.frames)
        self.frames += suggested[:MORE_FRAMES]
        self._show_frame_options()
        if self.frames:
            self.go(first_new if first_new < len(self.frames) else 0)

    def _show_frame_options(self) -> None:
        done = labelled_frames(self.session.dataset.root)
        options = [(f"{tree} · frame {i + 1}" + (" ✓ labelled" if i in done.get(tree, []) else ""), k)
                   for k, (tree, i) in enumerate(self.frames)]
        with self.board.quiet():
            self.frame_picker.options = options
            self.frame_picker.value = self.position if 0 <= self.position < len(options) else None
        trees = {t for t in done}
        fruit = sum(len(self.session.saved(t, i) or []) for t, indices in done.items() for i in indices)
        frames = sum(len(v) for v in done.values())
        where = html.escape(str(Path(self.session.dataset.root) / "labels"))
        self.label_summary.value = (f"<p>Labelled: <b>{frames}</b> frame{'s' * (frames != 1)} of {len(trees)} "
                                    f"tree{'s' * (len(trees) != 1)}, {fruit} fruit, "
                                    f"saved in <code>{where}</code>.</p>" if frames else
                                    "<p>No frame labelled yet. Suggested frames come first: spread over the trees, "
                                    "the ones where the model is unsure of the most of this tree's own fruit first (not the row behind).</p>")
        self.tune.enable(frames, len(trees))

    def _picked(self, value) -> None:
        if self.board.is_quiet or value is None or value == self.position:
            return
        self.go(value)

    def step(self, delta: int) -> None:
        if not self.frames:
            return
        if self.dirty and not self.save():
            return
        target = self.position + delta
        if target >= len(self.frames):
            self.more_frames()
            return
        self.go(max(0, target))

    def go(self, position: int) -> None:
        """Show one frame: its saved labels, else the model's guesses."""
        if self.dirty and position != self.position and not self.save():
            return
        tree, index = self.frames[position]
        try:
            image, _ = self.session.frame(tree, index)
            saved = self.session.saved(tree, index)
            circles = ([{"x": c.x, "y": c.y, "r": c.r, "state": "label"} for c in saved] if saved is not None else
                       [{"x": c.x, "y": c.y, "r": c.r, "state": "proposed"}
                        for c in self.session.proposals(tree, image)])
        except FruitappError as exc:
            self.board.on_error(str(exc))
            return
        self.position = position
        self.hidden = self.session.hidden_guesses if saved is None else 0
        height, width = image.shape[:2]
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 88])
        with self.annotator.hold_sync():
            self.annotator.natural_width, self.annotator.natural_height = width, height
            self.annotator.image = "data:image/jpeg;base64," + base64.b64encode(data.tobytes()).decode()
            radii = [c["r"] for c in circles]
            self.annotator.default_r = float(np.median(radii)) if radii else max(6.0, width / 80)
            self._set_circles(circles)
        with self.board.quiet():
            self.frame_picker.value = position
        self._show_status(saved is not None)

    def _set_circles(self, circles: list[dict]) -> None:
        self._loading = True
        try:
            self.annotator.selected = -1
            self.annotator.circles = circles
        finally:
            self._loading = False
        self.dirty = False

    def _edited(self) -> None:
        if not self._loading:
            self.dirty = True
            self._show_status(False)

    def _show_status(self, saved: bool) -> None:
        if not self.frames or self.position < 0:
            return
        tree, index = self.frames[self.position]
        circles = self.annotator.circles
        labels = sum(c.get("state") == "label" for c in circles)
        guesses = len(circles) - labels
        state = ("saved" if saved and not self.dirty else "changed, not saved yet" if self.dirty else "not labelled yet")
        hidden = self.hidden if not saved else 0
        self.frame_status.value = (f"<p><b>{html.escape(tree)}, frame {index + 1}</b> ({state}): {labels} labels, "
                                   f"{guesses} guesses not accepted" + (" (press A to accept them all)" if guesses else "")
                                   + (f"; {hidden} small guesses not shown (most are fruit of the row behind)"
                                      if hidden else "")
                                   + f". Model: {html.escape(Path(self.session.model).name)}.</p>")

    def save(self) -> bool:
        """Save the frame's labels (the accepted and drawn circles); False if it could not."""
        if not self.frames or self.position < 0:
            return False
        tree, index = self.frames[self.position]
        try:
            self.session.save(tree, index, self.annotator.labels)
        except FruitappError as exc:
            self.board.on_error(str(exc))
            return False
        self.dirty = False
        self._show_frame_options()
        self._show_status(True)
        return True