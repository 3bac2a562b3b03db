"""SfM time by stage (features, matching, mapping) with COLMAP options changed one at a time, on one
rendered day tree (fruit-focused images): which option buys the time, at what cost in registration
and landmark error. ``python -m bench sfm`` measures the defaults across image modes.

    python -m bench sfm_stages [--frames 60] [--size 1280x960] [--only "first octave 0"]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import cv2

from bench.bench_sfm import landmark_error, render_tree
from bench.common import size
from fruitapp.core.config import SfmConfig
from fruitapp.sfm.colmap import ColmapOptions, colmap_options, reconstruct
from fruitapp.sfm.fruitfocus import background_colour, fruit_focused


def _global_ba(ratio: float, iterations: int):
    def change(options: ColmapOptions) -> None:
        options.mapping.ba_global_frames_ratio = options.mapping.ba_global_points_ratio = ratio
        options.mapping.ba_global_max_num_iterations = iterations
    return change


VARIANTS = {
    # name: (colmap_options arguments, a change to the built options)
    "COLMAP's first octave -1": (dict(first_octave=-1), None),
    "first octave 0 (default)": (dict(first_octave=0), None),
    "first octave 0, global BA ratio 1.3, 25 iterations": (dict(first_octave=0), _global_ba(1.3, 25)),
    "first octave 0, overlap 4": (dict(first_octave=0, overlap=4), None),
    "first octave 0, 2048 features": (dict(first_octave=0, max_features=2048), None),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--size", default="1280x960")
    parser.add_argument("--only", nargs="+", help="variants whose name contains one of these")
    args = parser.parse_args()
    width, height = size(args.size)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        tree = render_tree(tmp, "day", width, height, args.frames)
        background = background_colour(tree.images)
        (tmp / "fruit").mkdir()
        for image, name, d in zip(tree.images, tree.names, tree.detections.frames):
            cv2.imwrite(str(tmp / "fruit" / name), fruit_focused(image, d.boxes, background, SfmConfig()))
        print(f"day tree, {args.frames} fruit-focused frames at {args.size}\n")
        print("| variant | features s | matching s | mapping s | total s | registered | landmark error % |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        for label, (arguments, change) in VARIANTS.items():
            if args.only and not any(o in label for o in args.only):
                continue
            options = colmap_options(tree.camera, **arguments)
            if change:
                change(options)
            result = reconstruct(tmp / "fruit", tree.camera, tmp / "work", image_names=tree.names, options=options)
            seconds = result.stage_seconds
            print(f"| {label} | {seconds['features']:.1f} | {seconds['matching']:.1f} | {seconds['mapping']:.1f} | "
                  f"{sum(seconds.values()):.1f} | {int(result.registered.sum())}/{len(tree.names)} | "
                  f"{landmark_error(tree, result):.1f} |", flush=True)


if __name__ == "__main__":
    main()
