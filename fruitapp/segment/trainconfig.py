"""Training settings (``TrainConfig``), apart from the training code so that the dashboard can show
them without loading torch: a page's kernel starts 2-3 s sooner (the fine-tune panel's defaults)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

ENCODER = "efficientnet-lite0"
"""The pretrained encoder (``lite.LiteFCN8s``, ImageNet weights)."""
ENCODERS = ("scratch", ENCODER)


@dataclass(frozen=True)
class TrainConfig:
    """Training settings. ``fine_tune()`` gives the defaults for starting from a trained model."""

    encoder: str = "scratch"
    """A new model's encoder: "scratch" (``FCN8s`` of ``width`` and ``stem``, no pretrained weights) or
    "efficientnet-lite0" (``LiteFCN8s`` from ImageNet weights). Fine-tuning keeps the base model's."""
    encoder_lr_factor: float = 0.3
    """A pretrained encoder learns at this share of ``learning_rate`` (the decoder at all of it), so
    a few hundred tiles adapt its ImageNet features without washing them out."""
    decoder_channels: int = 64
    width: float = 0.125
    stem: str = "strided"
    """Block 1 layout (``FCN8s`` stem): "strided" (the shipped model's: half the network's time at the
    same held-out F1, docs/BENCHMARKS.md) or "vgg" (block 1 as in VGG-16)."""
    crop: int = 256
    batch_size: int = 8
    epochs: int = 40
    steps_per_epoch: int = 60
    learning_rate: float = 3e-3
    weight_decay: float = 1e-4
    scale_min: float = 0.3
    scale_max: float = 1.2
    rotation_deg: float = 25.0
    hue_shift: float = 6.0
    """Max hue shift in OpenCV units (0-180)."""
    saturation: float = 0.3
    brightness: float = 0.35
    blur_probability: float = 0.25
    jpeg_probability: float = 0.25
    """Share of crops re-encoded as JPEG at quality 30-90: orchard video and phone photos are compressed.
    Off when fine-tuning (``fine_tune``), whose images are the user's own frames, JPEG already."""
    separate_touching: bool = True
    """Train on masks where touching fruit are kept apart by a background gap (one blob per fruit)."""
    fruit_weight: float = 3.0
    dice_weight: float = 1.0
    centres: bool = True
    """A new model gets the centre and radius heads (``segment.centres``): a frame's fruit are then
    the peaks of its centre map, one per fruit, each with its radius. A fine-tune keeps its base
    model's heads, and gives a base without them new ones."""
    centre_weight: float = 1.0
    """The heads' loss (``centres.centre_loss``) beside the mask's."""
    freeze_early: bool = False
    """Keep the network's layers before stride 8 (``SegmentationNet.early_layers``: weights and batch
    norm statistics) as the start model has them, so no gradient flows through the full-size layers.
    Off by default: the fast model fine-tuned to pears on 10 tiles scored F1 0.480 with it
    (`python -m bench --no-record finetune --set freeze_early=True`, 2026-12-24), against 0.591
    without (docs/benchmarks/finetune.md)."""
    teacher: str | None = None
    """A model (path, or a shipped model's name such as "accurate") to distil: its fruit probability maps
    of the training images are soft targets beside the labels (``train.teacher_maps``), so a fast
    network learns what a slower, better one sees. None: labels only. The shipped models use none: the
    red-and-green fast model trained 30 more epochs with the accurate one as teacher scored as its base
    on held-out trees (red F1 0.803 against 0.806, green 0.727 against 0.722 at the automatic scale;
    docs/benchmarks/models_distilled.md, 2026-12-25): the fast network's size, not its labels, seems
    to hold it back."""
    distill_weight: float = 1.0
    """The teacher term's weight against the labels' cross-entropy (with ``teacher``)."""
    validation_fraction: float = 0.2
    refit: bool = False
    """After choosing the best epoch on the held-back trees, train again from the same start on every
    image (held-back ones included) for that many epochs, the schedule fitted to them; its threshold and
    fruit radius stay those calibrated on the held-back trees, and a refit that scores below the
    choosing model on those images (which it learnt) is discarded. Off by default: on pears it did not
    pay (10 tiles: discarded, +41% time; 30 tiles: held-out F1 0.599 against 0.592, +54% time;
    `python -m bench finetune --compare-refit`, 2026-12-22)."""
    score_threshold: float = 0.5
    """The probability threshold each epoch is scored at on the held-back images (a new model's own is
    calibrated only at the end). A fine-tune scores at its base model's calibrated threshold, where the
    base is scored too: a base at 0.8 scored at 0.5 looked weaker than it is, and a fine-tune that could
    not pass it ran all its epochs."""
    patience: int = 8
    """Stop after this many epochs without a better validation F1 (counted in the last quarter)."""
    eval_scales: tuple[float, ...] = (1.0, 0.45)
    """Validation image scales: the labelled images as given, and (for the shared 640 px tiles) the
    fruit size of a 1280x960 frame."""
    seed: int = 0
    threads: int = 2
    device: str = "cpu"
    """Where the network trains: "cpu", "cuda" or "auto" (CUDA when torch sees a GPU); validation
    runs on the CPU either way (``segment.device``'s default)."""
    precision: str = "float32"
    """Arithmetic of the forward pass while training: "float32", or "auto" (bfloat16 autocast where the
    CPU runs it fast, as inference decides; weights, gradients and the loss stay float32)."""

    def __post_init__(self) -> None:
        if not 0 < self.scale_min <= self.scale_max:
            raise ValueError(f"need 0 < scale_min <= scale_max, got {self.scale_min}, {self.scale_max}")
        if self.crop % 32:
            raise ValueError(f"crop must be a multiple of 32, got {self.crop}")
        if not 0 <= self.validation_fraction < 1:
            raise ValueError(f"validation_fraction must be in [0, 1), got {self.validation_fraction}")
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {', '.join(ENCODERS)}, got {self.encoder!r}")
        if not 0 < self.encoder_lr_factor <= 1:
            raise ValueError(f"encoder_lr_factor must be in (0, 1], got {self.encoder_lr_factor}")
        if self.distill_weight < 0:
            raise ValueError(f"distill_weight must be >= 0, got {self.distill_weight}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise ValueError(f"device must be cpu, cuda or auto, got {self.device!r}")
        if self.precision not in ("float32", "auto"):
            raise ValueError(f"precision must be float32 or auto, got {self.precision!r}")

    @classmethod
    def fine_tune(cls, **changes: Any) -> TrainConfig:
        """Defaults for fine-tuning: fewer steps from a trained start, sized so that 10 labelled
        1280x960 frames fine-tune in under 5 minutes on 2 cores (docs/BENCHMARKS.md).

        The crops stay 256 px. At 192 a step costs 40% less (10 frames in 1.2-1.5 minutes against
        2.1-2.2, one machine, 2026-12-25) but F1 fell as often as it rose: automatic-scale F1 on
        held-out trees, 256 / 192 px (``python -m bench --no-record finetune [--fruit green] [--base
        MODEL] --set crop=192``): the fast model on pears, 10 tiles 0.577 / 0.615 and 30 tiles 0.575 /
        0.643; on green apples, 10 tiles 0.698 / 0.671 and 30 tiles 0.700 / 0.683; red-and-green on
        pears, 10 tiles 0.626 / 0.476; accurate on pears, 10 tiles 0.703 / 0.492 (the 256 px figures of
        the last two from docs/benchmarks/, 2026-12-22)."""
        return dataclasses.replace(cls(epochs=30, steps_per_epoch=30, learning_rate=2e-3, patience=6, precision="auto",
                                       jpeg_probability=0.0),
                                   **changes)
