"""How well the shipped segmenter finds fruit in rendered frames (a check that renders look like the real tiles).

Truth: the MOT boxes of target fruit at least 30% visible in that frame; detections whose centre falls on a
background-row fruit or a decoy are not counted as false positives (the segmenter cannot know rows).

    python bench/bench_synth_detection.py DATASET [--every 5]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from fruitapp.core.config import SegmentConfig
from fruitapp.metrics.counts import DetectionMetrics, matched_detections
from fruitapp.segment.infer import Segmenter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--visible", type=float, default=0.3)
    args = parser.parse_args()
    segmenter = Segmenter.from_config(SegmentConfig())
    total = DetectionMetrics(0, 0, 0)
    for tree in sorted(p for p in args.dataset.iterdir() if (p / "gt").is_dir()):
        mot = np.loadtxt(tree / "gt" / "mot_gt.txt", delimiter=",", ndmin=2)
        frames = sorted((tree / "frames").glob("*.jpg"))
        metrics = DetectionMetrics(0, 0, 0)
        for k in range(0, len(frames), args.every):
            rows = mot[(mot[:, 0] == k + 1)]
            boxes = rows[:, 2:6].copy()
            boxes[:, 2:] += boxes[:, :2]
            strong = rows[:, 8] >= args.visible
            det = segmenter.detect(cv2.imread(str(frames[k])))
            hit_strong = matched_detections(det.centers, det.boxes, det.scores, boxes[strong])
            # detections on weakly visible target fruit are neither right nor wrong
            rest = ~hit_strong
            hit_weak = np.zeros(len(det), bool)
            hit_weak[rest] = matched_detections(det.centers[rest], det.boxes[rest], det.scores[rest], boxes[~strong])
            tp = int(hit_strong.sum())
            metrics = metrics + DetectionMetrics(tp, int((~hit_strong & ~hit_weak).sum()), int(strong.sum()) - tp)
        print(f"{tree.name}: P {metrics.precision:.3f} R {metrics.recall:.3f} F1 {metrics.f1:.3f}")
        total = total + metrics
    print(f"all: P {total.precision:.3f} R {total.recall:.3f} F1 {total.f1:.3f}")


if __name__ == "__main__":
    main()
