"""How well the shipped segmenter finds fruit in rendered frames (a check that renders look like the real tiles).

Truth: the MOT boxes of target fruit at least 30% visible in that frame; detections whose centre falls on a
background-row fruit or a decoy are not counted as false positives (the segmenter cannot know rows).

    python -m bench synth_detection DATASET [DATASET ...] [--every 5]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from fruitapp.core.config import SegmentConfig
from fruitapp.metrics.detection import DetectionMetrics, matched_detections
from fruitapp.segment.infer import Segmenter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", type=Path, nargs="+")
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--visible", type=float, default=0.3)
    args = parser.parse_args()
    segmenter = Segmenter.from_config(SegmentConfig())
    print("| dataset | F1 per tree | all: precision | recall | F1 |")
    print("| --- | --- | ---: | ---: | ---: |")
    for dataset in args.datasets:
        per_tree, total = score_dataset(segmenter, dataset, args.every, args.visible)
        print(f"| {dataset.name} | {', '.join(f'{m.f1:.3f}' for m in per_tree)} | {total.precision:.3f} | "
              f"{total.recall:.3f} | {total.f1:.3f} |", flush=True)


def score_dataset(segmenter: Segmenter, dataset: Path, every: int, visible: float):
    """Each tree's detection metrics over every ``every``-th frame, and all trees'."""
    per_tree, total = [], DetectionMetrics(0, 0, 0)
    for tree in sorted(p for p in dataset.iterdir() if (p / "gt").is_dir()):
        mot = np.loadtxt(tree / "gt" / "mot_gt.txt", delimiter=",", ndmin=2)
        frames = sorted((tree / "frames").glob("*.jpg"))
        metrics = DetectionMetrics(0, 0, 0)
        for k in range(0, len(frames), every):
            rows = mot[(mot[:, 0] == k + 1)]
            boxes = rows[:, 2:6].copy()
            boxes[:, 2:] += boxes[:, :2]
            strong = rows[:, 8] >= visible
            det = segmenter.detect(cv2.imread(str(frames[k])))
            hit_strong = matched_detections(det.centers, det.boxes, det.scores, boxes[strong])
            # detections on weakly visible target fruit are neither right nor wrong
            rest = ~hit_strong
            hit_weak = np.zeros(len(det), bool)
            hit_weak[rest] = matched_detections(det.centers[rest], det.boxes[rest], det.scores[rest], boxes[~strong])
            tp = int(hit_strong.sum())
            metrics = metrics + DetectionMetrics(tp, int((~hit_strong & ~hit_weak).sum()), int(strong.sum()) - tp)
        per_tree.append(metrics)
        total = total + metrics
    return per_tree, total


if __name__ == "__main__":
    main()
