"""Running the segmentation network on frames: model files, probability maps, detections.

A model file is a ``torch.save`` of a plain dict (tensors, numbers, strings) loaded with
``weights_only=True``: no pickled code from a user's file ever runs.
"""

from __future__ import annotations

import functools
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from ..core.atomic import atomic_write_bytes
from ..core.config import SegmentConfig
from ..core.errors import InputError
from ..core.files import check_torch_file
from ..core.types import Detections
from .blobs import blobs_from_probability
from .centres import fruit_from_centres, with_uncovered_blobs
from .fruitsize import AUTO_SCALE_MIN_BLOBS, upper_quartile_radius
from .lite import LiteFCN8s
from .model import FCN8s, SegmentationNet
from .network import Network

MODEL_FORMAT = "fruitapp.fcn8s"
MODEL_FORMAT_VERSION = 3
"""2 added the ``stem`` field (version 1 files are all ``"vgg"``); 3 the ``architecture`` field
(older files are all ``"fcn8s"``) with the network's layout under ``layout``."""
ARCHITECTURES: dict[str, type[SegmentationNet]] = {cls.architecture: cls for cls in (FCN8s, LiteFCN8s)}
WEIGHTS = Path(__file__).resolve().parent / "weights"
SHIPPED_MODEL = WEIGHTS / "apple_fcn8s.pt"
NAMED_MODELS = {
    "shipped": SHIPPED_MODEL,
    "fast": SHIPPED_MODEL,
    # the pretrained encoder: held-out F1 0.819 against 0.805 at frame scale, 0.785 against 0.668 on
    # near fruit, at a third of the speed (5-6 against 13-18 frames/s at 1280x960; docs/BENCHMARKS.md)
    "accurate": WEIGHTS / "apple_lite0.pt",
    # the fast network trained on red and green apples (BBCH 81 + 76): held-out green F1 0.728 against
    # 0.565 at the automatic scale, red 0.798 against 0.806; it counts the rendered (red) validation
    # orchards with more misses (day -17.3% against -13.6%), so it is not the default (docs/BENCHMARKS.md)
    "apples": WEIGHTS / "apples_fcn8s.pt",
    # the fast network with the centre and radius heads (segment.centres), trained on red apples from the
    # fast model: held-out red F1 0.853 and green 0.701 at the automatic scale against 0.807 and 0.564,
    # but it counts the rendered validation orchards with more mistakes (day 113 and night 32 against 115
    # and 19), so it is not the default (docs/BENCHMARKS.md)
    "centres": WEIGHTS / "apple_centres.pt",
    # the same, trained on red and green apples from "apples": held-out red F1 0.822 and green 0.729 at the
    # automatic scale against "apples"' 0.798 and 0.728 (its counts are not measured)
    "apples-centres": WEIGHTS / "apples_centres.pt",
    # the accurate network with the heads, trained from "accurate" on red and green apples: held-out red F1
    # 0.852 and green 0.815 at the automatic scale against "accurate"'s 0.817 and 0.803 (counts not measured)
    "accurate-centres": WEIGHTS / "apple_lite0_centres.pt",
}
"""Models shipped with the package, by the name ``segment.model`` / ``--model`` may give instead of a path."""


def model_path(model: str | Path | None) -> Path:
    """The file ``segment.model`` names: None = the default shipped model, a name of ``NAMED_MODELS``, or a path."""
    if model is None:
        return SHIPPED_MODEL
    return NAMED_MODELS.get(str(model), Path(model))


def save_model(path: str | Path, model: SegmentationNet, card: dict[str, Any], *, half: bool = False) -> None:
    """Write a model file (atomically) with its model card embedded. ``half`` stores the float
    tensors as float16 (half the file; they load back as float32): for shipped weights."""
    buffer = io.BytesIO()
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    if half:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    torch.save({"format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "architecture": model.architecture,
                "layout": model.layout(), "state_dict": state, "card": json.dumps(card, sort_keys=True)}, buffer)
    atomic_write_bytes(Path(path), buffer.getvalue())


@dataclass(frozen=True)
class LoadedModel:
    model: SegmentationNet
    card: dict[str, Any]
    path: Path


