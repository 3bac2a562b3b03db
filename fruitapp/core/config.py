"""Pipeline configuration: one frozen dataclass per stage inside one :class:`PipelineConfig`.

Configs are plain values: change one with :func:`dataclasses.replace`, save with
:meth:`PipelineConfig.to_json`, load with :meth:`PipelineConfig.from_json` (unknown keys and wrong
types are rejected with a :class:`~fruitapp.core.errors.ConfigError` naming the key). Named presets
live in :data:`PRESETS`.

Which section a stage reads decides when its cached output is reused: changing a ``correct``
threshold never re-runs segmentation, tracking or SfM (see :mod:`fruitapp.run.runfolder`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from .atomic import atomic_write_text
from .errors import ConfigError
from .files import read_text
from .schema import load

if typing.TYPE_CHECKING:
    from .types import SequenceTracks

DepthRule = Literal["paper", "near_cluster"]


def _check(ok: bool, key: str, message: str) -> None:
    if not ok:
        raise ConfigError(f"{key}: {message}")


@dataclass(frozen=True)
class InputConfig:
    """How frames are read from a sequence."""

    frame_step: int = 1
    """Use every n-th frame (1 = all). Applies to image folders and videos alike."""

    def __post_init__(self) -> None:
        _check(self.frame_step >= 1, "input.frame_step", f"must be >= 1, got {self.frame_step}")


FRUIT_BY = ("auto", "centres", "blobs")
DEVICES = ("cpu", "cuda", "auto")


@dataclass(frozen=True)
class SegmentConfig:
    """Fruit segmentation (FCN) and blob extraction."""

    model: str | None = None
    """Path of a model file from ``fruitapp train``, or a shipped model's name: "fast" (the default,
    trained from scratch on red apples), "accurate" (the pretrained EfficientNet-Lite0 encoder, trained on
    red and green apples: better on near, partly hidden and green fruit, a third of the speed) or
    "apples" (the fast network trained on red and green apples); None = "fast"."""
    threshold: float | None = None
    """Fruit probability above which a pixel is fruit; None = the model's own, calibrated on its
    validation trees when it was trained (0.5 for a model without one)."""
    fruit_by: str = "auto"
    """How a frame's fruit are read from the network: "centres" (its centre map's peaks, each with its
    radius, ``segment.centres``), "blobs" (the paper's: the probability thresholded, touching blobs
    split by the distance transform) or "auto" (centres where the model has the heads)."""
    centre_threshold: float | None = None
    """With centres: a centre-map peak above this is a fruit; None = the model's own (calibrated), 0.3."""
    centre_blobs: bool = True
    """With centres: a blob whose centre no found fruit's circle covers is a fruit too (one the heads missed)."""
    device: str = "cpu"
    """Where the network runs: "cpu", "cuda" (a CUDA build of torch) or "auto" (CUDA if torch sees one)."""
    min_area_px: int = 20
    """Blobs (or centres' circles) under this many pixels at the network's input size are dropped."""
    split_touching: bool = True
    """Split touching fruit (distance-transform seeds + watershed); on by default because it
    raised blob F1 at frame scale from 0.64 to 0.73 on validation apple trees (docs/BENCHMARKS.md)."""
    min_radius_px: float = 5.0
    """With split_touching: the smallest fruit radius, in network-input pixels, that gets its own seed."""
    fruit_radius_px: float | None = None
    """Automatic inference scale: each image (``fruitapp detect``) or each sequence (from its first
    frames) is resized so that its fruit blobs' upper-quartile radius is about this many pixels, the
    fruit size the model detects best. A 640 px tile of close-up apples is shrunk, a frame of small
    far fruit enlarged (up to max_side). None = the model's own (calibrated on its validation trees
    when it was trained, 14 for a model without one); 0 = off: the fixed max_side / min_side sizes."""
    max_side: int = 1280
    """The network's input is at most this long (longer side; 0 = no limit): a speed limit, also
    for the automatic scale. Larger frames are shrunk."""
    min_side: int = 1280
    """Smaller frames are first enlarged so their longer side is this (0 = never), capped by
    max_side; with fruit_radius_px the automatic scale starts from this size."""
    threads: int = 2
    """Torch intra-op threads for inference."""
    precision: str = "auto"
    """Network arithmetic: "float32", "bfloat16", "int8", "auto" (bfloat16 where the CPU has
    native bfloat16 instructions, e.g. AVX-512 BF16: about 2x faster at the same blob F1, see
    docs/BENCHMARKS.md; float32 elsewhere) or "fastest" (``realtime`` sets it: bfloat16 where it is
    native, int8 elsewhere). "int8": a sequence's frames run through an 8-bit network calibrated on
    its scale probes (the search's own looks), about 2x faster than float32 on an AVX2 CPU; photos
    and the scale search stay float32 (``segment.network``)."""
    scale_search_frames: int = 0
    """The automatic scale's search on this many of the images choosing it (spread among them), then
    all of them go on from its scale (``Segmenter.choose_scale``): 0.6-2.6 s a tree of looks become
    0.15-0.9 s, the scale stopping where all agree but perhaps elsewhere within the search's 3%
    (``AUTO_SCALE_STEP``).
    0 = every image at every look (the default, whose counts are recorded; ``realtime`` uses 4: a
    seed-52 day tree's scale then landed at 1.0 instead of 0.985, and its count at 59 instead of 76)."""
    linear_shrink: bool = False
    """Shrink a frame by less than 2x for the network bilinearly instead of by pixel areas: a
    1280x960 frame at 0.975x took 2.8 ms instead of 15.5, its pixels within 2 grey levels of the
    areas' (at 0.6x, 0.7% of them differ by more than 8; bench/bench_frame_costs.py). Off by
    default, whose counts are recorded; ``realtime`` sets it."""

    def __post_init__(self) -> None:
        _check(self.precision in ("auto", "float32", "bfloat16", "int8", "fastest"), "segment.precision",
               f'must be "auto", "float32", "bfloat16", "int8" or "fastest", got {self.precision!r}')
        _check(self.threshold is None or 0.0 < self.threshold < 1.0, "segment.threshold",
               f"must be in (0, 1) or null (the model's own), got {self.threshold}")
        _check(self.min_area_px >= 0, "segment.min_area_px", f"must be >= 0, got {self.min_area_px}")
        _check(self.fruit_by in FRUIT_BY, "segment.fruit_by", f"must be one of {', '.join(FRUIT_BY)}, got {self.fruit_by!r}")
        _check(self.centre_threshold is None or 0.0 < self.centre_threshold < 1.0, "segment.centre_threshold",
               f"must be in (0, 1) or null (the model's own), got {self.centre_threshold}")
        _check(self.device in DEVICES, "segment.device", f"must be one of {', '.join(DEVICES)}, got {self.device!r}")
        _check(self.max_side >= 0, "segment.max_side", f"must be >= 0, got {self.max_side}")
        _check(self.min_side >= 0, "segment.min_side", f"must be >= 0, got {self.min_side}")
        _check(self.min_radius_px > 0, "segment.min_radius_px", f"must be > 0, got {self.min_radius_px}")
        _check(self.fruit_radius_px is None or self.fruit_radius_px >= 0, "segment.fruit_radius_px",
               f"must be >= 0 (0: fixed sizes) or null (the model's own), got {self.fruit_radius_px}")
        _check(self.threads >= 1, "segment.threads", f"must be >= 1, got {self.threads}")
        _check(self.scale_search_frames >= 0, "segment.scale_search_frames",
               f"must be >= 0 (0 = every image at every look), got {self.scale_search_frames}")


