"""What the landmarks stage costs: every tree of finished runs placed in 3D again (sfm.landmarks.localize
on its cached tracks and SfM model), with the rejoin candidates where the image says a lost fruit went
(track.refind) and with the 3D-near candidates only, beside the tree's SfM stage as it ran.

    python -m bench landmarks RUN [RUN ...]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from fruitapp.core.types import CameraIntrinsics
from fruitapp.run.session import LoadedRun
from fruitapp.sfm import landmarks as landmarks_module


def _seconds(call) -> tuple[float, object]:
    started = time.perf_counter()
    out = call()
    return time.perf_counter() - started, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    args = parser.parse_args()
    print("| run | sequences | tracks | landmarks, image and 3D candidates (s) | pairs kept | 3D candidates only (s) "
          "| pairs kept | SfM stage (s) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for run in args.runs:
        loaded = LoadedRun(run)
        totals = {"tracks": 0, "both": 0.0, "both_pairs": 0, "near": 0.0, "near_pairs": 0, "sfm": 0.0}
        for unit, outputs in loaded.units.items():  # a row is one sequence, placed in 3D at once
            tracks, sfm = outputs["tracks"], outputs["sfm"].full()
            camera_file = loaded.dataset / unit / "camera.json"
            camera = (CameraIntrinsics(**json.loads(camera_file.read_text())) if camera_file.is_file()
                      else CameraIntrinsics.guess(*outputs["detections"].image_size))
            seconds, both = _seconds(lambda t=tracks, s=sfm, c=camera: landmarks_module.localize(t, s, c))
            reach = landmarks_module.REJOIN_REACH
            landmarks_module.REJOIN_REACH = 0.0
            try:
                near_seconds, near = _seconds(lambda t=tracks, s=sfm, c=camera: landmarks_module.localize(t, s, c))
            finally:
                landmarks_module.REJOIN_REACH = reach
            done = run / "trees" / unit / "sfm.done.json"
            totals["sfm"] += json.loads(done.read_text()).get("seconds", 0.0) if done.exists() else 0.0
            totals["tracks"] += len(tracks.tracks)
            totals["both"] += seconds
            totals["both_pairs"] += len(both.rejoin_pairs)
            totals["near"] += near_seconds
            totals["near_pairs"] += len(near.rejoin_pairs)
        print(f"| {run.name} | {len(loaded.units)} | {totals['tracks']} | {totals['both']:.2f} | {totals['both_pairs']} "
              f"| {totals['near']:.2f} | {totals['near_pairs']} | {totals['sfm']:.1f} |")


if __name__ == "__main__":
    main()
