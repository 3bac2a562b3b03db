import pickle

import numpy as np
import pytest
import torch
from conftest import SAMPLE_TILES

from fruitapp.core.config import SegmentConfig
from fruitapp.core.errors import InputError
from fruitapp.core.types import Detections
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
                           "state_dict": {"x": torch.zeros(1)}}, p), "do not fit the fcn8s layout"),
    # crafted files: every field of the wrong type is named, never a traceback
    (lambda p: torch.save({"format": "fruitapp.fcn8s", "format_version": "2", "width": 0.125,
                           "state_dict": {}}, p), "bad format_version"),
    (lambda p: torch.save({"format": "fruitapp.fcn8s", "format_version": 2, "width": 0.125,
                           "state_dict": [torch.zeros(1)]}, p), "state_dict is not a mapping of tensors"),
    (lambda p: torch.save({"format": "fruitapp.fcn8s", "format_version": 3, "architecture": "resnet",
                           "layout": {}, "state_dict": {}}, p), "unknown architecture 'resnet'"),
    (lambda p: torch.save({"format": "fruitapp.fcn8s", "format_version": 3, "architecture": "fcn8s",
                           "layout": {"width": "wide"}, "state_dict": {}}, p), "bad layout field"),
    (lambda p: torch.save({"format": "fruitapp.fcn8s", "format_version": 2, "width": 1e300,
                           "state_dict": {}}, p), "bad layout field"),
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
    from fruitapp.segment.samples import load_samples
    from fruitapp.segment.validate import evaluate_samples

    loaded = load_model(None)
    threshold = loaded.card["threshold"]
    samples = load_samples(load_labelled_images(SAMPLE_TILES / "apple" / "images", SAMPLE_TILES / "apple" / "labels"))
    # Measured when the model was committed: F1 0.746 at frame scale, tile-scale recall 0.930, F1 0.726
    # at the automatic scale (0.468 at tile scale). These two trees show many unlabelled apples of the
    # row behind, hence the low tile-scale precision.
    frame = evaluate_samples(loaded.model, samples, scale=0.45, threshold=threshold)
    tile = evaluate_samples(loaded.model, samples, scale=1.0, threshold=threshold)
    assert frame.f1 >= 0.65, frame.to_dict()
    assert tile.recall >= 0.88, tile.to_dict()
    auto = evaluate_samples(loaded.model, samples, None, threshold=threshold,  # as `fruitapp detect` runs them
                            fruit_radius=loaded.card.get("fruit_radius_px"))
    assert auto.f1 >= 0.65 and auto.precision > tile.precision + 0.2, auto.to_dict()


@pytest.mark.skipif(not SHIPPED_MODEL.is_file(), reason="no shipped model in this checkout")
def test_calibrating_the_fruit_radius_scores_each_radius_as_detect_would_with_fewer_runs(monkeypatch):
    """One scale search per candidate radius on the same tiles: the runs they share are made once, and
    every radius scores exactly what evaluating the tiles with it alone scores."""
    from fruitapp.segment.labels import load_labelled_images
    from fruitapp.segment.samples import load_samples
    from fruitapp.segment.validate import FRUIT_RADIUS_CANDIDATES, calibrate_fruit_radius, evaluate_samples

    loaded = load_model(None)
    threshold = loaded.card["threshold"]
    samples = load_samples(load_labelled_images(SAMPLE_TILES / "apple" / "images", SAMPLE_TILES / "apple" / "labels"))[:4]
    runs = []
    run = Segmenter._detect_at
    monkeypatch.setattr(Segmenter, "_detect_at", lambda self, *args, **kw: runs.append(1) or run(self, *args, **kw))
    each = {r: evaluate_samples(loaded.model, samples, None, threshold=threshold, fruit_radius=r)
            for r in FRUIT_RADIUS_CANDIDATES}
    separate, runs[:] = len(runs), []
    radius, metrics = calibrate_fruit_radius(loaded.model, samples, threshold)
    assert {r: m.to_dict() for r, m in metrics.items()} == {r: m.to_dict() for r, m in each.items()}
    assert radius == max(FRUIT_RADIUS_CANDIDATES, key=lambda r: each[r].f1)
    assert len(runs) < 0.7 * separate, (len(runs), separate)
    assert loaded.model.training is False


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
    from fruitapp.segment.network import resolve_precision

    assert resolve_precision("auto") in ("float32", "bfloat16")
    assert resolve_precision("float32") == "float32"
    assert resolve_precision("int8") in ("int8", "float32")
    with pytest.raises(ValueError, match="segment.precision"):
        SegmentConfig(precision="int4")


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