def _build(data: dict, path: Path) -> SegmentationNet:
    """The network a model file describes (any field of the wrong type is an InputError)."""
    version = data.get("format_version", 0)
    if not isinstance(version, int) or isinstance(version, bool):
        raise InputError(f"model file has a bad format_version ({version!r}, expected an integer)", path)
    if version > MODEL_FORMAT_VERSION:
        raise InputError(f"model format version {version} is newer than this fruitapp reads "
                         f"({MODEL_FORMAT_VERSION}); upgrade fruitapp", path)
    if version < 3:  # the layout was two top-level fields
        architecture, layout = "fcn8s", {"width": data.get("width"), "stem": data.get("stem", "vgg")}
    else:
        architecture, layout = data.get("architecture"), data.get("layout")
    if architecture not in ARCHITECTURES:
        raise InputError(f"model file names an unknown architecture {architecture!r}; known: "
                         f"{', '.join(ARCHITECTURES)}", path)
    if not isinstance(layout, dict):
        raise InputError("model file has a bad layout field (expected a mapping)", path)
    try:
        if architecture == "fcn8s":
            return FCN8s(width=float(layout["width"]), stem=str(layout.get("stem", "vgg")),
                         centres=bool(layout.get("centres", False)))
        return LiteFCN8s(decoder_channels=int(layout["decoder_channels"]), centres=bool(layout.get("centres", False)))
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise InputError(f"model file has a bad layout field ({type(exc).__name__}: {exc})", path) from None


def load_model(path: str | Path | None = None) -> LoadedModel:
    """Load a fruitapp model file (None = the shipped apple model); anything else is an InputError."""
    path = model_path(path)
    if not path.is_file():
        hint = " (a shipped model is missing from the installation)" if path.parent == WEIGHTS else ""
        raise InputError(f"model file not found{hint}", path)
    # Before torch inflates a record: a 4 MB file whose compressed record declared 1 GiB was unpacked whole.
    check_torch_file(path, lambda why: InputError(f"not a fruitapp model file: {why}", path))
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or damaged files
        raise InputError(f"not a fruitapp model file (torch could not load it safely: {type(exc).__name__})",
                         path) from None
    if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
        raise InputError("not a fruitapp model file (no fruitapp.fcn8s header); train one with `fruitapp train`", path)
    model = _build(data, path)
    state = data.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise InputError("model file's state_dict is not a mapping of tensors", path)
    state = {k: v.float() if v.dtype == torch.float16 else v for k, v in state.items()}
    try:
        model.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise InputError(f"model weights do not fit the {model.architecture} layout "
                         f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})", path) from None
    model.eval()
    try:
        card = json.loads(data.get("card") or "{}")
    except (json.JSONDecodeError, TypeError):
        card = {}
    if not isinstance(card, dict):
        card = {}
    for key in ("threshold", "fruit_radius_px", "centre_threshold", "sequence_fruit_radius_px"):
        value = card.get(key)
        if value is not None and not (isinstance(value, (int, float)) and not isinstance(value, bool)
                                      and 0 <= value < 1e6):
            raise InputError(f"model card's {key} is not a number ({value!r})", path)
    for key in ("threshold", "centre_threshold"):
        if card.get(key) is not None and not 0 < card[key] < 1:
            raise InputError(f"model card's {key} must be in (0, 1), got {card[key]}", path)
    return LoadedModel(model=model, card=card, path=path)