TRACK_METHODS = ("paper", "bytetrack")
"""The trackers ``TrackConfig.method`` chooses from (track/methods.py has one for each)."""


@dataclass(frozen=True)
class TrackConfig:
    """KLT optical flow + Kalman filter + Hungarian assignment (paper, "Tracking between frames")."""

    klt_window: int = 21
    """Side of the KLT search window in pixels."""
    klt_levels: int = 3
    """Pyramid levels of the KLT tracker."""
    q_along: float = 4.0
    """Process noise variance along the camera motion direction (pixels^2); the paper makes it larger."""
    q_across: float = 1.0
    """Process noise variance across the camera motion direction (pixels^2)."""
    r_position: float = 4.0
    """Measurement noise variance of the flow-predicted position (pixels^2)."""
    r_velocity: float = 1.0
    """Measurement noise variance of the mean-flow velocity (pixels^2 / frame^2)."""
    max_cost: float = 1.5
    """Assignments costing more than this are refused (gating); 1 + (distance^2 / area-sum) <= max_cost."""
    max_missed: int = 0
    """Frames a track may go unmatched (carried on by its Kalman prediction) before it is lost.
    0 = the paper: a track is lost at its first missed detection."""
    method: str = "paper"
    """The tracker: "paper" (KLT + Kalman + Hungarian with the paper's cost; every field above) or
    "bytetrack" (the ``trackers`` package's ByteTrack on the same detections, which reads none of
    them: track/bytetrack.py)."""

    def __post_init__(self) -> None:
        _check(self.method in TRACK_METHODS, "track.method", f"must be one of {', '.join(TRACK_METHODS)}, got {self.method!r}")
        _check(self.klt_window >= 3 and self.klt_window % 2 == 1, "track.klt_window",
               f"must be an odd number >= 3, got {self.klt_window}")
        _check(self.klt_levels >= 0, "track.klt_levels", f"must be >= 0, got {self.klt_levels}")
        _check(self.max_missed >= 0, "track.max_missed", f"must be >= 0, got {self.max_missed}")
        for key in ("q_along", "q_across", "r_position", "r_velocity", "max_cost"):
            value = getattr(self, key)
            _check(value > 0, f"track.{key}", f"must be > 0, got {value}")


