"""The small typed data model that flows between the stages.

Arrays are parallel: row ``i`` of every array of a :class:`Detections` or :class:`Landmarks`
describes the same fruit. Shapes are checked in ``__post_init__``, so a malformed object fails where
it is made, not three stages later. Pixel coordinates are ``x`` = column, ``y`` = row, origin at the
top-left pixel corner; boxes are ``[x1, y1, x2, y2]``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError


def _as_array(value: Any, dtype: Any, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    given = np.asarray(value)
    if np.issubdtype(np.dtype(dtype), np.integer) and np.issubdtype(given.dtype, np.floating) \
            and not np.isfinite(given).all():
        raise ValueError(f"{name} holds a number that is not finite")  # a cast would make garbage of it
    array = given.astype(dtype, copy=False)
    if array.ndim != len(shape) or any(want is not None and got != want for got, want in zip(array.shape, shape)):
        dims = ", ".join("n" if s is None else str(s) for s in shape)
        raise ValueError(f"{name} must have shape ({dims}), got {array.shape}")
    return array


# --------------------------------------------------------------------------------------------------
# Camera


@dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera as in ``camera.json`` (COLMAP's PINHOLE model), pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    model: str = "PINHOLE"

    def __post_init__(self) -> None:
        if self.model != "PINHOLE":
            raise ValueError(f"model must be 'PINHOLE', got {self.model!r}")
        for name in ("width", "height", "fx", "fy"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name, limit in (("cx", self.width), ("cy", self.height)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0 <= value <= limit):
                raise ValueError(f"{name} must lie in [0, {limit}], got {value!r}")

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 calibration matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def guess(cls, width: int, height: int) -> CameraIntrinsics:
        """A fallback when a sequence has no camera.json: focal = 1.2 x the longer side (a common
        ~45 degree field of view, COLMAP's own default), principal point at the centre."""
        focal = 1.2 * max(width, height)
        return cls(width=width, height=height, fx=focal, fy=focal, cx=width / 2, cy=height / 2)

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "width": self.width, "height": self.height,
                "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}


# --------------------------------------------------------------------------------------------------
# Detections


@dataclass(eq=False)
class Detections:
    """The fruit candidates of one frame, ``n`` of them: blobs, or fruit found by their centres.

    Attributes:
        boxes: ``(n, 4)`` float64, ``[x1, y1, x2, y2]`` pixels, ``x1 <= x2`` and ``y1 <= y2``.
        centers: ``(n, 2)`` float64, ``[x, y]`` pixels (the blob's centroid, or the box centre).
        areas: ``(n,)`` float64, area in pixels (> 0): a blob's pixels, or pi r^2 of a fruit found by
            its centre with radius r (``radii``).
        scores: ``(n,)`` float32 in ``[0, 1]``: the mean fruit probability inside a blob, or a centre's
            peak probability.
        contours: ``n`` int32 arrays of shape ``(k_i, 2)``, the blob outlines ``[x, y]``; an empty
            tuple when the outlines are unknown (e.g. detections imported from boxes).
    """

    boxes: np.ndarray
    centers: np.ndarray
    areas: np.ndarray
    scores: np.ndarray
    contours: tuple[np.ndarray, ...] = ()

    def __post_init__(self) -> None:
        self.boxes = _as_array(self.boxes, np.float64, (None, 4), "boxes")
        n = len(self.boxes)
        self.centers = _as_array(self.centers, np.float64, (n, 2), "centers")
        self.areas = _as_array(self.areas, np.float64, (n,), "areas")
        self.scores = _as_array(self.scores, np.float32, (n,), "scores")
        self.contours = tuple(_as_array(c, np.int32, (None, 2), f"contours[{i}]") for i, c in enumerate(self.contours))
        if self.contours and len(self.contours) != n:
            raise ValueError(f"contours must hold {n} outlines (one per detection) or none, got {len(self.contours)}")
        for name in ("boxes", "centers", "areas", "scores"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"{name} must be finite")
        if (self.boxes[:, 2] < self.boxes[:, 0]).any() or (self.boxes[:, 3] < self.boxes[:, 1]).any():
            raise ValueError("boxes must be [x1, y1, x2, y2] with x1 <= x2 and y1 <= y2")
        if (self.areas <= 0).any():
            raise ValueError("areas must be > 0")
        if ((self.scores < 0) | (self.scores > 1)).any():
            raise ValueError("scores must lie in [0, 1]")

    def __len__(self) -> int:
        return len(self.boxes)

    def __getitem__(self, index: Any) -> Detections:
        """Select with a boolean mask, an index array or a slice: ``d[d.scores > 0.5]``."""
        rows = np.arange(len(self))[index]
        rows = np.atleast_1d(rows)
        return Detections(
            boxes=self.boxes[rows],
            centers=self.centers[rows],
            areas=self.areas[rows],
            scores=self.scores[rows],
            contours=tuple(self.contours[i] for i in rows) if self.contours else (),
        )

    def rescaled(self, fx: float, fy: float, image_size: tuple[int, int] | None = None) -> Detections:
        """The same blobs in an image ``fx`` x ``fy`` times the size (e.g. from a resized network
        input back to the frame); boxes and outlines are clipped to ``image_size`` (width, height)."""
        if fx == 1.0 and fy == 1.0:
            return self
        scale = np.array([fx, fy])
        boxes = self.boxes * np.tile(scale, 2)
        contours = tuple(np.round((c + 0.5) * scale - 0.5).astype(np.int32) for c in self.contours)
        if image_size is not None:
            width, height = image_size
            boxes = np.clip(boxes, 0, [width, height, width, height])
            contours = tuple(np.clip(c, 0, [width - 1, height - 1]) for c in contours)
        return Detections(boxes=boxes, centers=self.centers * scale, areas=self.areas * (fx * fy),
                          scores=self.scores, contours=contours)

    @property
    def radii(self) -> np.ndarray:
        """``(n,)`` fruit radii in pixels: a centre-map fruit's own radius (its area is the circle's,
        pi r^2), a blob's equivalent radius sqrt(area / pi). Every rule that sizes a fruit reads this."""
        return np.sqrt(self.areas / np.pi)

    @property
    def box_areas(self) -> np.ndarray:
        """``(n,)`` areas of the boxes in pixels (the tracking cost uses these)."""
        return (self.boxes[:, 2] - self.boxes[:, 0]) * (self.boxes[:, 3] - self.boxes[:, 1])

    @classmethod
    def empty(cls) -> Detections:
        return cls(boxes=np.zeros((0, 4)), centers=np.zeros((0, 2)), areas=np.zeros(0), scores=np.zeros(0))

    @classmethod
    def from_boxes(cls, boxes: Any, scores: Any | None = None) -> Detections:
        """Detections known only by their boxes: centre = box centre, area = inscribed ellipse."""
        boxes = _as_array(boxes, np.float64, (None, 4), "boxes")
        centers = np.stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2], axis=1)
        areas = np.pi / 4 * (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
        if scores is None:
            scores = np.ones(len(boxes), dtype=np.float32)
        return cls(boxes=boxes, centers=centers.reshape(-1, 2), areas=areas, scores=scores)


@dataclass(eq=False)
class SequenceDetections:
    """The detections of every frame of one sequence, with the frames' names and size."""

    frame_names: tuple[str, ...]
    image_size: tuple[int, int]
    """``(width, height)`` of the frames the detections are in."""
    frames: tuple[Detections, ...]
    skipped: tuple[str, ...] = ()
    """Frames of the sequence that could not be decoded and were left out."""
    inference_scale: float = 1.0
    """Network input size / frame size the frames ran at (``segment.fruit_radius_px``)."""

    def __post_init__(self) -> None:
        self.frame_names = tuple(self.frame_names)
        self.frames = tuple(self.frames)
        self.skipped = tuple(self.skipped)
        if len(self.frame_names) != len(self.frames):
            raise ValueError(f"frame_names ({len(self.frame_names)}) and frames ({len(self.frames)}) differ in length")

    def __len__(self) -> int:
        return len(self.frames)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Flat arrays for ``np.savez``: frames concatenated, with offsets (no pickle)."""
        counts = np.array([len(d) for d in self.frames], dtype=np.int64)
        has_contours = all(bool(d.contours) or len(d) == 0 for d in self.frames)
        contours = [c for d in self.frames for c in d.contours] if has_contours else []
        lengths = np.array([len(c) for c in contours], dtype=np.int64)

        def cat(name: str, width: int | None, dtype: Any) -> np.ndarray:
            shape = (0, width) if width else (0,)
            parts = [getattr(d, name) for d in self.frames]
            return np.concatenate(parts).astype(dtype) if parts else np.zeros(shape, dtype)

        return {
            "frame_names": np.array(self.frame_names, dtype=np.str_),
            "skipped": np.array(self.skipped, dtype=np.str_),
            "image_size": np.array(self.image_size, dtype=np.int64),
            "inference_scale": np.array(self.inference_scale, dtype=np.float64),
            "counts": counts,
            "boxes": cat("boxes", 4, np.float64),
            "centers": cat("centers", 2, np.float64),
            "areas": cat("areas", None, np.float64),
            "scores": cat("scores", None, np.float32),
            "has_contours": np.array(has_contours),
            "contour_lengths": lengths,
            "contour_points": np.concatenate(contours).astype(np.int32) if contours else np.zeros((0, 2), np.int32),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> SequenceDetections:
        counts = arrays["counts"]
        ends = np.cumsum(counts)
        starts = ends - counts
        has_contours = bool(arrays["has_contours"])
        offsets = np.cumsum(arrays["contour_lengths"])
        outlines = [arrays["contour_points"][e - n:e] for e, n in zip(offsets, arrays["contour_lengths"])]
        frames = []
        for start, end in zip(starts, ends):
            frames.append(Detections(
                boxes=arrays["boxes"][start:end],
                centers=arrays["centers"][start:end],
                areas=arrays["areas"][start:end],
                scores=arrays["scores"][start:end],
                contours=tuple(outlines[start:end]) if has_contours else (),
            ))
        return cls(frame_names=tuple(str(n) for n in arrays["frame_names"]),
                   image_size=(int(arrays["image_size"][0]), int(arrays["image_size"][1])),
                   frames=tuple(frames), skipped=tuple(str(n) for n in arrays.get("skipped", ())),
                   inference_scale=float(arrays.get("inference_scale", 1.0)))


# --------------------------------------------------------------------------------------------------
# Tracks


class TrackState(str, enum.Enum):
    """The paper's three kinds of track (its tracking figure: blue, cyan, green)."""

    NEW = "new"
    """Seen in one frame only (age 1)."""
    TRACKED = "tracked"
    """Seen in 2 or more frames, fewer than the counting threshold."""
    COUNTED = "counted"
    """Age reached the threshold: counted once the track is lost."""

    @classmethod
    def of_age(cls, age: int, min_age: int) -> TrackState:
        if age >= min_age:
            return cls.COUNTED
        return cls.NEW if age <= 1 else cls.TRACKED


@dataclass(eq=False)
class Track:
    """One fruit followed over ``k`` frames.

    Attributes:
        track_id: unique within its sequence, >= 0.
        frames: ``(k,)`` int64 frame indices, strictly increasing.
        detection_indices: ``(k,)`` int64, the row of the detection in that frame's :class:`Detections`.
        centers: ``(k, 2)`` float64 observed centres ``[x, y]``.
        boxes: ``(k, 4)`` float64 observed boxes ``[x1, y1, x2, y2]``.
        areas: ``(k,)`` float64 detection areas in pixels (``Detections.areas``).
    """

    track_id: int
    frames: np.ndarray
    detection_indices: np.ndarray
    centers: np.ndarray
    boxes: np.ndarray
    areas: np.ndarray

    def __post_init__(self) -> None:
        if self.track_id < 0:
            raise ValueError(f"track_id must be >= 0, got {self.track_id}")
        self.frames = _as_array(self.frames, np.int64, (None,), "frames")
        k = len(self.frames)
        if k == 0:
            raise ValueError(f"track {self.track_id} has no observations")
        if (np.diff(self.frames) <= 0).any():
            raise ValueError(f"track {self.track_id}: frames must be strictly increasing")
        self.detection_indices = _as_array(self.detection_indices, np.int64, (k,), "detection_indices")
        self.centers = _as_array(self.centers, np.float64, (k, 2), "centers")
        self.boxes = _as_array(self.boxes, np.float64, (k, 4), "boxes")
        self.areas = _as_array(self.areas, np.float64, (k,), "areas")

    @property
    def radii(self) -> np.ndarray:
        """``(k,)`` the fruit's radius in pixels in each frame (``Detections.radii``)."""
        return np.sqrt(self.areas / np.pi)

    @property
    def age(self) -> int:
        """The paper's age: the number of frames the fruit has been tracked in."""
        return len(self.frames)

    @property
    def first_frame(self) -> int:
        return int(self.frames[0])

    @property
    def last_frame(self) -> int:
        return int(self.frames[-1])

    def state(self, min_age: int) -> TrackState:
        return TrackState.of_age(self.age, min_age)


@dataclass(eq=False)
class SequenceTracks:
    """All tracks of one sequence, lost or flushed at its end."""

    tracks: tuple[Track, ...]
    num_frames: int
    frames_in_view: float
    """Estimated number of frames a fruit stays in view (from the mean flow and the image width);
    the auto track-age threshold is a share of it (``CorrectConfig.track_age_fraction``)."""

    def __post_init__(self) -> None:
        self.tracks = tuple(self.tracks)
        ids = [t.track_id for t in self.tracks]
        if len(set(ids)) != len(ids):
            raise ValueError("track ids must be unique")
        if self.num_frames < 0:
            raise ValueError(f"num_frames must be >= 0, got {self.num_frames}")
        if not (self.frames_in_view >= 0 and math.isfinite(self.frames_in_view)):
            raise ValueError(f"frames_in_view must be a finite number >= 0, got {self.frames_in_view}")

    def auto_min_age(self, fraction: float) -> int:
        """The automatic threshold: ``fraction`` of the frames a fruit stays in view, at least 2
        (the default fraction is ``CorrectConfig.track_age_fraction``; the paper's is one third)."""
        return max(2, int(round(self.frames_in_view * fraction)))

    def counted(self, min_age: int) -> list[Track]:
        """Tracks that reach the age threshold (``CorrectConfig.min_age`` gives it)."""
        return [t for t in self.tracks if t.age >= min_age]

    def to_arrays(self) -> dict[str, np.ndarray]:
        lengths = np.array([t.age for t in self.tracks], dtype=np.int64)

        def cat(name: str, width: int | None) -> np.ndarray:
            parts = [getattr(t, name) for t in self.tracks]
            if parts:
                return np.concatenate(parts)
            return np.zeros((0, width) if width else (0,))

        return {
            "track_ids": np.array([t.track_id for t in self.tracks], dtype=np.int64),
            "lengths": lengths,
            "frames": cat("frames", None).astype(np.int64),
            "detection_indices": cat("detection_indices", None).astype(np.int64),
            "centers": cat("centers", 2),
            "boxes": cat("boxes", 4),
            "areas": cat("areas", None),
            "num_frames": np.array(self.num_frames),
            "frames_in_view": np.array(self.frames_in_view),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> SequenceTracks:
        """Tracks from :meth:`to_arrays`' flat arrays, checked once for all tracks.

        The checks are those of :class:`Track`, vectorised: building each Track through its own
        checks cost 55 ms of a 65 ms re-count on a 4-tree run of 2,600 tracks a tree.
        """
        track_ids = _as_array(arrays["track_ids"], np.int64, (None,), "track_ids")
        lengths = _as_array(arrays["lengths"], np.int64, (len(track_ids),), "lengths")
        total = int(lengths.sum())
        frames = _as_array(arrays["frames"], np.int64, (total,), "frames")
        columns = {"detection_indices": _as_array(arrays["detection_indices"], np.int64, (total,), "detection_indices"),
                   "centers": _as_array(arrays["centers"], np.float64, (total, 2), "centers"),
                   "boxes": _as_array(arrays["boxes"], np.float64, (total, 4), "boxes"),
                   "areas": _as_array(arrays["areas"], np.float64, (total,), "areas")}
        if (track_ids < 0).any() or (lengths < 1).any():
            raise ValueError("track ids must be >= 0 and every track must have an observation")
        ends = np.cumsum(lengths)
        starts = ends - lengths
        steps = np.diff(frames)
        inside = np.ones(len(steps), bool)
        inside[ends[:-1] - 1] = False  # a step from one track's last frame to the next track's first
        if (steps[inside] <= 0).any():
            raise ValueError("track frames must be strictly increasing")
        tracks = []
        for tid, start, end in zip(track_ids.tolist(), starts.tolist(), ends.tolist()):
            track = object.__new__(Track)  # already checked above
            track.track_id, track.frames = tid, frames[start:end]
            for name, column in columns.items():
                setattr(track, name, column[start:end])
            tracks.append(track)
        return cls(tracks=tuple(tracks), num_frames=int(arrays["num_frames"]),
                   frames_in_view=float(arrays["frames_in_view"]))


# --------------------------------------------------------------------------------------------------
# Landmarks


@dataclass(eq=False)
class Landmarks:
    """The tracks of one tree placed in 3D, ``n`` of them, in the SfM model's units: what the
    landmarks stage measured, before any threshold.

    Attributes:
        track_ids: ``(n,)`` int64, the :class:`Track` each landmark comes from.
        positions_world: ``(n, 3)`` float64 3D centres in the SfM world frame (NaN: not placed in 3D).
        depths: ``(n,)`` float64 mean depth (camera z) over the frames the fruit was seen in (NaN: not placed).
        radii: ``(n,)`` float64, 3D radius estimate in model units (for the duplicate rule; NaN: not placed).
        sizes: ``(n,)`` float64 raw size, the 90th percentile of pixel area x depth^2 over the frames
            (model units; ``landmarks.SIZE_PERCENTILE``; NaN: not placed).
        first_frames, last_frames: ``(n,)`` int64, the track's first and last frame (two tracks of one
            fruit follow each other in time; the duplicate rule uses this).
        rejoin_pairs: ``(m, 2)`` int64 track ids (earlier, later) of track pairs never seen in one
            frame whose blob centres were triangulated together (candidates of the duplicate rule).
        rejoin_scores: ``(m,)`` float64, for each pair the median reprojection error of that joint
            triangulation over the blob radius: small when both tracks follow one fruit.
    """

    track_ids: np.ndarray
    positions_world: np.ndarray
    depths: np.ndarray
    radii: np.ndarray
    sizes: np.ndarray
    first_frames: np.ndarray
    last_frames: np.ndarray
    rejoin_pairs: np.ndarray
    rejoin_scores: np.ndarray

    FIELDS = ("track_ids", "positions_world", "depths", "radii", "sizes", "first_frames", "last_frames")
    """The per-landmark arrays (a subset takes rows of each)."""
    PAIR_FIELDS = ("rejoin_pairs", "rejoin_scores")

    def __post_init__(self) -> None:
        self.track_ids = _as_array(self.track_ids, np.int64, (None,), "track_ids")
        n = len(self.track_ids)
        self.positions_world = _as_array(self.positions_world, np.float64, (n, 3), "positions_world")
        for name in ("depths", "radii", "sizes"):
            setattr(self, name, _as_array(getattr(self, name), np.float64, (n,), name))
        for name in ("first_frames", "last_frames"):
            setattr(self, name, _as_array(getattr(self, name), np.int64, (n,), name))
        self.rejoin_pairs = _as_array(self.rejoin_pairs, np.int64, (None, 2), "rejoin_pairs")
        self.rejoin_scores = _as_array(self.rejoin_scores, np.float64, (len(self.rejoin_pairs),), "rejoin_scores")

    def __len__(self) -> int:
        return len(self.track_ids)

    def __getitem__(self, index: Any) -> Landmarks:
        """A subset of the landmarks; the rejoin pairs, named by track id, come along whole."""
        rows = np.atleast_1d(np.arange(len(self))[index])
        return Landmarks(**{name: getattr(self, name)[rows] for name in self.FIELDS},
                         **{name: getattr(self, name) for name in self.PAIR_FIELDS})

    @property
    def localized(self) -> np.ndarray:
        """``(n,)`` bool: placed in 3D (finite position and depth)."""
        return np.isfinite(self.positions_world).all(axis=1) & np.isfinite(self.depths) & (self.depths > 0)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in self.FIELDS + self.PAIR_FIELDS}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> Landmarks:
        """From :meth:`to_arrays` (caches of before the split also hold the correction's placeholder
        arrays; they are not read)."""
        return cls(**{name: arrays[name] for name in cls.FIELDS + cls.PAIR_FIELDS})


@dataclass(eq=False)
class FruitTracks:
    """A tree's tracks after the landmark-aided pass (sfm/aided.py) with their landmarks: what the count
    counts. Without that pass (switched off, or no 3D model) the 2D tracks and their landmarks.

    Attributes:
        tracks, landmarks: the tracks and one landmark per track, in the same order.
        bridged_ids, bridged_frames: ``(m,)`` int64, the frames a placed fruit's track was predicted
            in (its landmark projected there, no blob matched), between frames it was seen in; never
            observations of the track.
        bridged_centers: ``(m, 2)`` float64 the projected centres; ``bridged_radii``: ``(m,)`` their radii (px).
        aided: the landmark-aided pass made these tracks.
        count_bridged: bridged frames count towards a fruit's age (``fruit.count_bridged``).
        carried: ``(n,)`` bool per track, it carried a landmark its own blobs agree with (seen long
            enough, projecting onto them): a place in 3D the count can trust to tell two fruit apart.
        apart_pairs: ``(m, 2)`` int64 track ids (carried, other) of tracks seen in one frame where the
            other's blob lies outside the carried fruit's projected disc: never one fruit.
    """

    tracks: SequenceTracks
    landmarks: Landmarks
    bridged_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    bridged_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    bridged_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    bridged_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    aided: bool = False
    count_bridged: bool = False
    carried: np.ndarray | None = None
    apart_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))

    def __post_init__(self) -> None:
        n = len(self.tracks.tracks)
        if len(self.landmarks) != n:
            raise ValueError(f"{len(self.landmarks)} landmarks for {n} tracks")
        self.carried = _as_array(np.zeros(n, bool) if self.carried is None else self.carried, bool, (n,), "carried")
        self.apart_pairs = _as_array(self.apart_pairs, np.int64, (None, 2), "apart_pairs")
        self.bridged_ids = _as_array(self.bridged_ids, np.int64, (None,), "bridged_ids")
        m = len(self.bridged_ids)
        self.bridged_frames = _as_array(self.bridged_frames, np.int64, (m,), "bridged_frames")
        self.bridged_centers = _as_array(self.bridged_centers, np.float64, (m, 2), "bridged_centers")
        self.bridged_radii = _as_array(self.bridged_radii, np.float64, (m,), "bridged_radii")

    def bridged_of(self, track_id: int) -> np.ndarray:
        """The frames ``track_id`` was bridged over (predicted, not seen)."""
        return self.bridged_frames[self.bridged_ids == track_id]

    def subset(self, rows: np.ndarray, tracks: SequenceTracks, landmarks: Landmarks) -> FruitTracks:
        """These tracks' ``rows`` (``tracks`` and ``landmarks`` hold them, in order: a row's tree),
        with their bridged frames, carried flags and apart pairs."""
        ids = [t.track_id for t in tracks.tracks]
        keep = np.isin(self.bridged_ids, ids)
        pairs = self.apart_pairs[np.isin(self.apart_pairs, ids).all(axis=1)]
        return FruitTracks(tracks, landmarks, self.bridged_ids[keep], self.bridged_frames[keep],
                           self.bridged_centers[keep], self.bridged_radii[keep], self.aided, self.count_bridged,
                           self.carried[rows], pairs)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {**{f"tracks_{k}": v for k, v in self.tracks.to_arrays().items()},
                **{f"landmarks_{k}": v for k, v in self.landmarks.to_arrays().items()},
                "bridged_ids": self.bridged_ids, "bridged_frames": self.bridged_frames,
                "bridged_centers": self.bridged_centers, "bridged_radii": self.bridged_radii,
                "aided": np.array(self.aided), "count_bridged": np.array(self.count_bridged), "carried": self.carried,
                "apart_pairs": self.apart_pairs}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> FruitTracks:
        def part(prefix: str) -> dict[str, np.ndarray]:
            return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}

        return cls(SequenceTracks.from_arrays(part("tracks_")), Landmarks.from_arrays(part("landmarks_")),
                   arrays["bridged_ids"], arrays["bridged_frames"], arrays["bridged_centers"], arrays["bridged_radii"],
                   bool(arrays["aided"]), bool(arrays["count_bridged"]), arrays["carried"], arrays["apart_pairs"])


