"""The poses of the frames between keyframes, four ways, against every-frame SfM of the same
trees: straight lines between the keyframes (slerp), cubic splines (``keyframes.interpolate_poses``),
straight lines refined by a PnP on the fruit the keyframes' points place, and registered to the
keyframes' model by their keypoints followed into each frame (``register.register_between``, what the
preset does; the seconds it took are printed). For each: the rotation error
of those frames, in degrees, after the similarity that lays the keyframes on every-frame SfM's, and
each tree's corrected count from the same tracks (the duplicate rule's rejections shown: its joint
fits need the blob centres to meet within a blob radius).

    python -m bench keyframe_poses DATA KEYFRAME_RUN EVERY_FRAME_RUN

``KEYFRAME_RUN``: a finished ``--preset realtime`` run of ``DATA`` (its keyframes are the frames
with SfM observations), ``EVERY_FRAME_RUN`` one with every-frame SfM (``python -m bench realtime
--settings every realtime`` leaves both in its ``--work`` folder).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from fruitapp.core.atomic import load_npz
from fruitapp.core.config import CorrectConfig
from fruitapp.core.types import CameraIntrinsics, SequenceTracks
from fruitapp.count.counting import count_tree
from fruitapp.inputs.datasets import read_camera
from fruitapp.inputs.frames import read_image
from fruitapp.sfm.colmap import SfmResult, model_image_name
from fruitapp.sfm.keyframes import interpolate_poses
from fruitapp.sfm.landmarks import MIN_POINTS, localize, points_on_fruit, robust_mean
from fruitapp.sfm.merge import centres, similarity_between
from fruitapp.sfm.register import register_between


def straight_lines(cam_from_world: np.ndarray, registered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations slerped, centres on straight lines between the keyframes."""
    known = np.flatnonzero(registered)
    poses, filled = cam_from_world.copy(), registered.copy()
    wanted = np.setdiff1d(np.arange(known[0], known[-1] + 1), known)
    rotation = Slerp(known.astype(float), Rotation.from_matrix(cam_from_world[known, :, :3]))(wanted.astype(float)).as_matrix()
    where = centres(cam_from_world[known])
    centre = np.stack([np.interp(wanted, known, where[:, axis]) for axis in range(3)], axis=1)
    poses[wanted, :, :3] = rotation
    poses[wanted, :, 3] = -np.einsum("kij,kj->ki", rotation, centre)
    filled[wanted] = True
    return poses, filled


def refined_on_fruit(model: SfmResult, between: np.ndarray, tracks: SequenceTracks, camera: CameraIntrinsics,
                     min_fruit: int = 8) -> np.ndarray:
    """Straight-line poses of the frames ``between`` keyframes refined by ``cv2.solvePnP`` (from the
    interpolated pose) on the fruit placed by the keyframes' points against their blob centres."""
    seen: dict[int, tuple[list, list]] = {}
    for track in tracks.tracks:
        points = points_on_fruit(track, model)
        if len(points) < MIN_POINTS:
            continue
        centre = robust_mean(points)
        for frame, pixel in zip(track.frames, track.centers):
            if between[frame]:
                seen.setdefault(int(frame), ([], []))[0].append(centre)
                seen[int(frame)][1].append(pixel)
    poses = model.cam_from_world.copy()
    for frame, (fruit, pixels) in seen.items():
        if len(fruit) < min_fruit:
            continue
        xyz, uv = np.array(fruit), np.array(pixels)
        pose = poses[frame]
        before, use = misses(pose, xyz, uv, camera), np.ones(len(xyz), bool)
        for _ in range(2):  # the second time without the fruit that missed by over 3x the median
            ok, rvec, tvec = cv2.solvePnP(xyz[use], uv[use], camera.matrix, None, cv2.Rodrigues(pose[:, :3])[0],
                                          pose[:, 3].reshape(3, 1).copy(), useExtrinsicGuess=True,
                                          flags=cv2.SOLVEPNP_ITERATIVE)
            candidate = np.hstack([cv2.Rodrigues(rvec)[0], tvec.reshape(3, 1)]) if ok else pose
            after = misses(candidate, xyz, uv, camera)
            if not ok or not np.median(after) < np.median(before):
                break
            pose, before = candidate, after
            use = after <= 3 * np.median(after)
            if use.sum() < min_fruit:
                break
        poses[frame] = pose
    return poses


