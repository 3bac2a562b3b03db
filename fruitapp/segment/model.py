"""The paper's segmentation network: FCN-8s (Long et al.) with 2 classes, scaled by a width multiplier.

Layout as in FCN-8s: a VGG-16 encoder (blocks of 2, 2, 3, 3, 3 3x3 convolutions, each block ending
in a 2x2 max-pool), fc6/fc7 as convolutions, class scores at 1/32, upsampled x2 and added to scores
from pool4, x2 again and added to scores from pool3, then x8 to the input size.

Two deliberate differences, because no pretrained VGG weights can be had and the network trains from
scratch on a few hundred tiles: batch normalisation after every convolution, and bilinear
upsampling in place of learned deconvolutions (FCN initialises those to bilinear anyway). fc6 is a
3x3 convolution instead of 7x7: the fruit are small and 7x7 at 1/32 would see far past a fruit.

``stem="strided"`` is an option for speed: block 1 keeps its two convolutions but the first one
strides by 2 in place of the max-pool after the second, so block 1 works at half resolution. At
1280x960 block 1 is about half of the network's time on a CPU (64 px^2 of work per output pixel
with few channels is memory-bound), and the strided stem halves the whole network's time.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

CENTRE_CHANNELS = 2
"""The centre and radius heads' channels after the two class scores: centre logit, log radius (1/8 cells)."""

VGG16_BLOCKS = ((64, 2), (128, 2), (256, 3), (512, 3), (512, 3))
FC_CHANNELS = 4096


def _channels(base: int, width: float) -> int:
    return max(8, int(round(base * width / 8)) * 8)


STEMS = ("vgg", "strided")


