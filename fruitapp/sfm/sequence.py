"""The paper's SfM of one sequence: fruit-focused images first, whole images when too few features
lie near fruit, and a fruit-focused model that lost the pass's ends mended with whole images of those
ends (merge.extended) before the whole pass is tried on whole images (colmap.reconstruct runs each)."""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core.config import SfmConfig
from ..core.progress import ProgressEvent, no_progress
from ..core.types import CameraIntrinsics, SequenceDetections
from .colmap import (
    MAX_FEATURES,
    SIFT_IMAGE_SUFFIX,
    SfmResult,
    model_image_name,
    reconstruct,
    scaled_camera,
    sift_scale,
    with_full_size,
)
from .fruitfocus import background_colour, fruit_focused
from .merge import extended, unregistered_ends

log = logging.getLogger(__name__)

KEEP_DECODED_BYTES = 400 * 2**20
"""A pass whose frames take at most this much memory decoded is decoded once, not once per use
(a 100-frame chunk of 1280x960 frames fits); a longer one is streamed again for each try."""
END_SHARED = 6
"""Registered frames reconstructed again beside each unregistered end of a pass, on whole images,
so the end's model can be brought into the pass's frame (:func:`reconstruct_sequence`)."""

@dataclass
class _Tries:
    """One sequence's reconstructions on fruit-focused or whole images, of all its frames or some, with
    the notes of what was tried."""

    frames: Callable[[], Iterable[tuple[str, np.ndarray]]]
    detections: SequenceDetections
    names: list[str]
    camera: CameraIntrinsics
    config: SfmConfig
    work_dir: Path
    threads: int
    progress: Callable[[ProgressEvent], None]
    tree: str | None
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        wanted = set(self.detections.frame_names)
        width, height = self.detections.image_size
        if len(self.names) * width * height * 3 <= KEEP_DECODED_BYTES:  # decoded once for the background and every try
            kept = [(name, image) for name, image in self.frames() if name in wanted]
            self.frames = lambda: kept
        self.background = background_colour(image for name, image in self.frames() if name in wanted)
        self.position = {name: i for i, name in enumerate(self.detections.frame_names)}
        self.small = scaled_camera(self.camera, sift_scale(self.detections.image_size, self.config.max_image_side))

    def _write_images(self, mode: str, keep: set[int], folder: Path) -> None:
        """The chosen frames as SIFT reads them: fruit-focused or whole, shrunk once, uncompressed."""
        folder.mkdir(parents=True, exist_ok=True)
        for source_name, image in self.frames():
            k = self.position.get(source_name)
            if k is None or k not in keep:
                continue
            out = fruit_focused(image, self.detections.frames[k].boxes, self.background, self.config) \
                if mode == "fruit" else image
            if (self.small.width, self.small.height) != (out.shape[1], out.shape[0]):
                out = cv2.resize(out, (self.small.width, self.small.height), interpolation=cv2.INTER_AREA)
            cv2.imwrite(str((folder / self.names[k]).with_suffix(SIFT_IMAGE_SUFFIX)), out)

    def attempt(self, mode: str, chosen: np.ndarray | None = None, label: str = "") -> SfmResult | None:
        """One reconstruction of the frames at positions ``chosen`` (all by default) on ``mode``
        images; None when COLMAP raised."""
        config, names = self.config, self.names
        chosen = np.arange(len(names)) if chosen is None else np.sort(chosen)
        folder = self.work_dir / f"images_{mode}{label}"
        self._write_images(mode, set(chosen.tolist()), folder)
        try:
            result = reconstruct(folder, self.small, self.work_dir / f"colmap_{mode}{label}",
                                 image_names=[Path(names[k]).with_suffix(SIFT_IMAGE_SUFFIX).name for k in chosen],
                                 overlap=config.sequential_overlap, threads=self.threads,
                                 max_image_size=config.max_image_side, first_octave=config.sift_first_octave,
                                 min_features=config.min_fruit_features if mode == "fruit" else 0,
                                 max_features=MAX_FEATURES if mode == "fruit" else config.whole_image_features,
                                 progress=self.progress, tree=self.tree)
        except Exception as exc:  # COLMAP raises RuntimeError on degenerate input; a tree must never crash a run
            log.warning("%s: SfM on %s images%s failed: %s", self.tree, mode, label, exc)
            self.notes.append(f"SfM on {mode} images{label} failed ({exc})")
            return None
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        result = with_full_size(result, [names[k] for k in chosen], self.small.width / self.camera.width,
                                self.small.height / self.camera.height)
        result.mode = mode
        return result

    def with_ends(self, short_model: SfmResult) -> tuple[SfmResult, SfmResult]:
        """A fruit-focused model that lost the pass's ends: those ends on whole images merged into it,
        else the whole pass on whole images if that registers more. (the model kept, the merged one)"""
        config, names = self.config, self.names
        short = f"fruit-focused SfM registered {short_model.registered_fraction:.0%} of the frames"
        ends = unregistered_ends(short_model.registered, END_SHARED)
        merged = extended(short_model, [p for p in (self.attempt("full", end, f"_end{i}") for i, end in enumerate(ends))
                                        if p is not None])
        if merged.registered_fraction >= config.min_registered_fraction:
            self.notes.append(f"{short}: whole images tried at its unregistered ends, now "
                              f"{merged.registered_fraction:.0%}")
            return merged, merged
        self.notes.append(f"{short} ({merged.registered_fraction:.0%} with whole images at its ends): "
                          "tried whole images too")
        full = self.attempt("full")
        best = full if full is not None and full.registered.sum() > merged.registered.sum() else merged
        if best is merged:
            self.notes.append(f"kept the fruit-focused model with its ends ({int(merged.registered.sum())}/"
                              f"{len(names)} frames)")
        return best, merged