@dataclass(frozen=True)
class FruitConfig:
    """Tracking in 3D (sfm/aided.py): each placed fruit's landmark projected into the frames of the
    SfM model and offered to the assignment beside the 2D tracks, once the poses exist."""

    landmark_aid: bool = True
    """Run the landmark-aided pass; off: the 2D tracks are counted as they are."""
    reach: float = 0.8
    """A detection is a landmark's when its centre lies within this many projected radii of it."""
    gap: int = 8
    """Frames before and after a fruit's tracks where its landmark is still looked for."""
    min_seen: int = 4
    """Frames a track needs to carry its landmark into other frames (shorter ones scatter in depth)."""
    max_error: float = 0.5
    """A landmark is carried only when it projects within this many radii of its own track's blobs
    (median over their frames): a track that switched fruit has no single point."""
    count_bridged: bool = False
    """Frames a placed fruit was predicted in, between frames it was seen in, count towards its age."""
    outside: float = 3.0
    """A blob seen in a frame beside a carried fruit, its centre farther than this many projected radii
    from the fruit's, is never a piece of it (the count never joins their tracks); 0 = the image decides."""

    def __post_init__(self) -> None:
        for key in ("reach", "max_error"):
            _check(getattr(self, key) > 0, f"fruit.{key}", f"must be > 0, got {getattr(self, key)}")
        for key in ("gap", "min_seen", "outside"):
            _check(getattr(self, key) >= 0, f"fruit.{key}", f"must be >= 0, got {getattr(self, key)}")


