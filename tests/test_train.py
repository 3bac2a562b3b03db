import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import SAMPLE_TILES

from fruitapp.core.config import SegmentConfig
from fruitapp.segment.batches import augment
from fruitapp.segment.infer import Segmenter, load_model
from fruitapp.segment.labels import FruitLabels, LabelledImage, load_labelled_images
from fruitapp.segment.modelcard import model_card_markdown
from fruitapp.segment.samples import Sample, group_of, load_samples, split_by_group
from fruitapp.segment.train import TrainConfig, train_to_file

TINY = TrainConfig(width=0.125, crop=64, batch_size=2, epochs=2, steps_per_epoch=2, eval_scales=(0.5,), threads=1)


def test_tree_code_groups():
    assert group_of(Path("DSC_1043_17kv1r17k_12.jpg")) == "17kv1r17k"
    assert group_of(Path("frame_0007.png")) == "frame_0007"


def test_split_keeps_each_tree_on_one_side():
    samples = [Sample(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint8), np.zeros((0, 4)), f"t{i % 5}", str(i))
               for i in range(20)]
    train, val = split_by_group(samples, 0.2, seed=0)
    assert {s.group for s in train}.isdisjoint({s.group for s in val})
    assert len({s.group for s in val}) == 1 and len(train) + len(val) == 20
    assert split_by_group(samples[:1], 0.5, seed=0)[1] == []  # one tree: nothing to hold out


def test_augment_keeps_image_and_mask_aligned():
    rng = np.random.default_rng(1)
    mask = np.zeros((200, 300), np.uint8)
    mask[50:120, 80:150] = 1
    image = np.zeros((200, 300, 3), np.uint8)
    image[..., 0] = mask * 255  # red where the mask is
    sample = Sample(image, mask, np.zeros((0, 4)), "t", "x")
    config = dataclasses.replace(TINY, crop=96, hue_shift=0, saturation=0, brightness=0, blur_probability=0, jpeg_probability=0)
    for _ in range(10):
        crop, crop_mask, soft, _ = augment(sample, config, rng)
        assert soft is None
        assert crop.shape == (96, 96, 3) and crop_mask.shape == (96, 96)
        assert set(np.unique(crop_mask)) <= {0, 1}
        agree = ((crop[..., 0] > 127) == (crop_mask == 1)).mean()
        assert agree > 0.97


def test_augment_crops_a_teachers_map_with_the_image():
    rng = np.random.default_rng(2)
    mask = np.zeros((200, 300), np.uint8)
    mask[50:120, 80:150] = 1
    sample = Sample(np.zeros((200, 300, 3), np.uint8), mask, np.zeros((0, 4)), "t", "x")
    config = dataclasses.replace(TINY, crop=96)
    for _ in range(10):
        _, crop_mask, soft, _ = augment(sample, config, rng, soft=mask * 255)
        assert soft.shape == crop_mask.shape == (96, 96) and soft.dtype == np.uint8
        assert ((soft > 127) == (crop_mask == 1)).mean() > 0.97


def test_the_teacher_term_pulls_towards_the_teachers_map():
    from fruitapp.segment.batches import segmentation_loss

    logits = torch.zeros(1, 2, 8, 8)
    logits[:, 1, :, :4] = 4.0  # fruit on the left half
    labels = torch.zeros(1, 8, 8, dtype=torch.int64)
    agreeing, disagreeing = torch.zeros(1, 8, 8), torch.zeros(1, 8, 8)
    agreeing[..., :4] = 1.0
    disagreeing[..., 4:] = 1.0
    config = dataclasses.replace(TINY, distill_weight=1.0)
    plain = segmentation_loss(logits, labels, config)
    assert segmentation_loss(logits, labels, config, agreeing) < segmentation_loss(logits, labels, config, disagreeing)
    assert segmentation_loss(logits, labels, dataclasses.replace(config, distill_weight=0.0), disagreeing) == plain
    with pytest.raises(ValueError, match="distill_weight"):
        TrainConfig(distill_weight=-1)


