import pickle

import numpy as np
import pytest
import torch

from conftest import SAMPLE_TILES
from fruitapp.config import SegmentConfig
from fruitapp.errors import InputError
from fruitapp.segment.infer import SHIPPED_MODEL, Segmenter, load_model, save_model
from fruitapp.segment.model import FCN8s


def test_model_file_round_trip_gives_the_same_output(tiny_model, tmp_path):
    loaded = load_model(tiny_model)
    assert loaded.card == {"note": "random weights for tests"}
    save_model(tmp_path / "again.pt", loaded.model, loaded.card)
    again = load_model(tmp_path / "again.pt").model
    x = FCN8s.normalize(torch.randint(0, 256, (1, 3, 40, 56), dtype=torch.uint8))
    with torch.inference_mode():
        assert torch.equal(loaded.model(x), again(x))


class NotWeights:
    pass


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("make, message", [
    (lambda p: None, "model file not found"),
    (lambda p: p.write_bytes(b"\x00garbage"), "not a fruitapp model file"),
    (lambda p: torch.save({"weights": torch.zeros(3)}, p), "no fruitapp.fcn8s header"),
    (lambda p: p.write_bytes(pickle.dumps(NotWeights())), "not a fruitapp model file"),
    (lambda p: torch.save({"format": "fruitapp.fcn8s", "format_version": 99, "width": 0.125,
                           "state_dict": {}}, p), "newer than this fruitapp reads"),
    (lambda p: torch.save({"format": "fruitapp.fcn8s", "format_version": 1, "width": 0.125,
                           "state_dict": {"x": torch.zeros(1)}}, p), "do not fit the FCN-8s layout"),
])
def test_files_that_are_not_our_models_are_refused_by_name(tmp_path, make, message):
    path = tmp_path / "model.pt"
    make(path)
    with pytest.raises(InputError, match=f"model.pt: .*{message}"):
        load_model(path)


def test_a_pickle_with_code_is_never_executed(tmp_path):
    path = tmp_path / "evil.pt"
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    torch.save({"format": "fruitapp.fcn8s", "payload": Evil()}, path)
    with pytest.raises(InputError, match="not a fruitapp model file"):
        load_model(path)
    assert not marker.exists()


@pytest.mark.parametrize("shape, max_side", [((48, 64, 3), 0), ((120, 200, 3), 100), ((61, 33, 3), 1280)])
def test_probability_has_the_frame_size(tiny_model, shape, max_side):
    segmenter = Segmenter(load_model(tiny_model).model, SegmentConfig(max_side=max_side, threads=1))
    image = np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)
    prob = segmenter.probability(image)
    assert prob.shape == shape[:2] and prob.dtype == np.float32
    assert 0 <= prob.min() and prob.max() <= 1
    with pytest.raises(ValueError, match="BGR image"):
        segmenter.probability(image[:, :, 0])


@pytest.mark.skipif(not SHIPPED_MODEL.is_file(), reason="no shipped model in this checkout")
def test_shipped_model_finds_apples_on_unseen_trees():
    """A regression guard: the bundled apple tiles come from trees held out of training."""
    from fruitapp.segment.labels import load_labelled_images
    from fruitapp.segment.train import evaluate_samples, load_samples

    loaded = load_model(None)
    threshold = loaded.card["threshold"]
    samples = load_samples(load_labelled_images(SAMPLE_TILES / "apple" / "images", SAMPLE_TILES / "apple" / "labels"))
    # Measured when the model was committed: frame scale F1 0.746, tile scale recall 0.930. These two
    # trees show many unlabelled apples of the row behind, hence the low tile-scale precision.
    frame = evaluate_samples(loaded.model, samples, scale=0.45, threshold=threshold)
    tile = evaluate_samples(loaded.model, samples, scale=1.0, threshold=threshold)
    assert frame.f1 >= 0.65, frame.to_dict()
    assert tile.recall >= 0.88, tile.to_dict()


def test_segmenter_reads_bgr_frames_like_the_network_reads_rgb(tiny_model):
    """The inference copy has batch norm folded and its first convolution reads BGR: same map."""
    model = load_model(tiny_model).model
    image = np.random.default_rng(1).integers(0, 256, (40, 56, 3), dtype=np.uint8)
    prob = Segmenter(model, SegmentConfig(max_side=0, min_side=0, threads=1, precision="float32")).probability(image)
    rgb = torch.from_numpy(np.ascontiguousarray(image[:, :, ::-1])).permute(2, 0, 1).unsqueeze(0)
    with torch.inference_mode():
        expected = model.fruit_probability(model(FCN8s.normalize(rgb)))[0].numpy()
    np.testing.assert_allclose(prob, expected, atol=1e-4)
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # caller's model untouched


def test_bfloat16_inference_stays_close_to_float32(tiny_model):
    model = load_model(tiny_model).model
    image = np.random.default_rng(2).integers(0, 256, (64, 80, 3), dtype=np.uint8)
    maps = {p: Segmenter(model, SegmentConfig(max_side=0, min_side=0, threads=1, precision=p)).probability(image)
            for p in ("float32", "bfloat16")}
    assert maps["bfloat16"].dtype == np.float32
    assert np.abs(maps["bfloat16"] - maps["float32"]).max() < 0.05


def test_auto_precision_resolves_to_a_real_one():
    from fruitapp.segment.infer import resolve_precision

    assert resolve_precision("auto") in ("float32", "bfloat16")
    assert resolve_precision("float32") == "float32"
    with pytest.raises(ValueError, match="segment.precision"):
        SegmentConfig(precision="int8")


@pytest.mark.parametrize("stem", ["vgg", "strided"])
def test_model_files_keep_their_stem(tmp_path, stem):
    save_model(tmp_path / "m.pt", FCN8s(width=0.125, stem=stem), {})
    assert load_model(tmp_path / "m.pt").model.stem == stem


def test_version_1_model_files_without_a_stem_load_as_vgg(tmp_path):
    state = FCN8s(width=0.125).state_dict()
    torch.save({"format": "fruitapp.fcn8s", "format_version": 1, "width": 0.125, "state_dict": state,
                "card": "{}"}, tmp_path / "old.pt")
    assert load_model(tmp_path / "old.pt").model.stem == "vgg"
    torch.save({"format": "fruitapp.fcn8s", "format_version": 2, "width": 0.125, "stem": "octopus",
                "state_dict": state}, tmp_path / "bad.pt")
    with pytest.raises(InputError, match="bad.pt: .*bad layout field"):
        load_model(tmp_path / "bad.pt")
