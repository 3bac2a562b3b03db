"""Drawing tracks on frames, like the paper's tracking figure: blue = new, cyan = tracked, green = counted.

Used by ``fruitapp export-tracks`` (annotated frames or a WebM video) and by the dashboard's tree preview.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import cv2
import numpy as np

from ..core.atomic import atomic_write_bytes
from ..core.types import SequenceTracks, Track, TrackState

# BGR, after the paper's figure.
STATE_COLOURS = {TrackState.NEW: (255, 80, 0), TrackState.TRACKED: (255, 255, 0), TrackState.COUNTED: (0, 220, 0)}
TRAIL = 12
"""Frames of trajectory drawn behind each fruit."""


def draw_tracks(out: np.ndarray, tracks: SequenceTracks, frame: int,
                style: Callable[[Track, int], tuple[tuple[int, int, int], int] | None]) -> None:
    """Draw, in place, every track seen in ``frame``: its box and its recent path, in the (BGR colour,
    box thickness) that ``style(track, its index at this frame)`` gives; None skips the track."""
    for track in tracks.tracks:
        where = np.flatnonzero(track.frames == frame)
        if not len(where):
            continue
        i = int(where[0])
        drawn = style(track, i)
        if drawn is None:
            continue
        colour, thickness = drawn
        trail = track.centers[max(0, i - TRAIL):i + 1].round().astype(np.int32)
        if len(trail) > 1:
            cv2.polylines(out, [trail.reshape(-1, 1, 2)], False, colour, 1, cv2.LINE_AA)
        x1, y1, x2, y2 = track.boxes[i].round().astype(int)
        cv2.rectangle(out, (x1, y1), (x2, y2), colour, thickness)


def put_label(out: np.ndarray, text: str, scale: float = 0.8) -> None:
    """White text with a dark outline in the top-left corner, readable on leaves and sky."""
    cv2.putText(out, text, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(out, text, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 2, cv2.LINE_AA)


def draw_frame(image: np.ndarray, tracks: SequenceTracks, frame: int, min_age: int) -> np.ndarray:
    """A copy of ``image`` with every track seen in ``frame``: its box coloured by its state at that
    frame (age so far vs ``min_age``), its trajectory, and the running count in the corner."""
    out = image.copy()

    def by_state(track: Track, i: int):
        state = TrackState.of_age(i + 1, min_age)
        return STATE_COLOURS[state], 2 if state is TrackState.COUNTED else 1

    draw_tracks(out, tracks, frame, by_state)
    counted_so_far = sum(t.last_frame < frame and t.age >= min_age for t in tracks.tracks)  # lost and old enough
    put_label(out, f"frame {frame + 1}  counted {counted_so_far}")
    return out


def export_annotated(images: Iterable[np.ndarray], tracks: SequenceTracks, min_age: int, out: Path, *,
                     video: bool = False, fps: float = 10.0,
                     progress: Callable[[int, int], None] | None = None) -> list[Path]:
    """Write annotated frames (``out/frame_0001.jpg`` ...) or one ``out`` WebM video (VP8, which browsers
    play; OpenCV's MPEG-4 part 2 ``mp4v`` they do not, and its wheels have no H.264 encoder); returns the
    files written."""
    out = Path(out)
    written: list[Path] = []
    writer = None
    try:
        for k, image in enumerate(images):
            frame = draw_frame(image, tracks, k, min_age)
            if video:
                if writer is None:
                    out.parent.mkdir(parents=True, exist_ok=True)
                    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"VP80"), fps,
                                             (frame.shape[1], frame.shape[0]))
                    if not writer.isOpened():
                        raise OSError(f"cannot write video {out} (no VP8 encoder in this OpenCV build)")
                writer.write(frame)
            else:
                out.mkdir(parents=True, exist_ok=True)
                path = out / f"frame_{k + 1:04d}.jpg"
                atomic_write_bytes(path, cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
                written.append(path)
            if progress is not None:
                progress(k + 1, tracks.num_frames)
    finally:
        if writer is not None:
            writer.release()
            written.append(out)
    return written