class Reason(enum.IntEnum):
    """Why a landmark is kept or rejected by the count correction."""

    KEPT = 0
    SIZE_SMALL = 1
    SIZE_LARGE = 2
    DEPTH = 3
    """From the row behind: deeper than the depth factor x the reference depth."""
    DUPLICATE = 4
    """A second track of a fruit already counted; ``duplicate_of`` names the first."""
    UNLOCALIZED = 5
    """Could not be placed in 3D (too few points, not seen from registered frames): kept in the
    count, since no evidence rejects it."""
    MERGED = 6
    """One more track of a fruit counted once (a piece cut off by a leaf, or the fruit found again
    after it was lost): ``duplicate_of`` names the track that stands for the fruit (count.fruits)."""

    @property
    def label(self) -> str:
        return self.name.lower()


class Fate(enum.Enum):
    """What the count did with one track: the one vocabulary of the count, the views and the metrics.
    The value is the word a grower reads; :attr:`key` the name in tables and breakdowns."""

    COUNTED = "counted"
    TOO_SMALL = "too small"
    TOO_LARGE = "too large"
    ROW_BEHIND = "row behind"
    DUPLICATE = "duplicate"
    MERGED = "merged"
    TOO_SHORT = "too short to count"

    @property
    def key(self) -> str:
        """``counted``, ``too_short``, ``merged`` or the rejection's :class:`Reason` label (``size_small``, ...)."""
        return _FATE_KEYS[self]

    @classmethod
    def of_reason(cls, reason: Reason) -> Fate:
        """The fate of a track the correction decided (an unlocalized one is kept, so counted)."""
        return _FATE_OF_REASON[Reason(reason)]


