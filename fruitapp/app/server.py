"""Serving the dashboard: Voila behind a per-launch token, a Host check, idle-kernel culling and a cap
on live kernels; stopped with its kernels on SIGTERM as on Ctrl-C. README, "Security", says why.

``fruitapp app`` runs :func:`serve`. Voila reads its settings from a ``voila.py`` written to a
temporary folder for the launch (:func:`configure` is what that file calls).
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from ..core.errors import FruitappError
from ..core.hosts import LOOPBACK_NAMES, host_allowed
from ..run.pipeline import WAIT_POLICY
from .plotlywidget import serve_bundle

TEMPLATES_ROOT = Path(__file__).with_name("jupyter")
ALLOWED_HOSTS_ENV = "FRUITAPP_ALLOWED_HOSTS"
MAX_KERNELS_ENV = "FRUITAPP_MAX_KERNELS"
KERNEL_IDLE_ENV = "FRUITAPP_KERNEL_IDLE_S"
MAX_KERNELS = 6
"""Live dashboard kernels (each 150-900 MB); a page load beyond them is answered 503, not a new kernel."""
KERNEL_IDLE_S = 30
"""A kernel whose page is gone (closed or reloaded) is shut down after this long without activity.
A kernel with its page open is never culled; a count running in it keeps it active."""


LAUNCH_S = 60.0
"""A page load's kernel slot stays reserved this long at most: a kernel that failed to start frees it."""


class KernelSlots:
    """The kernel cap, counted under a lock with the launches still starting: page loads that arrive at
    once all pass the hook before any of their kernels is listed, so counting listed kernels alone let
    eight loads start eight kernels."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._seen: set[str] = set()
        self._starting: list[float] = []  # when each reserved launch passed the hook, oldest first

    def reserve(self, live_ids, cap: int, now: float | None = None) -> int | None:
        """Take a slot for a new kernel: None if taken, else how many kernels are live or starting."""
        now = time.monotonic() if now is None else now
        with self._lock:
            live = set(live_ids)
            started = len(live - self._seen)  # each new kernel is the oldest launch fulfilled
            self._seen = live
            self._starting = [t for t in self._starting[started:] if now - t < LAUNCH_S]
            busy = len(live) + len(self._starting)
            if busy >= cap:
                return busy
            self._starting.append(now)
            return None


SLOTS = KernelSlots()


def prelaunch(req_handler, notebook, cwd):
    """Voila's hook before a page starts its kernel: refuse a foreign Host and a kernel over the cap."""
    import tornado.web

    allowed = tuple(os.environ.get(ALLOWED_HOSTS_ENV, ",".join(LOOPBACK_NAMES)).split(","))
    if not host_allowed(req_handler.request.host or "", allowed):
        raise tornado.web.HTTPError(403, "Host %s is not this dashboard's address", req_handler.request.host)
    cap = int(os.environ.get(MAX_KERNELS_ENV, MAX_KERNELS))
    busy = SLOTS.reserve(req_handler.kernel_manager.list_kernel_ids(), cap)
    if busy is not None:
        raise tornado.web.HTTPError(503, "%d dashboards are open or opening (at most %d): close one, or wait %d s "
                                    "after closing a page", busy, cap, int(os.environ.get(KERNEL_IDLE_ENV, KERNEL_IDLE_S)))
    return None


def configure(c) -> None:
    """Fill Voila's traitlets config ``c`` (called from the launch's voila.py)."""
    idle = int(os.environ.get(KERNEL_IDLE_ENV, KERNEL_IDLE_S))
    allowed = tuple(os.environ.get(ALLOWED_HOSTS_ENV, ",".join(LOOPBACK_NAMES)).split(","))
    c.VoilaConfiguration.prelaunch_hook = prelaunch
    # Voila's /voila/files/ serves images under its root with no token and no Host check; the page
    # needs none of them (its frames come through the kernel), so none are served.
    c.VoilaConfiguration.file_allowlist = []
    # Every Jupyter handler (page, kernel API, websockets) checks the Host, not only the page's hook.
    # Jupyter takes any IP for a remote one unless it is a loopback address, so a server bound to a
    # LAN address keeps the hook's check alone.
    if not any(_is_remote_ip(name) for name in allowed):
        c.Voila.tornado_settings = {"allow_remote_access": False,
                                    "local_hostnames": [n.strip("[]") for n in allowed]}
    c.MappingKernelManager.cull_idle_timeout = idle
    c.MappingKernelManager.cull_interval = max(1, min(10, idle // 3))
    c.MappingKernelManager.cull_connected = False


def _is_remote_ip(name: str) -> bool:
    try:
        return not ipaddress.ip_address(name.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name


def serve(notebook: Path, host: str, port: int, token: str | None, env: dict[str, str],
          extra_hosts: tuple[str, ...] = ()) -> int:
    """Run Voila on ``notebook`` until it stops or this process is told to (SIGINT, SIGTERM, SIGHUP:
    passed on to Voila, which shuts its kernels down); returns Voila's exit status."""
    voila = shutil.which("voila", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    if voila is None:
        raise FruitappError("voila is not installed: install the app extra (pip install 'fruitapp[app]') or run `make app`")
    token = token or secrets.token_urlsafe(18)
    allowed = {*LOOPBACK_NAMES, host.lower(), *(h.lower() for h in extra_hosts)}
    config_dir = Path(tempfile.mkdtemp(prefix="fruitapp-voila-"))
    # Our Voila template (jupyter/voila/templates/fruitapp: lab's, without its CDN links) is found on
    # JUPYTER_PATH; so is plotly's chart script, served once for all the charts of a page (plotlywidget.py).
    jupyter_path = os.pathsep.join(p for p in (str(TEMPLATES_ROOT), env.get("JUPYTER_PATH", ""),
                                               str(config_dir / "jupyter")) if p)
    env = dict(env, **{ALLOWED_HOSTS_ENV: ",".join(sorted(allowed)), "JUPYTER_PATH": jupyter_path},
               **serve_bundle(config_dir / "jupyter"))
    # The kernels' torch waits passively, so a count overlaps one tree's SfM with the next tree's
    # segmentation (pipeline.overlap_pays); set before any kernel starts, as OpenMP reads it once.
    env.setdefault(*WAIT_POLICY)
    # The token goes in the launch's config file (a folder only this user can read), not in Voila's
    # arguments, which any local user can list.
    (config_dir / "voila.py").write_text("from fruitapp.app.server import configure\n\n"
                                         f"configure(c)  # noqa: F821\nc.Voila.token = {token!r}  # noqa: F821\n")
    command = [voila, str(notebook), f"--port={port}", f"--Voila.ip={host}", "--no-browser",
               f"--Voila.root_dir={notebook.parent}", "--show_tracebacks=False",
               f"--Voila.config_file_paths={config_dir}", "--template=fruitapp"]
    shown = f"[{host}]" if ":" in host else host
    print(f"fruitapp dashboard: http://{shown}:{port}/?token={token}  (Ctrl-C to stop)", flush=True)
    child = subprocess.Popen(command, env=env, cwd=notebook.parent)

    def pass_on(signum, frame):
        if child.poll() is None:
            child.send_signal(signal.SIGTERM if signum != signal.SIGINT else signal.SIGINT)

    previous = {s: signal.signal(s, pass_on) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        return child.wait()  # the handlers pass signals on; Voila stops its kernels, then exits
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        shutil.rmtree(config_dir, ignore_errors=True)
