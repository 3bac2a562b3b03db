"""The Label tab's lower half: fine-tune the detector on the dataset's labels in the background
(progress, an estimate of the time left, Cancel; before / after F1 side by side), and pick which of
the dataset's models counts it."""

from __future__ import annotations

import html
from pathlib import Path

from ..adapt.labelstore import SHIPPED_CHOICES, choose_model, chosen_model, dataset_models, model_label
from ..adapt.tuning import MIN_LABELLED_FRAMES, FineTuneJob, result_html
from ..core.errors import FruitappError
from ..segment.trainconfig import TrainConfig
from .panels import Board


class TunePanel:
    """Fine-tune and model choice for the :class:`~fruitapp.app.labeltab.LabelTab` ``tab``."""

    def __init__(self, board: Board, tab):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        self.board, self.tab = board, tab
        self.job = None
        number = dict(style={"description_width": "initial"})
        self.base_picker = w.Dropdown(description="Start from", options=[], layout=w.Layout(width="330px"), **number)
        self.epochs = w.BoundedIntText(value=_default_epochs(), min=1, max=200, description="Training passes",
                                       tooltip="epochs: passes over the labelled frames; fewer are faster, the "
                                       "default is chosen on held-out trees", layout=w.Layout(width="190px"), **number)
        self.tune_button = w.Button(description="Fine-tune", icon="graduation-cap", button_style="success",
                                    tooltip="train the model on the labelled frames, then count the dataset with it")
        self.tune_cancel = w.Button(description="Cancel", icon="stop", disabled=True,
                                    tooltip="stop the fine-tune; no model is written")
        self.tune_progress = w.FloatProgress(min=0, max=1, value=0, layout=w.Layout(width="360px"))
        self.tune_status = w.HTML()
        self.tune_result = w.HTML()
        self.model_picker = w.Dropdown(description="Count with", options=[], layout=w.Layout(width="480px"), **number)
        self.use_button = w.Button(description="Use and count", icon="play",
                                   tooltip="count this dataset with the model picked on the left")
        self.model_note = w.HTML()
        self.widget = w.VBox([
            w.HTML("<hr><b>Fine-tune the detector on these labels</b>"),
            w.HBox([self.base_picker, self.epochs, self.tune_button, self.tune_cancel]).add_class("fruitapp-buttons"),
            w.HBox([self.tune_progress, self.tune_status]), self.tune_result,
            w.HTML("<hr><b>This dataset's models</b>"),
            w.HBox([self.model_picker, self.use_button]).add_class("fruitapp-buttons"), self.model_note,
        ])
        self.tune_button.on_click(lambda _: self.start_fine_tune())
        self.tune_cancel.on_click(lambda _: self.job.cancel() if self.job else None)
        self.use_button.on_click(lambda _: self.use_model())

    @property
    def tuning(self) -> bool:
        return self.job is not None and self.job.running

    def clear(self) -> None:
        self.tune_result.value = self.tune_status.value = ""
        self.tune_progress.value = 0
        self.show_models()

    # -- fine-tuning -----------------------------------------------------------------------------

    def enable(self, frames: int, trees: int) -> None:
        busy = self.tuning
        self.tune_button.disabled = busy or frames < MIN_LABELLED_FRAMES
        if busy:
            return
        if frames < MIN_LABELLED_FRAMES:
            self.tune_status.value = f"<i>Label at least {MIN_LABELLED_FRAMES} frames to fine-tune.</i>"
        elif trees < 2:
            self.tune_status.value = ("<i>All labels are of one tree: the fine-tune cannot hold a tree back to "
                                      "measure itself. Label a frame of another tree for a before / after score.</i>")
        else:
            self.tune_status.value = ""

    def start_fine_tune(self) -> None:
        if self.tab.session is None or self.tuning or self.board.controller.running:
            self.board.on_error("Wait for the count to finish before fine-tuning." if self.board.controller.running
                                else "A fine-tune is running.")
            return
        if self.tab.dirty and not self.tab.save():
            return
        self.tune_button.disabled, self.tune_cancel.disabled, self.use_button.disabled = True, False, True
        self.tune_result.value = ""
        self.tune_progress.value = 0
        self.job = FineTuneJob(self.tab.session.dataset, self.base_picker.value, self.epochs.value,
                               on_progress=self._tune_progress, on_done=self._tune_done).start()

    def _tune_progress(self, text: str, fraction: float) -> None:
        self.tune_progress.value = fraction
        self.tune_status.value = html.escape(text)

    def _tune_done(self, result, error: str | None) -> None:
        self.tune_cancel.disabled, self.use_button.disabled = True, False
        self.tune_button.disabled = False
        if error:
            self.tune_status.value = f"<span class='bad' style='color:#b00'>{html.escape(error)}</span>"
            return
        self.tune_progress.value = 1
        self.tune_status.value = f"Done in {result.seconds:.0f} s."
        self.tune_result.value = result_html(result)
        self.show_models()
        if result.chosen:
            self.board.start_run()  # the dataset's model changed: count it again

    # -- models -------------------------------------------------------------------------------------

    def show_models(self) -> None:
        if self.tab.session is None:
            return
        root = self.tab.session.dataset.root
        own = [(model_label(e), str(e.path.resolve())) for e in dataset_models(root)]
        shipped = [(f"{name}: {words}", name) for name, words in SHIPPED_CHOICES.items()]
        try:
            chosen = chosen_model(root) or self.tab.session.model
        except FruitappError as exc:
            self.board.on_error(str(exc))
            chosen = "fast"
        with self.board.quiet():
            self.model_picker.options = [*own, *shipped]
            self.model_picker.value = chosen if chosen in [v for _, v in [*own, *shipped]] else "fast"
            self.base_picker.options = [*shipped, *own]
            # from the shipped model each time: a model tuned before may have trained on today's held-back tree
            self.base_picker.value = "fast"
        self.model_note.value = (f"<p>Counting with <b>{html.escape(Path(chosen).name)}</b>"
                                 + ("" if chosen in SHIPPED_CHOICES else f" (in <code>{html.escape(str(root))}/models/</code>, "
                                    "with its model card beside it)") + ".</p>")

    def use_model(self) -> None:
        if self.tab.session is None or self.board.controller.running or self.tuning:
            self.board.on_error("Wait for the running count or fine-tune to finish.")
            return
        try:
            choose_model(self.tab.session.dataset.root, self.model_picker.value)
        except FruitappError as exc:
            self.board.on_error(str(exc))
            return
        self.show_models()
        self.board.start_run()




def _default_epochs() -> int:
    return TrainConfig.fine_tune().epochs