DEFAULT_CENTRE_THRESHOLD = 0.3
"""A centre-map peak above this is a fruit, for a model whose card has no ``centre_threshold``."""
DEFAULT_FRUIT_RADIUS_PX = 14.0
"""The automatic scale's target for a model whose card has none, the shipped one included. Its
validation tile F1 peaks higher (0.804 at 18 px against 0.785 at 14), but counting rendered night
sequences at 14 (0.8x of a 960 px frame, instead of enlarging it 1.33x) kept 53 second
tracks of a fruit instead of 110 (docs/BENCHMARKS.md): near fruit shown large break into pieces."""
SEQUENCE_FRUIT_RADIUS_PX = 16.0
"""The automatic scale's target for a sequence (the scale chosen once from ``SCALE_PROBE_FRAMES``
spread over it), where a model's card has none. Frames from the middle of a pass show the crown's
nearest fruit, whose upper-quartile radius runs above a photo's; at 14 px the corrected counts of
four validation trees per preset (seed 5) were 4% low in day (L1 26) and right at night (L1 13); at
16, L1 9 and 24 (at 15: 22 and 19; probing the first 8 frames instead: 16 and 26). docs/BENCHMARKS.md."""
AUTO_SCALE_STEP = 1.03
"""The search stops when the scale the fruit ask for is within this factor of the current one. With
1.15, one rendered tree stopped at 1.17x where its neighbours went on to 1.33x, and counted 11% low
(docs/BENCHMARKS.md): the count follows the scale, so the search goes close to its fixed point. With
1.05 a rendered tree whose first frames were sky stopped 4.5% below its fixed point, where it counted
147 fruit tracks against 169 at it (``tests/test_scale_decoys.py``). Fruit that ask for a scale past
a limit (``max_side``, the plausible range) go to the limit even from within this factor: a 4-probe
search otherwise stopped a seed-7 day tree at 0.975 where every probe asked for more than 1.0, and
counted 90 fruit against the default's 99 at 1.0 (docs/BENCHMARKS.md)."""
AUTO_SCALE_MIN_BLOBS_PER_IMAGE = 2
"""A fruit-size estimate needs at least max(AUTO_SCALE_MIN_BLOBS, this x the images) blobs: a rendered
tree whose first frames showed a large red tag, and few fruit yet at the search's first small look,
measured the tag as its fruit and shrank its frames to 165x124 px (1 fruit counted of about 220);
with too few blobs the search looks larger first, where the fruit show and outnumber the tag."""
AUTO_SCALE_COLLAPSE = 0.25
"""A candidate scale at which fewer than this share of the blobs of the scale before remain (and
fewer than the minimum) is refused: the fruit vanished there, only large objects are left."""
PLAUSIBLE_FRUIT_RADIUS_M = (0.02, 0.06)
PLAUSIBLE_DISTANCE_M = (0.5, 5.0)
"""Fruit 4-12 cm across, filmed 0.5-5 m away: with the camera's focal length these bound the fruit
radius a frame can show, and so the scales the automatic search may choose."""
AUTO_SCALE_ROUNDS = 6
AUTO_SCALE_START_SIDE = 256
"""The automatic scale's first look: the longer side this long (see ``Segmenter.choose_scale``)."""
NETWORK_STRIDE = 8
"""Network inputs are a multiple of this on each side: blob F1 on validation tiles at 290 px was
0.820 against 0.831-0.841 at 280, 288, 296 and 304 (misaligned skip fusions; docs/BENCHMARKS.md)."""
AUTO_SCALE_MIN_SIDE = 64


SCALE_SAMPLE_IMAGES = 16
"""Images of one size (one camera) that choose their shared inference scale in a folder of photos."""


def spread_sample(items: Sequence[Any], count: int = SCALE_SAMPLE_IMAGES) -> list[Any]:
    """Up to ``count`` of ``items``, evenly spread from the first to the last."""
    picks = np.unique(np.linspace(0, len(items) - 1, min(len(items), count)).round().astype(int))
    return [items[i] for i in picks] if len(items) else []


def plausible_scales(focal_px: float, target_radius: float) -> tuple[float, float]:
    """The scales at which fruit of a plausible size (``PLAUSIBLE_FRUIT_RADIUS_M`` at
    ``PLAUSIBLE_DISTANCE_M``, seen with this focal length) would measure ``target_radius`` pixels."""
    largest = focal_px * PLAUSIBLE_FRUIT_RADIUS_M[1] / PLAUSIBLE_DISTANCE_M[0]
    smallest = focal_px * PLAUSIBLE_FRUIT_RADIUS_M[0] / PLAUSIBLE_DISTANCE_M[1]
    return target_radius / largest, target_radius / smallest


