"""Training and fine-tuning the FCN from a few labelled images (the paper: "training the FCN for
fruit segmentation using only a few labeled images ... achieves reasonable performance").

* Augmentation: flips, scale, rotation, colour and brightness jitter, blur, JPEG re-encoding. The shared tiles are
  640 px crops of 3008x2000 photos, while a 1280x960 frame shows fruit at about 0.4-0.5x their tile
  size; the default scale range (0.3-1.2) covers both, and more: within one orchard frame, near
  fruit are several times the size of far ones. (A model trained on 0.3-0.75 only scored held-out
  F1 0.845 at frame size against 0.805, but broke near fruit into pieces in rendered sequences, and
  counted them 14-28% high at night; docs/BENCHMARKS.md.)
* Loss: class-weighted cross-entropy plus soft Dice on the fruit class, which copes with images
  where fruit are a few percent of the pixels.
* Validation split by tree (``DSC_<photo>_<tree>_<tile>`` names; any other name is its own group),
  never by tile; blob F1 at tile scale and at frame scale; early stopping on their mean; then the probability
  threshold and the automatic scale's fruit radius are calibrated on it and written to the model card.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from .. import __version__
from ..core.atomic import atomic_write_text
from ..core.errors import InputError, RunCancelled
from .batches import augment, segmentation_loss
from .centres import centre_loss, centre_targets
from .checkpoint import TrainState, checkpoint_path, fingerprint, load_checkpoint, save_checkpoint
from .infer import load_model, save_model
from .labels import LabelledImage
from .lite import IMAGENET_ATTRIBUTION, LiteFCN8s
from .model import FCN8s, SegmentationNet, with_centre_heads
from .modelcard import TILE_FRAME_SCALE, model_card_markdown
from .network import device_words, resolve_device, resolve_precision
from .samples import FRAME_LONG_SIDE, Sample, load_samples, split_by_group
from .teacher import teacher_maps
from .trainconfig import ENCODER, TrainConfig
from .validate import (
    CALIBRATION_MIN_FRUIT,
    calibrate_centre_threshold,
    calibrate_fruit_radius,
    calibrate_threshold,
    evaluate_samples,
)

log = logging.getLogger(__name__)

STEP_PROBE = 3
"""Training steps timed at the start (after one warm-up step) for the measured cost per step."""


def new_model(config: TrainConfig) -> SegmentationNet:
    """An untrained network for ``config.encoder`` (the pretrained one with its ImageNet weights)."""
    if config.encoder == "scratch":
        return FCN8s(width=config.width, stem=config.stem, centres=config.centres)
    model = LiteFCN8s(decoder_channels=config.decoder_channels, centres=config.centres)
    model.load_imagenet()
    return model


def parameter_groups(model: SegmentationNet, config: TrainConfig) -> list[dict[str, Any]]:
    """One learning rate for a scratch network; a pretrained encoder's at ``encoder_lr_factor``."""
    if not isinstance(model, LiteFCN8s):
        return [{"params": list(model.parameters()), "lr": config.learning_rate}]
    encoder = {id(p) for p in model.encoder_parameters()}
    return [{"params": model.encoder_parameters(), "lr": config.learning_rate * config.encoder_lr_factor},
            {"params": [p for p in model.parameters() if id(p) not in encoder], "lr": config.learning_rate}]


def validation_scales(items) -> tuple[float, ...]:
    """The scales to validate at follow the labelled images: frames as they are (they already show
    the fruit at the size the count sees them); smaller photos also at ``TILE_FRAME_SCALE``."""
    from PIL import Image  # lazy: PIL is slow to import

    sides = []
    for item in list(items)[:16]:
        try:
            with Image.open(item.image_path) as image:
                sides.append(max(image.size))
        except OSError:
            continue
    frames = bool(sides) and float(np.median(sides)) >= FRAME_LONG_SIDE
    return (1.0,) if frames else (1.0, TILE_FRAME_SCALE)


