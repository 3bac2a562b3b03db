"""The counting rules on the left of the dashboard: one widget per ``CorrectConfig`` field a user
tunes (:class:`ThresholdPanel`), and the fit of those rules to the trees counted by hand, with a
reset to the defaults (:class:`FitPanel`)."""

from __future__ import annotations

import dataclasses
import html
import threading

from ..core.config import CorrectConfig
from ..core.errors import FruitappError
from ..core.progress import ProgressEvent
from ..core.rules import BY_NAME as RULE
from ..count import fit
from .panels import Board

SLIDER_LAYOUT = {"width": "330px"}
AUTO_AGE_HELP = f"auto: {RULE['track_age_fraction'].tip} Default {CorrectConfig.track_age_fraction:g}."


SIZE_SLIDER_MAX = RULE["size_max"].high
"""The size slider's end (x the average fruit): 0-5 over the slider, so a short drag moves a rule a little."""


class ThresholdPanel:
    """The counting rules on the left: one widget per ``CorrectConfig`` field a user tunes."""

    def __init__(self, board: Board):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        self.board = board
        defaults = CorrectConfig()
        style = {"description_width": "0px"}
        slider = w.Layout(**SLIDER_LAYOUT)
        self.auto_age = w.Checkbox(value=defaults.track_age is None, description="auto", indent=False,
                                   tooltip=AUTO_AGE_HELP, layout=w.Layout(width="80px"))
        self.auto_age_in_use = w.HTML(layout=w.Layout(width="250px"))
        self._idle_age = defaults.track_age or 6  # shown, disabled, while auto has no age in use
        age = RULE["track_age"]
        self.track_age = w.IntSlider(value=self._idle_age, min=age.low, max=age.high, disabled=defaults.track_age is None,
                                     style=style, layout=slider, continuous_update=False)
        self.size_range = w.FloatRangeSlider(value=(defaults.size_min, defaults.size_max), min=0.0, max=SIZE_SLIDER_MAX, step=0.05,
                                             style=style, layout=slider, continuous_update=False, readout_format=".2f")
        def rule_slider(name: str, **extra):
            rule = RULE[name]
            return w.FloatSlider(value=getattr(defaults, name), min=rule.low, max=rule.high, step=rule.step, style=style,
                                 layout=slider, continuous_update=False, **extra)

        self.depth_factor = rule_slider("depth_factor")
        self.depth_rule = w.ToggleButtons(options=[("the nearest row", "near_cluster"), ("all fruit (paper)", "paper")],
                                          value=defaults.depth_rule, style=style,
                                          tooltips=["the distance of the row being counted",
                                                    "the mean distance of every fruit, as in the paper"])
        self.duplicate_distance = rule_slider("duplicate_distance")
        self.duplicate_reprojection = rule_slider("duplicate_reprojection")
        merge = RULE["merge_tracks"]
        self.merge_tracks = w.Checkbox(value=defaults.merge_tracks, description=merge.short, indent=False,
                                       tooltip=merge.tip)
        self.together_extent = rule_slider("together_extent", disabled=not defaults.merge_tracks)
        self.track_age_fraction = rule_slider("track_age_fraction", disabled=defaults.track_age is not None)
        gap = RULE["refind_gap"]
        self.refind_gap = w.IntSlider(value=defaults.refind_gap, min=gap.low, max=gap.high, step=gap.step, style=style,
                                      layout=slider, continuous_update=False, disabled=not defaults.merge_tracks)
        self.refind_reach = rule_slider("refind_reach", disabled=not defaults.merge_tracks)
        self.separate_distance = rule_slider("separate_distance", disabled=not defaults.merge_tracks)

        def labelled(widget, *names: str, text: str | None = None):
            tip = " ".join(RULE[n].tip for n in names)
            return w.VBox([w.HTML(f"<span title='{html.escape(tip)}'>{html.escape(text or RULE[names[0]].words)}</span>"),
                           widget], layout=w.Layout(margin="0 0 6px 0"))

        self.rows = [
            labelled(self.track_age, "track_age"),
            w.HBox([self.auto_age, self.auto_age_in_use]),
            labelled(self.size_range, "size_min", "size_max", text="Fruit size kept (x the average fruit)"),
            labelled(self.depth_factor, "depth_factor"),
            labelled(self.depth_rule, "depth_rule"),
            labelled(self.duplicate_distance, "duplicate_distance"),
            labelled(self.duplicate_reprojection, "duplicate_reprojection"),
            self.merge_tracks,
            labelled(self.together_extent, "together_extent"),
        ]
        more = w.VBox([labelled(self.track_age_fraction, "track_age_fraction"),
                       labelled(self.refind_gap, "refind_gap"), labelled(self.refind_reach, "refind_reach"),
                       labelled(self.separate_distance, "separate_distance")])
        self.more = w.Accordion(children=[more], titles=("More rules",), selected_index=None)
        self.rows.append(self.more)
        self.auto_age.observe(lambda change: self._auto_toggled(), names="value")
        for widget in (self.track_age, self.size_range, self.depth_factor, self.depth_rule, self.duplicate_distance,
                       self.duplicate_reprojection, self.merge_tracks, self.together_extent, self.track_age_fraction,
                       self.refind_gap, self.refind_reach, self.separate_distance):
            widget.observe(lambda change: self.changed(), names="value")

    def values(self) -> dict:
        """The widgets as ``CorrectConfig`` field changes (the fields without a widget keep the run's)."""
        low, high = self.size_range.value
        return {"track_age": None if self.auto_age.value else int(self.track_age.value),
                "size_min": float(low), "size_max": float(max(high, low + 0.1)),
                "depth_factor": float(self.depth_factor.value), "depth_rule": self.depth_rule.value,
                "duplicate_distance": float(self.duplicate_distance.value),
                "duplicate_reprojection": float(self.duplicate_reprojection.value), "merge_tracks": bool(self.merge_tracks.value),
                "together_extent": float(self.together_extent.value),
                "track_age_fraction": float(self.track_age_fraction.value), "refind_gap": int(self.refind_gap.value),
                "refind_reach": float(self.refind_reach.value),
                "separate_distance": float(self.separate_distance.value)}

    def show(self, correct: CorrectConfig) -> None:
        """Move the widgets to ``correct`` without re-counting."""
        with self.board.quiet():
            self.auto_age.value = correct.track_age is None
            self.track_age.disabled = correct.track_age is None
            if correct.track_age is not None:
                self.track_age.value = correct.track_age
            self.size_range.max = max(SIZE_SLIDER_MAX, correct.size_max)  # a config's wider rule is shown, not clipped
            self.size_range.value = (correct.size_min, correct.size_max)
            self.depth_factor.value = correct.depth_factor
            self.depth_rule.value = correct.depth_rule
            self.duplicate_distance.value = correct.duplicate_distance
            self.duplicate_reprojection.value = correct.duplicate_reprojection
            self.merge_tracks.value = correct.merge_tracks
            self.together_extent.value = correct.together_extent
            self.track_age_fraction.value = correct.track_age_fraction
            self.refind_gap.value = correct.refind_gap
            self.refind_reach.value = correct.refind_reach
            self.separate_distance.value = correct.separate_distance
            self._enable(correct.merge_tracks, correct.track_age is None)

    def show_ages(self, views) -> None:
        """With auto on, the slider shows the age in use (the range when trees differ); off, nothing."""
        if not self.auto_age.value or not views:
            self.auto_age_in_use.value = ""
            if not views and self.auto_age.value:  # nothing counted: no age of another dataset's stays shown
                with self.board.quiet():
                    self.track_age.value = self._idle_age
                # the greyed slider's number is no tree's: say the age comes with the count
                self.auto_age_in_use.value = ("<span title='the automatic threshold per tree'>in use: chosen for "
                                              "each tree when it is counted</span>")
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

    def _enable(self, merge_tracks: bool, auto_age: bool) -> None:
        """The rules that act only with fruit counted (not tracks), or with the automatic age, greyed out without."""
        for widget in (self.together_extent, self.refind_gap, self.refind_reach, self.separate_distance):
            widget.disabled = not merge_tracks
        self.track_age_fraction.disabled = not auto_age

    def changed(self) -> None:
        self._enable(self.merge_tracks.value, self.auto_age.value)
        if not self.board.is_quiet:
            self.board.recount()


