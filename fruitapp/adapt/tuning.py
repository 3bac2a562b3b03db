"""Adapting the detector to a dataset: which frames to label, the model's guesses to start from,
and the fine-tune on the labels (split by tree, scored before and after on the held-back trees).

No widgets here: the Label tab (``labeltab.py``) and ``bench/bench_label_value.py`` call the same functions.
"""

from __future__ import annotations

import dataclasses
import datetime
import html
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.atomic import atomic_write_text
from ..core.config import SegmentConfig
from ..core.errors import InputError, RunCancelled
from ..core.files import inside
from ..core.types import Detections, SequenceDetections
from ..inputs.datasets import Dataset
from ..segment.samples import at_fruit_radius, load_samples, split_by_group
from .labelstore import (
    Circle,
    choose_model,
    chosen_model,
    labelled_frames,
    labelled_items,
    models_dir,
    read_frame_labels,
    save_frame_labels,
    write_model_summary,
)

UNCERTAIN_SCORE = 0.7
"""A detection scored below this is one the model is unsure of (a blob's mean fruit probability; a
centre-map fruit's peak probability: where the model sees a fruit it doubts): frames with many of them
teach it the most, and are suggested first."""
MIN_SPACING = 5
"""Suggested frames of one tree are at least this many frames apart (neighbours show the same fruit)."""
MIN_LABELLED_FRAMES = 2
SMALL_GUESS_FACTOR = 0.5
"""Guesses smaller than this share of the frame's upper-quartile guess radius are not proposed: most
are fruit of the row behind, which the user would delete one by one. On 15 demo frames (validation)
it took the corrections a user makes from 306 to 195 (bench/bench_labelling_time.py)."""
SMALL_GUESS_MIN = 8
"""Frames with fewer guesses keep them all (too few to tell the row behind by size)."""


def circles_from(detections: Detections) -> list[Circle]:
    """The model's blobs as circles to start labelling from: centre and mean half side of the box."""
    out = []
    for (x1, y1, x2, y2), (cx, cy) in zip(detections.boxes, detections.centers):
        out.append(Circle(float(cx), float(cy), float(max(1.0, ((x2 - x1) + (y2 - y1)) / 4))))
    return out


def without_small(circles: list[Circle]) -> tuple[list[Circle], int]:
    """The guesses worth proposing, and how many small ones were left out."""
    if len(circles) < SMALL_GUESS_MIN:
        return circles, 0
    floor = SMALL_GUESS_FACTOR * float(np.percentile([c.r for c in circles], 75))
    kept = [c for c in circles if c.r >= floor]
    return kept, len(circles) - len(kept)


def frame_uncertainty(detections: Detections) -> float:
    """How much labelling this frame would teach: its unsure blobs, then (a tie-break) all its blobs,
    of the tree's own fruit only. The small ones (``without_small``'s rule) are mostly the row behind,
    unsure because they are far: a frame full of them is one the user would spend deleting guesses in."""
    near = np.ones(len(detections), bool)
    if len(detections) >= SMALL_GUESS_MIN:
        radii = detections.radii
        near = radii >= SMALL_GUESS_FACTOR * float(np.percentile(radii, 75))
    return float((near & (detections.scores < UNCERTAIN_SCORE)).sum()) + 0.01 * float(near.sum())