@dataclass
class TrainResult:
    model: SegmentationNet
    card: dict[str, Any]


def seconds_at_most(config: TrainConfig, step_seconds: float, validation_seconds: float = 0.0) -> float:
    """How long the epochs of ``config`` take at most (early stopping ends sooner), from a measured cost
    per step and per scoring of the validation images; a refit then adds its chosen epochs' steps."""
    return config.epochs * (config.steps_per_epoch * step_seconds + validation_seconds)


def train(samples: Sequence[Sample], config: TrainConfig = TrainConfig(), *, base_model: Path | None = None,
          progress: Callable[[int, int, dict], None] | None = None,
          should_stop: Callable[[], bool] | None = None, checkpoint: Path | None = None,
          resume: bool = False, must_beat: float | None = None) -> TrainResult:
    """Train (or fine-tune from ``base_model``) and return the best model by validation F1;
    ``should_stop`` is asked before every step and True raises RunCancelled (the dashboard's Cancel).
    ``checkpoint``: written after every epoch (segment.checkpoint); with ``resume`` the run goes on
    from it. ``must_beat``: the validation F1 to pass (the base model's, scored as the epochs are):
    training stops after ``patience`` epochs that never reached it, and the card says so."""
    if not samples:
        raise InputError("no labelled images to train on")
    if resume and checkpoint is None:
        raise ValueError("resume needs a checkpoint path")
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        return _train(samples, config, base_model, progress, should_stop, checkpoint, resume, must_beat)
    finally:
        torch.set_num_threads(previous_threads)


@dataclass
class _Run:
    """One training run's state, as a checkpoint keeps it."""

    model: SegmentationNet
    optimizer: torch.optim.Optimizer
    scheduler: Any
    rng: np.random.Generator
    best_score: float = -math.inf
    best_state: dict | None = None
    best_epoch: int = 0
    history: list = dataclasses.field(default_factory=list)
    first_epoch: int = 1
    started: float = dataclasses.field(default_factory=time.perf_counter)


def _start(config: TrainConfig, base_model: Path | None) -> tuple[SegmentationNet, dict[str, Any], list, Any]:
    """The network to train (a new one, or the base model's), its frozen early layers and memory layout."""
    base_card: dict[str, Any] = {}
    if base_model is not None:
        loaded = load_model(base_model)
        model, base_card = loaded.model, loaded.card
        if config.centres and not model.centres:
            model = with_centre_heads(model)
    else:
        model = new_model(config)
    model.to(resolve_device(config.device)).train()
    frozen = model.early_layers() if config.freeze_early else []
    for layer in frozen:
        layer.requires_grad_(False)
    memory_format = torch.channels_last if model.train_channels_last else torch.contiguous_format
    return model.to(memory_format=memory_format), base_card, frozen, memory_format


def _schedule(model: SegmentationNet, config: TrainConfig, base_model: Path | None, rng: np.random.Generator) -> _Run:
    """AdamW with the one-cycle learning rate over every step (a shorter warm-up for a fine-tune)."""
    groups = parameter_groups(model, config)
    optimizer = torch.optim.AdamW(groups, lr=config.learning_rate, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=[g["lr"] for g in groups],
                                                    total_steps=config.epochs * config.steps_per_epoch,
                                                    pct_start=0.15 if base_model is None else 0.05)
    return _Run(model, optimizer, scheduler, rng)


def _resume(run: _Run, saved: TrainState, checkpoint: Path | None) -> None:
    run.model.load_state_dict(saved.model)
    run.optimizer.load_state_dict(saved.optimizer)
    run.scheduler.load_state_dict(saved.scheduler)
    run.rng.bit_generator.state = saved.numpy_rng
    torch.set_rng_state(saved.torch_rng)
    run.best_score, run.best_state, run.best_epoch, run.history = (saved.best_score, saved.best_state,
                                                                   saved.best_epoch, saved.history)
    run.first_epoch, run.started = saved.epoch + 1, run.started - saved.seconds
    log.info("resumed from %s after epoch %d", checkpoint, saved.epoch)


