"""The 3D fruit map: a viser server on 127.0.0.1 showing one tree's fruit and camera path.

Kept fruit are red spheres scaled by their estimated size; fruit rejected as too small or too large
are blue, fruit of the row behind grey, second counts of one fruit orange. Each group has a checkbox
in the map's panel. One server per kernel (``FruitMap.shared()``), stopped when the kernel exits.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import socket
import threading

import numpy as np
from scipy.spatial.transform import Rotation

from .sfm import SfmResult
from .types import Correction, Reason

GROUPS = {
    "kept": ("Counted fruit", (200, 30, 30), (Reason.KEPT,)),
    "size": ("Too small or too large (not fruit)", (40, 90, 220), (Reason.SIZE_SMALL, Reason.SIZE_LARGE)),
    "depth": ("Fruit from the row behind", (150, 150, 150), (Reason.DEPTH,)),
    "duplicate": ("Counted twice (merged)", (240, 140, 20), (Reason.DUPLICATE,)),
}


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float32)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.uint32)
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class FruitMap:
    """A viser server and the scene of the tree last shown."""

    _shared: "FruitMap | None" = None
    _lock = threading.Lock()

    def __init__(self, host: str = "127.0.0.1", port: int | None = None):
        import viser

        self.host = host
        self.port = port or free_port(host)
        # viser prints a banner whatever ``verbose`` says, through rich, which in a kernel displays it
        # as a cell output (stdout redirection misses it): a quiet rich console keeps the page clean.
        import rich

        console = rich.get_console()
        quiet = console.quiet
        console.quiet = True
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                self.server = viser.ViserServer(host=host, port=self.port, label="fruitapp 3D fruit map", verbose=False)
        finally:
            console.quiet = quiet
        self.server.scene.set_up_direction("-y")  # COLMAP's camera frame: y points down
        self.toggles = {}
        for key, (label, _, _) in GROUPS.items():
            box = self.server.gui.add_checkbox(label, initial_value=True)
            box.on_update(lambda event, k=key: self._set_visible(k))
            self.toggles[key] = box
        self._handles: dict[str, object] = {}
        self._cameras_of: SfmResult | None = None
        self.shown: dict[str, int] = {}

    @classmethod
    def shared(cls) -> "FruitMap":
        with cls._lock:
            if cls._shared is None:
                cls._shared = cls()
                atexit.register(cls._shared.stop)
            return cls._shared

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def _set_visible(self, key: str) -> None:
        handle = self._handles.get(key)
        if handle is not None:
            handle.visible = bool(self.toggles[key].value)

    def show(self, correction: Correction, sfm: SfmResult | None) -> dict[str, int]:
        """Draw one tree: fruit by group, and the registered cameras as frustums. Returns fruit per group."""
        vertices, faces = _icosahedron()
        landmarks = correction.landmarks
        localized = landmarks.localized
        scene = self.server.scene
        counts = {}
        with self.server.atomic():
            for key, (_, colour, reasons) in GROUPS.items():
                if key in self._handles:
                    self._handles.pop(key).remove()
                rows = np.flatnonzero(localized & np.isin(correction.reasons, [int(r) for r in reasons]))
                counts[key] = len(rows)
                if not len(rows):
                    continue
                radius = np.nan_to_num(landmarks.radii[rows], nan=0.03)
                self._handles[key] = scene.add_batched_meshes_simple(
                    f"/fruit/{key}", vertices, faces,
                    batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(rows), 1)),
                    batched_positions=landmarks.positions_world[rows].astype(np.float32),
                    batched_scales=np.maximum(radius, 1e-3).astype(np.float32),
                    batched_colors=np.array(colour, dtype=np.uint8), flat_shading=True,
                    visible=bool(self.toggles[key].value))
            if sfm is self._cameras_of:
                self.shown = counts
                return counts  # same tree: the cameras are already drawn
            self._cameras_of = sfm
            if "cameras" in self._handles:
                for handle in self._handles.pop("cameras"):
                    handle.remove()
            frustums = []
            if sfm is not None and sfm.registered.any():
                centres = np.array([-p[:, :3].T @ p[:, 3] for p in sfm.cam_from_world[sfm.registered]])
                target = (np.median(landmarks.positions_world[localized], axis=0) if localized.any()
                          else centres.mean(axis=0) + [0, 0, 1])
                distance = float(np.linalg.norm(target - centres.mean(axis=0))) or 1.0
                scale = 0.03 * distance
                self._aim(centres.mean(axis=0), target, distance)
                for i in np.flatnonzero(sfm.registered)[::2]:
                    pose = sfm.cam_from_world[i]
                    rotation = pose[:, :3].T
                    centre = -rotation @ pose[:, 3]
                    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
                    frustums.append(scene.add_camera_frustum(f"/cameras/{i}", fov=1.0, aspect=4 / 3, scale=scale,
                                                             wxyz=(w, x, y, z), position=centre, color=(30, 30, 30)))
            self._handles["cameras"] = frustums
        self.shown = counts
        return counts

    def _aim(self, cameras: np.ndarray, target: np.ndarray, distance: float) -> None:
        """Look at the fruit from behind and above the camera path, for new and connected viewers."""
        eye = cameras - (target - cameras) * 0.8 + np.array([0.0, -0.6 * distance, 0.0])
        self.server.initial_camera.position = tuple(float(x) for x in eye)
        self.server.initial_camera.look_at = tuple(float(x) for x in target)
        self.server.initial_camera.up = (0.0, -1.0, 0.0)
        for client in self.server.get_clients().values():
            client.camera.position = tuple(float(x) for x in eye)
            client.camera.look_at = tuple(float(x) for x in target)

    def stop(self) -> None:
        try:
            self.server.stop()
        except Exception:  # noqa: BLE001 - stopping at exit must never raise
            pass
