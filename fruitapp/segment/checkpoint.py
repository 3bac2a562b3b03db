"""A long training run that survives an interruption: after every epoch, everything the next epoch
needs (weights, optimizer and learning-rate schedule, the random streams, the best epoch so far and
the history) goes to ``OUT.checkpoint``; ``fruitapp train --resume`` goes on from there and ends
with the model an uninterrupted run would have made. The checkpoint is removed once the model is
written.

A checkpoint is only resumed with the settings, base model and labelled images it was made with:
anything else would train a different model under the old one's history.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..core.atomic import atomic_write_bytes
from ..core.errors import InputError
from ..core.files import MAX_MODEL_BYTES, check_torch_file
from .samples import Sample
from .trainconfig import TrainConfig

CHECKPOINT_FORMAT = "fruitapp-train-checkpoint"
CHECKPOINT_VERSION = 1


def checkpoint_path(out: Path) -> Path:
    """Where a training run writing ``out`` keeps its checkpoint."""
    return Path(str(out) + ".checkpoint")


def fingerprint(config: TrainConfig, base_model: Path | None, samples: Sequence[Sample]) -> dict[str, Any]:
    """What a checkpoint must match to be resumed: the settings, the base model and the images."""
    digest = hashlib.sha256()
    for sample in samples:
        digest.update(sample.name.encode("utf-8", "surrogateescape"))
        digest.update(np.ascontiguousarray(sample.mask).tobytes())
    settings = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(config).items()
                if k not in ("threads", "device")}  # another machine may go on with other cores, or a GPU
    return {"settings": settings,
            "base_model": str(base_model) if base_model is not None else None,
            "images": digest.hexdigest(), "image_count": len(samples)}


@dataclass
class TrainState:
    """Where a training run stands after ``epoch`` finished epochs."""

    epoch: int
    model: dict[str, torch.Tensor]
    optimizer: dict[str, Any]
    scheduler: dict[str, Any]
    numpy_rng: dict[str, Any]
    torch_rng: torch.Tensor
    best_score: float
    best_epoch: int
    best_state: dict[str, torch.Tensor] | None
    history: list[dict[str, Any]]
    seconds: float


def save_checkpoint(path: Path, state: TrainState, made_with: dict[str, Any]) -> None:
    """Write the checkpoint atomically (as ``infer.save_model`` writes a model): a run killed while
    writing keeps the previous epoch's."""
    buffer = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, "made_with": made_with,
                **dataclasses.asdict(state)}, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: Path, made_with: dict[str, Any]) -> TrainState:
    """The state saved at ``path``; InputError naming the problem when it is missing, unreadable or was
    made with other settings, another base model or other images."""
    if not path.is_file():
        raise InputError(f"no checkpoint to resume at {path}: the run finished, or never started; "
                         "train again without --resume")
    # a compressed record would be inflated whole by torch first; a checkpoint holds the optimiser's state too
    check_torch_file(path, lambda why: InputError(f"{path} is not a readable training checkpoint ({why}); delete "
                                                  "it and train again without --resume"), limit=4 * MAX_MODEL_BYTES)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated file, or not a checkpoint at all
        raise InputError(f"{path} is not a readable training checkpoint ({type(exc).__name__}); delete it and "
                         "train again without --resume") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{path} is not a fruitapp training checkpoint; delete it and train again without --resume")
    if data.get("format_version") != CHECKPOINT_VERSION:
        raise InputError(f"{path} was written by another fruitapp version (checkpoint format "
                         f"{data.get('format_version')}, this one reads {CHECKPOINT_VERSION}); train again without --resume")
    differences = _differences(data["made_with"], made_with)
    if differences:
        raise InputError(f"{path} was made by another training run ({'; '.join(differences)}); give the same "
                         "settings, base model and images to resume, or delete it to start again")
    fields = {f.name for f in dataclasses.fields(TrainState)}
    return TrainState(**{k: v for k, v in data.items() if k in fields})


def _differences(saved: dict[str, Any], now: dict[str, Any]) -> list[str]:
    found = [f"{key} {saved['settings'].get(key)!r} then, {value!r} now"
             for key, value in now["settings"].items() if saved["settings"].get(key) != value]
    if saved.get("base_model") != now["base_model"]:
        found.append(f"base model {saved.get('base_model')} then, {now['base_model']} now")
    if saved.get("images") != now["images"]:
        found.append(f"{saved.get('image_count')} labelled images then, {now['image_count']} other ones now"
                     if saved.get("image_count") != now["image_count"] else "the labelled images changed")
    return found