def _step(run: _Run, batch: list, config: TrainConfig, memory_format, bfloat16: bool) -> float:
    """One optimiser step on a batch of augmented crops; its loss."""
    device = next(run.model.parameters()).device
    x = torch.from_numpy(np.stack([b[0] for b in batch])).permute(0, 3, 1, 2).to(device).contiguous(
        memory_format=memory_format)
    y = torch.from_numpy(np.stack([b[1] for b in batch]).astype(np.int64)).to(device)
    soft = torch.from_numpy(np.stack([b[2] for b in batch])).float().to(device) / 255 if config.teacher else None
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bfloat16):
        scores = run.model.scores_at_eighth(run.model.normalize(x))
    logits = F.interpolate(scores[:, :2].float(), size=x.shape[-2:], mode="bilinear", align_corners=False)
    loss = segmentation_loss(logits, y, config, soft)
    if run.model.centres:
        targets = [centre_targets(b[3], *x.shape[-2:]) for b in batch]
        heat, peaks, log_radius, weight = (torch.from_numpy(np.stack(t)).to(device) for t in zip(*targets))
        loss = loss + config.centre_weight * centre_loss(scores[:, 2:], heat, peaks, log_radius, weight)
    run.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    run.optimizer.step()
    run.scheduler.step()
    return loss.item()


def _score(run: _Run, val_set: Sequence[Sample], config: TrainConfig, epoch: int, losses: list[float]) -> dict:
    """The epoch's row (loss, F1 / P / R at each validation scale); the best epoch kept."""
    row: dict[str, Any] = {"epoch": epoch, "loss": round(float(np.mean(losses)), 4)}
    if val_set:
        scores = {scale: evaluate_samples(run.model, val_set, scale, threshold=config.score_threshold)
                  for scale in config.eval_scales}
        for scale, m in scores.items():
            row[f"f1@{scale}"] = round(m.f1, 4)
            row[f"p@{scale}"] = round(m.precision, 3)
            row[f"r@{scale}"] = round(m.recall, 3)
        score = float(np.mean([m.f1 for m in scores.values()]))
    else:  # nothing held back: the schedule's end is the model
        score = float(epoch)
    run.history.append(row)
    if score > run.best_score:
        run.best_score, run.best_epoch = score, epoch
        run.best_state = {k: v.detach().clone() for k, v in run.model.state_dict().items()}
    return row


