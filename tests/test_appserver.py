"""`fruitapp app` as a stranger and as a careless user meet it: the token, the Host check, the kernel
cap, idle kernels culled, and SIGTERM stopping Voila with every kernel (README, "Security")."""

from __future__ import annotations

import http.client
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from urllib.parse import urlsplit

import psutil
import pytest

REPO = Path(__file__).resolve().parents[1]

from browserkit import free_port, wait_for_port

from fruitapp.app.server import host_allowed, prelaunch


@pytest.mark.parametrize("host, ok", [("127.0.0.1:8866", True), ("localhost", True), ("[::1]:8866", True),
                                      ("LOCALHOST:1", True), ("evil.example:8866", False),
                                      ("127.0.0.1.evil.example", False), ("", False), ("[::1]evil", False)])
def test_only_this_servers_own_names_are_accepted(host, ok):
    assert host_allowed(host, ("127.0.0.1", "localhost", "[::1]")) is ok


def test_a_page_beyond_the_kernel_cap_is_refused(monkeypatch):
    import tornado.web

    monkeypatch.setenv("FRUITAPP_MAX_KERNELS", "2")
    handler = SimpleNamespace(request=SimpleNamespace(host="127.0.0.1:1"),
                              kernel_manager=SimpleNamespace(list_kernel_ids=lambda: ["a"]))
    assert prelaunch(handler, None, None) is None
    handler.kernel_manager.list_kernel_ids = lambda: ["a", "b"]
    with pytest.raises(tornado.web.HTTPError) as refused:
        prelaunch(handler, None, None)
    assert refused.value.status_code == 503


def _get(url: str, path: str, host: str | None = None) -> int:
    parts = urlsplit(url)
    connection = http.client.HTTPConnection(parts.hostname, parts.port, timeout=120)
    connection.request("GET", path, headers={"Host": host} if host else {})
    status = connection.getresponse().status
    connection.close()
    return status


def _cmdline(process: psutil.Process) -> str:
    try:
        return " ".join(process.cmdline())
    except psutil.Error:  # gone, or a zombie, between the listing and the look
        return ""


def _kernels(server: psutil.Process) -> list[psutil.Process]:
    """The server's live kernel processes (one that exits while it is looked at is not one)."""
    return [child for child in server.children(recursive=True) if "ipykernel" in _cmdline(child)]


def test_the_dashboards_kernels_wait_passively_so_counts_overlap(tmp_path, monkeypatch):
    import fruitapp.app.server as appserver

    started = {}

    class Child:
        def __init__(self, command, env, cwd):
            started.update(command=command, env=env)

        def poll(self):
            return 0

        def wait(self):
            return 0

    monkeypatch.setattr(appserver.subprocess, "Popen", Child)
    notebook = tmp_path / "app.ipynb"
    notebook.write_text("{}")
    assert appserver.serve(notebook, "127.0.0.1", free_port(), "t0ken", {"PATH": os.environ["PATH"]}) == 0
    assert started["env"]["OMP_WAIT_POLICY"] == "PASSIVE"
    # a policy the user set is theirs
    appserver.serve(notebook, "127.0.0.1", free_port(), "t0ken", {"PATH": os.environ["PATH"], "OMP_WAIT_POLICY": "ACTIVE"})
    assert started["env"]["OMP_WAIT_POLICY"] == "ACTIVE"


def test_plotlys_chart_script_is_served_once_for_all_the_charts(tmp_path, monkeypatch):
    """`fruitapp app` serves plotly's 5 MB widget bundle as a file, and the kernels' charts carry a
    loader of it instead of a copy each (a page with a dozen charts took 30 s to draw)."""
    import fruitapp.app.server as appserver
    from fruitapp.app.plotlywidget import BUNDLE_ENV, figure_widget

    started = {}

    class Child:
        def __init__(self, command, env, cwd):
            path = env[BUNDLE_ENV]
            found = [Path(root) / "voila" / "templates" / "fruitapp" / "static" / Path(path).name
                     for root in env["JUPYTER_PATH"].split(os.pathsep)]
            started.update(path=path, sizes=[f.stat().st_size for f in found if f.is_file()])

        def wait(self):
            return 0

    monkeypatch.setattr(appserver.subprocess, "Popen", Child)
    notebook = tmp_path / "app.ipynb"
    notebook.write_text("{}")
    appserver.serve(notebook, "127.0.0.1", free_port(), "t0ken", {"PATH": os.environ["PATH"]})
    assert started["path"].startswith("voila/static/plotly-widget-") and started["path"].endswith(".js")
    assert len(started["sizes"]) == 1 and started["sizes"][0] > 1_000_000  # where Voila's /voila/static/ looks
    monkeypatch.setenv(BUNDLE_ENV, started["path"])
    loading = figure_widget()
    assert started["path"] in loading._esm and len(loading._esm) < 1000
    monkeypatch.delenv(BUNDLE_ENV)
    assert len(figure_widget()._esm) > 1_000_000  # outside `fruitapp app`: plotly's own widget


def test_the_served_dashboard_keeps_strangers_out_and_leaves_nothing_behind(tmp_path, rendered_orchard):
    port = free_port()
    log = tmp_path / "app.log"
    env = dict(os.environ, FRUITAPP_RUNS_DIR=str(tmp_path / "runs"), FRUITAPP_KERNEL_IDLE_S="3")
    with open(log, "w") as out:
        app = subprocess.Popen([sys.executable, "-m", "fruitapp.cli", "app", "--port", str(port),
                                "--data-root", str(rendered_orchard.parent)], stdout=out, stderr=subprocess.STDOUT,
                               start_new_session=True, env=env)
    server = psutil.Process(app.pid)
    try:
        wait_for_port(port, app)
        url = re.search(r"fruitapp dashboard: (http://\S+)", log.read_text()).group(1)
        token = url.split("token=", 1)[1]
        assert len(token) >= 20
        assert not any(token in _cmdline(p) for p in [server, *server.children(recursive=True)])
        assert _get(url, "/") in (302, 403)  # no token: the login page, no kernel
        assert _get(url, "/?token=wrong") in (302, 403)
        assert not _kernels(server)
        assert _get(url, f"/?token={token}", host=f"evil.example:{port}") == 403  # DNS rebinding
        assert not _kernels(server)
        frame = next(p for p in sorted((REPO / "data_samples").rglob("*.jpg")))
        for path in (f"/voila/files/{frame.relative_to(REPO)}", f"/voila/files/{frame.relative_to(REPO)}?token={token}"):
            assert _get(url, path) == 403  # Voila's file handler serves nothing, token or not
        assert _get(url, f"/api/kernels?token={token}", host=f"evil.example:{port}") == 403
        assert _get(url, f"/?token={token}") == 200
        assert len(_kernels(server)) == 1
        deadline = time.time() + 40  # no page holds it: culled once idle
        while _kernels(server) and time.time() < deadline:
            time.sleep(1)
        assert not _kernels(server), "the kernel of a page nobody holds was not culled"
        assert _get(url, f"/?token={token}") == 200
        everything = [server, *server.children(recursive=True)]
        assert _kernels(server)
        app.send_signal(signal.SIGTERM)  # to `fruitapp app` alone, as a service manager does
        app.wait(timeout=30)
        gone, alive = psutil.wait_procs(everything, timeout=30)
        assert not alive, [p.cmdline() for p in alive]
    finally:
        if app.poll() is None:
            os.killpg(app.pid, signal.SIGKILL)
            app.wait()