def test_jpeg_augmentation_compresses_the_crop_only():
    noise = np.random.default_rng(0).integers(0, 256, (200, 300, 3), dtype=np.uint8)
    mask = np.zeros((200, 300), np.uint8)
    mask[50:120, 80:150] = 1
    sample = Sample(noise, mask, np.zeros((0, 4)), "t", "x")
    plain = dataclasses.replace(TINY, crop=96, rotation_deg=0, hue_shift=0, saturation=0, brightness=0,
                                blur_probability=0, jpeg_probability=0)
    compressed = dataclasses.replace(plain, jpeg_probability=1.0)
    for seed in range(3):
        image, crop_mask, _, _ = augment(sample, plain, np.random.default_rng(seed))
        jpeg_image, jpeg_mask, _, _ = augment(sample, compressed, np.random.default_rng(seed))
        assert jpeg_image.shape == image.shape and jpeg_image.dtype == np.uint8
        assert np.array_equal(jpeg_mask, crop_mask)  # the label is untouched
        assert np.abs(jpeg_image.astype(int) - image.astype(int)).mean() > 5  # noise does not survive JPEG


@pytest.fixture(scope="module")
def pear_items():
    return load_labelled_images(SAMPLE_TILES / "pear" / "images", SAMPLE_TILES / "pear" / "labels")


def test_training_writes_a_loadable_model_with_its_card(pear_items, tmp_path):
    out = tmp_path / "pear.pt"
    # two trees so there is a validation split: the pear tiles, and two of them copied as another tree
    import shutil

    copies = []
    for k, item in enumerate(pear_items[:2]):
        shutil.copy(item.image_path, tmp_path / f"DSC_1_othertree_{k}.jpg")
        copies.append(LabelledImage(tmp_path / f"DSC_1_othertree_{k}.jpg", item.labels))
    pears = pear_items[:3]  # half the bundled tiles: the calibration after training costs most of the time
    items = pears + copies
    card = train_to_file(items, out, TINY, data_note="bundled pear tiles")
    loaded = load_model(out)
    assert loaded.card["data"] == "bundled pear tiles"
    assert loaded.card["epochs_run"] == 2 and len(loaded.card["history"]) == 2
    assert loaded.card["trained_from"].startswith("scratch")
    text = (tmp_path / "pear.pt.card.md").read_text()
    assert "# Model card" in text and "split by tree, never by tile" in text
    assert card["train_images"] + card["validation_images"] == len(items)
    assert card["validation_images"] in (2, len(pears)) and "validation" in card
    from fruitapp.segment.validate import FRUIT_RADIUS_CANDIDATES

    assert card["fruit_radius_px"] in FRUIT_RADIUS_CANDIDATES and "auto" in card["validation"]
    assert "Fruit radius for the automatic scale" in text
    assert Segmenter.from_config(SegmentConfig(model=str(out))).target_radius == card["fruit_radius_px"]
    assert Segmenter.from_config(SegmentConfig(model=str(out), fruit_radius_px=9.0)).target_radius == 9.0
    assert Segmenter.from_config(SegmentConfig(model=str(out), fruit_radius_px=0)).target_radius is None


def test_a_distilled_student_names_its_teacher(pear_items, tiny_model, tmp_path):
    from fruitapp.segment.teacher import teacher_maps

    samples = load_samples(pear_items[:2])
    maps = teacher_maps(samples, tiny_model, threads=1)
    assert [m.shape for m in maps] == [s.mask.shape for s in samples] and maps[0].dtype == np.uint8
    config = dataclasses.replace(TINY, epochs=1, validation_fraction=0.0, teacher=str(tiny_model))
    card = train_to_file(pear_items[:2], tmp_path / "student.pt", config)
    assert card["teacher"] == str(tiny_model) and card["settings"]["teacher"] == str(tiny_model)
    assert f"Distilled from: {tiny_model}" in (tmp_path / "student.pt.card.md").read_text()


