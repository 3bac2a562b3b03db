"""The circle annotator of the Label tab: an anywidget of our own (annotator.js).

Why our own: the paper labels fruit as circles (label.ag), while ``jupyter-bbox-widget`` draws
boxes, and neither has a state for the model's proposals against the accepted labels. This one is
about 200 lines of plain JavaScript (no build step, nothing fetched from the network) on anywidget,
which the dashboard's environment already has.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import anywidget
import traitlets


class CircleAnnotator(anywidget.AnyWidget):
    """A frame with one circle per fruit: the model's proposals (dashed) and the labels (solid)."""

    _esm = Path(__file__).with_name("annotator.js")
    image = traitlets.Unicode("").tag(sync=True)
    """The frame as a data URL (JPEG)."""
    natural_width = traitlets.Int(1).tag(sync=True)
    natural_height = traitlets.Int(1).tag(sync=True)
    display_width = traitlets.Int(900).tag(sync=True)
    circles = traitlets.List([]).tag(sync=True)
    """``{"x", "y", "r", "state"}`` in frame pixels; state "proposed" or "label"."""
    selected = traitlets.Int(-1).tag(sync=True)
    default_r = traitlets.Float(12.0).tag(sync=True)
    """The radius a plain click draws: the proposals' median, then the last one drawn or resized."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._commands: dict[str, Callable[[], None]] = {}
        self.on_msg(self._message)

    def on_command(self, name: str, callback: Callable[[], None]) -> None:
        """Run ``callback`` on a key press the page sends ("next", "previous", "save")."""
        self._commands[name] = callback

    def _message(self, _widget, content, _buffers) -> None:
        if isinstance(content, dict) and content.get("event") in self._commands:
            self._commands[content["event"]]()

    def accept_all(self) -> None:
        self.circles = [{**c, "state": "label"} for c in self.circles]

    @property
    def labels(self) -> list[dict]:
        return [c for c in self.circles if c.get("state") == "label"]
