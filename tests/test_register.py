"""The frames between keyframes registered to the keyframes' model by followed keypoints."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fruitapp.core.types import CameraIntrinsics
from fruitapp.sfm import register
from fruitapp.sfm.colmap import SfmResult
from fruitapp.sfm.keyframes import interpolate_poses
from fruitapp.sfm.merge import centres
from fruitapp.sfm.register import register_between

CAMERA = CameraIntrinsics(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
FRAMES = 13
KEYS = np.array([0, 4, 8, 12])


def _scene(seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """``(points (P, 3), cam_from_world (FRAMES, 3, 4))``: a walk of 5 cm a frame past a wall of points
    4-6 m away, the camera swaying by half a degree at 1.2 Hz (filmed at 10 Hz): faster than
    splines through keyframes 4 frames apart follow."""
    rng = np.random.default_rng(seed)
    points = np.column_stack([rng.uniform(-3.5, 4.5, 500), rng.uniform(-2.2, 2.2, 500), rng.uniform(4, 6, 500)])
    poses = []
    for k in range(FRAMES):
        sway = np.radians(0.5) * np.sin(0.75 * k)  # 1.2 Hz at 10 Hz
        rotation = Rotation.from_euler("yx", [sway, 0.6 * sway]).as_matrix().T
        centre = np.array([0.05 * k, 0.01 * np.sin(1.7 * k), 0.0])
        poses.append(np.hstack([rotation, (-rotation @ centre)[:, None]]))
    return points, np.array(poses)


def _project(points: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of the points in front of the camera and inside the image, and their rows."""
    seen = points @ pose[:, :3].T + pose[:, 3]
    xy = seen[:, :2] / seen[:, 2:] * [CAMERA.fx, CAMERA.fy] + [CAMERA.cx, CAMERA.cy]
    inside = (seen[:, 2] > 0) & (xy[:, 0] > 5) & (xy[:, 1] > 5) & (xy[:, 0] < CAMERA.width - 6) & \
        (xy[:, 1] < CAMERA.height - 6)
    return xy[inside], np.flatnonzero(inside)


def _image(points: np.ndarray, pose: np.ndarray, brightness: np.ndarray) -> np.ndarray:
    """A grey frame with each point drawn as a Gaussian spot (BGR, as frames are decoded)."""
    yy, xx = np.mgrid[0:CAMERA.height, 0:CAMERA.width]
    image = np.full((CAMERA.height, CAMERA.width), 60.0)
    for (x, y), row in zip(*_project(points, pose)):
        x0, y0 = int(x), int(y)
        patch = np.s_[max(y0 - 6, 0):y0 + 7, max(x0 - 6, 0):x0 + 7]
        image[patch] += brightness[row] * np.exp(-((xx[patch] - x) ** 2 + (yy[patch] - y) ** 2) / (2 * 1.8 ** 2))
    grey = np.clip(image, 0, 255).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


def _keyframe_model(points: np.ndarray, truth: np.ndarray, registered: np.ndarray | None = None) -> SfmResult:
    registered = np.ones(len(KEYS), bool) if registered is None else registered
    names = [f"f{k:02d}.png" for k in KEYS]
    observations = {name: _project(points, truth[k]) for name, k, ok in zip(names, KEYS, registered) if ok}
    poses = np.where(registered[:, None, None], truth[KEYS], np.nan)
    return SfmResult(names, registered, poses, points, np.zeros(len(points)), observations, 1, 0.5, "fruit")


def _frames(points: np.ndarray, truth: np.ndarray, blank: set[int] = frozenset()) -> list[tuple[str, np.ndarray]]:
    brightness = np.random.default_rng(9).uniform(80, 190, len(points))
    return [(f"f{k:02d}.png", np.full((CAMERA.height, CAMERA.width, 3), 60, np.uint8) if k in blank
             else _image(points, truth[k], brightness)) for k in range(FRAMES)]


def _splines(model: SfmResult) -> np.ndarray:
    poses = np.full((FRAMES, 3, 4), np.nan)
    poses[KEYS] = model.cam_from_world
    registered = np.zeros(FRAMES, bool)
    registered[KEYS] = model.registered
    return interpolate_poses(poses, registered)[0]