@dataclass(frozen=True)
class SfmConfig:
    """Structure from motion on fruit-focused images (paper, "3D Fruit Localization")."""

    enabled: bool = True
    """False skips SfM: every tree keeps its uncorrected count (a quick first look at a block)."""
    fruit_focused: bool = True
    """Mask everything but the fruit boxes before SIFT, as the paper does."""
    margin_px: int = 25
    """Margin added to each side of a fruit box in the fruit-focused image."""
    blur_px: int = 5
    """Side of the average-blur window applied along the edge of the kept regions."""
    min_fruit_features: int = 200
    """Below this many SIFT features per image near fruit, fall back to whole images."""
    whole_image_features: int = 1024
    """SIFT features kept per whole image (the fallback): as many as a fruit-focused image has, so the
    retry costs about what the first try did; 4096 (COLMAP's usual 8192 halved) made it cost 2.4x,
    matching and mapping four times the points (docs/BENCHMARKS.md)."""
    min_registered_fraction: float = 0.8
    """When fruit-focused SfM registers fewer frames than this share (frames at the ends of a pass
    show few fruit), whole images of its unregistered ends are reconstructed and merged into it;
    only if that still falls short is the whole pass tried on whole images (the model registering
    more frames kept). Night blocks: 7.9 frames/s against 6.6 (docs/BENCHMARKS.md)."""
    max_image_side: int = 1024
    """SIFT runs on images resized to at most this side. 1024 with an overlap of 6 ran 17% faster than
    1600 and 10 on a 60-frame 1280x960 tree, with the same landmark accuracy (docs/BENCHMARKS.md)."""
    sequential_overlap: int = 6
    """Sequential matching: each frame is matched with this many following frames."""
    chunk_frames: int = 100
    """A longer sequence (a row) is reconstructed in chunks of this many frames, overlapping by
    ``chunk_overlap``, merged into one frame by the poses of the frames they share: incremental
    mapping slows faster than linearly with the frames, and a chunk that fails loses only its stretch."""
    chunk_overlap: int = 20
    keyframe_parallax: float = 0.0
    """SfM on keyframes only: a new keyframe each time the tracked fruit have moved this share of the
    image width; the frames between get interpolated poses (``sfm/keyframes.py``). 0 = every frame."""
    features: Literal["sift", "klt"] = "sift"
    """How the keyframes are matched. ``sift``: the paper's SIFT features on the fruit-focused images,
    matched sequentially. ``klt``: corners near the fruit followed frame to frame by KLT, a keyframe
    matching another on the points followed between them (``sfm/klt.py``), SIFT where too few frames
    register. SfM then takes about half the time, which pays where SfM, not segmentation, holds a
    count up (night trees: 7.9 frames/s against 5.9 with keyframes), but the fruit landed 1.05-2.8x
    further from the truth, so no preset uses it (docs/BENCHMARKS.md, "Real time")."""
    klt_points: int = 800
    """``klt``: corners kept alive per frame (refilled when 40% are lost)."""
    sift_first_octave: int | None = None
    """SIFT's first octave; None = 0 for images of at least 720 px on their longer side (as SIFT
    sees them, after max_image_side), else COLMAP's -1. -1 doubles every image first: 0 ran 3x faster
    on a 60-frame 1280x960 tree (17 s against 51 s), registered all frames as well and placed the fruit
    at least as accurately, but on 400x300 frames it found too few features to register half of them
    (docs/BENCHMARKS.md)."""

    def __post_init__(self) -> None:
        _check(self.margin_px >= 0, "sfm.margin_px", f"must be >= 0, got {self.margin_px}")
        _check(self.blur_px >= 1 and self.blur_px % 2 == 1, "sfm.blur_px",
               f"must be an odd number >= 1, got {self.blur_px}")
        _check(self.min_fruit_features >= 0, "sfm.min_fruit_features", f"must be >= 0, got {self.min_fruit_features}")
        _check(self.whole_image_features >= 64, "sfm.whole_image_features",
               f"must be >= 64, got {self.whole_image_features}")
        _check(self.klt_points >= 50, "sfm.klt_points", f"must be >= 50, got {self.klt_points}")
        _check(self.max_image_side >= 64, "sfm.max_image_side", f"must be >= 64, got {self.max_image_side}")
        _check(0 <= self.min_registered_fraction <= 1, "sfm.min_registered_fraction",
               f"must be in [0, 1], got {self.min_registered_fraction}")
        _check(self.sift_first_octave is None or -1 <= self.sift_first_octave <= 3, "sfm.sift_first_octave",
               f"must be in -1..3 or null (by image size), got {self.sift_first_octave}")
        _check(self.sequential_overlap >= 1, "sfm.sequential_overlap", f"must be >= 1, got {self.sequential_overlap}")
        _check(self.chunk_frames >= 10, "sfm.chunk_frames", f"must be >= 10, got {self.chunk_frames}")
        _check(0 <= self.keyframe_parallax <= 0.5, "sfm.keyframe_parallax",
               f"must be in [0, 0.5] (a share of the image width), got {self.keyframe_parallax}")
        _check(3 <= self.chunk_overlap <= self.chunk_frames // 2, "sfm.chunk_overlap",
               f"must be 3 to half of chunk_frames ({self.chunk_frames // 2}), got {self.chunk_overlap}")