def suggest_frames(frame_counts: dict[str, int], count: int, labelled: dict[str, list[int]] | None = None,
                   detections: dict[str, SequenceDetections] | None = None,
                   windows: dict[str, tuple[int, int]] | None = None) -> list[tuple[str, int]]:
    """``count`` (tree, frame index) pairs to label next: spread over the trees in turn, and within a
    tree the frames with the most uncertain blobs first (evenly spaced frames when nothing is counted
    yet), never within ``MIN_SPACING`` frames of one already labelled or suggested. A tree of a row
    takes its frames from its ``windows`` entry (first, last) only: the row's frames are shared."""
    labelled = labelled or {}
    detections = detections or {}
    windows = windows or {}
    ranked: dict[str, list[int]] = {}
    for tree, n in frame_counts.items():
        if n <= 0:
            continue
        found = detections.get(tree)
        if found is not None and len(found) == n:
            order = sorted(range(n), key=lambda i: (-frame_uncertainty(found.frames[i]), i))
        else:  # the middle of evenly spaced stretches first
            lo, hi = windows.get(tree, (0, n - 1))
            order = sorted(range(lo, hi + 1), key=lambda i: (_spread_rank(i - lo, hi - lo + 1), i))
        if tree in windows:
            order = [i for i in order if windows[tree][0] <= i <= windows[tree][1]]
        ranked[tree] = order
    taken = {tree: list(labelled.get(tree, [])) for tree in ranked}
    out: list[tuple[str, int]] = []
    position = {tree: 0 for tree in ranked}
    while len(out) < count and any(position[t] < len(ranked[t]) for t in ranked):
        for tree in sorted(ranked, key=lambda t: (len(taken[t]), list(ranked).index(t))):
            order = ranked[tree]
            while position[tree] < len(order):
                i = order[position[tree]]
                position[tree] += 1
                if all(abs(i - j) >= MIN_SPACING for j in taken[tree]):
                    taken[tree].append(i)
                    out.append((tree, i))
                    break
            if len(out) >= count:
                break
    return out


def _spread_rank(i: int, n: int) -> int:
    """Frames in the order of a binary subdivision of the sequence: the middle, the quarters, the eighths..."""
    return _spread_order(n).get(i, n)


def _spread_order(n: int) -> dict[int, int]:
    order: dict[int, int] = {}
    depth = 1
    while len(order) < n and depth < 16:
        for k in range(1, 2 ** depth, 2):
            order.setdefault(min(n - 1, int(k / 2 ** depth * n)), len(order))
        depth += 1
    return order


@dataclass(frozen=True)
class FineTuneResult:
    """A fine-tune's outcome, as the page and the bench report it."""

    model: Path
    before_f1: float | None
    """The model it started from, on the held-back trees' labelled frames at the fruit size the count
    shows the network (``at_fruit_radius``), with its own threshold; ``after_f1`` the same for the new one."""
    after_f1: float | None
    train_frames: int
    validation_frames: int
    validation_trees: tuple[str, ...]
    seconds: float
    base: str
    chosen: bool = False
    """Chosen for the dataset: it scored at least the model it started from (or no tree was held back)."""
    stopped: str | None = None
    """Why training stopped before its epochs, when it never came up to the model it started from."""
    final_epochs: int | None = None
    """The epochs the held-back frames chose, for which the final model trained again on every labelled
    frame (``TrainConfig.refit``); None when the chosen model is the one that trained without them."""
    refit_discarded: str | None = None
    """Why the model trained again on every frame was not kept (the one that chose is)."""


