"""Serving the dashboard: Voila behind a per-launch token (its cookie SameSite=Strict), a Host check
and a refusal of what other sites' pages send on every handler, idle-kernel culling and a cap on live
kernels, the kernels' 3D maps on the page's own port (mapproxy); stopped with its kernels on SIGTERM
as on Ctrl-C. README, "Security", says why.

``fruitapp app`` runs :func:`serve`. Voila reads its settings from a ``voila.py`` written to a
temporary folder for the launch (:func:`configure` is what that file calls).
"""

from __future__ import annotations

import ipaddress
import os
import posixpath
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
from ..core.hosts import LOOPBACK_NAMES, MAP_REGISTRY_ENV, host_allowed, refusal
from ..run.pipeline import WAIT_POLICY
from .mapproxy import handlers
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


def allowed_hosts() -> tuple[str, ...]:
    """The names this launch answers to (``serve`` passes them to Voila's process)."""
    return tuple(os.environ.get(ALLOWED_HOSTS_ENV, ",".join(LOOPBACK_NAMES)).split(","))


def prelaunch(req_handler, notebook, cwd):
    """Voila's hook before a page starts its kernel: refuse a foreign Host and a kernel over the cap."""
    import tornado.web  # lazy: tornado is slow to import

    if not host_allowed(req_handler.request.host or "", allowed_hosts()):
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
    allowed = allowed_hosts()
    c.VoilaConfiguration.prelaunch_hook = prelaunch
    # Every Jupyter handler (the page, the kernels' API and websockets, the login page) asks the
    # identity provider who is calling, before anything else: there, a request another site made is
    # refused (hosts.refusal), with the token's cookie or not. The cookie itself is not sent with one
    # (SameSite=Strict), but another port of this machine is the same site to a browser.
    c.Voila.identity_provider_class = own_pages_only()
    c.IdentityProvider.cookie_options = {"samesite": "Strict", "httponly": True}
    guard_statics()
    serve_maps()
    # Voila's /voila/files/ serves images under its root with no token and no Host check; the page
    # needs none of them (its frames come through the kernel), so none are served.
    c.VoilaConfiguration.file_allowlist = []
    # Jupyter's own Host check on every handler too, where it works: it takes any IP for a remote one
    # unless it is a loopback address, so for a server bound to a LAN address it stays off (the
    # identity provider's refusal checks the Host there).
    if not any(_is_remote_ip(name) for name in allowed):
        c.Voila.tornado_settings = {"allow_remote_access": False,
                                    "local_hostnames": [n.strip("[]") for n in allowed]}
    c.MappingKernelManager.cull_idle_timeout = idle
    c.MappingKernelManager.cull_interval = max(1, min(10, idle // 3))
    c.MappingKernelManager.cull_connected = False


def own_pages_only():
    """Voila's identity provider (the token, its cookie) refusing, with 403, every request that
    :func:`hosts.refusal <fruitapp.core.hosts.refusal>` refuses."""
    import tornado.web  # lazy: tornado is slow to import
    from jupyter_server.auth.identity import PasswordIdentityProvider  # lazy: jupyter_server is slow to import

    class OwnPagesOnly(PasswordIdentityProvider):
        def get_user(self, handler):
            why = refusal(handler.request.headers, allowed_hosts())
            if why is not None:
                handler.current_user = None  # as Jupyter's own Host check does: its error page asks for it
                raise tornado.web.HTTPError(403, "refused: " + why.replace("%", "%%"))
            return super().get_user(handler)

    return OwnPagesOnly


def serve_maps() -> None:
    """The kernels' 3D maps through this server (app/mapproxy.py): Voila has no setting for more
    handlers, so its handler list gets the map's two in front, once."""
    from voila.app import Voila  # lazy: voila is slow to import

    original = Voila.init_handlers
    if getattr(original, "with_maps", False):
        return

    def init_handlers(self):
        return handlers(self.server_url) + original(self)

    init_handlers.with_maps = True
    Voila.init_handlers = init_handlers


def guard_statics() -> None:
    """Voila's template files handler (/voila/templates/NAME/static/PATH) asserts the shape of the path
    it is given after normalising it, so an encoded ``%2e%2e`` answered 500 from an AssertionError (no
    file outside was served); its /voila/static/ answered 403 to the same. Voila has no setting for its
    handlers: their path parsers are wrapped, once, to answer 404 to a path that does not stay in its
    folder."""
    import tornado.web  # lazy: tornado is slow to import
    from voila.static_file_handler import MultiStaticFileHandler, TemplateStaticFileHandler  # lazy: voila is slow to import

    for handler, inside in ((TemplateStaticFileHandler, template_path_inside), (MultiStaticFileHandler, path_inside)):
        parse = handler.parse_url_path
        if getattr(parse, "guarded", False):
            continue

        def parse_url_path(self, path, parse=parse, inside=inside):
            if not inside(path):
                raise tornado.web.HTTPError(404)
            return parse(self, path)

        parse_url_path.guarded = True
        handler.parse_url_path = parse_url_path


def path_inside(path: str) -> bool:
    """Whether a URL's file path stays in its folder however it normalises: relative, not above it once
    normalised, no NUL or backslash."""
    inside = posixpath.normpath(path or ".")
    return ("\\" not in path and "\0" not in path and not path.startswith("/") and inside != ".."
            and not inside.startswith("../"))


def template_path_inside(path: str) -> bool:
    """Whether ``TEMPLATE/static/FILE`` names a file in a template's static folder: the template one
    plain name, FILE in the folder (:func:`path_inside`) and not the folder itself."""
    template, static, rest = (path.split("/", 2) + ["", ""])[:3]
    return (static == "static" and template not in ("", ".", "..") and posixpath.normpath(rest or ".") != "."
            and path_inside(rest))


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
    maps = config_dir / "maps"  # the kernels' 3D map ports (hosts.register_map), in the launch's private folder
    maps.mkdir()
    env = dict(env, **{ALLOWED_HOSTS_ENV: ",".join(sorted(allowed)), "JUPYTER_PATH": jupyter_path,
                       MAP_REGISTRY_ENV: str(maps)}, **serve_bundle(config_dir / "jupyter"))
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
