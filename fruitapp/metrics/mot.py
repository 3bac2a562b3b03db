"""MOTChallenge files and tracking metrics: MOTA and IDF1 (motmetrics), HOTA (TrackEval).

Rows are ``frame, id, left, top, width, height`` with 1-based frames, as in MOTChallenge. Truth from
``fruitapp synth`` adds a visibility column; truth boxes seen less than ``min_visibility`` are
"distractors" as in the MOT17 evaluation: hypotheses that fall on them are dropped, neither right
nor wrong.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from ..core.atomic import atomic_write_text
from ..core.errors import InputError
from ..core.types import SequenceTracks
from ..geometry.boxes import box_iou


def tracks_to_rows(tracks: SequenceTracks, min_age: int = 1) -> np.ndarray:
    """(N, 6) MOT rows of the tracks of age >= ``min_age``, sorted by frame then id."""
    rows = []
    for t in tracks.tracks:
        if t.age < min_age:
            continue
        for frame, box in zip(t.frames, t.boxes):
            rows.append((frame + 1, t.track_id + 1, box[0], box[1], box[2] - box[0], box[3] - box[1]))
    array = np.array(rows, dtype=np.float64).reshape(-1, 6)
    return array[np.lexsort((array[:, 1], array[:, 0]))] if len(array) else array


def mot_text(tracks: SequenceTracks, min_age: int = 1) -> str:
    """MOTChallenge text: ``frame,id,left,top,width,height,conf,-1,-1,-1`` per observation."""
    out = io.StringIO()
    for f, i, x, y, w, h in tracks_to_rows(tracks, min_age):
        out.write(f"{int(f)},{int(i)},{x:.2f},{y:.2f},{w:.2f},{h:.2f},1,-1,-1,-1\n")
    return out.getvalue()


def write_mot(path: str | Path, tracks: SequenceTracks, min_age: int = 1) -> None:
    atomic_write_text(Path(path), mot_text(tracks, min_age))


def read_mot(path: str | Path) -> np.ndarray:
    """(N, >= 6) rows of a MOT file (empty file -> no rows); a damaged file is an InputError naming it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the MOT file ({exc})", path) from None
    if not text.strip():
        return np.zeros((0, 9))
    try:
        rows = np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InputError(f"not a MOT file ({str(exc).splitlines()[0]})", path) from None
    if rows.shape[1] < 6:
        raise InputError(f"a MOT row needs at least 6 numbers (frame,id,x,y,w,h), found {rows.shape[1]}", path)
    if not np.isfinite(rows).all() or np.abs(rows).max() > 1e9:
        raise InputError("a MOT file with a number that is not finite or beyond 1e9", path)
    return rows


def _xyxy(rows: np.ndarray) -> np.ndarray:
    boxes = rows[:, 2:6].copy()
    boxes[:, 2:] += boxes[:, :2]
    return boxes


def _per_frame(truth: np.ndarray, hyp: np.ndarray, min_visibility: float):
    """Per frame: truth ids/boxes (visible enough) and hypothesis ids/boxes with distractors removed."""
    frames = sorted(set(truth[:, 0].astype(int)) | set(hyp[:, 0].astype(int)))
    for f in frames:
        t = truth[truth[:, 0] == f]
        h = hyp[hyp[:, 0] == f]
        if t.shape[1] > 8:
            weak = t[t[:, 8] < min_visibility]
            t = t[t[:, 8] >= min_visibility]
            if len(weak) and len(h):
                # a hypothesis whose centre lies in a weakly visible fruit's box is neither right nor wrong,
                # unless it also overlaps a counted one
                hb, wb = _xyxy(h), _xyxy(weak)
                cx, cy = (hb[:, 0] + hb[:, 2]) / 2, (hb[:, 1] + hb[:, 3]) / 2
                on_weak = ((cx[:, None] >= wb[None, :, 0]) & (cx[:, None] <= wb[None, :, 2])
                           & (cy[:, None] >= wb[None, :, 1]) & (cy[:, None] <= wb[None, :, 3])).any(axis=1)
                if len(t):
                    on_weak &= box_iou(hb, _xyxy(t)).max(axis=1) < 0.5
                h = h[~on_weak]
        yield f, t[:, 1].astype(int), _xyxy(t), h[:, 1].astype(int), _xyxy(h)


def tracking_metrics(truth: np.ndarray, hyp: np.ndarray, min_visibility: float = 0.3, iou: float = 0.5) -> dict:
    """MOTA, IDF1, ID switches (motmetrics, IoU >= ``iou``) and HOTA (TrackEval) of ``hyp`` against ``truth``."""
    import motmetrics as mm  # lazy: motmetrics is slow to import

    acc = mm.MOTAccumulator(auto_id=True)
    frames = list(_per_frame(truth, hyp, min_visibility))
    for _, t_ids, t_boxes, h_ids, h_boxes in frames:
        distance = 1.0 - box_iou(t_boxes, h_boxes)
        distance[distance > 1.0 - iou] = np.nan
        acc.update(t_ids.tolist(), h_ids.tolist(), distance)
    summary = mm.metrics.create().compute(acc, metrics=["mota", "idf1", "num_switches", "precision", "recall"],
                                          name="x")
    result = {key: float(summary[key].iloc[0]) for key in ("mota", "idf1", "precision", "recall")}
    result["id_switches"] = int(summary["num_switches"].iloc[0])
    result["hota"] = hota(frames)
    return result


def hota(frames: list) -> float:
    """HOTA (TrackEval's implementation, averaged over IoU thresholds 0.05-0.95)."""
    with contextlib.redirect_stdout(io.StringIO()):  # TrackEval prints about optional datasets on import
        from trackeval.metrics import HOTA  # lazy: trackeval is slow to import

    gt_index: dict[int, int] = {}
    hyp_index: dict[int, int] = {}
    data = {"gt_ids": [], "tracker_ids": [], "similarity_scores": []}
    for _, t_ids, t_boxes, h_ids, h_boxes in frames:
        data["gt_ids"].append(np.array([gt_index.setdefault(i, len(gt_index)) for i in t_ids], dtype=int))
        data["tracker_ids"].append(np.array([hyp_index.setdefault(i, len(hyp_index)) for i in h_ids], dtype=int))
        data["similarity_scores"].append(box_iou(t_boxes, h_boxes))
    data.update(num_timesteps=len(frames), num_gt_ids=len(gt_index), num_tracker_ids=len(hyp_index),
                num_gt_dets=int(sum(len(x) for x in data["gt_ids"])),
                num_tracker_dets=int(sum(len(x) for x in data["tracker_ids"])))
    if not data["num_gt_dets"] or not data["num_tracker_dets"]:
        return 0.0
    return float(np.mean(HOTA().eval_sequence(data)["HOTA"]))