def fine_tune_dataset(dataset: Dataset, base: str | Path | None = None, *, epochs: int | None = None,
                      progress: Callable[[int, int, dict], None] | None = None,
                      stop: threading.Event | None = None, choose: bool = True,
                      name: str | None = None) -> FineTuneResult:
    """Fine-tune ``base`` (a shipped model's name or a file; None = the default) on the dataset's labelled
    frames; write it to the dataset's models/ with its card and, with ``choose``, count the dataset
    with it from now on. ``stop`` set cancels within one training step (RunCancelled; nothing written)."""
    from ..segment.infer import SEQUENCE_FRUIT_RADIUS_PX, load_model, model_path, save_model  # lazy: torch is slow to import
    from ..segment.modelcard import model_card_markdown  # lazy: with the training below
    from ..segment.train import TrainConfig, base_f1, seconds_at_most, train  # lazy: torch is slow to import

    items = labelled_items(dataset.root)
    if len(items) < MIN_LABELLED_FRAMES:
        raise InputError(f"label at least {MIN_LABELLED_FRAMES} frames first ({len(items)} labelled)", dataset.root)
    # Frames, validated as the count sees them: at the fruit size of the count's automatic scale, never
    # shrunk to the shared tiles' 0.45.
    config = TrainConfig.fine_tune(eval_scales=(1.0,))
    if epochs is not None:
        config = dataclasses.replace(config, epochs=max(1, int(epochs)))
    started = time.perf_counter()
    base_path = model_path(base)
    loaded = load_model(base_path)
    radius = float(loaded.card.get("fruit_radius_px") or SEQUENCE_FRUIT_RADIUS_PX)
    samples = at_fruit_radius(load_samples(items, separate=config.separate_touching), radius,
                              SegmentConfig().max_side)
    _, held = split_by_group(samples, config.validation_fraction, config.seed)
    before = must_beat = None
    scoring_seconds = 0.0
    # every epoch is scored as the base is, at the base's calibrated threshold: like with like
    config = dataclasses.replace(config, score_threshold=float(loaded.card.get("threshold", 0.5)))
    if held:
        clock = time.perf_counter()
        before = must_beat = base_f1(loaded.model, held, config)
        scoring_seconds = time.perf_counter() - clock  # what scoring an epoch costs (the same frames, scale)
    should_stop = (lambda: stop.is_set()) if stop is not None else None

    def report(epoch: int, epochs: int, row: dict) -> None:
        if progress is None:
            return
        if before is not None:
            row = {**row, "base_f1": round(before, 4)}
        if "step_seconds" in row:
            row = {**row, "at_most_seconds": round(seconds_at_most(config, row["step_seconds"], scoring_seconds), 1),
                   "refit": bool(held) and config.refit, "steps_per_epoch": config.steps_per_epoch}
        progress(epoch, epochs, row)

    result = train(samples, config, base_model=base_path, progress=report, should_stop=should_stop,
                   must_beat=must_beat)
    after = result.card.get("validation", {}).get("1.0", {}).get("f1")
    created = datetime.datetime.now()
    out = models_dir(dataset.root) / f"{name or 'finetuned-' + created.strftime('%Y%m%d-%H%M%S')}.pt"
    card = dict(result.card, data=f"{len(items)} frames labelled in the dashboard ({dataset.root.name})")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        inside(dataset.root, out.parent, lambda why: InputError(f"cannot save the model here: {why}", out.parent))
        save_model(out, result.model, card)
        atomic_write_text(Path(str(out) + ".card.md"), model_card_markdown(card))
    except OSError as exc:
        raise InputError(f"cannot save the model ({exc.strerror})", out.parent) from exc
    refit = result.card.get("refit")
    outcome = FineTuneResult(model=out, before_f1=before, after_f1=after,
                             train_frames=len(samples) if refit else len(samples) - len(held),
                             validation_frames=len(held), validation_trees=tuple(sorted({s.group for s in held})),
                             seconds=round(time.perf_counter() - started, 1), base=str(base or "fast"),
                             chosen=choose and (before is None or after is None or after >= before),
                             stopped=result.card.get("stopped"), final_epochs=refit["epochs"] if refit else None,
                             refit_discarded=result.card.get("refit_discarded"))
    write_model_summary(out, {**dataclasses.asdict(outcome), "model": out.name,
                              "created": created.strftime("%Y-%m-%d %H:%M")})
    if outcome.chosen:
        choose_model(dataset.root, out)
    return outcome