def test_freeze_early_keeps_the_full_size_layers_as_the_base_has_them(pear_items, tiny_model, tmp_path):
    config = TrainConfig.fine_tune(crop=64, batch_size=2, epochs=1, steps_per_epoch=3, eval_scales=(0.5,), threads=1,
                                   freeze_early=True, validation_fraction=0.0)
    train_to_file(pear_items[:2], tmp_path / "ft.pt", config, base_model=tiny_model)
    base, tuned = load_model(tiny_model).model.state_dict(), load_model(tmp_path / "ft.pt").model.state_dict()
    early = [k for k in base if k.startswith(("block1.", "block2."))]
    assert early and any(k.endswith("running_mean") for k in early)
    assert all(torch.equal(base[k], tuned[k]) for k in early)  # weights and batch norm statistics
    assert not torch.equal(base["block3.0.weight"], tuned["block3.0.weight"])


def test_fine_tuning_starts_from_the_given_model(pear_items, tiny_model, tmp_path):
    config = TrainConfig.fine_tune(crop=64, batch_size=2, epochs=1, steps_per_epoch=1, eval_scales=(0.5,), threads=1)
    card = train_to_file(pear_items[:3], tmp_path / "ft.pt", config, base_model=tiny_model)
    assert card["trained_from"] == str(tiny_model)
    assert load_model(tmp_path / "ft.pt").model.width == 0.125


def test_images_without_fruit_are_fine(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), np.full((64, 64, 3), 90, np.uint8))
    items = [LabelledImage(tmp_path / "a.png", FruitLabels(width=64, height=64, boxes=np.zeros((0, 4))))]
    samples = load_samples(items)
    assert samples[0].mask.sum() == 0
    train_to_file(items, tmp_path / "m.pt", dataclasses.replace(TINY, epochs=1, validation_fraction=0.0))
    assert load_model(tmp_path / "m.pt").card["validation_images"] == 0


def test_a_pretrained_encoder_model_trains_and_names_its_base_weights(pear_items, tmp_path):
    from fruitapp.segment.lite import LiteFCN8s

    config = dataclasses.replace(TINY, encoder="efficientnet-lite0", epochs=1, steps_per_epoch=2, validation_fraction=0)
    card = train_to_file(pear_items[:2], tmp_path / "lite.pt", config, data_note="two pear tiles")
    loaded = load_model(tmp_path / "lite.pt")
    assert isinstance(loaded.model, LiteFCN8s)
    assert card["trained_from"] == "efficientnet-lite0 ImageNet weights"
    assert "Apache License 2.0" in card["base_weights"] and "efficientnet-lite0" in card["architecture"]
    text = (tmp_path / "lite.pt.card.md").read_text()
    assert "Base weights: EfficientNet-Lite0 ImageNet-1k weights" in text
    # fine-tuning keeps the architecture and passes the attribution on
    tuned = train_to_file(pear_items[:2], tmp_path / "tuned.pt", dataclasses.replace(config, encoder="scratch"),
                          base_model=tmp_path / "lite.pt")
    assert isinstance(load_model(tmp_path / "tuned.pt").model, LiteFCN8s) and tuned["base_weights"] == card["base_weights"]


def test_validation_scales_follow_the_labelled_images(tmp_path):
    import cv2

    from fruitapp.segment.train import validation_scales

    def item(name, width, height):
        path = tmp_path / f"{name}.png"
        cv2.imwrite(str(path), np.zeros((height, width, 3), np.uint8))
        return LabelledImage(path, None)  # only the image's size is read

    frames = [item(f"f{k}", 1280, 960) for k in range(3)]
    tiles = [item(f"t{k}", 640, 640) for k in range(3)]
    assert validation_scales(frames) == (1.0,)         # frames already show the fruit at the count's size
    assert validation_scales(tiles) == (1.0, 0.45)     # tiles are also shrunk to a frame's fruit size