PAPER_TRACK_AGE_FRACTION = 1 / 3
"""The paper's automatic track-age threshold: a third of the frames a fruit stays in view."""


@dataclass(frozen=True)
class CorrectConfig:
    """Counting and count correction: cheap, applied from cache on every re-count.

    The track-age threshold lives here, not in :class:`TrackConfig`, so that changing it re-counts
    from the cached tracks instead of re-tracking.
    """

    track_age: int | None = None
    """A lost track is counted if its age reaches this; None = auto: ``track_age_fraction`` of the
    number of frames a fruit stays in view."""
    track_age_fraction: float = 0.1
    """The auto threshold's share of the frames in view. The paper uses ``PAPER_TRACK_AGE_FRACTION``; with the 3D correction
    behind it, 1/10 counted best on rendered day and night orchards (docs/BENCHMARKS.md), because fruit
    behind leaves are seen in short stretches: a lower bar counts them, and the correction then
    drops the row behind and the doubles that a lower bar lets in."""
    size_min: float = 0.4
    """Landmarks smaller than this times the mean relative size are rejected (size_small). The paper's
    0.5 rejects fruit seen only partly, in a few frames (a fruit seen in 3-4 frames shows a median 0.7
    of its size); 0.4 made the fewest per-fruit errors on rendered validation orchards, now that the
    pieces it used to drop are joined to their fruit instead (docs/BENCHMARKS.md)."""
    size_max: float = 4.0
    """Landmarks larger than this times the mean relative size are rejected (size_large)."""
    depth_factor: float = 1.5
    """Landmarks deeper than this times the reference depth are rejected as the row behind (depth)."""
    depth_rule: DepthRule = "near_cluster"
    """Reference depth: "paper" = mean depth of all fruit; "near_cluster" = robust, the near row's."""
    duplicate_distance: float = 1.0
    """Two tracks whose 3D centres are closer than this times their mean radius are one fruit."""
    duplicate_reprojection: float = 0.35
    """Two tracks never seen in one frame are also one fruit when their blob centres, triangulated
    together as one point, reproject within this many blob radii (median over their frames); 0 = off.
    Chosen on rendered validation orchards with the per-fruit error breakdown (docs/BENCHMARKS.md)."""
    merge_tracks: bool = True
    """Count fruit, not tracks (count.fruits): every track, however short, joined with the other tracks
    of its fruit (pieces seen together, the fruit lost and found again, by the two duplicate rules
    above), and a fruit counted when its tracks together were seen long enough. False: the paper's
    count of tracks, with the duplicate rules among the counted ones."""
    refind_gap: int = 6
    """A track that starts at most this many frames after another ended, where that one's fruit would be
    by then, is the fruit found again (with ``merge_tracks``); 0 = off."""
    refind_reach: float = 1.5
    """How near (x the fruit's radius in the image) the new track must start to where the lost one's fruit
    would be."""
    together_extent: float = 1.4
    """Two tracks seen in the same frames are pieces of one fruit when, in every frame they share, the
    box around both is at most this many times the fruit's size (its tracks' typical box side); 0 = off.
    The pieces' own boxes understate the fruit they are cut from, so the bar sits above 1; 1.4 made the
    fewest per-fruit mistakes on rendered validation orchards (docs/BENCHMARKS.md)."""

    separate_distance: float = 0.0
    """Two groups of tracks placed in 3D farther apart than this x their two radii are two fruit, whatever
    the image says; 0 = off: the pieces' own landmarks scatter too far (validation, 1-3: day 130-138 and
    night 22-31 mistakes against 115 and 19, the pieces of a fruit kept apart; docs/BENCHMARKS.md)."""

    def __post_init__(self) -> None:
        _check(self.separate_distance >= 0, "correct.separate_distance", f"must be >= 0, got {self.separate_distance}")
        _check(self.track_age is None or self.track_age >= 1, "correct.track_age",
               f"must be >= 1 or null (auto), got {self.track_age}")
        _check(0 < self.track_age_fraction <= 1, "correct.track_age_fraction",
               f"must be in (0, 1], got {self.track_age_fraction}")
        _check(self.size_min >= 0, "correct.size_min", f"must be >= 0, got {self.size_min}")
        _check(self.size_max > self.size_min, "correct.size_max",
               f"must be greater than size_min ({self.size_min}), got {self.size_max}")
        _check(self.depth_factor > 0, "correct.depth_factor", f"must be > 0, got {self.depth_factor}")
        _check(self.duplicate_distance >= 0, "correct.duplicate_distance",
               f"must be >= 0, got {self.duplicate_distance}")
        _check(self.duplicate_reprojection >= 0, "correct.duplicate_reprojection",
               f"must be >= 0, got {self.duplicate_reprojection}")

    def min_age(self, tracks: SequenceTracks) -> int:
        """The track-age threshold for ``tracks``: ``track_age``, or the automatic one."""
        return self.track_age if self.track_age is not None else tracks.auto_min_age(self.track_age_fraction)