def result_html(result: FineTuneResult) -> str:
    """Before and after, side by side, and what the re-count will re-run."""
    def f1(value: float | None) -> str:
        return f"{value:.3f}" if value is not None else "not measured"

    held = (f"{_n(result.validation_frames, 'labelled frame')} of {', '.join(map(html.escape, result.validation_trees))}, "
            "held back from training" if result.validation_trees else
            "no tree held back (all labels are of one tree), so the gain is not measured")
    then = ("Chosen for this dataset, and counting again with it: every stage re-runs, since the detections "
            "change and with them the tracks, the fruit-focused images of the 3D model and the fruit positions."
            if result.chosen else
            "<b>It scored below the model it started from, so the dataset keeps its model.</b> Label more frames "
            "(of more trees), or pick it below to count with it anyway.")
    if result.stopped:
        then += f" Training {html.escape(result.stopped)}, so it was not run to the end."
    if result.refit_discarded:
        then += (" The model trained again on every labelled frame was not kept: "
                 f"{html.escape(result.refit_discarded)}.")
    trained = (f"the held-back frames chose {_n(result.final_epochs, 'epoch')}, for which the final model trained "
               f"again on all {_n(result.train_frames, 'labelled frame')} (their F1 above is of the run that chose)"
               if result.final_epochs else f"trained on {_n(result.train_frames, 'frame')}")
    gain = ("" if result.before_f1 is None or result.after_f1 is None else
            f" ({result.after_f1 - result.before_f1:+.3f})")
    return (f"<table class='fruitapp-summary'><thead><tr><th></th><th>model</th><th>detection F1</th></tr></thead>"
            f"<tr><td>before</td><td>{html.escape(Path(result.base).name)}</td><td>{f1(result.before_f1)}</td></tr>"
            f"<tr><td>after</td><td>{html.escape(result.model.name)}</td><td><b>{f1(result.after_f1)}</b>{gain}</td></tr>"
            f"</table><p>F1 on {held}; {trained} in {result.seconds:.0f} s. "
            f"Saved as <code>{html.escape(str(result.model))}</code> with its model card. {then}</p>")


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


class FineTuneJob:
    """One fine-tune in a background thread, with progress, an estimate of the time left and Cancel."""

    def __init__(self, dataset: Dataset, base: str | Path | None = None, epochs: int | None = None,
                 on_progress: Callable[[str, float], None] | None = None,
                 on_done: Callable[[FineTuneResult | None, str | None], None] | None = None):
        self.dataset, self.base, self.epochs = dataset, base, epochs
        self.on_progress = on_progress or (lambda text, fraction: None)
        self.on_done = on_done or (lambda result, error: None)
        self.stop = threading.Event()
        self.result: FineTuneResult | None = None
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._started = 0.0
        self._training_started: float | None = None
        self._final_from: int | None = None
        self._epoch_seconds = 0.0
        self._finished = False

    def start(self) -> FineTuneJob:
        self._started = time.perf_counter()
        self.on_progress("Reading the labelled frames and scoring the current model...", 0.0)
        self._thread.start()
        return self

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    @property
    def running(self) -> bool:
        """Until its outcome is known (``on_done`` may start the next work while the thread ends)."""
        return self._thread.is_alive() and not self._finished

    def cancel(self) -> None:
        self.stop.set()

    def _epoch(self, epoch: int, epochs: int, row: dict) -> None:
        if "at_most_seconds" in row:  # measured on the first training steps, before any epoch ends
            self._training_started = time.perf_counter()
            self._epoch_seconds = row["steps_per_epoch"] * row["step_seconds"]
            then = (", then the final model on every labelled frame for the epochs they choose"
                    if row.get("refit") else "")
            self.on_progress(f"Training: at most {_duration(row['at_most_seconds'])} for {epochs} epochs "
                             f"(measured: {row['step_seconds']:.2f} s a step; it may stop early), then a short "
                             f"calibration{then}.", 0.0)
            return
        elapsed = time.perf_counter() - (self._training_started or self._started)
        if row.get("final"):
            first = self._final_from = self._final_from or epoch - 1
            self.on_progress(f"The final model on every labelled frame: epoch {epoch - first} of {epochs - first}; "
                             f"about {_duration(self._epoch_seconds * (epochs - epoch))} left.", epoch / epochs)
            return
        left = elapsed / epoch * (epochs - epoch)
        f1 = next((v for k, v in row.items() if k.startswith("f1@")), None)
        # F1 on the held-back frames: how well it finds the fruit a person marked there (1 = all, no extras)
        score = f", score on the frames kept back {f1:.2f}" if f1 is not None else ""
        if f1 is not None and row.get("base_f1") is not None:
            # beside the model it must pass: training stops once it cannot (segment.train's must_beat)
            score += f" (the current model: {row['base_f1']:.2f})"
        self.on_progress(f"Epoch {epoch} of {epochs}{score}; about {_duration(left)} left "
                         "(it may stop early), then a short calibration.", epoch / epochs)

    def _run(self) -> None:
        try:
            self.result = fine_tune_dataset(self.dataset, self.base, epochs=self.epochs, progress=self._epoch,
                                            stop=self.stop)
        except RunCancelled:
            self.error = "Cancelled: no model was written; the dataset keeps its model."
        except InputError as exc:
            self.error = str(exc)
        except Exception as exc:  # noqa: BLE001 - the page must say what failed
            self.error = f"Unexpected error while fine-tuning: {exc!r}"
        self._finished = True
        self.on_done(self.result, self.error)


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    return f"{seconds} s" if seconds < 90 else f"{seconds // 60} min {seconds % 60:02d} s"


