"""Fruit as points: the centre heads' targets, the peaks read back from their maps, the heads on the
networks, and the settings that choose them (``segment.centres``)."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
import torch

from fruitapp.core.config import SegmentConfig
from fruitapp.core.errors import InputError
from fruitapp.segment.batches import augment
from fruitapp.segment.centres import STRIDE, centre_loss, centre_targets, fruit_from_centres
from fruitapp.segment.infer import Segmenter, load_model, save_model
from fruitapp.segment.lite import LiteFCN8s
from fruitapp.segment.model import FCN8s, with_centre_heads
from fruitapp.segment.network import resolve_device
from fruitapp.segment.samples import Sample
from fruitapp.segment.trainconfig import TrainConfig


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return np.log(p / (1 - p))


def test_a_fruits_target_peaks_at_its_own_cell_with_its_radius():
    heat, peaks, log_radius, weight = centre_targets(np.array([[100.0, 60.0, 16.0]]), 128, 256)
    assert heat.shape == (16, 32)
    assert np.argwhere(peaks == 1).tolist() == [[60 // STRIDE, 100 // STRIDE]]
    assert heat[7, 12] == 1.0 and heat.max() == 1.0
    assert np.exp(log_radius[7, 12]) * STRIDE == pytest.approx(16.0)
    assert weight[7, 12] > 0.9 and weight[0, 0] == 0  # the radius is learnt at the fruit's core only


def test_two_touching_fruit_keep_their_own_peaks_and_radii():
    fruit = np.array([[80.0, 64.0, 20.0], [120.0, 64.0, 20.0]])  # centres two radii apart: the blobs touch
    heat, peaks, log_radius, _ = centre_targets(fruit, 128, 192)
    assert peaks.sum() == 2
    assert heat[8, 12] < 0.5  # the cell between them is not a centre
    found = fruit_from_centres(_logit(heat), log_radius, threshold=0.5)
    assert len(found) == 2
    assert sorted(found.centers[:, 0]) == pytest.approx([80.0, 120.0], abs=3)  # within a third of a cell
    assert found.radii == pytest.approx([20.0, 20.0], abs=0.1)
    assert found.areas == pytest.approx(np.pi * 400)


def test_a_second_maximum_within_a_fruits_radius_is_that_fruit_again():
    logit = np.full((20, 20), -8.0)
    logit[10, 10], logit[10, 12] = 3.0, 2.0  # two cells apart: 16 px, a third of a 48 px radius
    log_radius = np.full((20, 20), np.log(48 / STRIDE))
    found = fruit_from_centres(logit, log_radius, threshold=0.3)
    assert len(found) == 1 and found.scores[0] == pytest.approx(1 / (1 + np.exp(-3.0)), rel=1e-5)
    small = fruit_from_centres(logit, np.full((20, 20), np.log(12 / STRIDE)), threshold=0.3)
    assert len(small) == 2  # the same peaks 16 px apart are two fruit of 12 px


def test_peaks_below_the_threshold_or_the_smallest_fruit_are_no_fruit():
    logit = np.full((10, 10), -8.0)
    logit[3, 3], logit[6, 7] = 0.0, 2.0  # p = 0.5 and 0.88
    log_radius = np.full((10, 10), np.log(2.0))
    assert len(fruit_from_centres(logit, log_radius, threshold=0.6)) == 1
    assert len(fruit_from_centres(logit, log_radius, threshold=0.3)) == 2
    assert len(fruit_from_centres(logit, log_radius, threshold=0.3, min_radius_px=20)) == 0
    assert len(fruit_from_centres(np.full((10, 10), -8.0), log_radius, threshold=0.3)) == 0


def test_the_loss_is_lowest_for_the_targets_own_maps():
    fruit = np.array([[40.0, 40.0, 12.0], [90.0, 70.0, 18.0]])
    targets = [torch.from_numpy(t)[None] for t in centre_targets(fruit, 128, 128)]
    heat, peaks, log_radius, _ = targets
    right = torch.stack([torch.from_numpy(_logit(heat[0].numpy()) * (1 + 3 * peaks[0].numpy())),
                         log_radius[0]])[None].float()
    wrong = torch.stack([torch.zeros_like(heat[0]), torch.zeros_like(heat[0])])[None]
    assert centre_loss(right, *targets) < 0.2 * centre_loss(wrong, *targets)


def test_a_crops_fruit_move_with_its_pixels_mirror_images_included():
    mask = np.zeros((300, 400), np.uint8)
    cv2.circle(mask, (370, 40), 25, 1, -1)  # near a corner: the reflected border shows its mirror images
    image = np.dstack([mask * 255] * 3).astype(np.uint8)
    sample = Sample(image, mask, np.array([[345.0, 15.0, 395.0, 65.0]]), "t", "x")
    config = dataclasses.replace(TrainConfig(), crop=128, hue_shift=0, saturation=0, brightness=0,
                                 blur_probability=0, jpeg_probability=0)
    rng = np.random.default_rng(3)
    whole = 0
    for _ in range(40):
        _, crop_mask, _, fruit = augment(sample, config, rng)
        count, labels, stats, centroids = cv2.connectedComponentsWithStats(crop_mask)
        for k in range(1, count):
            x, y, w, h, area = stats[k]
            if x == 0 or y == 0 or x + w == 128 or y + h == 128:
                continue  # cut by the crop's edge: its centroid is not the fruit's centre
            distances = np.hypot(*(fruit[:, :2] - centroids[k]).T)
            assert distances.min() < 2.0, "a whole fruit in the crop has no centre target"
            assert np.sqrt(area / np.pi) == pytest.approx(fruit[distances.argmin(), 2], rel=0.1)
            whole += 1
    assert whole >= 5


@pytest.mark.parametrize("make", [lambda: FCN8s(width=0.125, stem="strided"), lambda: LiteFCN8s(decoder_channels=16)])
def test_heads_added_to_a_trained_network_leave_its_mask_as_it_was(make):
    torch.manual_seed(0)
    model = make().eval()
    headed = with_centre_heads(model).eval()
    x = torch.randn(1, 3, 96, 128)
    with torch.no_grad():
        assert torch.allclose(model(x), headed(x), atol=1e-5)
        scores = headed.scores_at_eighth(x)
    assert headed.centres and scores.shape == (1, 4, 12, 16)
    assert torch.sigmoid(scores[:, 2]).max() < 0.05  # a new head sees no fruit yet


def test_a_model_file_keeps_its_heads_and_an_old_one_finds_blobs(tmp_path):
    blobs_only = load_model(None).model
    path = tmp_path / "headed.pt"
    save_model(path, with_centre_heads(blobs_only), {"centre_threshold": 0.35})
    loaded = load_model(path)
    assert loaded.model.centres and loaded.card["centre_threshold"] == 0.35
    assert Segmenter(loaded.model).by_centres
    assert not Segmenter(loaded.model, SegmentConfig(fruit_by="blobs")).by_centres
    assert not Segmenter(FCN8s(width=0.125, stem="strided")).by_centres
    with pytest.raises(InputError, match="centre heads"):
        Segmenter(FCN8s(width=0.125, stem="strided"), SegmentConfig(fruit_by="centres"))


def test_a_bad_centre_threshold_in_a_card_is_refused(tmp_path):
    path = tmp_path / "bad.pt"
    save_model(path, with_centre_heads(FCN8s(width=0.125, stem="strided")), {"centre_threshold": 1.5})
    with pytest.raises(InputError, match="centre_threshold"):
        load_model(path)


def test_the_device_setting():
    assert resolve_device("cpu").type == "cpu"
    if not torch.cuda.is_available():
        assert resolve_device("auto").type == "cpu"
        with pytest.raises(InputError, match="no CUDA GPU"):
            resolve_device("cuda")
    with pytest.raises(ValueError, match="device"):
        SegmentConfig(device="tpu")
    with pytest.raises(ValueError, match="fruit_by"):
        SegmentConfig(fruit_by="pixels")


def test_detect_writes_each_fruits_circle(tmp_path):
    from fruitapp.core.types import Detections
    from fruitapp.segment.detect import coco_results

    found = Detections(boxes=[[10, 20, 30, 40]], centers=[[20, 30]], areas=[np.pi * 100], scores=[0.9])
    row = coco_results("a.jpg", found)[0]
    assert row["center"] == [20.0, 30.0] and row["radius"] == pytest.approx(10.0)
    json.dumps(row)


def test_a_cards_sequence_radius_sets_the_scale_of_sequences_not_of_photos(tmp_path):
    path = tmp_path / "m.pt"
    save_model(path, with_centre_heads(FCN8s(width=0.125, stem="strided")),
               {"fruit_radius_px": 17.0, "sequence_fruit_radius_px": 24.0})
    segmenter = Segmenter.from_config(SegmentConfig(model=str(path)))
    assert segmenter.target_radius == 17.0 and segmenter.sequence_target_radius == 24.0
    given = Segmenter.from_config(SegmentConfig(model=str(path), fruit_radius_px=12.0))
    assert given.target_radius == given.sequence_target_radius == 12.0  # the user's setting wins for both


def test_the_shipped_centre_models_have_heads_and_their_cards_say_how_they_find_fruit():
    from fruitapp.segment.infer import NAMED_MODELS

    for name in ("centres", "apples-centres", "accurate-centres"):
        loaded = load_model(name)
        assert loaded.model.centres and 0 < loaded.card["centre_threshold"] < 1
        assert NAMED_MODELS[name].with_suffix(".pt.card.md").is_file()
    assert not load_model("fast").model.centres  # the default counts by blobs (docs/BENCHMARKS.md)