@dataclass(frozen=True)
class HarvestConfig:
    """Fruit size in millimetres and yield in kilograms: applied from cache like ``correct``.

    The 3D model has no unit. One of two things gives it one: the mean diameter of a caliper sample
    (``fruit_diameter_mm`` here for the whole dataset, or ``calipers.csv`` in the dataset folder
    per tree, which wins), or the camera's distance to the canopy (``camera_distance_m``). Without
    either, sizes stay relative and no yield is given.
    """

    fruit_diameter_mm: float | None = None
    """Mean diameter of the fruit measured by caliper, for every tree without its own calipers.csv rows."""
    camera_distance_m: float | None = None
    """The camera's typical distance to the canopy it films (used when no caliper mean is known)."""
    density_g_cm3: float = 0.85
    """Fruit density; mass = density x the sphere of the fruit's diameter (apples 0.8-0.9, pears ~1.0)."""
    class_width_mm: float = 5.0
    """Width of the calibre classes of the size distribution."""
    diameter_cv: float = 0.08
    """The crop's coefficient of variation of fruit diameter, used when no caliper sample of 5 or more
    fruit gives the real spread (apples and pears typically 0.06-0.10)."""

    def __post_init__(self) -> None:
        for key in ("fruit_diameter_mm", "camera_distance_m"):
            value = getattr(self, key)
            _check(value is None or (0 < value < 1e4 and value == value), f"harvest.{key}",
                   f"must be a positive number or null, got {value}")
        _check(0.1 <= self.density_g_cm3 <= 3 and self.density_g_cm3 == self.density_g_cm3, "harvest.density_g_cm3",
               f"must be between 0.1 and 3, got {self.density_g_cm3}")
        _check(0.5 <= self.class_width_mm <= 100 and self.class_width_mm == self.class_width_mm,
               "harvest.class_width_mm", f"must be between 0.5 and 100, got {self.class_width_mm}")
        _check(0 <= self.diameter_cv <= 1 and self.diameter_cv == self.diameter_cv, "harvest.diameter_cv",
               f"must be between 0 and 1, got {self.diameter_cv}")

    @property
    def has_scale(self) -> bool:
        return self.fruit_diameter_mm is not None or self.camera_distance_m is not None


