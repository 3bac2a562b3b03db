"""The segmentation network made ready for inference on this CPU, in the arithmetic
``segment.precision`` asks for: float32, bfloat16, or int8.

int8: the convolutions run on 8-bit integers through oneDNN, about twice as fast as float32 on an
AVX2 CPU (42 against 88 ms for a 1248x936 frame, docs/BENCHMARKS.md). The weights are quantized
per output channel; the activations need ranges, which a sequence's own frames give: the float
passes of its scale search run with min/max observers (``torch.ao.quantization``'s FX graph mode,
reading every ``OBSERVED_ROW_STEP``-th row of each activation), and the ranges of the 12 probes at
the scale chosen make its int8 network, at no pass of its own. A night orchard gets a night
orchard's ranges. The layers a model names in ``float_in_int8`` (FCN8s's strided stem, which reads
the image) stay float32. Until it is calibrated, or for a photo on its own, the network runs in
float32; so does a network that loses accuracy in int8 (``SegmentationNet.runs_in_int8``: the
EfficientNet-Lite0 encoder).

"fastest" (``--preset realtime``) is native bfloat16 where the CPU has it, int8 elsewhere. There
an int8 frame is faster (34-42 against 52 ms a 1280x960 input on an AMD EPYC with AVX-512 BF16,
bench/bench_int8_layers.py), but the scale search's looks then run in float32 to calibrate it: a
tree of 60 frames took 0.7 s longer. And bfloat16 is the default's own arithmetic, with no ranges
to move a count (int8's moved a block's count by up to 2%; docs/BENCHMARKS.md).
"""

from __future__ import annotations

import contextlib
import copy
import warnings
from collections.abc import Iterator, Sequence

import numpy as np
import torch
from torch import nn
from torch.ao.quantization.observer import MinMaxObserver, PerChannelMinMaxObserver

from .model import SegmentationNet, fold_batch_norm, probability_from_scores

INT8_ENGINES = ("onednn", "x86", "fbgemm")
"""torch's quantized engines, the fastest first: on a 2-core AVX2 EPYC a 1248x936 frame took 42 ms
with oneDNN, 75 with x86/fbgemm (whose 7-bit activations avoid an overflow older CPUs risk)."""


OBSERVED_ROW_STEP = 4
"""The calibration's observers read every 4th row of an activation, not all of them: a 1280x960
look of the scale search took 125 ms against 190 reading every row (125 without observers), and
the int8 network flipped as many fruit pixels (bench/bench_int8_layers.py, docs/BENCHMARKS.md).
A range is a min and a max over millions of values; neighbouring rows hold nearly
the same ones."""


class _RowSampledMinMax(MinMaxObserver):
    """torch's MinMaxObserver over every ``OBSERVED_ROW_STEP``-th row of an (N, C, H, W) activation."""

    def forward(self, x_orig: torch.Tensor) -> torch.Tensor:
        if x_orig.dim() == 4 and x_orig.shape[2] >= 2 * OBSERVED_ROW_STEP:
            super().forward(x_orig[:, :, ::OBSERVED_ROW_STEP])
            return x_orig
        return super().forward(x_orig)


def int8_engine() -> str | None:
    """The quantized engine int8 runs on here, or None when torch has none."""
    supported = set(torch.backends.quantized.supported_engines)
    return next((engine for engine in INT8_ENGINES if engine in supported), None)