_FATE_OF_REASON = {Reason.KEPT: Fate.COUNTED, Reason.UNLOCALIZED: Fate.COUNTED, Reason.SIZE_SMALL: Fate.TOO_SMALL,
                   Reason.SIZE_LARGE: Fate.TOO_LARGE, Reason.DEPTH: Fate.ROW_BEHIND, Reason.DUPLICATE: Fate.DUPLICATE,
                   Reason.MERGED: Fate.MERGED}
_FATE_KEYS = {Fate.COUNTED: "counted", Fate.TOO_SHORT: "too_short",
              **{fate: reason.label for reason, fate in _FATE_OF_REASON.items() if fate is not Fate.COUNTED}}


@dataclass(frozen=True)
class TrackFate:
    """One track's fate under the rules in use, and the numbers behind it (count.counting.track_fates)."""

    track_id: int
    fate: Fate
    first_frame: int = -1
    last_frame: int = -1
    age: int = 0
    """The frames it was seen in (for the track that stands for a fruit of several tracks: the whole
    fruit's span, and the frames any of them saw it in)."""
    duplicate_of: int = -1
    """The fruit's track this one duplicates (DUPLICATE) or was merged into (MERGED)."""
    relative_size: float = float("nan")
    relative_depth: float = float("nan")
    tracks: int = 1
    """The tracks of this fruit (for the track that stands for it; 1 for the others)."""

    @property
    def fruit(self) -> int:
        """The track that stands for this track's fruit: itself when counted, the one it was merged into
        when merged; -1 otherwise."""
        return self.track_id if self.fate is Fate.COUNTED else self.duplicate_of if self.fate is Fate.MERGED else -1

    @property
    def label(self) -> str:
        if self.fate is Fate.DUPLICATE:
            return f"duplicate of #{self.duplicate_of}"
        if self.fate is Fate.MERGED:
            return f"merged into #{self.duplicate_of}"
        if self.tracks > 1:
            return f"{self.fate.value} ({self.tracks} tracks, one fruit)"
        return self.fate.value

    def describe(self) -> str:
        """One line for a tooltip or the map's panel."""
        over = f" over its {self.tracks} tracks" if self.tracks > 1 else ""
        parts = [f"fruit #{self.track_id}: {self.label}", f"frames {self.first_frame + 1}-{self.last_frame + 1} "
                 f"({self.age} seen{over})"]
        if math.isfinite(self.relative_size):
            parts.append(f"size {self.relative_size:.2f}x the average")
        if math.isfinite(self.relative_depth):
            parts.append(f"depth {self.relative_depth:.2f}x the row's")
        return ", ".join(parts)


