"""The paper's tracker against SORT, ByteTrack, OC-SORT and BoT-SORT (the `trackers` package), same detections.

For every tree of the given rendered datasets: detections come from the shipped segmenter (cached in
RUN/); every tracker sees the same detections and frames; a track id is counted once it has at least the
paper tracker's auto age threshold (a third of the frames a fruit stays in view). Metrics against the
rendered truth: count L1 / error mean / error std (uncorrected counts), IDF1, HOTA, MOTA, and tracking
frames per second (detection excluded; KLT and camera-motion compensation included).

    python -m bench trackers DATASET [DATASET ...] --run-root /tmp/bench_runs

The `trackers` and `supervision` packages are in the main install (`make install` adds them without
their opencv-python dependency, which would clash with opencv-python-headless): ByteTrack is also
fruitapp's second tracker (``track.method = "bytetrack"``, fruitapp/track/bytetrack.py).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from fruitapp.core.atomic import load_npz
from fruitapp.core.config import PipelineConfig, TrackConfig
from fruitapp.core.types import SequenceDetections, TreeResult
from fruitapp.count.counting import TreeView
from fruitapp.inputs.datasets import open_dataset
from fruitapp.metrics.counts import count_metrics
from fruitapp.metrics.mot import read_mot, tracking_metrics, tracks_to_rows
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.stages import DEFAULT_STAGES, Pipeline
from fruitapp.track.tracker import track_sequence


def _detections(dataset: Path, run: Path) -> dict[str, SequenceDetections]:
    def counter(tree, outputs, correct, gt):
        return TreeView(TreeResult(tree, 0, 0, gt), None, 0)

    count_dataset(dataset, run, PipelineConfig(), pipeline=Pipeline(stages=DEFAULT_STAGES[:1], counter=counter))
    return {s.name: SequenceDetections.from_arrays(load_npz(run / "trees" / s.name / "detections.npz"))
            for s in open_dataset(dataset).sequences}


def generic_tracker_rows(name: str, frames: list[np.ndarray], detections: SequenceDetections) -> tuple[np.ndarray, float]:
    """MOT rows (frame, id, x, y, w, h) from one of the `trackers` package's trackers, and its seconds."""
    import supervision as sv
    import trackers

    make = {
        "SORT": lambda: trackers.SORTTracker(frame_rate=10),
        "ByteTrack": lambda: trackers.ByteTrackTracker(frame_rate=10),
        "OC-SORT": lambda: trackers.OCSORTTracker(frame_rate=10),
        "BoT-SORT": lambda: trackers.BoTSORTTracker(frame_rate=10, enable_cmc=True),
    }[name]
    tracker = make()
    rows = []
    seconds = 0.0
    for k, (image, det) in enumerate(zip(frames, detections.frames)):
        sv_det = sv.Detections(xyxy=det.boxes.astype(np.float32).reshape(-1, 4),
                               confidence=det.scores.astype(np.float32), class_id=np.zeros(len(det), dtype=int))
        start = time.perf_counter()
        out = tracker.update(sv_det, frame=image)
        seconds += time.perf_counter() - start
        if out.tracker_id is None:
            continue
        for box, tid in zip(out.xyxy, out.tracker_id):
            if tid >= 0:
                rows.append((k + 1, tid + 1, box[0], box[1], box[2] - box[0], box[3] - box[1]))
    return np.array(rows, dtype=np.float64).reshape(-1, 6), seconds


def count_rows(rows: np.ndarray, min_age: int) -> int:
    if not len(rows):
        return 0
    _, ages = np.unique(rows[:, 1], return_counts=True)
    return int((ages >= min_age).sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", type=Path, nargs="+")
    parser.add_argument("--run-root", type=Path, default=Path("/tmp/fruitapp_bench_runs"))
    parser.add_argument("--trackers", nargs="+", default=["paper", "paper+coast", "SORT", "ByteTrack", "OC-SORT", "BoT-SORT"])
    args = parser.parse_args()
    table: dict[str, dict] = {name: {"est": {}, "truth": {}, "metrics": [], "seconds": 0.0, "frames": 0}
                              for name in args.trackers}
    for dataset in args.datasets:
        detections = _detections(dataset, args.run_root / dataset.name)
        truth = open_dataset(dataset).ground_truth
        for tree, det in detections.items():
            key = f"{dataset.name}/{tree}"
            images = [cv2.imread(str(p)) for p in sorted((dataset / tree / "frames").glob("*.jpg"))]
            grays = [cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in images]
            mot_truth = read_mot(dataset / tree / "gt" / "mot_gt.txt")
            start = time.perf_counter()
            paper = track_sequence(grays, det, TrackConfig())
            paper_seconds = time.perf_counter() - start
            min_age = paper.auto_min_age(1 / 3)  # the paper's third
            for name in args.trackers:
                if name.startswith("paper"):
                    config = TrackConfig(max_missed=2) if name == "paper+coast" else TrackConfig()
                    start = time.perf_counter()
                    tracks = paper if name == "paper" else track_sequence(grays, det, config)
                    seconds = paper_seconds if name == "paper" else time.perf_counter() - start
                    rows = tracks_to_rows(tracks)
                    estimate = len(tracks.counted(min_age))
                else:
                    rows, seconds = generic_tracker_rows(name, images, det)
                    estimate = count_rows(rows, min_age)
                entry = table[name]
                entry["est"][key] = estimate
                entry["truth"][key] = truth[tree]
                entry["metrics"].append(tracking_metrics(mot_truth, rows))
                entry["seconds"] += seconds
                entry["frames"] += len(grays)
                print(f"{key} {name}: count {estimate} / truth {truth[tree]}", file=sys.stderr, flush=True)
    print("| tracker | count / truth | count L1 | error mean % | error std % | IDF1 | HOTA | MOTA | frames/s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, entry in table.items():
        m = count_metrics(entry["est"], entry["truth"])
        mean = {k: float(np.mean([x[k] for x in entry["metrics"]])) for k in ("idf1", "hota", "mota")}
        print(f"| {name} | {sum(entry['est'].values())} / {sum(entry['truth'].values())} | {m.l1} | "
              f"{m.error_mean_pct:.1f} | {m.error_std_pct:.1f} | {mean['idf1']:.3f} | {mean['hota']:.3f} | {mean['mota']:.3f} | "
              f"{entry['frames'] / max(entry['seconds'], 1e-9):.0f} |")


if __name__ == "__main__":
    main()
