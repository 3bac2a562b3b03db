"""Rendering: a hand-held pinhole camera walking along the row, painter's-order quads, and the truth.

Each quad is drawn with one homography (cv2.warpPerspective into its bounding box), back to front; an
id buffer written alongside gives every fruit's visible pixels. The ground is ray-cast per pixel
(cv2.remap), the far woods are one more quad. Then the camera: illumination jitter, horizontal motion
blur, sensor noise, JPEG.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from fruitapp.synth.scene import Scene, SynthPreset

NEAR = 0.15


@dataclass(frozen=True)
class Pose:
    """``cam_from_world``: X_cam = R @ X_world + t (COLMAP's convention)."""

    rotation: np.ndarray
    translation: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return -self.rotation.T @ self.translation

    def quaternion_wxyz(self) -> np.ndarray:
        x, y, z, w = Rotation.from_matrix(self.rotation).as_quat()
        return np.array([w, x, y, z])


def _smooth_jitter(rng: np.random.Generator, times: np.ndarray, amplitude: float) -> np.ndarray:
    """Hand-held sway: a sum of three slow sinusoids (0.2-1.5 Hz), peak about ``amplitude``."""
    out = np.zeros_like(times)
    for _ in range(3):
        out += np.sin(2 * np.pi * rng.uniform(0.2, 1.5) * times + rng.uniform(0, 2 * np.pi)) * rng.uniform(0.3, 0.6)
    return out * amplitude / 1.35


def trajectory(p: SynthPreset, frames: int, rng: np.random.Generator, row_length: float = 0.0) -> list[Pose]:
    """The camera's walk past one tree at x = 0, or past a row whose trees stand from x = 0 to
    ``row_length`` (then ``frames`` is the frames of one tree's pass, and the walk has more)."""
    length = p.pass_length()
    if p.speed_mps > 0:
        length = p.speed_mps / p.rate_hz * max(frames - 1, 1)
    step = length / max(frames - 1, 1)
    if row_length > 0:
        frames = int(round((length + row_length) / step)) + 1
    xs = np.linspace(-length / 2, row_length + length / 2, frames)
    times = np.arange(frames) / p.rate_hz
    height = _smooth_jitter(rng, times, p.jitter_height)
    angle = np.radians(p.jitter_angle_deg)
    yaw, pitch, roll = (_smooth_jitter(rng, times, a) for a in (angle, angle, angle * 0.3))
    poses = []
    for k in range(frames):
        rotation = Rotation.from_euler("yxz", [yaw[k], pitch[k], roll[k]]).as_matrix().T
        centre = np.array([xs[k], height[k], 0.0])
        poses.append(Pose(rotation, -rotation @ centre))
    return poses


@dataclass
class FrameTruth:
    visible_pixels: np.ndarray   # (objects,) pixels of each object in the final image
    full_area: np.ndarray        # (objects,) pixels it would cover unoccluded and uncropped (0 if behind)
    centre_px: np.ndarray        # (objects, 2) projected centre
    radius_px: np.ndarray        # (objects, 2) projected radius in x and y (fx r / z, fy r / z)
    depth: np.ndarray            # (objects,) camera z of the centre
    id_image: np.ndarray | None = None

    @property
    def visible_fraction(self) -> np.ndarray:
        return np.where(self.full_area > 0, np.minimum(self.visible_pixels / np.maximum(self.full_area, 1e-9), 1.0), 0.0)


def project_points(points: np.ndarray, pose: Pose, p: SynthPreset) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) and camera depth (N,) of world points."""
    cam = points @ pose.rotation.T + pose.translation
    z = cam[:, 2]
    safe = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = np.stack([p.fx * cam[:, 0] / safe + p.width / 2, p.fx * cam[:, 1] / safe + p.height / 2], axis=1)
    return uv, z


def _ground(scene: Scene, pose: Pose, p: SynthPreset, canvas: np.ndarray) -> None:
    h, w = canvas.shape[:2]
    step = 2  # the ground is smooth enough to ray-cast at half resolution
    ys, xs = np.mgrid[0:h:step, 0:w:step].astype(np.float32)
    rays_cam = np.stack([(xs - p.width / 2) / p.fx, (ys - p.height / 2) / p.fx, np.ones_like(xs)], axis=-1)
    rays = rays_cam @ pose.rotation  # world directions (R^T d, row-vector form)
    c = pose.centre
    down = rays[..., 1]
    hit = down > 1e-4
    t = np.where(hit, (scene.ground_y - c[1]) / np.where(hit, down, 1), 0)
    gx, gz = c[0] + t * rays[..., 0], c[2] + t * rays[..., 2]
    map_x = cv2.resize((gx * 100).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    map_y = cv2.resize((gz * 100).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    tex = scene.ground
    map_x = np.mod(map_x, tex.shape[1]).astype(np.float32)
    map_y = np.mod(map_y, tex.shape[0]).astype(np.float32)
    ground = cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP).astype(np.float32)
    mask = cv2.resize(hit.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    # Haze towards the horizon, and for the flash the inverse-square fall-off.
    dist = cv2.resize(t.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    if p.night:
        gain = np.clip((p.row_depth / np.maximum(dist, 0.5)) ** 2, 0, 1.2) * 0.8
    else:
        gain = 0.9 * np.exp(-np.maximum(dist - 3, 0) / 40)
    ground *= (gain * mask)[..., None]
    canvas *= (1 - mask)[..., None]
    canvas += ground


def _sky(p: SynthPreset, pose: Pose) -> np.ndarray:
    if p.night:
        return np.full((p.height, p.width, 3), 4.0, np.float32)
    # A pale blue gradient that follows the horizon under the camera's pitch.
    rows = (np.arange(p.height, dtype=np.float32) - p.height / 2) / p.fx
    elevation = -rows - pose.rotation[1, 2]
    top, horizon = np.array([215, 175, 130], np.float32), np.array([240, 228, 215], np.float32)
    mix = np.clip(elevation / 0.6, 0, 1)[:, None]
    column = horizon * (1 - mix) + top * mix
    return np.repeat(column[:, None, :], p.width, axis=1)


def _draw_quad(canvas: np.ndarray, ids: np.ndarray, texture: np.ndarray, corners: np.ndarray, gain: float,
               object_id: int) -> None:
    h, w = canvas.shape[:2]
    x0, y0 = np.floor(corners.min(axis=0)).astype(int)
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 1
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return
    th, tw = texture.shape[:2]
    src = np.array([[0, 0], [tw, 0], [tw, th], [0, th]], np.float32)
    homography = cv2.getPerspectiveTransform(src, (corners - [x0, y0]).astype(np.float32))
    patch = cv2.warpPerspective(texture, homography, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    alpha = patch[..., 3]
    covered = alpha > 127
    a = alpha.astype(np.float32) * (1 / 255)
    rgb = patch[..., :3].astype(np.float32)
    if gain != 1.0:
        rgb *= gain
    canvas[y0:y1, x0:x1] = cv2.blendLinear(rgb, canvas[y0:y1, x0:x1], a, 1 - a)
    ids[y0:y1, x0:x1][covered] = object_id


def render_frame(scene: Scene, pose: Pose, p: SynthPreset, rng: np.random.Generator,
                 keep_ids: bool = False) -> tuple[bytes, FrameTruth]:
    """One JPEG frame and the truth of every object in it."""
    canvas = _sky(p, pose).astype(np.float32, copy=False)
    ids = np.zeros((p.height, p.width), np.int32)
    if scene.far is not None:
        far = scene.far
        half_w, top = far["width"] / 2, far["top"]
        corners_w = np.array([[-half_w, top, far["z"]], [half_w, top, far["z"]],
                              [half_w, scene.ground_y, far["z"]], [-half_w, scene.ground_y, far["z"]]])
        tex = far["texture"]
        uv, z = project_points(corners_w, pose, p)
        if np.all(z > NEAR):
            _draw_quad(canvas, ids, tex, uv, 1.0, 0)
    _ground(scene, pose, p, canvas)

    corners = np.stack([scene.centres - scene.u - scene.v, scene.centres + scene.u - scene.v,
                        scene.centres + scene.u + scene.v, scene.centres - scene.u + scene.v], axis=1)
    n = len(scene.centres)
    uv, z = project_points(corners.reshape(-1, 3), pose, p)
    uv, z = uv.reshape(n, 4, 2), z.reshape(n, 4)
    in_front = np.all(z > NEAR, axis=1)
    lo, hi = uv.min(axis=1), uv.max(axis=1)
    on_screen = in_front & (hi[:, 0] > 0) & (lo[:, 0] < p.width) & (hi[:, 1] > 0) & (lo[:, 1] < p.height)
    centre_z = (scene.centres @ pose.rotation.T + pose.translation)[:, 2]
    gain = scene.gain.astype(np.float64)
    if p.night:
        gain = gain * np.clip((p.row_depth / np.maximum(centre_z, 0.3)) ** 2, 0, 1.35)
    for index in np.flatnonzero(on_screen)[np.argsort(-centre_z[on_screen], kind="stable")]:
        _draw_quad(canvas, ids, scene.textures[scene.texture[index]], uv[index], float(gain[index]),
                   int(scene.object_id[index]))

    # Truth for every countable object (visible pixels from the id buffer, full area from its quad).
    objects = len(scene.objects["id"])
    obj_quads = np.flatnonzero(scene.object_id > 0)
    order = scene.object_id[obj_quads] - 1
    poly = uv[obj_quads]
    shoelace = 0.5 * np.abs(np.sum(poly[:, :, 0] * np.roll(poly[:, :, 1], -1, axis=1)
                                   - np.roll(poly[:, :, 0], -1, axis=1) * poly[:, :, 1], axis=1))
    full = np.zeros(objects)
    full[order] = np.where(in_front[obj_quads], shoelace * np.pi / 4, 0.0)  # the disc inscribed in its quad
    points = np.stack([scene.objects["x"], scene.objects["y"], scene.objects["z"]], axis=1)
    centre_px, depth = project_points(points, pose, p)
    radius = scene.objects["radius"][:, None] * p.fx / np.maximum(depth, 1e-9)[:, None] * np.ones((1, 2))
    visible = np.bincount(ids.ravel(), minlength=objects + 1)[1:].astype(np.float64)
    truth = FrameTruth(visible, full, centre_px, radius, depth, ids if keep_ids else None)
    return _camera_effects(canvas, p, rng), truth


def _camera_effects(canvas: np.ndarray, p: SynthPreset, rng: np.random.Generator) -> bytes:
    light = 1 + rng.normal(0, p.light_jitter) + rng.normal(0, p.light_jitter / 3, 3)
    image = canvas * light.astype(np.float32)
    blur = int(round(p.blur_px * p.width / 1280))
    if blur >= 2:
        image = cv2.blur(image, (blur, 1))
    if p.noise > 0:
        image += rng.normal(0, p.noise, image.shape).astype(np.float32)
    ok, jpeg = cv2.imencode(".jpg", np.clip(image, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, p.jpeg_quality])
    assert ok
    return jpeg.tobytes()