@dataclass(frozen=True)
class PipelineConfig:
    """Everything a run depends on, one section per stage."""

    input: InputConfig = field(default_factory=InputConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    sfm: SfmConfig = field(default_factory=SfmConfig)
    fruit: FruitConfig = field(default_factory=FruitConfig)
    correct: CorrectConfig = field(default_factory=CorrectConfig)
    harvest: HarvestConfig = field(default_factory=HarvestConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self, path: str | Path | None = None) -> str:
        """The config as JSON text; also written (atomically) to ``path`` when given."""
        text = json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"
        if path is not None:
            atomic_write_text(Path(path), text)
        return text

    @classmethod
    def from_dict(cls, data: Any) -> PipelineConfig:
        return load(cls, data)

    @classmethod
    def from_json(cls, source: str | Path) -> PipelineConfig:
        """Load from a JSON file path or a JSON string; missing keys take their defaults."""
        text, where = str(source), "config"
        if not text.lstrip().startswith("{"):
            path = Path(source)
            where = str(path)
            text = read_text(path, lambda why: ConfigError(f"{path}: cannot read config ({why})"), limit=1 << 20)
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{where}: not valid JSON (line {exc.lineno}: {exc.msg})") from exc
        except RecursionError:
            raise ConfigError(f"{where}: not valid JSON (nested too deeply)") from None
        return cls.from_dict(data)

    def fingerprint(self, *sections: str) -> str:
        """A short hash of the named sections (all when none named), for stage caching."""
        data = self.to_dict()
        chosen = {name: data[name] for name in (sections or data)}
        blob = json.dumps(chosen, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


PRESETS: dict[str, PipelineConfig] = {
    # fruitapp's defaults, chosen on rendered validation orchards (docs/BENCHMARKS.md). From the paper:
    # the largest size (4 x the mean size) and the depth factor (1.5); our own: the smallest size 0.4
    # (the paper's is 0.5), the near-cluster reference depth, the track-age share of 0.1 (the paper's
    # is 1/3), fruit counted, not tracks, and the duplicate rules.
    "default": PipelineConfig(),
    # The paper's counting rules as written: a third of the frames in view, the mean depth of all fruit,
    # the size rule 0.5-4, tracks counted (not fruit).
    "paper": PipelineConfig(correct=CorrectConfig(track_age_fraction=PAPER_TRACK_AGE_FRACTION, depth_rule="paper",
                                                  size_min=0.5, merge_tracks=False)),
    # A quick look at a block: every second frame, the network's input at most 960 px (the SfM
    # settings are the defaults: they are already the fast ones, docs/BENCHMARKS.md).
    "fast": PipelineConfig(
        input=InputConfig(frame_step=2),
        segment=SegmentConfig(max_side=960),
    ),
    # Counting as fast as the camera films: SfM on keyframes (a new one each time the fruit moved 5%
    # of the width), the frames between registered to them (sfm/register.py), the network in native
    # bfloat16 or else int8 ("fastest", segment.network), the inference scale searched on 4 probe
    # frames first, frames shrunk by less than 2x bilinearly. The 4-probe search can stop elsewhere
    # within its 3% (a seed-52 day tree at 1.0 instead of 0.985: 59 fruit instead of 76; not at a
    # limit the fruit ask past, which it goes to, docs/BENCHMARKS.md), but
    # searching every probe was 10-25% slower and moved the 8 test orchards' totals as far (2.9%
    # against 3.2% on average). The parallax chosen among 0.03-0.05 on rendered
    # orchards (seed 52): 0.05 was the fastest and moved the counts no further than 0.03 ("Real
    # time"). Keyframes matched on KLT points (sfm.features = "klt") are not part of it: with int8
    # they made day trees 27-33% faster, but moved the counts further and placed the fruit less
    # accurately (docs/BENCHMARKS.md).
    "realtime": PipelineConfig(segment=SegmentConfig(scale_search_frames=4, linear_shrink=True, precision="fastest"),
                               sfm=SfmConfig(keyframe_parallax=0.05)),
}


def preset(name: str) -> PipelineConfig:
    """The named preset; the error lists the known names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; known presets: {', '.join(sorted(PRESETS))}") from None
