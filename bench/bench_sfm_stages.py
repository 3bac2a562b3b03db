"""SfM time by stage (features, matching, mapping) with COLMAP options changed one at a time, on one
rendered day tree (fruit-focused images): which option buys the time, at what cost in registration
and landmark error. ``bench/bench_sfm.py`` measures the adopted defaults across image modes.

    python bench/bench_sfm_stages.py [--frames 60] [--size 1280x960] [--only "first octave 0"]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_correction import label_tracks  # noqa: E402
from bench_sfm import umeyama  # noqa: E402

from fruitapp.config import PipelineConfig, SfmConfig  # noqa: E402
from fruitapp.io import open_dataset, read_camera  # noqa: E402
from fruitapp.landmarks import localize  # noqa: E402
from fruitapp.mot import read_mot  # noqa: E402
from fruitapp.pipeline import DEFAULT_STAGES, Pipeline, count_dataset  # noqa: E402
from fruitapp.runfolder import load_npz  # noqa: E402
from fruitapp.sfm import _quiet_colmap, _to_result, background_colour, fruit_focused  # noqa: E402
from fruitapp.synth import preset, render_dataset  # noqa: E402
from fruitapp.types import SequenceDetections, SequenceTracks, TreeResult  # noqa: E402

VARIANTS = {
    "COLMAP's first octave -1": dict(first_octave=-1),
    "first octave 0 (default)": dict(),
    "first octave 0, global BA ratio 1.3, 25 iterations": dict(global_ratio=1.3, global_iters=25),
    "first octave 0, overlap 4": dict(overlap=4),
    "first octave 0, 2048 features": dict(max_features=2048),
}


def run_variant(image_dir: Path, names, camera, work: Path, *, first_octave=0, max_size=1024, overlap=6,
                max_features=4096, global_ratio=1.1, global_iters=50):
    import pycolmap

    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    database = work / "database.db"
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{camera.fx},{camera.fy},{camera.cx},{camera.cy}"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads, extraction.use_gpu = 2, False
    extraction.sift.max_num_features, extraction.max_image_size = max_features, max_size
    extraction.sift.first_octave = first_octave
    times = [time.perf_counter()]
    pycolmap.extract_features(database, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)
    times.append(time.perf_counter())
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap, pairing.num_threads = overlap, 2
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads, matching.use_gpu = 2, False
    pycolmap.match_sequential(database, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu)
    times.append(time.perf_counter())
    options = pycolmap.IncrementalPipelineOptions()
    options.ba_refine_focal_length = options.ba_refine_principal_point = options.ba_refine_extra_params = False
    options.num_threads, options.random_seed = 2, 0
    options.ba_global_frames_ratio = options.ba_global_points_ratio = global_ratio
    options.ba_global_max_num_iterations = global_iters
    models = pycolmap.incremental_mapping(database, image_dir, work / "sparse", options=options)
    times.append(time.perf_counter())
    return _to_result(models, names), np.diff(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--size", default="1280x960")
    parser.add_argument("--only", nargs="+", help="variants whose name contains one of these")
    args = parser.parse_args()
    width, height = (int(x) for x in args.size.split("x"))
    _quiet_colmap()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        render_dataset(tmp / "d", preset("day", width=width, height=height), trees=1, frames=args.frames, seed=11)
        count_dataset(tmp / "d", tmp / "run", PipelineConfig(),
                      pipeline=Pipeline(stages=DEFAULT_STAGES[:2], counter=lambda t, o, c, g: TreeResult(t, 0, 0, g)))
        tree = tmp / "d" / "tree_01"
        det = SequenceDetections.from_arrays(load_npz(tmp / "run" / "trees" / "tree_01" / "detections.npz"))
        tracks = SequenceTracks.from_arrays(load_npz(tmp / "run" / "trees" / "tree_01" / "tracks.npz"))
        camera = read_camera(tree / "camera.json")
        names = [f"{k:04d}.png" for k in range(len(det.frames))]
        images = [f.image for f in open_dataset(tmp / "d").sequence("tree_01").open()]
        background = background_colour(images)
        (tmp / "fruit").mkdir()
        for image, name, d in zip(images, names, det.frames):
            cv2.imwrite(str(tmp / "fruit" / name), fruit_focused(image, d.boxes, background, SfmConfig()))
        fruits = np.genfromtxt(tree / "gt" / "fruits.csv", delimiter=",", names=True, dtype=None, encoding=None)
        truth_xyz = {int(r["id"]): np.array([r["x"], r["y"], r["z"]]) for r in fruits}
        labels = label_tracks(tracks.tracks, read_mot(tree / "gt" / "mot_gt.txt"))
        print(f"day tree, {args.frames} fruit-focused frames at {args.size}\n")
        print("| variant | features s | matching s | mapping s | total s | registered | landmark error % |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        for label, options in VARIANTS.items():
            if args.only and not any(o in label for o in args.only):
                continue
            result, seconds = run_variant(tmp / "fruit", names, camera, tmp / "work", **options)
            landmarks = localize(tracks, result, camera)
            rows = [i for i, t in enumerate(tracks.tracks) if labels[t.track_id] and landmarks.localized[i]]
            error = float("nan")
            if len(rows) >= 4:
                found = landmarks.positions_world[rows]
                truth = np.array([truth_xyz[labels[tracks.tracks[i].track_id]] for i in rows])
                s, r, t = umeyama(found, truth)
                residual = np.linalg.norm(truth - (s * found @ r.T + t), axis=1)
                error = 100 * float(np.median(residual)) / (2 * preset("day").canopy[0])
            print(f"| {label} | {seconds[0]:.1f} | {seconds[1]:.1f} | {seconds[2]:.1f} | {seconds.sum():.1f} | "
                  f"{int(result.registered.sum())}/{len(names)} | {error:.1f} |", flush=True)


if __name__ == "__main__":
    main()
