"""The 3D fruit map: a viser server on 127.0.0.1 showing one tree's fruit and camera path.

Each fruit is a sphere of its estimated size in the colour of its fate, as in the tree view
(``review.FATE_COLOURS``): counted, too small, too large, row behind, duplicate. Each group has a
checkbox in the map's panel; clicking a fruit names it there and calls ``on_pick`` (the dashboard
jumps to it in the tree view). A threshold change moves fruit between the groups' handles and keeps
the view; only a new tree re-aims the camera, framed on its counted fruit. One server per kernel
(``FruitMap.shared()``), stopped when the kernel exits.
"""

from __future__ import annotations

import atexit
import contextlib
import http
import io
import socket
import threading

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.hosts import LOOPBACK_NAMES, register_map
from ..core.hosts import refusal as hosts_refusal
from ..core.types import Correction, Fate, Reason
from ..sfm.colmap import SfmResult
from .review import rgb, tree_rgb
from .rowview import RowMap

GROUPS = {
    "kept": (Fate.COUNTED, (Reason.KEPT, Reason.UNLOCALIZED)),
    "size_small": (Fate.TOO_SMALL, (Reason.SIZE_SMALL,)),
    "size_large": (Fate.TOO_LARGE, (Reason.SIZE_LARGE,)),
    "depth": (Fate.ROW_BEHIND, (Reason.DEPTH,)),
    "duplicate": (Fate.DUPLICATE, (Reason.DUPLICATE,)),
    "merged": (Fate.MERGED, (Reason.MERGED,)),
}
"""The map's groups: the fates a counted track can have, in the tree view's colours."""


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float32)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.uint32)
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


_SERVE_LOCK = threading.Lock()


def refusal(headers, port: int) -> str | None:
    """Why a request to the map's server on ``port`` is refused (None: it is the map's own page or
    its websocket): a Host other than this machine's names (DNS rebinding), or a websocket opened
    from another origin than the map's page (a foreign web site reading the scene). The dashboard's
    rule (``hosts.refusal``); the map's page is framed by the dashboard, another site to a browser."""
    return hosts_refusal(headers, LOOPBACK_NAMES, port, framed=True)


@contextlib.contextmanager
def _guarded_websockets(port: int):
    """viser serves its page and websocket with ``websockets.asyncio.server.serve`` and has no hook
    for either; while the server starts, that ``serve`` gets a ``process_request`` that answers 403
    to what :func:`refusal` refuses, before viser's own (which serves the page's files)."""
    import websockets.asyncio.server as ws_server  # lazy: websockets is slow to import

    original = ws_server.serve

    def serve(handler, host, port_attempt, *args, process_request=None, **kwargs):
        def check(connection, request):
            why = refusal(request.headers, port_attempt)
            if why is not None:
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"{why}\n")
            if process_request is None:
                return None
            page = request.path.partition("?")[0] in ("/", "/index.html")
            if page and "Accept-Encoding" in request.headers:
                del request.headers["Accept-Encoding"]  # the page as plain HTML, to add our script to
            response = process_request(connection, request)
            return _without_webgl_banner(response) if page and response is not None else response

        return original(handler, host, port_attempt, *args, process_request=check, **kwargs)

    with _SERVE_LOCK:
        ws_server.serve = serve
        try:
            yield
        finally:
            ws_server.serve = original


HIDE_WEBGL_BANNER = b"""<script>
// viser warns "Software WebGL rendering detected" on every machine without a GPU, over the map's
// corner; the map draws a few hundred spheres, which software rendering does well. That one notice
// is closed as soon as it appears; any other stays.
new MutationObserver(() => {
  for (const note of document.querySelectorAll(".mantine-Notification-root, [role=alert]")) {
    if (note.textContent.includes("Software WebGL")) note.style.display = "none";
  }
}).observe(document.documentElement, {childList: true, subtree: true});
</script>"""


