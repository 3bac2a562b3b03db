"""The network in int8: calibrated on a sequence's own frames, close to float32, float32 where it cannot be."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import torch

from fruitapp.core.config import SegmentConfig, preset
from fruitapp.segment import network
from fruitapp.segment.infer import Segmenter, load_model
from fruitapp.segment.model import FCN8s

pytestmark = pytest.mark.skipif(network.int8_engine() is None, reason="this torch has no quantized engine")


def _frames(rendered_orchard, tree="tree_01", scale=1.0):
    frames = [cv2.imread(str(p)) for p in sorted((rendered_orchard / tree / "frames").iterdir())]
    return [cv2.resize(f, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR) for f in frames] if scale != 1 else frames


def test_int8_runs_float32_until_calibrated_then_stays_close_to_it(rendered_orchard):
    frames = _frames(rendered_orchard, scale=2.6)  # the scale a sequence of these frames runs at
    net = network.Network(load_model(None).model, "int8", threads=1)
    frame = frames[7]
    size = frame.shape[:2]
    float32 = network.Network(load_model(None).model, "float32", threads=1).probability(frame, size)
    np.testing.assert_array_equal(net.probability(frame, size, int8=True), float32)  # not calibrated yet
    net.calibrate([frames[0], frames[15]])
    int8 = net.probability(frame, size, int8=True)
    assert int8.dtype == np.float32 and int8.shape == size
    fruit, fruit8 = float32 > 0.8, int8 > 0.8
    assert fruit.sum() > 500  # the frame shows fruit: the comparison means something
    assert (fruit != fruit8).sum() < 0.1 * fruit.sum()  # measured: 1.4%, at the fruit's edges
    assert not np.array_equal(int8, float32)  # and the int8 network did run
    np.testing.assert_array_equal(net.probability(frame, size), float32)  # float32 stays asked for by name


def test_a_sequence_in_int8_calibrates_on_its_probes_and_runs_its_frames_in_int8(rendered_orchard, monkeypatch):
    frames = _frames(rendered_orchard)
    segmenter = Segmenter.from_config(dataclasses.replace(preset("realtime").segment, threads=1, precision="int8"))
    assert segmenter.network.precision == "int8"
    calibrated = []
    finish = segmenter.network.finish_calibration
    monkeypatch.setattr(segmenter.network, "finish_calibration", lambda shape: (calibrated.append(tuple(shape)), finish(shape)))
    scale, probes = segmenter.set_sequence_scale(frames[::4])
    # the ranges come from the search's own looks at the scale chosen: no pass of their own
    assert calibrated == [segmenter._resized(frames[0], scale).shape[:2]] and segmenter.network.int8 is not None
    assert not segmenter.network._observed
    ran = []
    maps = segmenter.network.maps
    monkeypatch.setattr(segmenter.network, "maps",
                        lambda *a, int8=False, observe=False: (ran.append((int8, observe)), maps(*a, int8=int8))[1])
    int8 = segmenter.detect(frames[5])
    segmenter.detect(frames[5], scale=scale)
    assert ran == [(True, False), (False, False)]  # an explicit scale (a photo, a look of the search) stays float32
    float32 = Segmenter.from_config(dataclasses.replace(preset("realtime").segment, threads=1, precision="float32"))
    _, float_probes = float32.set_sequence_scale(frames[::4])
    assert [len(d) for d in probes] == [len(d) for d in float_probes]  # observing changes no look
    assert abs(len(int8) - len(float32.detect(frames[5]))) <= max(1, len(int8) // 10)


def test_the_shipped_models_stem_stays_float32_and_the_rest_runs_in_int8():
    """The strided stem reads the image: float32 there cost nothing and flipped a fifth fewer fruit
    pixels (bench/bench_int8_layers.py)."""
    import torch.ao.nn.quantized as quantized

    model = load_model(None).model
    assert model.stem == "strided" and model.float_in_int8 == ("block1",)
    net = network.Network(model, "int8", threads=1)
    net.calibrate([np.random.default_rng(4).integers(0, 256, (96, 128, 3), dtype=np.uint8)])

    def quantized_convs(module):
        return [m for m in module.modules() if isinstance(m, quantized.Conv2d)]

    stem, rest = net.int8.get_submodule("model.block1"), net.int8.get_submodule("model.block2")
    assert not quantized_convs(stem) and any(isinstance(m, torch.nn.Conv2d) for m in stem.modules())
    assert quantized_convs(rest)
    assert FCN8s(width=0.125, stem="vgg").float_in_int8 == ()  # its two full-size convolutions would cost


def test_without_a_quantized_engine_int8_means_float32(monkeypatch):
    monkeypatch.setattr(network, "int8_engine", lambda: None)
    assert network.resolve_precision("int8") == "float32"
    net = network.Network(load_model(None).model, "int8", threads=1)
    net.calibrate([np.zeros((64, 64, 3), np.uint8)])
    assert net.precision == "float32" and net.int8 is None


def test_the_pretrained_encoder_stays_float32_in_int8_precision():
    """Measured (bench/bench_int8.py): in int8 it lost pear recall, 0.236 -> 0.195."""
    image = np.random.default_rng(3).integers(0, 256, (96, 128, 3), dtype=np.uint8)
    net = network.Network(load_model("accurate").model, "int8", threads=1)
    net.calibrate([image])
    assert net.precision == "float32" and net.int8 is None


def test_the_realtime_preset_runs_native_bfloat16_or_else_int8_and_the_default_neither_int8(monkeypatch):
    """On a CPU with native bfloat16 an int8 tree of 60 frames was no faster, and moved the counts
    by its ranges (docs/BENCHMARKS.md)."""
    assert preset("realtime").segment.precision == "fastest" and SegmentConfig().precision == "auto"
    monkeypatch.setattr(network, "native_bfloat16", lambda: True)
    assert network.resolve_precision("fastest") == network.resolve_precision("auto") == "bfloat16"
    assert network.Network(load_model(None).model, "fastest", threads=1).precision == "bfloat16"
    monkeypatch.setattr(network, "native_bfloat16", lambda: False)
    assert (network.resolve_precision("fastest"), network.resolve_precision("auto")) == ("int8", "float32")
    monkeypatch.setattr(network, "int8_engine", lambda: None)
    assert network.resolve_precision("fastest") == "float32"


def test_the_calibration_reads_every_4th_row_of_an_activation():
    """A range is a min and a max over millions of values; every 4th row cut a look's observer cost
    to a third and flipped as many fruit pixels (bench/bench_int8_layers.py)."""
    observer = network._RowSampledMinMax()
    x = torch.zeros(1, 2, 16, 5)
    x[0, 0, 4, 1], x[0, 1, 8, 3] = 3.0, -2.0  # on read rows
    x[0, 0, 5, 0], x[0, 1, 7, 2] = 9.0, -7.0  # between them
    assert observer(x) is x
    assert (observer.min_val.item(), observer.max_val.item()) == (-2.0, 3.0)
    small = network._RowSampledMinMax()
    small(x[:, :, 4:10])  # too few rows to thin: all of them read
    assert (small.min_val.item(), small.max_val.item()) == (-7.0, 9.0)