def fruit_fate(fates: dict[int, TrackFate], fate: TrackFate) -> Fate:
    """What became of a track's fruit: a track merged into a fruit the correction rejected shares
    that fruit's fate (a piece of a fruit of the row behind is of the row behind)."""
    if fate.fate is Fate.MERGED and fate.duplicate_of in fates:
        into = fates[fate.duplicate_of].fate
        if into not in (Fate.COUNTED, Fate.TOO_SHORT):
            return into
    return fate.fate


@dataclass(frozen=True)
class TruthFruit:
    """One object of a rendered orchard's truth (``gt/fruits.csv``): what the per-fruit breakdown scores a count against."""

    id: int
    row: str
    """``target`` or ``background`` (the row behind)."""
    kind: str
    """``fruit`` or a decoy's kind."""
    in_truth: bool
    """Counted in ground_truth.csv (target-row fruit seen at least ``visible_min``)."""
    tree: str = ""
    """In a row, the tree it grows on."""
    other: bool = False
    """In the truth of another tree of the row than the one scored."""


@dataclass(eq=False)
class Correction:
    """What the count correction (``correct.correct``) decided for the counted tracks' landmarks.

    Attributes:
        landmarks: the ``n`` counted tracks' :class:`Landmarks`.
        reasons: ``(n,)`` int8 :class:`Reason` codes.
        duplicate_of: ``(n,)`` int64, the track id this one duplicates or was merged into, -1 where
            neither.
        relative_depths: ``(n,)`` float64, depth over the tree's reference depth (NaN: not placed in 3D).
        relative_sizes: ``(n,)`` float64, raw size over the mean raw size of the near row's fruit
            (NaN: not placed in 3D, or no fruit left in the near row).
    """

    landmarks: Landmarks
    reasons: np.ndarray
    duplicate_of: np.ndarray
    relative_depths: np.ndarray
    relative_sizes: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.landmarks)
        self.reasons = _as_array(self.reasons, np.int8, (n,), "reasons")
        self.duplicate_of = _as_array(self.duplicate_of, np.int64, (n,), "duplicate_of")
        self.relative_depths = _as_array(self.relative_depths, np.float64, (n,), "relative_depths")
        self.relative_sizes = _as_array(self.relative_sizes, np.float64, (n,), "relative_sizes")
        valid = {int(r) for r in Reason}
        if not set(np.unique(self.reasons).tolist()) <= valid:
            raise ValueError(f"reasons must be Reason codes {sorted(valid)}")
        if ((self.duplicate_of >= 0) != np.isin(self.reasons, (Reason.DUPLICATE, Reason.MERGED))).any():
            raise ValueError("duplicate_of must be set exactly where the reason is DUPLICATE or MERGED")

    def __len__(self) -> int:
        return len(self.landmarks)

    @property
    def track_ids(self) -> np.ndarray:
        return self.landmarks.track_ids

    @property
    def kept(self) -> np.ndarray:
        """``(n,)`` bool: the landmarks that stay in the corrected count."""
        return (self.reasons == Reason.KEPT) | (self.reasons == Reason.UNLOCALIZED)

    @property
    def fruit(self) -> np.ndarray:
        """``(n,)`` bool: the landmarks that stand for a fruit (every one but the tracks merged into another)."""
        return self.reasons != Reason.MERGED

    def reason_labels(self) -> list[str]:
        """One label per landmark: ``kept``, ``size_small``, ... , ``duplicate_of 12``, ``merged_into 7``."""
        return [f"duplicate_of {d}" if r == Reason.DUPLICATE else f"merged_into {d}" if r == Reason.MERGED
                else Reason(r).label for r, d in zip(self.reasons.tolist(), self.duplicate_of.tolist())]

    def rejected_counts(self) -> dict[str, int]:
        """How many landmarks each rule removed, and how many tracks were merged into another (the
        counts.csv columns)."""
        return {reason.label: int(np.sum(self.reasons == reason))
                for reason in (Reason.SIZE_SMALL, Reason.SIZE_LARGE, Reason.DEPTH, Reason.DUPLICATE, Reason.MERGED)}