def _strided_stem(c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(3, c_out, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c_out),
                         nn.ReLU(inplace=True),
                         nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def _block(c_in: int, c_out: int, convs: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(convs):
        layers += [nn.Conv2d(c_in if i == 0 else c_out, c_out, 3, padding=1, bias=False),
                   nn.BatchNorm2d(c_out), nn.ReLU(inplace=True)]
    layers.append(nn.MaxPool2d(2, 2, ceil_mode=True))
    return nn.Sequential(*layers)


def normalize(images_uint8_rgb: torch.Tensor) -> torch.Tensor:
    """``(B, 3, H, W)`` uint8 RGB -> float in about [-1, 1] (both encoders' input: EfficientNet-Lite
    was trained on (x - 127) / 128, near enough to this)."""
    return images_uint8_rgb.float().div_(127.5).sub_(1.0)


class SegmentationNet(nn.Module):
    """What training and inference need of a fruit segmentation network.

    A subclass gives ``scores_at_eighth`` (class scores at 1/8 of the input size), ``first_conv``
    (the convolution that reads the image: inference flips its input channels to read BGR) and
    ``layout()`` (the constructor arguments a model file stores); the rest is shared.
    """

    architecture = ""
    """The model file's ``architecture`` field."""
    train_channels_last = False
    """Train in channels-last memory layout (depthwise convolutions: 0.64 s against 1.1 s a step)."""
    runs_in_int8 = True
    """Whether ``segment.precision = "int8"`` quantizes it (``network.Network``): measured on real
    photos no model saw (bench/bench_int8.py), FCN8s kept its blob F1 (apples 0.807 -> 0.805, pears
    0.197 -> 0.206; with the stem in float32, 0.804 and 0.202)."""
    float_in_int8: tuple[str, ...] = ()
    """Submodules (attribute names) that stay float32 inside the int8 network."""
    normalize = staticmethod(normalize)
    centres = False
    """Whether the network has the centre and radius heads (``centres.CENTRE_CHANNELS``): its 1/8 scores
    then hold, after the two class scores, a fruit-centre logit and the log of the fruit's radius in
    1/8 cells (``segment.centres``). Set by the constructor."""

    @property
    def output_channels(self) -> int:
        return 2 + (CENTRE_CHANNELS if self.centres else 0)

    def scores_at_eighth(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    @property
    def first_conv(self) -> nn.Conv2d:
        raise NotImplementedError

    def layout(self) -> dict:
        raise NotImplementedError

    def early_layers(self) -> list[nn.Module]:
        """The layers before stride 8, which read edges and colour blobs at full and half size: the
        costliest per parameter to train, and what ``TrainConfig.freeze_early`` keeps as they are."""
        raise NotImplementedError

    def describe(self) -> str:
        """One line for the model card."""
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 2, H, W)`` class logits at the input's size (the centre heads, if any, left out: training
        reads them at 1/8 from :meth:`scores_at_eighth`)."""
        return F.interpolate(self.scores_at_eighth(x)[:, :2], size=x.shape[-2:], mode="bilinear", align_corners=False)

    def fruit_probability(self, logits: torch.Tensor) -> torch.Tensor:
        """``(B, H, W)`` probability of the fruit class from full-size logits."""
        return logits.softmax(dim=1)[:, 1]

    def fruit_probability_map(self, x: torch.Tensor, size: tuple[int, int] | None = None) -> torch.Tensor:
        """``(B, H, W)`` fruit probability at ``size`` (default: the input's), for inference.

        Same result as ``fruit_probability(forward(x))`` at less cost: with two classes the softmax is
        the sigmoid of the score difference, and bilinear upsampling is linear, so only that one
        channel is upsampled, straight to the output size.
        """
        return probability_from_scores(self.scores_at_eighth(x), size or tuple(x.shape[-2:]))


def probability_from_scores(score: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """``(B, H, W)`` fruit probability at ``size`` from ``(B, 2, h, w)`` class scores (see
    :meth:`SegmentationNet.fruit_probability_map`)."""
    margin = (score[:, 1:2] - score[:, 0:1]).float()  # float32 even under bfloat16
    margin = F.interpolate(margin, size=size, mode="bilinear", align_corners=False)
    return torch.sigmoid(margin)[:, 0]


class FCN8s(SegmentationNet):
    """FCN-8s with channels scaled by ``width`` (1.0 = VGG-16's 64..512, fc 4096) and a ``stem``
    (``"vgg"``: block 1 as in VGG-16; ``"strided"``: block 1 at half resolution, see the module text).

    ``forward`` takes ``(B, 3, H, W)`` float images normalised by :meth:`normalize` and returns
    ``(B, 2, H, W)`` class logits (0 = not fruit, 1 = fruit) for any ``H``, ``W``.
    """

    def __init__(self, width: float = 0.25, num_classes: int = 2, stem: str = "vgg", centres: bool = False):
        super().__init__()
        self.centres = centres
        if not 0 < width <= 1:
            raise ValueError(f"width must be in (0, 1], got {width}")
        if stem not in STEMS:
            raise ValueError(f"stem must be one of {STEMS}, got {stem!r}")
        self.width = width
        self.stem = stem
        self.num_classes = num_classes
        chans = [_channels(c, width) for c, _ in VGG16_BLOCKS]
        blocks, c_in = [], 3
        for (_, convs), c_out in zip(VGG16_BLOCKS, chans):
            blocks.append(_block(c_in, c_out, convs))
            c_in = c_out
        self.block1, self.block2, self.block3, self.block4, self.block5 = blocks
        if stem == "strided":
            self.block1 = _strided_stem(chans[0])
            # In float32 inside the int8 network it cost nothing measurable (about 40 ms a 1280x960
            # frame either way) and flipped a fifth fewer fruit pixels against float32 (1.30% -> 1.03%
            # on rendered frames, bench/bench_int8_layers.py); the VGG stem's full-size convolutions would cost.
            self.float_in_int8 = ("block1",)
        fc = _channels(FC_CHANNELS, width)
        self.fc = nn.Sequential(
            nn.Conv2d(chans[4], fc, 3, padding=1, bias=False), nn.BatchNorm2d(fc), nn.ReLU(inplace=True),
            nn.Dropout2d(0.2),
            nn.Conv2d(fc, fc, 1, bias=False), nn.BatchNorm2d(fc), nn.ReLU(inplace=True),
            nn.Dropout2d(0.2),
        )
        outputs = num_classes + (CENTRE_CHANNELS if centres else 0)
        self.score_fr = nn.Conv2d(fc, outputs, 1)
        self.score_pool4 = nn.Conv2d(chans[3], outputs, 1)
        self.score_pool3 = nn.Conv2d(chans[2], outputs, 1)
        # The heads also read pool3 through a 3x3 convolution of their own: where a fruit's centre lies
        # is a question of its neighbourhood at 1/8, which the 1x1 skip scores alone do not see.
        self.centre_head = (nn.Sequential(nn.Conv2d(chans[2], chans[2], 3, padding=1, bias=False),
                                          nn.BatchNorm2d(chans[2]), nn.ReLU(inplace=True),
                                          nn.Conv2d(chans[2], CENTRE_CHANNELS, 1)) if centres else None)
        # FCN-8s zero-initialises the skip scores, so training starts from the coarse prediction.
        for layer in (self.score_pool4, self.score_pool3):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        for m in self.modules():
            if isinstance(m, nn.Conv2d) and m not in (self.score_fr, self.score_pool4, self.score_pool3):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        if self.centre_head is not None:
            init_centre_output(self.centre_head[-1])
        # Small initial scores: the first steps start near p = 0.5 instead of saturated logits.
        nn.init.normal_(self.score_fr.weight, std=0.01)
        nn.init.zeros_(self.score_fr.bias)

    def scores_at_eighth(self, x: torch.Tensor) -> torch.Tensor:
        """Class scores at 1/8 of the input size, after both skip fusions."""
        pool3 = self.block3(self.block2(self.block1(x)))          # 1/8
        pool4 = self.block4(pool3)                                 # 1/16
        score = self.score_fr(self.fc(self.block5(pool4)))         # 1/32
        score = F.interpolate(score, size=pool4.shape[-2:], mode="bilinear", align_corners=False)
        score = score + self.score_pool4(pool4)                    # fuse at 1/16
        score = F.interpolate(score, size=pool3.shape[-2:], mode="bilinear", align_corners=False)
        score = score + self.score_pool3(pool3)                    # fuse at 1/8
        if self.centre_head is None:
            return score
        return torch.cat([score[:, :2], score[:, 2:] + self.centre_head(pool3)], dim=1)

    architecture = "fcn8s"

    @property
    def first_conv(self) -> nn.Conv2d:
        return self.block1[0]

    def layout(self) -> dict:
        return {"width": float(self.width), "stem": self.stem, "centres": self.centres}

    def early_layers(self) -> list[nn.Module]:
        return [self.block1, self.block2]

    def describe(self) -> str:
        heads = ", centre and radius heads" if self.centres else ""
        return (f"FCN-8s (VGG-16 layout, batch norm, bilinear upsampling), width {self.width}, {self.stem} stem{heads}, "
                f"{parameter_count(self)} parameters")


def init_centre_output(conv: nn.Conv2d) -> None:
    """The heads start from a low centre probability everywhere (CenterNet's prior of 0.1 per cell would
    flood a frame of few fruit: 0.01) and a radius of e^1 = 2.7 cells (22 network pixels)."""
    nn.init.normal_(conv.weight, std=0.01)
    with torch.no_grad():
        conv.bias.copy_(torch.tensor([-4.6, 1.0]))


def with_centre_heads(model: SegmentationNet) -> SegmentationNet:
    """A copy of ``model`` with new centre and radius heads, every other weight as ``model`` has them:
    a trained blob model is the start of one that also marks centres."""
    if model.centres:
        return copy.deepcopy(model)
    fresh = type(model)(**{**model.layout(), "centres": True})
    state = fresh.state_dict()
    for name, value in model.state_dict().items():
        if state[name].shape == value.shape:
            state[name] = value.clone()
        else:  # a score layer: its class channels are the old ones, its head channels stay new
            state[name][:value.shape[0]] = value
    fresh.load_state_dict(state)
    return fresh


def fold_batch_norm(model: SegmentationNet) -> SegmentationNet:
    """An inference copy of ``model`` with every batch norm folded into the convolution before it.

    Same outputs in eval mode (up to float rounding) for about 20% less time on the CPU: batch norm
    on the full-resolution first block is a pass over memory of its own.
    """
    folded = copy.deepcopy(model).eval()
    for sequence in [m for m in folded.modules() if isinstance(m, nn.Sequential)]:
        layers, kept = list(sequence), []
        for layer in layers:
            if isinstance(layer, nn.BatchNorm2d) and kept and isinstance(kept[-1], nn.Conv2d):
                kept[-1] = fuse_conv_bn_eval(kept[-1], layer)
            else:
                kept.append(layer)
        sequence._modules.clear()
        for index, layer in enumerate(kept):
            sequence.add_module(str(index), layer)
    return folded


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