def test_fine_tuning_trains_in_bfloat16_where_the_cpu_has_it_and_nothing_else_is_accepted():
    assert TrainConfig().precision == "float32" and TrainConfig.fine_tune().precision == "auto"
    with pytest.raises(ValueError, match="precision must be float32 or auto"):
        TrainConfig(precision="float16")


def test_app_labelled_frames_are_grouped_by_their_tree():
    assert group_of(Path("tree_07__frame-00012.jpg")) == "tree_07"
    assert group_of(Path("tree_07__frame00012.jpg")) == "tree_07"  # as earlier versions named it
    assert group_of(Path("my__tree__frame00003.png")) == "my__tree"
    assert group_of(Path("tree_07__frame12.jpg")) == "tree_07__frame12"  # not the app's 5-digit form


def _small_samples() -> list[Sample]:
    """Four 128 px images of red discs on green, two trees: training with a held-back tree in seconds."""
    import cv2

    rng = np.random.default_rng(0)
    samples = []
    for k in range(4):
        image = np.zeros((128, 128, 3), np.uint8)
        image[:] = (40, 120, 40)
        mask = np.zeros((128, 128), np.uint8)
        centres = rng.integers(20, 108, size=(3, 2))
        for x, y in centres:
            cv2.circle(image, (int(x), int(y)), 10, (200, 30, 30), -1)
            cv2.circle(mask, (int(x), int(y)), 10, 1, -1)
        boxes = np.array([[x - 10, y - 10, x + 10, y + 10] for x, y in centres], float)
        samples.append(Sample(image, mask, boxes, f"tree{k % 2}", f"DSC_1_tree{k % 2}_{k}.jpg"))
    return samples


def test_a_fine_tune_that_never_comes_up_to_its_base_stops_and_says_so(tmp_path, monkeypatch):
    import fruitapp.segment.train as training
    from fruitapp.adapt.tuning import FineTuneResult, result_html
    from fruitapp.metrics.detection import DetectionMetrics
    from fruitapp.segment.train import train

    # the fruit-radius calibration after training is not what this test is about, and the slowest part
    monkeypatch.setattr(training, "calibrate_fruit_radius",
                        lambda model, samples, threshold, centre_threshold=None: (14.0, {14.0: DetectionMetrics(0, 0, 0)}))
    samples = _small_samples()
    config = dataclasses.replace(TINY, epochs=8, patience=2, validation_fraction=0.5, refit=True)
    result = train(samples, config, must_beat=1.01)  # an F1 no model reaches
    assert "refit" not in result.card  # a model that will not be chosen is not trained again
    assert result.card["validation_images"] == 2
    assert result.card["epochs_run"] == 2 and "stopped after 2 epochs" in result.card["stopped"]
    assert "never the base model's 1.010" in result.card["stopped"]
    outcome = FineTuneResult(model=tmp_path / "m.pt", before_f1=0.87, after_f1=0.78, train_frames=2, validation_frames=2,
                             validation_trees=("t2",), seconds=40.0, base="fast", stopped=result.card["stopped"])
    text = result_html(outcome)
    assert "keeps its model" in text and "Training stopped after 2 epochs" in text


def test_a_short_fine_tune_below_its_base_stops_after_a_third_of_its_epochs(monkeypatch):
    import fruitapp.segment.train as training
    from fruitapp.metrics.detection import DetectionMetrics

    monkeypatch.setattr(training, "calibrate_fruit_radius",
                        lambda model, samples, threshold, centre_threshold=None: (14.0, {14.0: DetectionMetrics(0, 0, 0)}))
    config = dataclasses.replace(TINY, epochs=8, patience=6, validation_fraction=0.5)
    result = training.train(_small_samples(), config, must_beat=1.01)
    assert result.card["epochs_run"] == 3 and "stopped after 3 epochs" in result.card["stopped"]


