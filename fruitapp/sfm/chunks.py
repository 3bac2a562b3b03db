"""Structure from motion of a long pass (a row): chunks of frames reconstructed one by one, each
brought into the first one's frame by the similarity that maps the poses of the frames they share.

Why chunks: incremental mapping's bundle adjustments slow faster than linearly with the frames, and a
chunk that fails (a stretch of sky, a gap between trees) loses only its own frames. A chunk is
aligned by the similarity of the frames it shares with the merged model (``merge``); a chunk
that shares too few registered frames, or whose shared cameras disagree, starts a new group; the
group registering most frames is kept, as the largest model of one reconstruction is.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from ..core.config import SfmConfig
from ..core.progress import SFM_CHUNKS_TASK, ProgressEvent, no_progress
from ..core.types import CameraIntrinsics, SequenceDetections
from .colmap import SfmResult, model_image_name
from .merge import ModelGroup, similarity_between
from .sequence import reconstruct_sequence


def chunk_ranges(frames: int, size: int, overlap: int) -> list[tuple[int, int]]:
    """``[start, end)`` of each chunk: one when ``frames <= size``, else the fewest chunks of at most
    ``size`` frames that overlap by ``overlap``, all of one length (106 frames: 0-63 and 43-106)."""
    if frames <= size:
        return [(0, frames)]
    count = math.ceil((frames - overlap) / (size - overlap))
    length = math.ceil((frames + (count - 1) * overlap) / count)
    starts = [round(i * (frames - length) / (count - 1)) for i in range(count)]
    return [(start, start + length) for start in starts]


def merge_chunks(names: list[str], pieces: list[SfmResult]) -> tuple[SfmResult, str]:
    """One model from the chunks' (in pass order), and a sentence on how they merged."""
    groups: list[ModelGroup] = []
    current: ModelGroup | None = None
    for index, piece in enumerate(pieces):
        if piece.mode == "failed" or piece.registered.sum() < 3:
            current = None
            continue
        if current is not None:
            transform = similarity_between(*current.shared_poses(piece))
            if transform is not None:
                current.add(index, piece, transform)
                continue
        current = ModelGroup.empty(names)
        current.add(index, piece, None)
        groups.append(current)
    if not groups:
        failed = SfmResult.failed(names, "")
        return failed, f"none of the {len(pieces)} chunks reconstructed"
    best = max(groups, key=lambda g: int(g.registered.sum()))
    used = [pieces[i] for i in best.members]
    modes = [p.mode for p in used]
    points, errors = best.joined_points()
    weights = np.array([max(len(p.points), 1) for p in used], np.float64)
    # a tie goes to the first chunk's mode: a set of strings has another order in each process
    result = SfmResult(
        image_names=list(names), registered=best.registered, cam_from_world=best.cam_from_world, points=points,
        point_error=errors, observations=best.observations, models=sum(p.models for p in pieces),
        mean_reprojection_error=float(np.average([p.mean_reprojection_error for p in used], weights=weights)),
        mode=max(dict.fromkeys(modes), key=modes.count), features_per_image=float(np.mean([p.features_per_image for p in used])),
        stage_seconds={k: sum(p.stage_seconds.get(k, 0.0) for p in pieces) for k in ("features", "matching", "mapping")})
    parts = [f"{len(pieces)} chunks merged into one frame"]
    if len(used) < len(pieces):
        parts = [f"{len(used)} of {len(pieces)} chunks merged into one frame (the others failed or shared too few "
                 "frames; their frames are not registered)"]
    if len(set(modes)) > 1:
        parts.append(f"{modes.count('fruit')} on fruit-focused images, {modes.count('full')} on whole images")
    return result, ", ".join(parts)


def reconstruct_pass(frames_at: Callable[[range | None], Iterable[tuple[str, np.ndarray]]],
                     detections: SequenceDetections, camera: CameraIntrinsics, config: SfmConfig, work_dir: Path, *,
                     threads: int = 2, progress: Callable[[ProgressEvent], None] = no_progress,
                     tree: str | None = None, ends_covered: Callable[[SfmResult], str | None] | None = None) -> SfmResult:
    """:func:`sequence.reconstruct_sequence` on the whole pass, or chunk by chunk when it is longer than
    ``config.chunk_frames``. ``frames_at(positions)`` yields (name, image) of the frames at those
    positions of the pass (all for None); a few more are fine, they are skipped by name.
    ``ends_covered`` (see ``reconstruct_sequence``) speaks for the whole pass, so chunks never use it."""
    ranges = chunk_ranges(len(detections), config.chunk_frames, config.chunk_overlap)
    if len(ranges) == 1:
        return reconstruct_sequence(lambda: frames_at(None), detections, camera, config, work_dir, threads=threads,
                                    progress=progress, tree=tree, ends_covered=ends_covered)
    slack = len(detections.skipped)  # unreadable frames shift a position past the detections' index
    pieces = []
    for index, (start, end) in enumerate(ranges):
        progress(ProgressEvent(SFM_CHUNKS_TASK, index, len(ranges), tree=tree, unit="chunk"))
        part = SequenceDetections(frame_names=detections.frame_names[start:end], image_size=detections.image_size,
                                  frames=detections.frames[start:end], inference_scale=detections.inference_scale)
        folder = Path(work_dir) / f"chunk_{index:03d}"
        pieces.append(reconstruct_sequence(lambda s=start, e=end: frames_at(range(s, e + slack)), part, camera, config,
                                           folder, threads=threads, tree=tree))
        shutil.rmtree(folder, ignore_errors=True)  # a 1,000-frame row would otherwise keep every chunk's images
    progress(ProgressEvent(SFM_CHUNKS_TASK, len(ranges), len(ranges), tree=tree, unit="chunk"))
    names = _all_names(detections)
    result, how = merge_chunks(names, pieces)
    notes = [p.message for p in pieces if p.message]
    shown = "; ".join(dict.fromkeys(notes))
    result.message = f"SfM in {how}" + (f" ({shown})" if shown else "")
    if result.registered.sum() < 3:
        return SfmResult.failed(names, result.message)
    return result


def _all_names(detections: SequenceDetections) -> list[str]:
    return [model_image_name(n) for n in detections.frame_names]