def _stop(run: _Run, epoch: int, config: TrainConfig, must_beat: float | None, held_back: bool) -> str | None:
    """Why training ends after this epoch ("" for patience run out), or None to go on."""
    # The one-cycle learning rate is high for most of the run and validation F1 is noisy there;
    # the best epochs come as it anneals, so patience only counts in the last quarter (counting
    # from the half stopped an 80-epoch apple run at epoch 48, before the anneal).
    if epoch - max(run.best_epoch, (3 * config.epochs) // 4) >= config.patience:
        log.info("early stop: no better validation F1 for %d epochs", config.patience)
        return ""
    if must_beat is not None and held_back and epoch >= _base_patience(config) and run.best_score < must_beat:
        # a fine-tune that has not come up to its base in this many epochs would only cost more
        # time to be thrown away (the Label tab keeps the base when the new one scores lower)
        stopped = (f"stopped after {epoch} epochs: its score on the held-back images (F1) reached "
                   f"{run.best_score:.3f}, never the "
                   f"base model's {must_beat:.3f}")
        log.info("early stop: %s", stopped)
        return stopped
    return None


def _base_patience(config: TrainConfig) -> int:
    """The epochs a fine-tune gets to come up to its base: ``patience``, but at most a third of a short
    run's epochs (8 epochs that never passed the base all ran with a patience of 6)."""
    return max(2, min(config.patience, math.ceil(config.epochs / 3)))


def _keep(run: _Run, epoch: int, checkpoint: Path, made_with: str) -> None:
    save_checkpoint(checkpoint, TrainState(
        epoch=epoch, model=run.model.state_dict(), optimizer=run.optimizer.state_dict(),
        scheduler=run.scheduler.state_dict(), numpy_rng=run.rng.bit_generator.state, torch_rng=torch.get_rng_state(),
        best_score=run.best_score, best_epoch=run.best_epoch, best_state=run.best_state, history=run.history,
        seconds=time.perf_counter() - run.started), made_with)


def _card(run: _Run, config: TrainConfig, base_model: Path | None, base_card: dict, train_set, val_set,
          stopped: str | None) -> dict[str, Any]:
    """The model card: what it was trained from and on, its history, and (with held-back images) its
    calibrated threshold and fruit radius and its validation scores."""
    model = run.model
    card: dict[str, Any] = {
        "fruitapp_version": __version__,
        "architecture": model.describe(),
        "trained_from": str(base_model) if base_model else
        ("scratch (no pretrained weights)" if config.encoder == "scratch" else f"{ENCODER} ImageNet weights"),
        "base_weights": base_card.get("base_weights") if base_model else
        (IMAGENET_ATTRIBUTION if config.encoder != "scratch" else None),
        **({"teacher": str(config.teacher)} if config.teacher else {}),
        "train_images": len(train_set), "train_groups": sorted({s.group for s in train_set}),
        "validation_images": len(val_set), "validation_groups": sorted({s.group for s in val_set}),
        "best_epoch": run.best_epoch, "epochs_run": len(run.history),
        "seconds": round(time.perf_counter() - run.started, 1),
        "trained_on": device_words(config.device, config.threads),
        **({"stopped": stopped} if stopped else {}),
        "settings": {k: v for k, v in dataclasses.asdict(config).items()},
        "history": run.history,
    }
    if val_set:
        threshold, by_threshold = calibrate_threshold(model, val_set, config.eval_scales)
        card["threshold"] = threshold
        card["threshold_f1"] = by_threshold
        centre_threshold = None
        if model.centres:
            centre_threshold, by_centre = calibrate_centre_threshold(model, val_set, config.eval_scales, threshold)
            card["centre_threshold"] = centre_threshold
            card["centre_threshold_f1"] = by_centre
        # A few validation fruit choose the radius badly (pears fine-tuned on 10 tiles: one held-out
        # tree chose a radius that scored 0.43 on the test trees against 0.65 at the tiles' size):
        # below CALIBRATION_MIN_FRUIT the training images help choose it too.
        enough = sum(len(s.boxes) for s in val_set) >= CALIBRATION_MIN_FRUIT
        radius, by_radius = calibrate_fruit_radius(model, val_set if enough else [*val_set, *train_set], threshold,
                                                   centre_threshold)
        card["fruit_radius_px"] = radius
        card["fruit_radius_f1"] = {str(r): round(m.f1, 4) for r, m in by_radius.items()}
        card["validation"] = {str(scale): evaluate_samples(model, val_set, scale, threshold=threshold,
                                                           centre_threshold=centre_threshold).to_dict()
                              for scale in config.eval_scales}
        auto = by_radius[radius] if enough else evaluate_samples(model, val_set, None, threshold=threshold,
                                                                  fruit_radius=radius, centre_threshold=centre_threshold)
        card["validation"]["auto"] = auto.to_dict()
    else:
        for key in ("fruit_radius_px", "centre_threshold"):
            if key in base_card:
                card[key] = base_card[key]
    return card


def _train(samples: Sequence[Sample], config: TrainConfig, base_model: Path | None,
           progress: Callable[[int, int, dict], None] | None, should_stop: Callable[[], bool] | None,
           checkpoint: Path | None, resume: bool, must_beat: float | None) -> TrainResult:
    made_with = fingerprint(config, base_model, samples)
    saved = load_checkpoint(checkpoint, made_with) if resume else None
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    train_set, val_set = split_by_group(samples, config.validation_fraction, config.seed)
    model, base_card, frozen, memory_format = _start(config, base_model)
    run = _schedule(model, config, base_model, rng)
    stopped = None
    if saved is not None:
        _resume(run, saved, checkpoint)
        if progress and run.history:
            progress(saved.epoch, config.epochs, run.history[-1])
    weights = np.array([1.0 + s.mask.mean() * 5 for s in train_set])  # images with more fruit a bit more often
    weights /= weights.sum()
    fruit_pixels = [np.flatnonzero(s.mask) for s in train_set]
    soft_maps = teacher_maps(train_set, config.teacher, config.threads) if config.teacher else [None] * len(train_set)
    on_gpu = resolve_device(config.device).type == "cuda"
    bfloat16 = config.precision == "auto" and (torch.cuda.is_bf16_supported() if on_gpu else
                                               resolve_precision("auto") == "bfloat16")
    step_clock: list[float] = []
    for epoch in range(run.first_epoch, config.epochs + 1):
        losses = []
        for layer in frozen:  # their batch norm statistics too (each epoch's validation puts them back in training mode)
            layer.eval()
        for _ in range(config.steps_per_epoch):
            if epoch == run.first_epoch and len(step_clock) < STEP_PROBE + 1:
                # the first step warms up; the next STEP_PROBE give a measured cost per step, reported
                # once (progress's epoch 0) so that a caller can say up front how long training takes
                step_clock.append(time.perf_counter())
                if len(step_clock) == STEP_PROBE + 1 and progress and run.first_epoch == 1:
                    progress(0, config.epochs, {"epoch": 0, "step_seconds": round(
                        (step_clock[-1] - step_clock[1]) / (STEP_PROBE - 1), 4)})
            if should_stop is not None and should_stop():
                raise RunCancelled("training cancelled")
            batch = [augment(train_set[i], config, rng, fruit_pixels[i], soft_maps[i])
                     for i in rng.choice(len(train_set), config.batch_size, p=weights)]
            losses.append(_step(run, batch, config, memory_format, bfloat16))
        row = _score(run, val_set, config, epoch, losses)
        if progress:
            progress(epoch, config.epochs, row)
        log.info("epoch %d: %s", epoch, row)
        stopped = _stop(run, epoch, config, must_beat, bool(val_set))
        if stopped is not None:
            break
        if checkpoint is not None:
            _keep(run, epoch, checkpoint, made_with)
    stopped = stopped or None
    assert run.best_state is not None
    model.load_state_dict(run.best_state)
    model.eval()
    for layer in frozen:
        layer.requires_grad_(True)
    card = _card(run, config, base_model, base_card, train_set, val_set, stopped)
    if config.refit and val_set and stopped is None and (must_beat is None or run.best_score >= must_beat):
        model = _refit(samples, config, base_model, run.best_epoch, len(run.history), progress, should_stop, card) or model
    return TrainResult(model=model, card=card)


def _refit(samples: Sequence[Sample], config: TrainConfig, base_model: Path | None, epochs: int, done: int,
           progress: Callable[[int, int, dict], None] | None, should_stop: Callable[[], bool] | None,
           card: dict[str, Any]) -> SegmentationNet | None:
    """``config.refit``: the chosen number of epochs, its schedule run whole (warm-up and anneal in
    ``epochs``), from the same start, on every image; ``card`` (the choosing run's) says so. Progress
    goes on from the ``done`` epochs. (Stopping the choosing run's schedule at its best epoch instead
    left the learning rate high: pears refitted on 10 tiles scored F1 0.26 against 0.59.)"""
    def final_progress(epoch: int, total: int, row: dict) -> None:
        if progress is not None and epoch:
            progress(done + epoch, done + epochs, {**row, "epoch": done + epoch, "final": True})

    final = _train(samples, dataclasses.replace(config, epochs=epochs, validation_fraction=0.0, refit=False),
                   base_model, final_progress, should_stop, None, False, None)
    card["seconds"] = round(card["seconds"] + final.card["seconds"], 1)
    held = [s for s in samples if s.group in set(card["validation_groups"])]
    refit_f1, chosen_f1 = refit_scores(final.model, held, config, card)
    if refit_f1 < chosen_f1:
        card["refit_discarded"] = (f"the model trained again on every image scored {refit_f1:.3f} on the held-back "
                                   f"images it learnt, below the {chosen_f1:.3f} of the one that never saw them")
        log.info("refit discarded: %s", card["refit_discarded"])
        return None
    card["refit"] = {"epochs": epochs, "images": len(samples), "seconds": final.card["seconds"],
                     "history": final.card["history"], "held_back_f1": round(refit_f1, 4)}
    card["train_images"], card["train_groups"] = len(samples), sorted({s.group for s in samples})
    return final.model


def refit_scores(model: SegmentationNet, held: Sequence[Sample], config: TrainConfig,
                 card: dict[str, Any]) -> tuple[float, float]:
    """(the refitted model's, the choosing model's) mean F1 on the held-back images at the card's
    threshold. The refit learnt those images, so its score can only flatter it: one below the choosing
    model's means the refit went wrong, and the choosing model is kept."""
    threshold, centre_threshold = float(card.get("threshold", 0.5)), card.get("centre_threshold")
    refit = float(np.mean([evaluate_samples(model, held, scale, threshold=threshold, centre_threshold=centre_threshold).f1
                           for scale in config.eval_scales]))
    return refit, float(np.mean([card["validation"][str(scale)]["f1"] for scale in config.eval_scales]))


def base_f1(model: SegmentationNet, held: Sequence[Sample], config: TrainConfig) -> float:
    """A base model's F1 on the held-back images as training scores its epochs (at ``score_threshold``,
    the mean over ``eval_scales``): what a fine-tune must pass to be worth keeping."""
    return float(np.mean([evaluate_samples(model, held, scale, threshold=config.score_threshold).f1
                          for scale in config.eval_scales]))


def train_to_file(items: Sequence[LabelledImage], out: Path, config: TrainConfig, *, base_model: Path | None = None,
                  data_note: str = "", progress: Callable[[int, int, dict], None] | None = None,
                  resume: bool = False, beat_base: bool = False) -> dict[str, Any]:
    """Train, then write ``out`` (weights with the card embedded) and ``out`` + ``.card.md``. Every
    finished epoch is kept in ``out`` + ``.checkpoint`` until the model is written; ``resume`` goes on
    from it. Without ``resume``, a checkpoint left by an interrupted run is refused, not overwritten.

    ``beat_base`` (a fine-tune): the base model is scored on the held-back images first, training stops
    once it cannot pass that score (``train``'s ``must_beat``), and the card's ``base_f1`` /
    ``beats_base`` say how the two compare."""
    checkpoint = checkpoint_path(out)
    if not resume and checkpoint.exists():
        raise InputError(f"{checkpoint} holds an interrupted training run: add --resume to go on from it, or "
                         "delete it to start again")
    samples = load_samples(items, separate=config.separate_touching)
    must_beat = None
    if beat_base and base_model is not None:
        _, held = split_by_group(samples, config.validation_fraction, config.seed)  # the split train() makes
        base = load_model(base_model)
        # the epochs are scored where the base is: at its own calibrated threshold
        config = dataclasses.replace(config, score_threshold=float(base.card.get("threshold", 0.5)))
        must_beat = base_f1(base.model, held, config) if held else None
    result = train(samples, config, base_model=base_model, progress=progress, checkpoint=checkpoint, resume=resume,
                   must_beat=must_beat)
    card = dict(result.card, data=data_note)
    if must_beat is not None:
        best = max(float(np.mean([row[f"f1@{scale}"] for scale in config.eval_scales])) for row in card["history"])
        card.update(base_f1=round(must_beat, 4), best_f1=round(best, 4), beats_base=best >= must_beat)
    save_model(out, result.model, card)
    atomic_write_text(Path(str(out) + ".card.md"), model_card_markdown(card))
    checkpoint.unlink(missing_ok=True)
    return card