class FixedFruit(Segmenter):
    """A segmenter whose 'network' finds fruit of one true size: ``radius`` frame pixels seen at
    any scale (``None``: no fruit). Records the scales it ran at."""

    def __init__(self, radius, config=SegmentConfig()):
        super().__init__(FCN8s(width=0.125), config)
        self.radius, self.ran = radius, []

    def _detect_at(self, image, scale, int8=False):
        self.ran.append(scale)
        if self.radius is None:
            return Detections.empty()
        n = 5
        r = np.full(n, float(self.radius))
        centers = np.column_stack([np.linspace(50, 150, n), np.full(n, 60.0)])
        return Detections(boxes=np.column_stack([centers - r[:, None], centers + r[:, None]]), centers=centers,
                          areas=np.pi * r ** 2, scores=np.full(n, 0.9))


@pytest.mark.parametrize("radius, longest, expected", [
    (28.0, 640, 0.5),        # close-up tile: shrunk so its fruit are 14 px
    (14.0, 1280, 1.0),       # already at the model's size: one pass
    (7.0, 800, 1280 / 800),  # small fruit: enlarged up to max_side, no further
])
def test_the_automatic_scale_brings_fruit_to_the_models_size(radius, longest, expected):
    segmenter = FixedFruit(radius)
    image = np.zeros((longest * 3 // 4, longest, 3), np.uint8)
    scale, detections = segmenter.choose_scale([image, image])
    assert scale == pytest.approx(expected, rel=0.01)
    assert segmenter.ran[-1] == scale and len(detections) == 2
    start = 256 / longest  # the search starts small, then goes to the scale the fruit ask for
    assert segmenter.ran == [start, start, scale, scale]


class PerImageFruit(FixedFruit):
    """Fruit of a radius per image (frame px), the image told by its first pixel; records each run."""

    def __init__(self, radii, config=SegmentConfig(scale_search_frames=4)):
        super().__init__(None, config)
        self.radii, self.runs = radii, []

    def _detect_at(self, image, scale, int8=False):
        self.radius = self.radii[int(image[0, 0, 0])]
        self.runs.append((int(image[0, 0, 0]), scale))
        return super()._detect_at(image, scale)


def test_a_few_images_search_for_the_scale_and_all_of_them_confirm_it():
    # the four spread images (0, 4, 7, 11) ask for 14/28 = 0.5; pooled with the others, 14/40
    radii = [28.0 if i in (0, 4, 7, 11) else 40.0 for i in range(12)]
    images = [np.full((480, 640, 3), i, np.uint8) for i in range(12)]
    segmenter = PerImageFruit(radii)
    scale, detections = segmenter.choose_scale(images)
    assert scale == pytest.approx(14 / 40) and len(detections) == 12
    runs = segmenter.runs
    assert len(runs) == len(set(runs))  # no image ran twice at one scale
    start = 256 / 640
    assert sorted(i for i, at in runs if at == start) == [0, 4, 7, 11]  # the search's looks: 4 images
    assert sum(at == 0.5 for _, at in runs) == 12 and sum(at == scale for _, at in runs) == 12
    agreeing = PerImageFruit([28.0] * 12)  # the few agree with all: 4 images at the start, 12 at the scale kept
    assert agreeing.choose_scale(images)[0] == pytest.approx(0.5)
    assert len(agreeing.runs) == 4 + 12 and agreeing.runs.count((1, 0.5)) == 1
    every = PerImageFruit(radii, SegmentConfig())  # the default: every image at every look
    assert every.choose_scale(images)[0] == pytest.approx(14 / 40)
    assert sorted(i for i, at in every.runs if at == start) == list(range(12))


class ScaleDependentFruit(FixedFruit):
    """Fruit whose measured frame-pixel radius depends on the scale looked at (``radius_at(scale)``),
    as a network's blobs do."""

    def __init__(self, radius_at, config=SegmentConfig()):
        super().__init__(None, config)
        self.radius_at = radius_at

    def _detect_at(self, image, scale, int8=False):
        self.radius = self.radius_at(scale)
        return super()._detect_at(image, scale)


@pytest.mark.parametrize("config", [SegmentConfig(), SegmentConfig(scale_search_frames=4)])
def test_fruit_asking_past_the_size_limit_go_to_it_even_from_close_by(config):
    # small looks ask for 0.975; at 0.975 the fruit ask for 1.01, past max_side's 1.0 and within 3%
    segmenter = ScaleDependentFruit(lambda scale: 14 / 0.975 if scale < 0.9 else 14 / 1.01, config)
    images = [np.zeros((960, 1280, 3), np.uint8)] * 6
    scale, _ = segmenter.choose_scale(images)
    assert scale == 1.0
    assert segmenter.ran[-1] == 1.0 and pytest.approx(0.975) in segmenter.ran
    near = ScaleDependentFruit(lambda scale: 14 / 0.975 if scale < 0.9 else 14 / 0.99, config)
    assert near.choose_scale(images)[0] == pytest.approx(0.975)  # within 3% and inside the limits: stays


def test_a_few_images_of_far_larger_blobs_do_not_set_the_scale():
    images = [np.full((480, 640, 3), i, np.uint8) for i in range(12)]
    tagged = PerImageFruit([60.0 if i < 3 else 28.0 for i in range(12)], SegmentConfig())  # a tag in 3 frames
    assert tagged.choose_scale(images)[0] == pytest.approx(14 / 28)
    half = PerImageFruit([60.0 if i < 6 else 28.0 for i in range(12)], SegmentConfig())  # half: no odd ones out
    assert half.choose_scale(images)[0] == pytest.approx(14 / 60)
    near = PerImageFruit([40.0 if i < 3 else 28.0 for i in range(12)], SegmentConfig())  # nearer fruit, kept
    assert near.choose_scale(images)[0] == pytest.approx(14 / np.percentile([40.0] * 15 + [28.0] * 45, 75))


def test_without_fruit_or_without_the_rule_the_size_limits_decide():
    image = np.zeros((300, 400, 3), np.uint8)
    empty = FixedFruit(None)
    assert empty.choose_scale([image])[0] == pytest.approx(1280 / 400)  # looked for from small to max_side
    assert empty.ran == pytest.approx([0.64, 1.28, 2.56, 3.2])  # the last look is kept
    fixed = FixedFruit(28.0, SegmentConfig(fruit_radius_px=0))
    assert fixed.choose_scale([image])[0] == pytest.approx(1280 / 400) and len(fixed.ran) == 1


def test_a_sequence_scale_is_kept_for_every_later_frame():
    segmenter = FixedFruit(28.0)
    image = np.zeros((480, 640, 3), np.uint8)
    scale, _ = segmenter.set_sequence_scale([image] * 3)
    segmenter.ran.clear()
    segmenter.detect(image)
    segmenter.detect(image, scale=0.25)
    assert segmenter.ran == [scale, 0.25]


@pytest.mark.parametrize("scale, linear", [(0.975, True), (0.6, True), (0.4, False), (1.5, True)])
def test_linear_shrink_takes_bilinear_pixels_only_where_a_shrink_does_not_alias(scale, linear):
    import cv2

    image = np.random.default_rng(0).integers(0, 256, (480, 640, 3), np.uint8)
    fast = Segmenter(FCN8s(width=0.125), SegmentConfig(linear_shrink=True))._resized(image, scale)
    exact = Segmenter(FCN8s(width=0.125))._resized(image, scale)
    size = fast.shape[1::-1]
    assert fast.shape == exact.shape
    bilinear = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
    assert np.array_equal(fast, bilinear) == linear
    assert np.array_equal(exact, bilinear) == (scale > 1)  # the default shrinks by pixel areas


def test_detections_rescale_to_the_frame():
    d = Detections(boxes=[[10, 20, 30, 40]], centers=[[20, 30]], areas=[300.0], scores=[0.8],
                   contours=(np.array([[10, 20], [29, 39]]),))
    big = d.rescaled(2.0, 2.0, image_size=(50, 60))
    np.testing.assert_allclose(big.boxes, [[20, 40, 50, 60]])  # clipped to the 50 px width
    np.testing.assert_allclose(big.centers, [[40, 60]])
    assert big.areas[0] == 1200.0 and big.scores[0] == pytest.approx(0.8)
    np.testing.assert_array_equal(big.contours[0], [[20, 40], [49, 59]])
    assert d.rescaled(1.0, 1.0) is d


@pytest.mark.skipif(not SHIPPED_MODEL.is_file(), reason="no shipped model in this checkout")
def test_the_automatic_scale_follows_the_photos_resolution():
    """The bundled apple tiles, as they are and enlarged 2x: the scale chosen halves, so the network
    sees the fruit at one size, and the blob F1 beats the fixed enlargement to 1280 px."""
    import cv2

    from fruitapp.metrics.detection import DetectionMetrics, match_detections
    from fruitapp.segment.labels import load_labelled_images
    from fruitapp.segment.samples import load_samples

    items = load_labelled_images(SAMPLE_TILES / "apple" / "images", SAMPLE_TILES / "apple" / "labels")
    samples = load_samples(items[::2])
    tiles = [np.ascontiguousarray(s.image[:, :, ::-1]) for s in samples]
    segmenter = Segmenter.from_config(SegmentConfig())
    scale, detections = segmenter.choose_scale(tiles)
    doubled = [cv2.resize(t, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR) for t in tiles]
    assert 0.3 <= scale <= 0.75, scale  # apples are about 27 px in radius on these tiles
    assert segmenter.choose_scale(doubled)[0] == pytest.approx(scale / 2, rel=0.25)

    def f1(found):
        total = DetectionMetrics(0, 0, 0)
        for d, s in zip(found, samples):
            total = total + match_detections(d.centers, d.boxes, d.scores, s.boxes)
        return total.f1

    enlarged = [segmenter.detect(t, scale=segmenter.size_scale(*t.shape[:2])) for t in tiles]
    assert f1(detections) > f1(enlarged) + 0.1, (f1(detections), f1(enlarged))


def test_detect_chooses_one_scale_per_image_size(tmp_path):
    """A folder of photos: images of one size (one camera) share the scale their sample chose."""
    import cv2

    from fruitapp.segment.detect import detect_images, image_size, shared_scales

    for i, (w, h) in enumerate([(64, 48), (64, 48), (64, 48), (96, 128), (96, 128)]):
        cv2.imwrite(str(tmp_path / f"img{i}.png"), np.full((h, w, 3), 40 * i, np.uint8))
    (tmp_path / "broken.jpg").write_bytes(b"not a jpeg")
    assert image_size(tmp_path / "img3.png") == (96, 128) and image_size(tmp_path / "broken.jpg") is None

    class Recording(FixedFruit):
        def choose_scale(self, images):
            self.groups = getattr(self, "groups", []) + [sorted({int(im[0, 0, 0]) for im in images})]
            return images[0].shape[1] / 100, []

    segmenter = Recording(10.0)
    paths = sorted(tmp_path.glob("img*.png"))
    assert shared_scales(paths, segmenter) == {(64, 48): 0.64, (96, 128): 0.96}
    assert segmenter.groups == [[0, 40, 80], [120, 160]]
    segmenter.ran.clear()
    detect_images(tmp_path / "img3.png", tmp_path / "out", SegmentConfig(), segmenter_factory=lambda c: segmenter)
    assert segmenter.ran == [0.96]


def test_a_card_with_a_non_numeric_threshold_is_refused(tiny_model, tmp_path):
    data = torch.load(tiny_model, weights_only=True)
    data["card"] = '{"threshold": "high"}'
    torch.save(data, tmp_path / "model.pt")
    with pytest.raises(InputError, match="model.pt: model card's threshold is not a number"):
        load_model(tmp_path / "model.pt")


def test_pretrained_encoder_model_files_round_trip_and_read_bgr(tmp_path):
    from fruitapp.segment.lite import LiteFCN8s

    torch.manual_seed(0)
    model = LiteFCN8s(decoder_channels=16).eval()
    save_model(tmp_path / "lite.pt", model, {"threshold": 0.6})
    loaded = load_model(tmp_path / "lite.pt")
    assert isinstance(loaded.model, LiteFCN8s) and loaded.model.decoder_channels == 16
    image = np.random.default_rng(2).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    prob = Segmenter(loaded.model, SegmentConfig(max_side=0, min_side=0, threads=1, precision="float32")).probability(image)
    rgb = torch.from_numpy(np.ascontiguousarray(image[:, :, ::-1])).permute(2, 0, 1).unsqueeze(0)
    with torch.inference_mode():
        expected = model.fruit_probability(model(model.normalize(rgb)))[0].numpy()
    np.testing.assert_allclose(prob, expected, atol=1e-4)  # folded, BGR-reading copy: the same map


def test_shipped_models_are_chosen_by_name():
    from fruitapp.segment.infer import NAMED_MODELS, model_path
    from fruitapp.segment.lite import LiteFCN8s

    assert model_path(None) == model_path("fast") == model_path("shipped") == SHIPPED_MODEL
    accurate = load_model("accurate")
    assert isinstance(accurate.model, LiteFCN8s) and accurate.path == NAMED_MODELS["accurate"]
    assert "Apache License 2.0" in accurate.card["base_weights"] and 0 < accurate.card["threshold"] < 1
    apples = load_model("apples")  # both apple sets named in its card, the test trees held out of both
    assert apples.path == NAMED_MODELS["apples"] and "AppleBBCH76" in apples.card["data"]
    assert "AppleBBCH81" in apples.card["data"] and "test trees held out of every set" in apples.card["data"]
    assert model_path("my/model.pt").name == "model.pt"


class TagThenFruit(FixedFruit):
    """A big fruit-coloured tag (radius 120 frame px) shows at every scale; the fruit (radius 20 px,
    ten of them) only once they are at least 6 network pixels in radius."""

    def _detect_at(self, image, scale, int8=False):
        self.ran.append(scale)
        radii = [120.0] + ([20.0] * 10 if 20.0 * scale >= 6 else [])
        r = np.array(radii)
        centers = np.column_stack([np.linspace(50, 600, len(r)), np.full(len(r), 200.0)])
        return Detections(boxes=np.column_stack([centers - r[:, None], centers + r[:, None]]), centers=centers,
                          areas=np.pi * r ** 2, scores=np.full(len(r), 0.9))


def test_a_large_decoy_cannot_shrink_the_frames_away():
    image = np.zeros((960, 1280, 3), np.uint8)
    # at the first look (256 px: fruit 4 px across) only the tag shows; it must not be taken for the fruit
    scale, detections = TagThenFruit(None).choose_scale([image] * 8, focal_px=1536)
    assert scale == pytest.approx(14 / 20, rel=0.1)
    assert all(len(d) == 11 for d in detections)


def test_the_camera_bounds_the_automatic_scale():
    from fruitapp.segment.infer import plausible_scales

    low, high = plausible_scales(1536, 14)
    assert low == pytest.approx(14 / (1536 * 0.06 / 0.5)) and high == pytest.approx(14 / (1536 * 0.02 / 5))
    image = np.zeros((960, 1280, 3), np.uint8)
    # a "fruit" 400 px in radius is no fruit this camera can film at orchard distances
    scale, _ = FixedFruit(400.0).choose_scale([image] * 4, focal_px=1536)
    assert scale == pytest.approx(low)
