"""Running the segmentation network on frames: model files, probability maps, detections.

A model file is a ``torch.save`` of a plain dict (tensors, numbers, strings) loaded with
``weights_only=True``: no pickled code from a user's file ever runs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from ..config import SegmentConfig
from ..errors import InputError
from ..types import Detections
from .blobs import blobs_from_probability
from .model import FCN8s, fold_batch_norm

MODEL_FORMAT = "fruitapp.fcn8s"
MODEL_FORMAT_VERSION = 2
"""2 added the ``stem`` field (version 1 files are all ``"vgg"``)."""
SHIPPED_MODEL = Path(__file__).resolve().parent / "weights" / "apple_fcn8s.pt"


def save_model(path: str | Path, model: FCN8s, card: dict[str, Any]) -> None:
    """Write a model file (atomically) with its model card embedded."""
    from ..runfolder import atomic_write_bytes
    import io

    buffer = io.BytesIO()
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    torch.save({"format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "width": float(model.width),
                "stem": model.stem, "state_dict": state, "card": json.dumps(card, sort_keys=True)}, buffer)
    atomic_write_bytes(Path(path), buffer.getvalue())


@dataclass(frozen=True)
class LoadedModel:
    model: FCN8s
    card: dict[str, Any]
    path: Path


def load_model(path: str | Path | None = None) -> LoadedModel:
    """Load a fruitapp model file (None = the shipped apple model); anything else is an InputError."""
    path = Path(path) if path is not None else SHIPPED_MODEL
    if not path.is_file():
        hint = " (the shipped model is missing from the installation)" if path == SHIPPED_MODEL else ""
        raise InputError(f"model file not found{hint}", path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or damaged files
        raise InputError(f"not a fruitapp model file (torch could not load it safely: {type(exc).__name__})",
                         path) from None
    if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
        raise InputError("not a fruitapp model file (no fruitapp.fcn8s header); train one with `fruitapp train`", path)
    if data.get("format_version", 0) > MODEL_FORMAT_VERSION:
        raise InputError(f"model format version {data['format_version']} is newer than this fruitapp reads "
                         f"({MODEL_FORMAT_VERSION}); upgrade fruitapp", path)
    try:
        model = FCN8s(width=float(data["width"]), stem=str(data.get("stem", "vgg")))
    except (TypeError, ValueError) as exc:
        raise InputError(f"model file has a bad layout field ({exc})", path) from None
    try:
        model.load_state_dict(data["state_dict"])
    except (RuntimeError, KeyError) as exc:
        raise InputError(f"model weights do not fit the FCN-8s layout ({str(exc).splitlines()[0]})", path) from None
    model.eval()
    try:
        card = json.loads(data.get("card") or "{}")
    except json.JSONDecodeError:
        card = {}
    return LoadedModel(model=model, card=card, path=path)


def resolve_precision(precision: str) -> str:
    """``"auto"`` -> ``"bfloat16"`` where oneDNN runs bfloat16 natively on this CPU, else ``"float32"``.

    Emulated bfloat16 (CPUs without AVX-512 BF16 or AMX) is slower than float32, so auto never picks it.
    """
    if precision != "auto":
        return precision
    try:
        native = bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        native = False
    return "bfloat16" if native else "float32"


class Segmenter:
    """Frames in (BGR uint8, any size), fruit probability maps and Detections out."""

    def __init__(self, model: FCN8s, config: SegmentConfig = SegmentConfig(), model_threshold: float = 0.5):
        # A folded copy: the caller's model (perhaps in the middle of training) is left as it is.
        self.model = fold_batch_norm(model).to(memory_format=torch.channels_last)
        # The network was trained on RGB; reversing its first convolution's input channels lets it
        # read OpenCV's BGR frames as they are, without a flipped copy of every frame.
        first = self.model.block1[0]
        first.weight.data = first.weight.data.flip(1).contiguous(memory_format=torch.channels_last)
        self.config = config
        self.threshold = config.threshold if config.threshold is not None else model_threshold
        self.bfloat16 = resolve_precision(config.precision) == "bfloat16"

    @classmethod
    def from_config(cls, config: SegmentConfig) -> Segmenter:
        loaded = load_model(config.model)
        return cls(loaded.model, config, model_threshold=float(loaded.card.get("threshold", 0.5)))

    def _inference_scale(self, height: int, width: int) -> float:
        longest = max(height, width)
        if self.config.max_side and longest > self.config.max_side:
            return self.config.max_side / longest
        target = min(self.config.min_side, self.config.max_side) if self.config.max_side else self.config.min_side
        if target and longest < target:
            return target / longest
        return 1.0

    def probability(self, image_bgr: np.ndarray) -> np.ndarray:
        """``(H, W)`` float32 fruit probability, at the frame's own size."""
        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
            raise ValueError(f"expected an (H, W, 3) BGR image, got shape {image_bgr.shape}")
        height, width = image_bgr.shape[:2]
        scale = self._inference_scale(height, width)
        small = image_bgr if scale == 1.0 else cv2.resize(
            image_bgr, (max(1, round(width * scale)), max(1, round(height * scale))),
            interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
        bgr = np.ascontiguousarray(small)
        previous = torch.get_num_threads()
        torch.set_num_threads(self.config.threads)
        try:
            with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bfloat16):
                x = torch.from_numpy(bgr).permute(2, 0, 1).unsqueeze(0).contiguous(memory_format=torch.channels_last)
                # straight to the frame's own size, from the network's 1/8 scores
                prob = self.model.fruit_probability_map(FCN8s.normalize(x), size=(height, width))[0].float().numpy()
        finally:
            torch.set_num_threads(previous)
        return prob.astype(np.float32, copy=False)

    def detect(self, image_bgr: np.ndarray) -> Detections:
        return blobs_from_probability(self.probability(image_bgr), threshold=self.threshold,
                                      min_area_px=self.config.min_area_px,
                                      split_touching=self.config.split_touching,
                                      min_radius_px=self.config.min_radius_px)