@functools.lru_cache(maxsize=4)
def _model_for_inference(path: str, mtime_ns: int, size: int) -> LoadedModel:
    """A model file loaded once per process and version (a run of many trees pays it once):
    :class:`Segmenter` folds a copy of it, so the cached one is never changed."""
    return load_model(path)


def _network_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """(height, width) of the network's input for ``scale`` x a frame: each side rounded to a multiple
    of ``NETWORK_STRIDE``, so the 1/8 score grid lies on the input's pixels."""
    return tuple(max(NETWORK_STRIDE, round(side * scale / NETWORK_STRIDE) * NETWORK_STRIDE) for side in (height, width))


class Segmenter:
    """Frames in (BGR uint8, any size), fruit probability maps and Detections out.

    Blobs are found at the network's input size and mapped back to the frame, so the blob rules
    (``min_area_px``, ``min_radius_px``) apply at the fruit size the network sees, whatever the
    frame's resolution. That size is chosen per image (``detect``) or once per sequence
    (``set_sequence_scale``) from ``target_radius`` (see :meth:`choose_scale`).
    """

    def __init__(self, model: SegmentationNet, config: SegmentConfig = SegmentConfig(), model_threshold: float = 0.5,
                 model_fruit_radius: float | None = None, model_centre_threshold: float | None = None,
                 model_sequence_radius: float | None = None):
        self.network = Network(model, config.precision, config.threads, config.device)
        self.config = config
        self.threshold = config.threshold if config.threshold is not None else model_threshold
        if config.fruit_by == "centres" and not model.centres:
            raise InputError("segment.fruit_by = centres needs a model with centre heads; this one finds blobs "
                             "(train one with `fruitapp train`, or use fruit_by = auto)")
        self.by_centres = model.centres and config.fruit_by != "blobs"
        """Whether a frame's fruit are the peaks of the centre map (``segment.centres``), not blobs."""
        self.centre_threshold = (config.centre_threshold if config.centre_threshold is not None else
                                 model_centre_threshold if model_centre_threshold is not None else
                                 DEFAULT_CENTRE_THRESHOLD)
        radius = config.fruit_radius_px if config.fruit_radius_px is not None else model_fruit_radius
        self.target_radius: float | None = (DEFAULT_FRUIT_RADIUS_PX if radius is None else radius) or None
        """The automatic scale's target (network pixels) for photos; None: fixed sizes."""
        if config.fruit_radius_px is None and model_sequence_radius is not None:
            radius = model_sequence_radius  # chosen on the counts of validation orchards, not on photos
        self.sequence_target_radius: float | None = (SEQUENCE_FRUIT_RADIUS_PX if radius is None else radius) or None
        """The same for a sequence (:meth:`set_sequence_scale`)."""
        self.sequence_scale: float | None = None
        """Set by :meth:`set_sequence_scale`: every frame then runs at this scale."""
        self._observing = False  # within set_sequence_scale, int8: the looks calibrate the network

    @classmethod
    def from_config(cls, config: SegmentConfig) -> Segmenter:
        path = model_path(config.model)
        stat = path.stat() if path.is_file() else None
        loaded = _model_for_inference(str(path), stat.st_mtime_ns if stat else 0, stat.st_size if stat else 0)
        return cls(loaded.model, config, model_threshold=float(loaded.card.get("threshold", 0.5)),
                   model_fruit_radius=loaded.card.get("fruit_radius_px"),
                   model_centre_threshold=loaded.card.get("centre_threshold"),
                   model_sequence_radius=loaded.card.get("sequence_fruit_radius_px"))

    def size_scale(self, height: int, width: int) -> float:
        """The scale from ``max_side`` / ``min_side`` alone."""
        longest = max(height, width)
        if self.config.max_side and longest > self.config.max_side:
            return self.config.max_side / longest
        target = min(self.config.min_side, self.config.max_side) if self.config.max_side else self.config.min_side
        if target and longest < target:
            return target / longest
        return 1.0

    def _scale_limits(self, height: int, width: int) -> tuple[float, float]:
        longest = max(height, width)
        upper = self.config.max_side / longest if self.config.max_side else float("inf")
        return min(1.0, AUTO_SCALE_MIN_SIDE / longest), upper

    def choose_scale(self, images: Sequence[np.ndarray], focal_px: float | None = None,
                     target: float | None = None) -> tuple[float, list[Detections]]:
        """The inference scale for images of one size, and their detections at it.

        Without ``target_radius`` (``segment.fruit_radius_px = 0``): the ``max_side``/``min_side``
        size. With it, the scale at which the blobs' upper-quartile radius (:func:`upper_quartile_radius`)
        measures ``target_radius`` network pixels, the fruit size the model detects best. The search
        starts small (longer side ``AUTO_SCALE_START_SIDE``) and doubles until enough blobs show
        (``AUTO_SCALE_MIN_BLOBS_PER_IMAGE``: one large decoy is not a fruit size), then moves to the
        scale the measure asks for, at most ``AUTO_SCALE_ROUNDS`` times, refusing a scale at which
        the blobs collapse (``AUTO_SCALE_COLLAPSE``). With ``scale_search_frames`` set and more images
        than that, the search runs on that many first, then goes on from their scale with all of
        them, so the scale still stops where all agree; no image runs twice at one scale. Starting
        small matters: a network shown fruit far above its size breaks them into fruit-sized pieces,
        whose measure then barely changes with the scale, so a search from above stops short; fruit
        shown small stay whole, and their measure follows the scale. The scale stays within
        ``AUTO_SCALE_MIN_SIDE`` .. ``max_side`` (speed) and, given the camera's ``focal_px``, within
        :func:`plausible_scales`. Without enough fruit at any scale, the ``max_side`` / ``min_side`` size.
        """
        if not images:
            raise ValueError("choose_scale needs at least one image")
        height, width = images[0].shape[:2]
        target = self.target_radius if target is None else target
        fixed = self.size_scale(height, width)
        if target is None:
            return fixed, [self._detect_at(image, fixed) for image in images]
        lower, upper = self._scale_limits(height, width)
        if focal_px:
            low, high = plausible_scales(focal_px, target)
            lower, upper = max(lower, min(low, upper)), max(min(upper, high), lower)
        found: dict[tuple[int, float], Detections] = {}

        def look(picks: Sequence[int], at: float) -> tuple[list[Detections], float | None, int]:
            for i in picks:
                if (i, at) not in found:
                    found[i, at] = self._detect_at(images[i], at)
            detections = [found[i, at] for i in picks]
            need = max(AUTO_SCALE_MIN_BLOBS, AUTO_SCALE_MIN_BLOBS_PER_IMAGE * len(picks))
            return detections, upper_quartile_radius(detections, need), sum(len(d) for d in detections)

        def search(picks: Sequence[int], scale: float) -> tuple[float, list[Detections]] | None:
            detections, radius, blobs = look(picks, scale)
            while radius is None and scale < upper:
                scale = min(2 * scale, upper)
                detections, radius, blobs = look(picks, scale)
            if radius is None:
                return None
            for _ in range(AUTO_SCALE_ROUNDS):
                wanted = float(np.clip(target / radius, lower, upper))
                past_limit = wanted != scale and wanted in (lower, upper)
                if max(wanted / scale, scale / wanted) < AUTO_SCALE_STEP and not past_limit:
                    break
                more, more_radius, more_blobs = look(picks, wanted)
                if more_blobs < AUTO_SCALE_COLLAPSE * blobs and more_radius is None:
                    break  # the fruit vanished at the smaller scale: keep the one they showed at
                scale, detections, radius, blobs = wanted, more, more_radius, more_blobs
                if radius is None:
                    break
            return scale, detections

        every = range(len(images))
        scale = float(np.clip(AUTO_SCALE_START_SIDE / max(height, width), lower, upper))
        few = spread_sample(every, self.config.scale_search_frames or len(images))
        if len(few) < len(images):
            first = search(few, scale)
            scale = first[0] if first is not None else scale
        chosen = search(every, scale)
        if chosen is None:
            return fixed, look(every, fixed)[0]
        return chosen

    def set_sequence_scale(self, images: Sequence[np.ndarray], focal_px: float | None = None) -> tuple[float, list[Detections]]:
        """Choose one scale for a whole sequence from some of its frames (:meth:`choose_scale`);
        later :meth:`detect` calls use it, so a fruit keeps one blob scale along its track. With int8
        precision, the search runs in float32 with observers, and ``images`` at the chosen scale
        calibrate the int8 network those calls run (:class:`~.network.Network`)."""
        self.sequence_scale = None
        self._observing = self.network.precision == "int8"
        try:
            if self.sequence_target_radius is None:
                scale, detections = self.choose_scale(images, focal_px)
            else:
                scale, detections = self.choose_scale(images, focal_px, target=self.sequence_target_radius)
        finally:
            self._observing = False
        self.sequence_scale = scale
        if self.network.precision == "int8":
            height, width = _network_size(*images[0].shape[:2], scale)
            self.network.finish_calibration((height, width))
        return scale, detections

    def input_plan(self, height: int, width: int, scale: float) -> tuple[tuple[int, int], int]:
        """The network input's (width, height) for ``scale`` x a frame (:func:`_network_size`), and the
        OpenCV interpolation that makes it: two scales with one plan give the network the same input."""
        # Pixel areas where a shrink would alias; bilinear, 5x faster, where it would not (see the config).
        by_area = scale < 0.5 or (scale < 1 and not self.config.linear_shrink)
        return _network_size(height, width, scale)[::-1], cv2.INTER_AREA if by_area else cv2.INTER_LINEAR

    def _resized(self, image_bgr: np.ndarray, scale: float) -> np.ndarray:
        """The network's input: ``scale`` x the image (:meth:`input_plan`)."""
        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
            raise ValueError(f"expected an (H, W, 3) BGR image, got shape {image_bgr.shape}")
        height, width = image_bgr.shape[:2]
        size, interpolation = self.input_plan(height, width, scale)
        if size == (width, height):
            return np.ascontiguousarray(image_bgr)
        return np.ascontiguousarray(cv2.resize(image_bgr, size, interpolation=interpolation))

    def probability(self, image_bgr: np.ndarray) -> np.ndarray:
        """``(H, W)`` float32 fruit probability, at the frame's own size (``max_side``/``min_side`` scale)."""
        height, width = image_bgr.shape[:2]
        return self.network.probability(self._resized(image_bgr, self.size_scale(height, width)), (height, width))

    def fruit_in(self, probability: np.ndarray, heads: np.ndarray | None) -> Detections:
        """A network input's fruit, in its pixels: the centre map's peaks (:attr:`by_centres`), else the
        probability's blobs."""
        if self.by_centres and heads is not None:
            fruit = fruit_from_centres(heads[0], heads[1], self.centre_threshold,
                                       min_radius_px=float(np.sqrt(self.config.min_area_px / np.pi)))
            if not self.config.centre_blobs:
                return fruit
            blobs = blobs_from_probability(probability, threshold=self.threshold, min_area_px=self.config.min_area_px)
            return with_uncovered_blobs(fruit, blobs)
        return blobs_from_probability(probability, threshold=self.threshold, min_area_px=self.config.min_area_px,
                                      split_touching=self.config.split_touching, min_radius_px=self.config.min_radius_px)

    def _detect_at(self, image_bgr: np.ndarray, scale: float, int8: bool = False) -> Detections:
        small = self._resized(image_bgr, scale)
        prob, heads = self.network.maps(small, small.shape[:2], int8=int8, observe=self._observing)
        height, width = image_bgr.shape[:2]
        return self.fruit_in(prob, heads).rescaled(width / small.shape[1], height / small.shape[0], (width, height))

    def detect(self, image_bgr: np.ndarray, scale: float | None = None) -> Detections:
        """Fruit blobs in the frame's pixels, at ``scale`` (network input / frame size) when given,
        else at the sequence's scale when one is set, else at a scale chosen for this image alone."""
        if scale is None and self.sequence_scale is not None:
            return self._detect_at(image_bgr, self.sequence_scale, int8=True)
        if scale is not None:
            return self._detect_at(image_bgr, scale)
        return self.choose_scale([image_bgr])[1][0]
