"""SfM modes on one rendered tree: fruit-focused images (the paper's), whole images, and whole images
with COLMAP's own masks (mask_path: the same fruit boxes + margin). Time, registered frames, mean
reprojection error, and landmark error against the rendered truth after a similarity alignment.

    python -m bench sfm [--frames 60] [--size 1280x960] [--preset day]
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bench.common import fit_similarity, label_tracks, size, stopwatch
from fruitapp.core.atomic import load_npz
from fruitapp.core.config import PipelineConfig, SfmConfig
from fruitapp.core.types import SequenceDetections, SequenceTracks, TreeResult
from fruitapp.count.counting import TreeView
from fruitapp.inputs.datasets import open_dataset, read_camera
from fruitapp.metrics.mot import read_mot
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.stages import DEFAULT_STAGES, Pipeline
from fruitapp.sfm.colmap import reconstruct
from fruitapp.sfm.fruitfocus import background_colour, fruit_focused, fruit_mask
from fruitapp.sfm.landmarks import localize
from fruitapp.synth import preset, render_dataset


@dataclass
class RenderedTree:
    """One rendered tree with its detections and tracks, and the truth to score landmarks against."""

    preset: str
    camera: object
    images: list
    names: list[str]
    detections: SequenceDetections
    tracks: SequenceTracks
    labels: dict[int, int]
    truth_xyz: dict[int, np.ndarray]


def render_tree(tmp: Path, preset_name: str, width: int, height: int, frames: int) -> RenderedTree:
    """Render one tree (seed 11) into ``tmp`` and run the detection and tracking stages on it."""
    render_dataset(tmp / "d", preset(preset_name, width=width, height=height), trees=1, frames=frames, seed=11)

    def counter(tree, outputs, correct, gt):
        return TreeView(TreeResult(tree, 0, 0, gt), None, 0)

    count_dataset(tmp / "d", tmp / "run", PipelineConfig(), pipeline=Pipeline(stages=DEFAULT_STAGES[:2], counter=counter))
    tree = tmp / "d" / "tree_01"
    tracks = SequenceTracks.from_arrays(load_npz(tmp / "run" / "trees" / "tree_01" / "tracks.npz"))
    images = [f.image for f in open_dataset(tmp / "d").sequence("tree_01").open()]
    fruits = np.genfromtxt(tree / "gt" / "fruits.csv", delimiter=",", names=True, dtype=None, encoding=None)
    return RenderedTree(
        preset=preset_name, camera=read_camera(tree / "camera.json"), images=images,
        names=[f"{k:04d}.png" for k in range(len(images))],
        detections=SequenceDetections.from_arrays(load_npz(tmp / "run" / "trees" / "tree_01" / "detections.npz")),
        tracks=tracks, labels=label_tracks(tracks.tracks, read_mot(tree / "gt" / "mot_gt.txt")),
        truth_xyz={int(r["id"]): np.array([r["x"], r["y"], r["z"]]) for r in fruits})


def landmark_error(tree: RenderedTree, result) -> float:
    """Median distance of the tracks' landmarks from their true fruit after a similarity alignment,
    as a percentage of the canopy width (NaN with fewer than 4 placed fruit)."""
    landmarks = localize(tree.tracks, result, tree.camera)
    ids = [i for i, t in enumerate(tree.tracks.tracks) if tree.labels[t.track_id] and landmarks.localized[i]]
    if len(ids) < 4:
        return float("nan")
    found = landmarks.positions_world[ids]
    truth = np.array([tree.truth_xyz[tree.labels[tree.tracks.tracks[i].track_id]] for i in ids])
    s, r, t = fit_similarity(found, truth)
    residual = np.linalg.norm(truth - (s * found @ r.T + t), axis=1)
    return 100 * float(np.median(residual)) / (2 * preset(tree.preset).canopy[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--size", default="1280x960")
    parser.add_argument("--preset", default="day")
    parser.add_argument("--max-image-side", type=int, default=SfmConfig().max_image_side)
    parser.add_argument("--overlap", type=int, default=SfmConfig().sequential_overlap)
    parser.add_argument("--first-octave", type=int, default=SfmConfig().sift_first_octave)
    parser.add_argument("--modes", nargs="+", default=["fruit", "full", "masks"])
    args = parser.parse_args()
    width, height = size(args.size)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        tree = render_tree(tmp, args.preset, width, height, args.frames)
        config = SfmConfig(max_image_side=args.max_image_side, sequential_overlap=args.overlap,
                           sift_first_octave=args.first_octave)
        background = background_colour(tree.images)
        folders = {m: tmp / m for m in args.modes}
        for folder in folders.values():
            folder.mkdir()
        (tmp / "mask_files").mkdir()
        for image, name, d in zip(tree.images, tree.names, tree.detections.frames):
            for mode, folder in folders.items():
                cv2.imwrite(str(folder / name), fruit_focused(image, d.boxes, background, config) if mode == "fruit" else image)
            cv2.imwrite(str(tmp / "mask_files" / f"{name}.png"), fruit_mask(image.shape[:2], d.boxes, config.margin_px))
        blobs = sum(len(d) for d in tree.detections.frames) / len(tree.detections.frames)
        print(f"{args.preset} tree, {args.frames} frames at {args.size}, {blobs:.0f} fruit blobs per frame; SIFT at most "
              f"{args.max_image_side} px, first octave {args.first_octave}, sequential overlap {args.overlap}\n")
        print("| images | SfM seconds | registered | mean reprojection error (px) | SIFT features per image | "
              "landmark error (median, % of canopy width) |")
        print("| --- | ---: | ---: | ---: | ---: | ---: |")
        for mode, folder in folders.items():
            with stopwatch() as watch:
                result = reconstruct(folder, tree.camera, tmp / f"colmap_{mode}", image_names=tree.names,
                                     overlap=config.sequential_overlap, max_image_size=config.max_image_side,
                                     first_octave=config.sift_first_octave,
                                     mask_dir=tmp / "mask_files" if mode == "masks" else None)
            seconds = watch.seconds
            label = {"fruit": "fruit-focused (paper)", "full": "whole images", "masks": "whole images + COLMAP masks"}[mode]
            print(f"| {label} | {seconds:.1f} | {int(result.registered.sum())}/{len(tree.names)} | "
                  f"{result.mean_reprojection_error:.2f} | {result.features_per_image:.0f} | "
                  f"{landmark_error(tree, result):.1f} |", flush=True)


if __name__ == "__main__":
    main()