def _degrees(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(Rotation.from_matrix(a[:, :, :3] @ b[:, :, :3].transpose(0, 2, 1)).magnitude())


NAMES = [f"f{k:02d}.png" for k in range(FRAMES)]


# followed in the frames as they are, or halved (as 1280x960 frames are); from where the splines put
# the keypoints, or without a prior, through the whole pyramid from where they were
@pytest.mark.parametrize("follow_side, guessed", [(640, True), (320, True), (640, False)])
def test_the_frames_between_keyframes_are_registered_closer_than_the_splines(monkeypatch, follow_side, guessed):
    monkeypatch.setattr(register, "FOLLOW_SIDE", follow_side)
    points, truth = _scene()
    model = _keyframe_model(points, truth)
    splines = _splines(model)
    prior = splines if guessed else np.full_like(splines, np.nan)
    poses, registered = register_between(_frames(points, truth), NAMES, KEYS, model, prior, CAMERA)
    assert registered.all()
    between = np.setdiff1d(np.arange(FRAMES), KEYS)
    assert np.allclose(poses[KEYS], truth[KEYS])
    spline_error, registered_error = _degrees(splines[between], truth[between]), _degrees(poses[between], truth[between])
    assert np.median(spline_error) > 0.1  # the sway between keyframes: the splines cut across it
    assert registered_error.max() < 0.06 and np.median(registered_error) < np.median(spline_error) / 5
    assert np.linalg.norm(centres(poses[between]) - centres(truth[between]), axis=1).max() < 0.005  # 5 mm


def test_a_frame_without_keypoints_or_far_from_its_neighbours_keeps_no_registered_pose():
    points, truth = _scene()
    model = _keyframe_model(points, truth)
    splines = _splines(model)
    splines[6, :, :3] = Rotation.from_euler("y", 3.0, degrees=True).as_matrix() @ truth[6, :, :3]  # a 3-degree prior
    poses, registered = register_between(_frames(points, truth, blank={2}), NAMES, KEYS, model, splines, CAMERA)
    assert not registered[2] and np.isnan(poses[2]).all()  # a blank frame: nothing to follow
    assert not registered[6]  # its fit turned 3 degrees from the neighbours' path: refused
    assert registered[[1, 3, 5, 7, 9, 10, 11]].all()


def test_a_keyframe_that_did_not_register_is_registered_too_even_past_the_waiting_limit(monkeypatch):
    monkeypatch.setattr(register, "MAX_WAITING", 3)  # frames 1-7 wait for keyframe 8: the oldest from 0 alone
    points, truth = _scene()
    model = _keyframe_model(points, truth, registered=np.array([True, False, True, True]))
    poses, registered = register_between(_frames(points, truth), NAMES, KEYS, model, _splines(model), CAMERA)
    assert registered.all()
    assert _degrees(poses, truth).max() < 0.1  # followed from a keyframe up to 4 frames away


def test_the_frames_past_the_first_and_last_registered_keyframe_are_registered_from_it():
    """Without a pose their fruit cannot be placed, and no size or depth rule rejects them."""
    points, truth = _scene()
    model = _keyframe_model(points, truth, registered=np.array([False, True, True, False]))
    splines = _splines(model)
    ends = [0, 1, 2, 3, 9, 10, 11, 12]
    assert np.isnan(splines[ends]).all()  # no spline reaches them
    poses, registered = register_between(_frames(points, truth), NAMES, KEYS, model, splines, CAMERA)
    assert registered.all()
    # followed from one keyframe up to 4 frames away: measured 0.04-0.08 degrees and 4-8 mm off
    assert _degrees(poses[ends], truth[ends]).max() < 0.1
    assert np.linalg.norm(centres(poses[ends]) - centres(truth[ends]), axis=1).max() < 0.01


def test_a_frame_past_the_last_keyframe_turned_far_from_the_walk_gets_no_pose():
    """Past the last keyframe there is no spline to check a fit against: the walk's own motion per
    frame, from its keyframes, bounds it instead."""
    points, truth = _scene()
    model = _keyframe_model(points, truth, registered=np.array([True, True, True, False]))
    filmed = truth.copy()
    filmed[11, :, :3] = Rotation.from_euler("y", 3.0, degrees=True).as_matrix() @ truth[11, :, :3]
    poses, registered = register_between(_frames(points, filmed), NAMES, KEYS, model, _splines(model), CAMERA)
    assert registered[[9, 10, 12]].all() and not registered[11]
    assert _degrees(poses[[9, 10, 12]], truth[[9, 10, 12]]).max() < 0.1


@pytest.mark.parametrize("registered_keys", [[True, False, False, False], [False, False, False, False]])
def test_a_model_of_fewer_than_two_keyframes_registers_nothing_between(registered_keys):
    points, truth = _scene()
    model = _keyframe_model(points, truth, registered=np.array(registered_keys))
    poses, registered = register_between(_frames(points, truth), NAMES, KEYS, model, _splines(model), CAMERA)
    assert registered.tolist() == [k in KEYS[registered_keys] for k in range(FRAMES)]


def test_sfm_on_keyframes_registers_the_frames_between_and_says_so(monkeypatch, tmp_path):
    from fruitapp.core.config import SfmConfig
    from fruitapp.core.types import Detections, SequenceDetections, SequenceTracks
    from fruitapp.sfm import keyframes

    points, truth = _scene()
    frames = _frames(points, truth, blank={6})
    model = _keyframe_model(points, truth)
    monkeypatch.setattr(keyframes, "choose_keyframes", lambda *args: KEYS)
    monkeypatch.setattr(keyframes, "reconstruct_pass", lambda *args, **kwargs: model)  # COLMAP stood in for
    empty = Detections(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    detections = SequenceDetections(tuple(NAMES), (CAMERA.width, CAMERA.height), (empty,) * FRAMES)
    result = keyframes.reconstruct_keyframes(
        lambda positions: [frames[k] for k in (range(FRAMES) if positions is None else positions)], detections,
        SequenceTracks((), FRAMES, 1.0), CAMERA, SfmConfig(keyframe_parallax=0.05), tmp_path)
    assert result.registered.all()
    assert "8 other frames registered to them by followed keypoints, 1 pose interpolated" in result.message
    assert _degrees(np.delete(result.cam_from_world, 6, axis=0), np.delete(truth, 6, axis=0)).max() < 0.03
    assert _degrees(result.cam_from_world[6:7], truth[6:7])[0] < 0.5  # the blank frame: on the splines


@pytest.mark.parametrize("blank, tries, note", [
    (set(), ["fruit"], "with the other frames registered to it by followed keypoints, 100% of all frames: no retry"),
    ({9, 10, 11, 12}, ["fruit", "full_end0", "full"], "tried whole images too"),
])
def test_a_keyframe_model_short_at_its_end_is_retried_on_whole_images_only_when_its_frames_stay_short(
        monkeypatch, tmp_path, blank, tries, note):
    """The last keyframe did not register (3 of 4: under ``min_registered_fraction``). When the
    frames past keyframe 8 register from it, 13 of 13 frames have a pose and no whole-image try runs;
    when they show nothing to follow, 9 of 13 do, and the ends and then the whole pass are tried."""
    from fruitapp.core.config import SfmConfig
    from fruitapp.core.types import Detections, SequenceDetections, SequenceTracks
    from fruitapp.sfm import keyframes
    from fruitapp.sfm import sequence as sfm  # reconstruct_sequence calls reconstruct from here

    points, truth = _scene()
    frames = _frames(points, truth, blank=blank)
    seen: list[str] = []

    def colmap(folder, camera, work_dir, *, image_names, **options):  # COLMAP stood in for
        seen.append(folder.name.removeprefix("images_"))
        if folder.name != "images_fruit":
            return SfmResult.failed(list(image_names), "stood in for")
        model = _keyframe_model(points, truth, registered=np.array([True, True, True, False]))
        rename = dict(zip(model.image_names, image_names))
        model.image_names = list(image_names)
        model.observations = {rename[n]: o for n, o in model.observations.items()}
        model.features_per_image = 500.0
        return model

    monkeypatch.setattr(sfm, "reconstruct", colmap)
    monkeypatch.setattr(keyframes, "choose_keyframes", lambda *args: KEYS)
    empty = Detections(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    detections = SequenceDetections(tuple(NAMES), (CAMERA.width, CAMERA.height), (empty,) * FRAMES)
    result = keyframes.reconstruct_keyframes(
        lambda positions: [frames[k] for k in (range(FRAMES) if positions is None else positions)], detections,
        SequenceTracks((), FRAMES, 1.0), CAMERA, SfmConfig(keyframe_parallax=0.05), tmp_path)
    assert seen == tries
    assert "fruit-focused SfM registered 75% of the frames" in result.message and note in result.message, result.message
    assert result.registered[:9].all() and result.registered[9:].all() == (not blank)