def misses(cam_from_world: np.ndarray, xyz: np.ndarray, uv: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Pixel distances of ``xyz`` projected by the pose from ``uv`` (inf behind the camera)."""
    seen = xyz @ cam_from_world[:, :3].T + cam_from_world[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        projected = seen[:, :2] / seen[:, 2:] * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    return np.where(seen[:, 2] > 0, np.linalg.norm(projected - uv, axis=1), np.inf)


def rotation_errors(poses: np.ndarray, every: SfmResult, keyframes: np.ndarray, between: np.ndarray) -> np.ndarray:
    """Degrees between the poses of the frames ``between`` and every-frame SfM's, after the
    similarity that lays the keyframes on every-frame SfM's."""
    both = keyframes & every.registered
    transform = similarity_between(every.cam_from_world[both], poses[both])
    moved = transform.poses(poses[between])
    relative = np.einsum("kji,kjl->kil", moved[:, :, :3], every.cam_from_world[between][:, :, :3])
    return np.degrees(np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def keyframe_model(keyed: SfmResult, keyframes: np.ndarray) -> SfmResult:
    """The keyframes' own model out of a keyframe run (its images in order: the keyframes alone)."""
    keys = np.flatnonzero(keyframes)
    return dataclasses.replace(keyed, image_names=[keyed.image_names[k] for k in keys], registered=keyed.registered[keys],
                               cam_from_world=keyed.cam_from_world[keys])


def load(run: Path, tree: str) -> tuple[SequenceTracks, SfmResult]:
    return (SequenceTracks.from_arrays(load_npz(run / "trees" / tree / "tracks.npz")),
            SfmResult.from_arrays(load_npz(run / "trees" / tree / "sfm.npz")))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("keyframe_run", type=Path)
    parser.add_argument("every_run", type=Path)
    args = parser.parse_args()
    ways = ("straight lines", "splines", "lines + PnP on fruit", "registered")
    print("| tree | every-frame count (duplicates) | " + " | ".join(f"{w}: rotation error median / max, count (duplicates)"
                                                          for w in ways) + " |")
    print("| --- | --- |" + " --- |" * len(ways))
    totals, errors = {"every": 0, **{w: 0 for w in ways}}, {w: [] for w in ways}
    registering = 0.0
    for tree in sorted(p.name for p in (args.keyframe_run / "trees").iterdir()):
        camera = read_camera(args.data / tree / "camera.json")
        tracks, keyed = load(args.keyframe_run, tree)
        every_tracks, every = load(args.every_run, tree)
        keyframes = np.array([n in keyed.observations for n in keyed.image_names]) & keyed.registered
        only_keys = np.where(keyframes[:, None, None], keyed.cam_from_world, np.nan)
        lines, filled = straight_lines(only_keys, keyframes)
        between = filled & ~keyframes
        line_model = dataclasses.replace(keyed, registered=filled, cam_from_world=lines)
        splines = interpolate_poses(only_keys, keyframes)[0]
        started = time.perf_counter()
        registered = interpolate_poses(*register_between(
            ((model_image_name(f.name), read_image(f)) for f in sorted((args.data / tree / "frames").iterdir())),
            keyed.image_names, np.flatnonzero(keyframes), keyframe_model(keyed, keyframes), splines, camera))[0]
        registering += time.perf_counter() - started
        models = {"straight lines": line_model,
                  "splines": dataclasses.replace(keyed, cam_from_world=splines, registered=filled),
                  "lines + PnP on fruit": dataclasses.replace(line_model, cam_from_world=refined_on_fruit(
                      line_model, between, tracks, camera)),
                  "registered": dataclasses.replace(keyed, cam_from_world=registered, registered=filled)}

        def counted(tr: SequenceTracks, model: SfmResult, tree=tree, camera=camera) -> tuple[int, int]:
            view = count_tree(tree, {"tracks": tr, "landmarks": localize(tr, model, camera), "sfm": model},
                              CorrectConfig(), None)
            return view.result.corrected, view.result.rejected.get("duplicate", 0)

        every_count = counted(every_tracks, every)
        totals["every"] += every_count[0]
        cells = [f"{every_count[0]} ({every_count[1]})"]
        for way, model in models.items():
            angles = rotation_errors(model.cam_from_world, every, keyframes, between & every.registered)
            errors[way].extend(angles.tolist())
            count = counted(tracks, model)
            totals[way] += count[0]
            cells.append(f"{np.median(angles):.3f} / {angles.max():.3f}, {count[0]} ({count[1]})")
        print(f"| {tree} | " + " | ".join(cells) + " |", flush=True)
    print(f"| all | {totals['every']} | " + " | ".join(
        f"{np.median(errors[w]):.3f} / {np.max(errors[w]):.3f}, {totals[w]} ({100 * (totals[w] / totals['every'] - 1):+.1f}%)"
        for w in ways) + " |")
    print(f"\nregistering the frames between keyframes took {registering:.1f} s (frames decoded from disk included)")


if __name__ == "__main__":
    main()
