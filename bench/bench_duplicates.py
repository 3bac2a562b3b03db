"""Is the duplicate rule's distance right? For pairs of counted tracks never seen in one frame together,
the 3D distance between their landmarks in units of their mean radius: pairs on the same true fruit
(doubles the rule should merge) against pairs on different fruit (which it must not merge); and the
same for the joint-triangulation scores of the landmarks' rejoin pairs (tracks near in 3D, or starting
where the image says a lost fruit would be). Pairs on two fruit are not all joined: the association
never joins two groups that hold two things seen at once (count.fruits); what the rules do to the
count is in the per-fruit breakdown's choice tables (fruit_errors --try).

    python -m bench duplicates RUN [RUN ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bench.bench_correction import load
from fruitapp.core.types import Reason
from fruitapp.count.correct import correct


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    args = parser.parse_args()
    same, diff = [], []
    joint_same, joint_diff = [], []
    for run in args.runs:
        trees, base = load(run)
        for _, tracks, landmarks, labels, _ in trees:
            for (a, b), score in zip(landmarks.rejoin_pairs.tolist(), landmarks.rejoin_scores.tolist()):
                fa, fb = labels.get(a, 0), labels.get(b, 0)
                if fa and fb:
                    (joint_same if fa == fb else joint_diff).append(score)
            counted = tracks.counted(base.min_age(tracks))
            row = {int(t): i for i, t in enumerate(landmarks.track_ids)}
            lm = correct(landmarks[np.array([row[t.track_id] for t in counted], dtype=np.int64)], base)
            keep = np.flatnonzero(lm.landmarks.localized & (lm.reasons != Reason.DEPTH))
            for i, a in enumerate(keep):
                for b in keep[i + 1:]:
                    fa, fb = labels[int(lm.track_ids[a])], labels[int(lm.track_ids[b])]
                    marks = lm.landmarks
                    together = marks.first_frames[b] <= marks.last_frames[a] and marks.first_frames[a] <= marks.last_frames[b]
                    if not fa or not fb or together:
                        continue
                    d = np.linalg.norm(marks.positions_world[a] - marks.positions_world[b]) / ((marks.radii[a] + marks.radii[b]) / 2)
                    (same if fa == fb else diff).append(d)
    same, diff = np.array(same), np.array(diff)
    print(f"{len(same)} pairs on one fruit (median distance {np.median(same):.1f} radii), {len(diff)} pairs on two\n")
    print("| duplicate_distance (radii) | doubles merged | different fruit merged by mistake |")
    print("| ---: | ---: | ---: |")
    for factor in (1, 2, 3, 5):
        print(f"| {factor} | {int((same < factor).sum())} of {len(same)} | {int((diff < factor).sum())} |")
    joint_same, joint_diff = np.array(joint_same), np.array(joint_diff)
    print(f"\nJoint triangulation (the landmarks' rejoin pairs, all tracks): {len(joint_same)} candidate pairs on one "
          f"fruit, {len(joint_diff)} on two\n")
    print("| duplicate_reprojection (blob radii) | pairs on one fruit | pairs on two fruit |")
    print("| ---: | ---: | ---: |")
    for threshold in (0.25, 0.35, 0.5, 0.75):
        print(f"| {threshold} | {int((joint_same < threshold).sum())} | {int((joint_diff < threshold).sum())} |")


if __name__ == "__main__":
    main()