def reconstruct_sequence(frames: Callable[[], Iterable[tuple[str, np.ndarray]]], detections: SequenceDetections,
                         camera: CameraIntrinsics, config: SfmConfig, work_dir: Path, *, threads: int = 2,
                         progress: Callable[[ProgressEvent], None] = no_progress, tree: str | None = None,
                         ends_covered: Callable[[SfmResult], str | None] | None = None) -> SfmResult:
    """The paper's SfM: fruit-focused images first, whole images when too few features lie near fruit.
    A fruit-focused model registering under ``min_registered_fraction`` of the frames has mostly lost
    them at the pass's ends, where the tree's fruit come into view: whole images of those ends (with
    ``END_SHARED`` registered frames beside each) are reconstructed and merged into it first, and the
    whole pass on whole images is tried only when that falls short too (the model registering more is
    kept). ``ends_covered(model)``, when given, says (a note) that the caller covers such a model's
    lost frames itself, so no whole-image retry runs (keyframes: the frames past its ends registered
    by followed keypoints), or None to retry. ``frames()`` yields (name, image) pairs of the frames
    that have detections, and is called once per pass, so the images are streamed. Never raises on a
    failed model.

    The images are shrunk to ``max_image_side`` here, once, and written uncompressed: COLMAP reading
    and shrinking full-size PNGs itself took a third of its feature time. A fruit-focused try with
    too few features stops before matching, so the whole-image retry costs only its own run."""
    names = [model_image_name(n) for n in detections.frame_names]
    if len(names) < 3:
        return SfmResult.failed(names, f"only {len(names)} frames: SfM needs at least 3")
    tries = _Tries(frames, detections, names, camera, config, Path(work_dir), threads, progress, tree)
    notes = tries.notes
    best = tries.attempt("fruit") if config.fruit_focused else None
    merged = None
    if best is not None and best.features_per_image < config.min_fruit_features:
        notes.append(f"{best.features_per_image:.0f} features per fruit-focused image "
                     f"(< {config.min_fruit_features}): tried whole images")
        best = None  # too few features near fruit: the paper's fallback, whatever registered
    elif best is not None and best.registered_fraction < config.min_registered_fraction:
        covered = ends_covered(best) if ends_covered is not None else None
        if covered:  # kept as it is: the caller's work on this very model stands
            notes.append(f"fruit-focused SfM registered {best.registered_fraction:.0%} of the frames: {covered}")
            merged = best
        else:
            best, merged = tries.with_ends(best)
    if best is None:
        best = tries.attempt("full")
    if best is None or best.registered.sum() < 3:
        registered = 0 if best is None else int(best.registered.sum())
        return SfmResult.failed(names, "; ".join(notes + [f"SfM registered {registered} of {len(names)} frames"]))
    if notes and best is not merged:
        notes.append(f"kept the {best.mode} model ({int(best.registered.sum())}/{len(names)} frames)")
    best.message = "; ".join(notes)
    return best