def native_bfloat16() -> bool:
    """Whether oneDNN runs bfloat16 natively on this CPU (AVX-512 BF16 or AMX)."""
    try:
        return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_device(device: str) -> torch.device:
    """``segment.device`` as a torch device: "auto" is CUDA when torch sees a GPU, else the CPU; "cuda"
    without one is an error that says how to get one."""
    if device == "cpu" or (device == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        from ..core.errors import InputError  # lazy: only this error needs it

        raise InputError("--device cuda: this torch sees no CUDA GPU (a CPU build, or no NVIDIA driver); "
                         "install a CUDA build of torch (README, 'A GPU') or use --device cpu")
    return torch.device("cuda")


def device_words(device: str, threads: int) -> str:
    """Where work on ``device`` runs, in words for a model card: the GPU's name, or the CPU's threads."""
    resolved = resolve_device(device)
    if resolved.type == "cuda":
        return f"GPU ({torch.cuda.get_device_name(resolved)})"
    return f"CPU ({threads} threads, no GPU)"


def resolve_precision(precision: str) -> str:
    """``"auto"`` -> ``"bfloat16"`` where oneDNN runs bfloat16 natively on this CPU, else ``"float32"``;
    ``"fastest"`` -> ``"bfloat16"`` there, else ``"int8"``; ``"int8"`` -> ``"float32"`` where torch
    has no quantized engine.

    Emulated bfloat16 (CPUs without AVX-512 BF16 or AMX) is slower than float32, so neither picks it.
    """
    if precision == "fastest":
        precision = "bfloat16" if native_bfloat16() else "int8"
    if precision == "int8":
        return "int8" if int8_engine() else "float32"
    if precision != "auto":
        return precision
    return "bfloat16" if native_bfloat16() else "float32"


class _Scores(nn.Module):
    """The network's class scores at 1/8 as a module of its own: the graph FX quantizes."""

    def __init__(self, model: SegmentationNet):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model.scores_at_eighth(x)


def _without_dropout(model: nn.Module) -> nn.Module:
    """Dropout is the identity at inference, but FX would leave it in float between int8 layers."""
    for module in model.modules():
        for name, child in list(module.named_children()):
            if isinstance(child, nn.Dropout | nn.Dropout2d):
                setattr(module, name, nn.Identity())
    return model


class Network:
    """Fruit probability maps from BGR uint8 images, in the precision asked for."""

    def __init__(self, model: SegmentationNet, precision: str = "auto", threads: int = 2, device: str = "cpu"):
        self.device = resolve_device(device)
        # A folded copy: the caller's model (perhaps in the middle of training) is left as it is.
        self.model = fold_batch_norm(model).to(self.device, memory_format=torch.channels_last)
        # The network was trained on RGB; reversing its first convolution's input channels lets it
        # read OpenCV's BGR frames as they are, without a flipped copy of every frame.
        first = self.model.first_conv
        first.weight.data = first.weight.data.flip(1).contiguous(memory_format=torch.channels_last)
        self.precision = resolve_precision(precision)
        if self.precision == "int8" and not model.runs_in_int8:
            self.precision = "float32"
        if self.device.type == "cuda":
            # a GPU's own arithmetic: bfloat16 where it has it, no int8 path (torch's is CPU-only)
            self.precision = "bfloat16" if precision in ("auto", "fastest", "bfloat16") and \
                torch.cuda.is_bf16_supported() else "float32"
        self.threads = threads
        if self.precision == "bfloat16":
            # bfloat16 weights, not autocast: autocast converts every layer's weights again on every
            # call, and runs the ReLUs apart; measured, a 1280x960 frame took 89 ms against 57 ms.
            self.model = self.model.to(torch.bfloat16)
        self.engine = int8_engine() if self.precision == "int8" else None
        """The quantized engine int8 runs on (torch's setting is global: set again before each call)."""
        self.int8: nn.Module | None = None
        """The int8 scores, once calibrated (:meth:`calibrate`, :meth:`finish_calibration`)."""
        self._template: nn.Module | None = None
        self._observed: dict[tuple[int, ...], nn.Module] = {}

    def _input(self, bgr: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(bgr).permute(2, 0, 1).unsqueeze(0).contiguous(memory_format=torch.channels_last)
        x = self.model.normalize(x.to(self.device))
        return x.to(torch.bfloat16) if self.precision == "bfloat16" else x

    def calibrate(self, images_bgr: Sequence[np.ndarray]) -> None:
        """With int8 precision: the activation ranges from ``images_bgr`` (network-input sized, all
        of one size), then :meth:`probability` runs in int8. Nothing for other precisions."""
        for image in images_bgr:
            self.probability(image, image.shape[:2], observe=True)
        if images_bgr:
            self.finish_calibration(images_bgr[0].shape[:2])

    def finish_calibration(self, input_shape: tuple[int, int]) -> None:
        """The int8 network from the ranges observed on inputs of ``input_shape`` (height, width);
        float32 stays where none were."""
        observed = self._observed.pop(tuple(input_shape), None)
        self._observed.clear()
        if observed is None:
            return
        from torch.ao.quantization.quantize_fx import convert_fx  # lazy: torch is slow to import

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # FX graph mode's notices of its own deprecation
            self.int8 = convert_fx(observed)

    def _observer(self, x: torch.Tensor) -> nn.Module:
        """The float network with min/max observers for inputs of ``x``'s size: one per size, since
        the ranges that matter are those at the scale a sequence settles on."""
        key = tuple(x.shape[-2:])
        if key in self._observed:
            return self._observed[key]
        with torch.inference_mode(False):  # convert_fx makes parameters of these weights
            if self._template is None:
                from torch.ao.quantization import QConfig, get_default_qconfig_mapping  # lazy: torch is slow to import
                from torch.ao.quantization.quantize_fx import prepare_fx  # lazy: torch is slow to import

                torch.backends.quantized.engine = self.engine
                qconfig = QConfig(
                    activation=_RowSampledMinMax.with_args(dtype=torch.quint8, reduce_range=self.engine != "onednn"),
                    weight=PerChannelMinMaxObserver.with_args(dtype=torch.qint8, qscheme=torch.per_channel_symmetric))
                mapping = get_default_qconfig_mapping(self.engine).set_global(qconfig)
                for name in self.model.float_in_int8:
                    mapping = mapping.set_module_name(f"model.{name}", None)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    example = torch.zeros(1, 3, *key).contiguous(memory_format=torch.channels_last)
                    self._template = prepare_fx(_Scores(_without_dropout(copy.deepcopy(self.model))).eval(),
                                                mapping, example_inputs=(example,))
            self._observed[key] = copy.deepcopy(self._template)
        return self._observed[key]

    def probability(self, bgr: np.ndarray, size: tuple[int, int], int8: bool = False,
                    observe: bool = False) -> np.ndarray:
        """``(height, width)`` = ``size`` float32 fruit probability of the network-input image ``bgr``.
        ``int8``: by the calibrated int8 network where there is one. ``observe`` (int8 precision):
        in float32, its activation ranges recorded for :meth:`finish_calibration`, at no extra pass."""
        return self.maps(bgr, size, int8=int8, observe=observe)[0]

    def maps(self, bgr: np.ndarray, size: tuple[int, int], int8: bool = False,
             observe: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """The fruit probability at ``size`` (:meth:`probability`) and, for a network with centre heads,
        its ``(2, h, w)`` float32 heads at 1/8 (centre logit, log radius in cells; ``segment.centres``),
        both from one pass; None for a network without them."""
        with self._threads(), torch.inference_mode():
            x = self._input(bgr)
            if int8 and self.int8 is not None:
                torch.backends.quantized.engine = self.engine
                scores = self.int8(x)
            elif observe and self.precision == "int8":
                scores = self._observer(x)(x)
            else:
                scores = self.model.scores_at_eighth(x)
            # straight to the wanted size, from the network's 1/8 scores (upsampled in float32)
            prob = probability_from_scores(scores, size)[0].float().cpu().numpy().astype(np.float32, copy=False)
            heads = scores[0, 2:].float().cpu().numpy() if self.model.centres else None
            return prob, heads

    @contextlib.contextmanager
    def _threads(self) -> Iterator[None]:
        previous = torch.get_num_threads()
        torch.set_num_threads(self.threads)
        try:
            yield
        finally:
            torch.set_num_threads(previous)