def test_the_label_tabs_fine_tune_scores_its_epochs_where_it_scores_the_base(tmp_path, monkeypatch):
    from conftest import write_dataset

    import fruitapp.adapt.tuning as tuning
    import fruitapp.segment.train as training
    from fruitapp.adapt.tuning import LabelSession
    from fruitapp.inputs.datasets import open_dataset
    from fruitapp.segment.infer import load_model as load

    root = write_dataset(tmp_path / "orchard", trees={"t1": 3, "t2": 3})
    dataset = open_dataset(root)
    for tree in ("t1", "t2"):
        LabelSession(dataset).save(tree, 1, [[11, 24, 5]])
    seen = {}

    def fake_train(samples, config, **kw):
        seen.update(threshold=config.score_threshold, must_beat=kw["must_beat"])
        raise RuntimeError("enough")

    scored = []
    monkeypatch.setattr(training, "train", fake_train)
    monkeypatch.setattr(training, "base_f1", lambda model, held, config: scored.append(config.score_threshold) or 0.9)
    with pytest.raises(RuntimeError, match="enough"):
        tuning.fine_tune_dataset(dataset, "fast")
    base_threshold = float(load("fast").card.get("threshold", 0.5))
    assert seen == {"threshold": base_threshold, "must_beat": 0.9} and scored == [base_threshold]


def test_a_refit_trains_the_epochs_chosen_on_held_back_trees_again_on_every_image(monkeypatch):
    import fruitapp.segment.train as training
    from fruitapp.metrics.detection import DetectionMetrics

    monkeypatch.setattr(training, "calibrate_fruit_radius",
                        lambda model, samples, threshold, centre_threshold=None: (14.0, {14.0: DetectionMetrics(0, 0, 0)}))
    samples = _small_samples()
    config = dataclasses.replace(TINY, epochs=3, steps_per_epoch=4, patience=10, validation_fraction=0.5)
    rows = []
    chosen = training.train(samples, config)
    refitted = training.train(samples, dataclasses.replace(config, refit=True),
                              progress=lambda epoch, total, row: rows.append((epoch, total, row)))
    card = refitted.card
    best = chosen.card["best_epoch"]
    assert card["best_epoch"] == best and card["refit"]["epochs"] == best
    assert card["refit"]["images"] == len(samples) == card["train_images"]
    assert len(card["refit"]["history"]) == best
    # calibrated on the held-back trees by the choosing run, which is what the card reports
    assert card["threshold"] == chosen.card["threshold"] and card["validation"] == chosen.card["validation"]
    assert "validation ones included" in model_card_markdown(card)
    a, b = chosen.model.state_dict(), refitted.model.state_dict()
    assert any(not torch.equal(a[k], b[k]) for k in a)  # the held-back images trained it too
    # progress: the measured cost per step first, then the choosing epochs, then the final ones after them
    assert rows[0][0] == 0 and rows[0][2]["step_seconds"] > 0
    choosing = [r for r in rows[1:] if not r[2].get("final")]
    final = [r for r in rows if r[2].get("final")]
    assert [r[0] for r in choosing] == [1, 2, 3]
    assert [(e, t) for e, t, _ in final] == [(3 + k, 3 + best) for k in range(1, best + 1)]


def test_the_label_tabs_progress_says_up_front_how_long_training_takes():
    from fruitapp.adapt.tuning import FineTuneJob

    said = []
    job = FineTuneJob(None, on_progress=lambda text, fraction: said.append((text, fraction)))
    job._started = 0.0
    job._epoch(0, 30, {"epoch": 0, "step_seconds": 0.25, "at_most_seconds": 262.5, "refit": True,
                       "steps_per_epoch": 30})
    assert "at most 4 min 22 s for 30 epochs" in said[-1][0] and "0.25 s a step" in said[-1][0]
    assert "then the final model on every labelled frame" in said[-1][0]
    job._epoch(1, 30, {"epoch": 1, "f1@1.0": 0.81})
    assert said[-1][0].startswith("Epoch 1 of 30, score on the frames kept back 0.81")
    job._epoch(2, 30, {"epoch": 2, "f1@1.0": 0.77, "base_f1": 0.915})
    assert said[-1][0].startswith("Epoch 2 of 30, score on the frames kept back 0.77 (the current model: 0.92)")
    job._epoch(13, 20, {"epoch": 13, "final": True})
    job._epoch(14, 20, {"epoch": 14, "final": True})
    assert said[-1][0].startswith("The final model on every labelled frame: epoch 2 of 8; about 45 s left")


