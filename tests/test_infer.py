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
    # Measured when the model was committed: frame scale F1 0.689, tile scale recall 0.930. These two
    # trees show many unlabelled apples of the row behind, hence the low tile-scale precision.
    frame = evaluate_samples(loaded.model, samples, scale=0.45, threshold=threshold)
    tile = evaluate_samples(loaded.model, samples, scale=1.0, threshold=threshold)
    assert frame.f1 >= 0.65, frame.to_dict()
    assert tile.recall >= 0.88, tile.to_dict()