def detections_of(loaded, tree: str) -> SequenceDetections | None:
    """A counted tree's cached detections (for the suggestions), or None."""
    if loaded is None or tree not in loaded.outputs or "detections" not in loaded.outputs[tree]:
        return None
    return loaded.outputs[tree]["detections"]



class LabelSession:
    """The Label tab's work without widgets: frames to label, the model's proposals, saving labels."""

    def __init__(self, dataset: Dataset, loaded=None):
        self.dataset, self.loaded = dataset, loaded
        self._sources: dict = {}
        self._segmenter = None
        self._segmenter_model: object = ()
        self.hidden_guesses = 0
        """Small guesses left out of the last proposals (``without_small``)."""

    @property
    def model(self) -> str:
        """The model counting this dataset now (what the proposals come from)."""
        chosen = chosen_model(self.dataset.root)
        if chosen is not None:
            return chosen
        if self.loaded is not None and self.loaded.config.segment.model:
            return self.loaded.config.segment.model
        return "fast"

    def frame_counts(self) -> dict[str, int]:
        return {tree: len(self._source(tree)) for tree in self.dataset.trees}

    def _source(self, tree: str):
        if tree not in self._sources:
            self._sources[tree] = self.dataset.sequence(tree).open()
        return self._sources[tree]

    def frame(self, tree: str, index: int):
        """(BGR image, its file for an image folder or None for a video) of one frame."""
        sequence = self.dataset.sequence(tree)
        found = self._source(tree).frames_at([index])
        if not found:
            raise InputError(f"tree {tree} has no frame {index + 1}", sequence.frames_path)
        frame = found[0]
        return frame.image, (None if sequence.is_video else sequence.frames_path / frame.name)

    def proposals(self, tree: str, image: np.ndarray) -> list[Circle]:
        """The current model's fruit in ``image``, at the tree's inference scale when it was counted."""
        from ..segment.infer import Segmenter  # lazy: torch is slow to import

        model = self.model
        if self._segmenter is None or self._segmenter_model != model:
            self._segmenter = Segmenter.from_config(SegmentConfig(model=None if model == "fast" else model))
            self._segmenter_model = model
        counted = detections_of(self.loaded, tree)
        scale = counted.inference_scale if counted is not None and self._counted_with(model) else None
        kept, self.hidden_guesses = without_small(circles_from(self._segmenter.detect(image, scale=scale)))
        return kept

    def _counted_with(self, model: str) -> bool:
        counted = self.loaded.config.segment.model if self.loaded is not None else None
        return (counted or "fast") == model

    def suggestions(self, count: int) -> list[tuple[str, int]]:
        detections = {t: d for t in self.dataset.trees if (d := detections_of(self.loaded, t)) is not None}
        windows = {t: (span.start_frame, span.end_frame) for t in self.dataset.trees if (span := self.dataset.span(t))}
        return suggest_frames(self.frame_counts(), count, labelled_frames(self.dataset.root), detections, windows)

    def saved(self, tree: str, index: int) -> list[Circle] | None:
        return read_frame_labels(self.dataset.root, tree, index)

    def save(self, tree: str, index: int, circles) -> Path:
        image, path = self.frame(tree, index)
        return save_frame_labels(self.dataset, tree, index, circles, image, path)