# --------------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True)
class TreeResult:
    """The count of one tree, as written to ``counts.csv``."""

    tree: str
    uncorrected: int
    """Counted tracks (age threshold), before the 3D correction."""
    corrected: int
    """After the 3D correction; equals ``uncorrected`` when the tree could not be corrected."""
    ground_truth: int | None = None
    rejected: dict[str, int] = field(default_factory=dict)
    """How many landmarks each rejection reason removed."""
    sfm_mode: str = ""
    """``fruit`` (fruit-focused images), ``full`` (fallback to whole images), or ``failed``."""
    note: str = ""
    """Why the correction did not apply, or other remarks on this tree."""
    warning: str = ""
    """Something looks wrong with this tree's count (``counting.check_trees``): shown first in the
    note column of counts.csv, in summary.json's ``warnings``, on the console and the dashboard."""
    min_age: int | None = None
    """The track-age threshold this tree was counted with (the automatic one resolved)."""
    mean_diameter_mm: float | None = None
    """Mean diameter of the counted fruit, when the run has a unit for its 3D model (``harvest``)."""
    kg: float | None = None
    """Mass of the counted fruit (yield), with the diameter."""
    calibres: dict[str, int] = field(default_factory=dict)
    """Counted fruit per calibre class (``"70-75"`` mm), with the diameter."""
    size_source: str = ""
    """What gave the sizes their unit: a caliper mean (the tree's or the dataset's) or the camera distance."""

    def __post_init__(self) -> None:
        if not self.tree:
            raise ValueError("tree must be a non-empty name")
        for name in ("uncorrected", "corrected"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")
        if self.ground_truth is not None and self.ground_truth < 0:
            raise InputError(f"ground truth of tree {self.tree!r} must be >= 0, got {self.ground_truth}")
