"""Automatic split of a whole-row video into trees, against the rendered truth: the rendered trees'
sequences are joined into one video (each tree's pass starts and ends where the camera sees only the
gap), and the cuts found are compared with the true boundaries.

    python -m bench split DATASET [DATASET ...] [--step 2]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import cv2

from fruitapp.core.config import SegmentConfig
from fruitapp.run.split import blob_areas_per_frame, gaps_to_ranges, near_row_counts
from fruitapp.segment.infer import Segmenter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", type=Path, nargs="+")
    parser.add_argument("--step", type=int, default=2)
    args = parser.parse_args()
    segmenter = Segmenter.from_config(SegmentConfig())
    print("| dataset | trees | true cuts | found (gaps only) | found (number of trees given) |")
    print("| --- | ---: | --- | --- | --- |")
    for dataset in args.datasets:
        trees = sorted(p for p in dataset.iterdir() if (p / "frames").is_dir())
        frames = [f for t in trees for f in sorted((t / "frames").glob("*.jpg"))]
        lengths = [len(list((t / "frames").glob("*.jpg"))) for t in trees]
        truth = [sum(lengths[:i]) for i in range(1, len(trees))]
        with tempfile.TemporaryDirectory() as tmp:
            video = Path(tmp) / "row.avi"
            first = cv2.imread(str(frames[0]))
            writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, first.shape[1::-1])
            for f in frames:
                writer.write(cv2.imread(str(f)))
            writer.release()
            counts = near_row_counts(blob_areas_per_frame(video, lambda image: segmenter.detect(image).areas,
                                                          step=args.step))
        gaps = [r.start for r in gaps_to_ranges(counts, step=args.step, frames=len(frames))[1:]]
        known = [r.start for r in gaps_to_ranges(counts, step=args.step, frames=len(frames), trees=len(trees))[1:]]
        print(f"| {dataset.name} | {len(trees)} | {truth} | {gaps} | {known} |", flush=True)


if __name__ == "__main__":
    main()
