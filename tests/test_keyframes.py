"""SfM on keyframes: which frames are keyframes, and the poses of the frames between them."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from fruitapp.core.types import SequenceTracks, Track
from fruitapp.sfm.keyframes import choose_keyframes, frame_motion, interpolate_poses
from fruitapp.sfm.merge import centres


def _moving(track_id: int, first: int, last: int, speed: float) -> Track:
    frames = np.arange(first, last + 1)
    x = 600 - speed * (frames - first)
    centers = np.stack([x, np.full(len(frames), 100.0 + track_id)], axis=1)
    boxes = np.concatenate([centers - 5, centers + 5], axis=1)
    return Track(track_id, frames, np.zeros(len(frames)), centers, boxes, np.full(len(frames), 80.0))


def test_a_keyframe_each_time_the_fruit_moved_the_parallax():
    tracks = SequenceTracks(tuple(_moving(i, 2 * i, 2 * i + 12, 10.0) for i in range(10)), 40, 20.0)
    motion = frame_motion(tracks, 40)
    assert motion[0] == 0 and np.allclose(motion[1:31], 10.0)
    keys = choose_keyframes(tracks, 40, 640, 0.05)  # 32 px: a keyframe every 4th frame
    assert keys[0] == 0 and keys[-1] == 39
    assert np.all(np.diff(keys[:-1]) == 4)
    assert len(choose_keyframes(tracks, 40, 640, 0.0)) == 40  # off: every frame
    assert len(choose_keyframes(SequenceTracks((), 40, 1.0), 40, 640, 0.05)) == 40  # nothing tracked


def test_the_frames_between_keyframes_get_poses_on_the_path():
    rng = np.random.default_rng(0)
    poses = []
    for k in range(21):
        rotation = Rotation.from_euler("yxz", [0.01 * np.sin(k / 3), 0.005 * k, 0.0]).as_matrix().T
        centre = np.array([0.1 * k, 0.01 * np.sin(k / 4), rng.normal(0, 0.001)])
        poses.append(np.hstack([rotation, (-rotation @ centre)[:, None]]))
    truth = np.array(poses)
    registered = np.zeros(21, bool)
    registered[2:21:3] = True  # keyframes 2, 5, ..., 20; frames 0 and 1 come before the first
    known = np.where(registered[:, None, None], truth, np.nan)
    filled_poses, filled = interpolate_poses(known, registered)
    assert not filled[:2].any() and filled[2:].all()
    error = np.linalg.norm(centres(filled_poses[2:]) - centres(truth[2:]), axis=1)
    assert error.max() < 0.005  # half a centimetre on 0.3 m between keyframes
    angles = Rotation.from_matrix(filled_poses[2:, :, :3] @ truth[2:, :, :3].transpose(0, 2, 1)).magnitude()
    assert np.degrees(angles).max() < 0.1
    assert np.allclose(filled_poses[registered], truth[registered])


def test_a_hand_held_sway_between_keyframes_is_followed_closer_than_by_straight_lines():
    frames, rate = 40, 10.0  # a 0.7 Hz sway of 1 degree, filmed at 10 Hz, keyframes 3 frames apart
    t = np.arange(frames) / rate
    sway = np.radians(1.0) * np.sin(2 * np.pi * 0.7 * t)
    truth = []
    for k in range(frames):
        rotation = Rotation.from_euler("yx", [sway[k], 0.5 * sway[k]]).as_matrix().T
        centre = np.array([0.05 * k, 0.02 * np.sin(2 * np.pi * 0.7 * t[k]), 0.0])
        truth.append(np.hstack([rotation, (-rotation @ centre)[:, None]]))
    truth = np.array(truth)
    registered = np.zeros(frames, bool)
    registered[0:frames:3] = True
    filled_poses, filled = interpolate_poses(np.where(registered[:, None, None], truth, np.nan), registered)
    between = filled & ~registered
    angles = np.degrees(Rotation.from_matrix(filled_poses[between, :, :3] @ truth[between, :, :3].transpose(0, 2, 1))
                        .magnitude())
    # straight lines between the keyframes: slerp of the rotations
    keys = np.flatnonzero(registered)
    lines = Slerp(keys.astype(float), Rotation.from_matrix(truth[keys, :, :3]))(np.flatnonzero(between).astype(float))
    line_angles = np.degrees((lines * Rotation.from_matrix(truth[between, :, :3]).inv()).magnitude())
    # far closer inside; in the first and last gaps a spline has only one side to lean on
    assert np.median(angles) < 0.25 * np.median(line_angles) and angles.max() <= line_angles.max()
    error = np.linalg.norm(centres(filled_poses[between]) - centres(truth[between]), axis=1)
    assert error.max() < 0.002