def _without_webgl_banner(response):
    """viser's page with :data:`HIDE_WEBGL_BANNER` in its head."""
    body = bytes(response.body)
    if b"</head>" not in body:
        return response
    response.body = body.replace(b"</head>", HIDE_WEBGL_BANNER + b"</head>", 1)
    del response.headers["Content-Length"]  # websockets' Headers adds a second one on assignment
    response.headers["Content-Length"] = str(len(response.body))
    return response


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class FruitMap:
    """A viser server and the scene of the tree last shown."""

    _shared: FruitMap | None = None
    _lock = threading.Lock()

    def __init__(self, host: str = "127.0.0.1", port: int | None = None):
        import viser  # lazy: viser is slow to import

        self.host = host
        self.port = port or free_port(host)
        # viser prints a banner whatever ``verbose`` says, through rich, which in a kernel displays it
        # as a cell output (stdout redirection misses it): a quiet rich console keeps the page clean.
        import rich

        console = rich.get_console()
        quiet = console.quiet
        console.quiet = True
        try:
            with contextlib.redirect_stdout(io.StringIO()), _guarded_websockets(self.port):
                self.server = viser.ViserServer(host=host, port=self.port, label="fruitapp 3D fruit map", verbose=False)
        finally:
            console.quiet = quiet
        register_map(self.port)  # under fruitapp app, the page's server passes requests on to it
        self.server.scene.set_up_direction("-y")  # COLMAP's camera frame: y points down
        # a narrow panel whose groups fold away: at 1024 px the map's frame is 600 px wide, and the
        # default panel covered half of it
        self.server.gui.configure_theme(control_width="small", show_share_button=False)
        self.toggles = {}
        with self.server.gui.add_folder("Groups shown", expand_by_default=False):
            for key, (fate, _) in GROUPS.items():
                # a fruit's other tracks are hidden at first: each fruit shows once, at its tracks' joined place
                box = self.server.gui.add_checkbox(fate.value, initial_value=key != "merged")
                box.on_update(lambda event, k=key: self._set_visible(k))
                self.toggles[key] = box
            self.toggles["cameras"] = self.server.gui.add_checkbox("camera path", initial_value=True)
            self.toggles["sections"] = self.server.gui.add_checkbox("tree sections", initial_value=True)
        self.toggles["sections"].on_update(lambda event: self._set_visible("sections"))
        self.toggles["cameras"].on_update(lambda event: self._set_visible("cameras"))
        self.picked = self.server.gui.add_markdown("Click a fruit to name it.")
        self.on_pick = None
        """Called with the track id of a clicked fruit (from viser's thread)."""
        self._handles: dict[str, object] = {}
        self._rows: dict[str, np.ndarray] = {}
        self._correction: Correction | None = None
        self._cameras_of: SfmResult | None = None
        self.shown: dict[str, int] = {}
        self.updates = 0
        """How many times the scene's fruit were redrawn (the tests see the map follow a slider)."""

    @classmethod
    def shared(cls) -> FruitMap:
        with cls._lock:
            if cls._shared is None:
                cls._shared = cls()
                atexit.register(cls._shared.stop)
            return cls._shared

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def _set_visible(self, key: str) -> None:
        for name, handles in self._handles.items():
            if name != key and not name.startswith(key + "/"):
                continue
            for handle in handles if isinstance(handles, list) else [handles]:
                handle.visible = bool(self.toggles[key].value)

    def _groups(self, correction: Correction, row: RowMap | None) -> dict[str, tuple[np.ndarray, tuple[int, int, int]]]:
        """Landmark rows and colour of each drawn group; a row's counted fruit one group per tree."""
        localized = correction.landmarks.localized
        groups = {}
        for key, (fate, reasons) in GROUPS.items():
            rows = np.flatnonzero(localized & np.isin(correction.reasons, [int(r) for r in reasons]))
            if key == "kept" and row is not None:
                for i, tree in enumerate(row.trees):
                    groups[f"kept/{tree}"] = (rows[row.tree_of[rows] == i], tree_rgb(i))
            else:
                groups[key] = (rows, rgb(fate))
        return groups

    def show(self, correction: Correction, sfm: SfmResult | None, row: RowMap | None = None) -> dict[str, int]:
        """Draw one tree (or its whole ``row``: each tree's counted fruit in its colour, and the cuts
        between them): fruit by fate, and the registered cameras as frustums. Returns fruit per group.
        The same tree again (a threshold change) only moves fruit between groups; the view stays."""
        vertices, faces = _icosahedron()
        if row is not None:
            correction = row.correction
        landmarks = correction.landmarks
        localized = landmarks.localized
        scene = self.server.scene
        counts = {}
        groups = self._groups(correction, row)
        with self.server.atomic():
            for stale in [k for k in self._handles if k not in groups and k not in ("cameras", "sections")]:
                self._handles.pop(stale).remove()  # a row's per-tree groups after a single tree, or back
            for key, (rows, colour) in groups.items():
                counts[key] = len(rows)
                self._rows[key] = rows
                handle = self._handles.get(key)
                toggle = self.toggles[key.split("/")[0]]
                if not len(rows):
                    if handle is not None:
                        self._handles.pop(key).remove()
                    continue
                wxyzs = np.tile(np.array([1.0, 0, 0, 0], dtype=np.float32), (len(rows), 1))
                positions = landmarks.positions_world[rows].astype(np.float32)
                scales = np.maximum(np.nan_to_num(landmarks.radii[rows], nan=0.03), 1e-3).astype(np.float32)
                if handle is not None:  # in place: the browser keeps its view and its scene
                    handle.batched_wxyzs, handle.batched_positions, handle.batched_scales = wxyzs, positions, scales
                    continue
                handle = scene.add_batched_meshes_simple(
                    f"/fruit/{key}", vertices, faces, batched_wxyzs=wxyzs, batched_positions=positions,
                    batched_scales=scales, batched_colors=np.array(colour, dtype=np.uint8),
                    flat_shading=True, visible=bool(toggle.value))
                handle.on_click(lambda event, k=key: self._clicked(k, event.ray_origin, event.ray_direction))
                self._handles[key] = handle
            self._correction = correction
            self.updates += 1
            self.shown = counts
            if sfm is not self._cameras_of:  # another tree (or dataset): the last fruit clicked is not in it
                self._cameras_of = sfm
                self.picked.content = "Click a fruit to name it."
                self._draw_cameras(sfm, landmarks.positions_world[localized & correction.kept])
                self._draw_sections(row, sfm, landmarks.positions_world[localized & correction.kept])
        return counts

    def _draw_sections(self, row: RowMap | None, sfm: SfmResult | None, kept: np.ndarray) -> None:
        """A row's cuts as upright frames across it, and each tree's name over its section."""
        for handle in self._handles.pop("sections", []):
            handle.remove()
        sections = row.sections if row is not None else None
        if sections is None or not sections.placed or sfm is None or len(kept) < 3:
            return
        registered = sfm.cam_from_world[sfm.registered]
        up = -registered[:, 1, :3].mean(axis=0)  # the cameras' -y: up in the world (COLMAP's y points down)
        up = up - (up @ sections.axis) * sections.axis
        up /= np.linalg.norm(up) or 1.0
        across = np.cross(sections.axis, up)
        middle = np.median(kept, axis=0)
        height = float(np.percentile(np.abs((kept - middle) @ up), 95)) * 1.3 or 1.0
        depth = float(np.percentile(np.abs((kept - middle) @ across), 95)) * 1.3 or 1.0
        base = middle - ((middle - sections.origin) @ sections.axis) * sections.axis
        handles = []
        for k, cut in enumerate(sections.cuts):
            centre = base + cut * sections.axis
            corners = [centre + a * height * up + b * depth * across for a, b in ((-1, -1), (-1, 1), (1, 1), (1, -1))]
            segments = np.array([[corners[i], corners[(i + 1) % 4]] for i in range(4)], dtype=np.float32)
            handles.append(self.server.scene.add_line_segments(f"/sections/cut_{k}", segments, colors=(90, 90, 90),
                                                               line_width=2.0))
        edges = [-np.inf, *sections.cuts, np.inf]
        along = sections.along(kept)
        for i, tree in enumerate(row.trees):
            mine = kept[(along >= edges[i]) & (along < edges[i + 1])]
            if len(mine):
                handles.append(self.server.scene.add_label(f"/sections/{tree}", tree,
                                                           position=tuple(np.median(mine, axis=0) + 1.2 * height * up)))
        self._handles["sections"] = handles

    def _draw_cameras(self, sfm: SfmResult | None, kept: np.ndarray) -> None:
        for handle in self._handles.pop("cameras", []):
            handle.remove()
        frustums = []
        if sfm is not None and sfm.registered.any():
            centres = np.array([-p[:, :3].T @ p[:, 3] for p in sfm.cam_from_world[sfm.registered]])
            target, extent = _frame_on(kept, centres)
            self._aim(centres.mean(axis=0), target, extent)
            drawn = np.flatnonzero(sfm.registered)[::3]
            if len(drawn) > 1:  # a long row: frustums no larger than the steps between them
                steps = np.linalg.norm(np.diff(centres[::3], axis=0), axis=1)
                extent = min(extent, 6 * float(np.median(steps)) / 0.4 if np.median(steps) > 0 else extent)
            for i in drawn:
                pose = sfm.cam_from_world[i]
                rotation = pose[:, :3].T
                x, y, z, w = Rotation.from_matrix(rotation).as_quat()
                frustums.append(self.server.scene.add_camera_frustum(
                    f"/cameras/{i}", fov=1.0, aspect=4 / 3, scale=0.08 * extent, wxyz=(w, x, y, z),
                    position=-rotation @ pose[:, 3], color=(60, 60, 60), visible=bool(self.toggles["cameras"].value)))
        self._handles["cameras"] = frustums

    def _clicked(self, key: str, origin, direction) -> None:
        """The fruit of group ``key`` nearest the clicked ray (viser gives no instance for meshes)."""
        rows, correction = self._rows.get(key), self._correction
        if correction is None or rows is None or not len(rows):
            return
        points = correction.landmarks.positions_world[rows]
        o, d = np.asarray(origin, float), np.asarray(direction, float)
        d = d / (np.linalg.norm(d) or 1.0)
        offset = points - o
        along = np.clip(offset @ d, 0, None)
        miss = np.linalg.norm(offset - along[:, None] * d, axis=1)
        row = int(rows[int(np.argmin(miss))])
        track_id = int(correction.track_ids[row])
        tree = f" of {key.split('/', 1)[1]}" if "/" in key else ""
        self.picked.content = (f"**Fruit #{track_id}**{tree}: {GROUPS[key.split('/')[0]][0].value}, frames "
                               f"{int(correction.landmarks.first_frames[row]) + 1}-"
                               f"{int(correction.landmarks.last_frames[row]) + 1}; shown in the tree view.")
        if self.on_pick is not None:
            self.on_pick(track_id)

    def _aim(self, cameras: np.ndarray, target: np.ndarray, extent: float) -> None:
        """Look at the counted fruit from the camera path's side, near enough that the crown fills the
        view, for new and connected viewers."""
        towards = cameras - target
        towards = towards / (np.linalg.norm(towards) or 1.0)
        eye = target + towards * 2.2 * extent + np.array([0.0, -0.5 * extent, 0.0])
        self.server.initial_camera.position = tuple(float(x) for x in eye)
        self.server.initial_camera.look_at = tuple(float(x) for x in target)
        self.server.initial_camera.up = (0.0, -1.0, 0.0)
        for client in self.server.get_clients().values():
            client.camera.position = tuple(float(x) for x in eye)
            client.camera.look_at = tuple(float(x) for x in target)

    def stop(self) -> None:
        try:
            register_map(self.port, on=False)
            self.server.stop()
        except Exception:  # noqa: BLE001 - stopping at exit must never raise
            pass


def _frame_on(kept: np.ndarray, cameras: np.ndarray) -> tuple[np.ndarray, float]:
    """The centre of the counted fruit and a radius holding most of them (the view's frame); the
    camera path stands in when no fruit was placed."""
    points = kept[np.isfinite(kept).all(axis=1)] if len(kept) else kept
    if len(points) < 3:
        centre = cameras.mean(axis=0) + [0, 0, 1]
        return centre, 1.0
    centre = np.median(points, axis=0)
    extent = float(np.percentile(np.linalg.norm(points - centre, axis=1), 90)) or 1.0
    return centre, extent