def test_a_refit_that_scores_below_the_choosing_model_is_discarded(monkeypatch):
    import fruitapp.segment.train as training
    from fruitapp.metrics.detection import DetectionMetrics

    monkeypatch.setattr(training, "calibrate_fruit_radius",
                        lambda model, samples, threshold, centre_threshold=None: (14.0, {14.0: DetectionMetrics(0, 0, 0)}))
    monkeypatch.setattr(training, "refit_scores", lambda model, held, config, card: (0.41, 0.62))
    config = dataclasses.replace(TINY, epochs=2, steps_per_epoch=2, patience=10, validation_fraction=0.5)
    samples = _small_samples()
    chosen = training.train(samples, config)
    kept = training.train(samples, dataclasses.replace(config, refit=True))
    assert "refit" not in kept.card and "scored 0.410 on the held-back images" in kept.card["refit_discarded"]
    assert kept.card["train_images"] == chosen.card["train_images"] < len(samples)
    a, b = chosen.model.state_dict(), kept.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)  # the choosing run's model, as if no refit had run


def test_the_fine_tune_result_says_which_model_it_kept(tmp_path):
    from fruitapp.adapt.tuning import FineTuneResult, result_html

    common = dict(model=tmp_path / "m.pt", before_f1=0.70, after_f1=0.78, validation_frames=2,
                  validation_trees=("t2",), seconds=90.0, base="fast", chosen=True)
    refitted = result_html(FineTuneResult(train_frames=10, final_epochs=9, **common))
    assert "the held-back frames chose 9 epochs" in refitted and "on all 10 labelled frames" in refitted
    kept = result_html(FineTuneResult(train_frames=8, refit_discarded="it scored 0.41", **common))
    assert "trained on 8 frames" in kept and "was not kept: it scored 0.41" in kept


def test_a_fine_tune_to_file_is_scored_against_its_base_on_the_same_held_back_images(pear_items, tiny_model, tmp_path,
                                                                                      monkeypatch):
    import shutil

    import fruitapp.segment.train as training
    from fruitapp.metrics.detection import DetectionMetrics

    monkeypatch.setattr(training, "calibrate_fruit_radius",
                        lambda model, samples, threshold, centre_threshold=None: (14.0, {14.0: DetectionMetrics(0, 0, 0)}))
    copies = []
    for k, item in enumerate(pear_items[:2]):  # a second tree, so that one is held back
        shutil.copy(item.image_path, tmp_path / f"DSC_1_othertree_{k}.jpg")
        copies.append(LabelledImage(tmp_path / f"DSC_1_othertree_{k}.jpg", item.labels))
    held_sizes = []
    monkeypatch.setattr(training, "base_f1", lambda model, held, config: held_sizes.append(len(held)) or 1.01)
    config = TrainConfig.fine_tune(crop=64, batch_size=2, epochs=2, steps_per_epoch=1, eval_scales=(0.5,), threads=1,
                                   validation_fraction=0.5)
    card = train_to_file(pear_items[:2] + copies, tmp_path / "ft.pt", config, base_model=tiny_model, beat_base=True)
    assert held_sizes == [card["validation_images"]] and held_sizes[0] > 0  # the images the epochs are scored on
    assert card["base_f1"] == 1.01 and not card["beats_base"]
    assert card["best_f1"] == max(row["f1@0.5"] for row in card["history"])
    plain = train_to_file(pear_items[:2] + copies, tmp_path / "plain.pt", config, base_model=tiny_model)
    assert "base_f1" not in plain and len(held_sizes) == 1  # not asked: the base is not scored