class FitPanel:
    """"Fit to ground truth" (leave-one-tree-out, shown before anything changes), "Apply" on confirm,
    and "Reset to defaults"."""

    def __init__(self, board: Board, thresholds: ThresholdPanel):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        self.board, self.thresholds = board, thresholds
        self.proposal = None
        self.fit_button = w.Button(description="Fit to ground truth", icon="crosshairs", disabled=True,
                                   layout=w.Layout(width="auto"),
                                   tooltip="search the counting rules against the trees counted by hand; "
                                           "nothing changes until you apply")
        self.apply_button = w.Button(description="Apply fitted rules", button_style="warning", icon="check",
                                     layout=w.Layout(display="none", width="auto"))
        self.reset_button = w.Button(description="Reset to defaults", icon="undo", disabled=True,
                                     layout=w.Layout(width="auto"),
                                     tooltip="the rules every run starts from")
        self.result = w.HTML()
        self.fit_button.on_click(lambda _: self.fit())
        self.apply_button.on_click(lambda _: self.apply())
        self.reset_button.on_click(lambda _: self.reset())
        self.widget = w.VBox([w.HBox([self.fit_button, self.reset_button]).add_class("fruitapp-buttons"), self.result,
                              self.apply_button])

    def enable(self, loaded: bool, trees_with_truth: int = 0) -> None:
        """After a run is loaded (or a dataset opened: ``loaded`` False). A fit needs trees counted by hand."""
        self.reset_button.disabled = not loaded
        self.fit_button.disabled = not loaded or trees_with_truth < fit.MIN_TREES
        self.proposal, self.apply_button.layout.display = None, "none"
        self.result.value = ("" if not loaded or trees_with_truth >= fit.MIN_TREES else
                             f"<span class='muted' style='color:#666'>Fitting the rules needs {fit.MIN_TREES} trees "
                             f"counted by hand (ground_truth.csv); this dataset has {trees_with_truth}.</span>")

    def fit(self, wait: bool = False) -> None:
        """Search in the background (a large dataset takes a while), then show the proposal."""
        def progress(event: ProgressEvent) -> None:
            self.result.value = f"<i>Fitting: {event.done} of {event.total} rule sets tried...</i>"

        def work() -> None:
            try:
                self.show_proposal(self.board.controller.fit(report=progress))
            except FruitappError as exc:
                self.result.value = f"<p class='bad'>{html.escape(str(exc))}</p>"
            finally:
                self.fit_button.disabled = False

        self.fit_button.disabled = True
        self.result.value = "<i>Fitting...</i>"
        worker = threading.Thread(target=work, daemon=True)
        worker.start()
        if wait:
            worker.join()

    def show_proposal(self, fit) -> None:
        current = self.board.controller.correct
        changes = fit.changes(current)
        trees = len(fit.held_out)
        lines = "".join(f"<li>{html.escape(RULE[f].short)}: {_word(now)} &rarr; <b>{_word(new)}</b></li>"
                        for f, (now, new) in changes.items())
        verdict = ("The fitted rules count trees they have not seen better than the rules in use."
                   if fit.held_out_l1 < fit.current_l1 else
                   "The fitted rules do not count unseen trees better: keep the rules in use.")
        self.result.value = (
            f"<div class='fruitapp-fit' title='L1: each tree&#39;s |count - hand count| summed'><b>Held-out error: "
            f"{fit.held_out_l1} fruit off, summed over the trees</b> with fitted rules against "
            f"<b>{fit.current_l1}</b> with the rules in use, over {trees} trees counted by hand (each tree counted "
            f"with the rules fitted to the other {trees - 1}; {fit.combinations} rule sets tried). {verdict}"
            + (f"<br>Fitted to all {trees} trees:<ul>{lines}</ul>" if changes else " The rules in use are already the best fit.")
            + "</div>")
        self.proposal = fit if changes else None
        self.apply_button.layout.display = None if changes else "none"

    def apply(self) -> None:
        if self.proposal is None:
            return
        self._set(self.proposal.best)
        self.result.value += "<p><i>Applied. Reset to defaults brings back the usual rules.</i></p>"
        self.proposal, self.apply_button.layout.display = None, "none"

    def reset(self) -> None:
        self._set(CorrectConfig())
        self.result.value, self.apply_button.layout.display = "<p><i>Back to the default rules.</i></p>", "none"

    def _set(self, rules: CorrectConfig) -> None:
        controller = self.board.controller
        # the fields without a widget (the auto share) go straight into the rules; the sliders follow
        controller.correct = dataclasses.replace(controller.correct, track_age_fraction=rules.track_age_fraction)
        self.thresholds.show(rules)
        self.board.recount()


def _word(value) -> str:
    return "auto" if value is None else html.escape(f"{value:g}" if isinstance(value, float) else str(value))
