"""`fruitapp app` against another site's page in the same browser (issue 53, items 2 and 4): after one
token login, a page on another local origin (another port of 127.0.0.1 is the same *site*) that
navigates to the dashboard or opens its kernels' API or websockets gets 403 and starts no kernel; the
token's cookie is SameSite=Strict and HttpOnly; encoded traversals of Voila's static handlers answer
404, not 500. Every test starts its own server and leaves no process behind."""

from __future__ import annotations

import contextlib
import http.client
import re
from urllib.parse import urlsplit

import psutil
import pytest
from browserkit import serve_dashboard
from conftest import write_dataset
from test_appserver import _kernels

from fruitapp.core.hosts import refusal

ALLOWED = ("127.0.0.1", "localhost", "::1", "[::1]")


@contextlib.contextmanager
def dashboard(tmp_path):
    """`fruitapp app` on a free port over a tiny dataset: yields (port, token, server process); on the
    way out it is stopped, and every process it started must be gone."""
    data = write_dataset(tmp_path / "data" / "orchard")
    with contextlib.ExitStack() as stack:
        url, _runs, pid = stack.enter_context(serve_dashboard(data.parent, tmp_path))
        server = psutil.Process(pid)
        seen: dict[int, psutil.Process] = {pid: server}

        def remember():
            seen.update((p.pid, p) for p in server.children(recursive=True))

        stack.callback(remember)  # the processes as they are when the server is told to stop
        parts = urlsplit(url)
        yield parts.port, url.split("token=", 1)[1], server, remember
    _, alive = psutil.wait_procs(list(seen.values()), timeout=30)
    for process in alive:
        process.kill()
    assert not alive, f"left behind: {[p.pid for p in alive]}"


def _request(port: int, path: str, method: str = "GET", **headers) -> http.client.HTTPResponse:
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    connection.request(method, path, headers={"Host": f"127.0.0.1:{port}", **headers})
    response = connection.getresponse()
    response.body = response.read()
    connection.close()
    return response


def _fetch(site: str | None, mode: str = "navigate") -> dict[str, str]:
    return {} if site is None else {"Sec-Fetch-Site": site, "Sec-Fetch-Mode": mode}


def _websocket_status(port: int, kernel: str, cookie: str, origin: str | None, site: str | None) -> int:
    """101 when the kernel's websocket opens (closed again at once), else the refusal's status."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    headers = {"Cookie": cookie, **_fetch(site, "websocket")}
    try:
        with connect(f"ws://127.0.0.1:{port}/api/kernels/{kernel}/channels", additional_headers=headers,
                     origin=origin, open_timeout=60):
            return 101
    except InvalidStatus as refused:
        return refused.response.status_code


def test_pages_of_other_sites_are_refused_and_start_no_kernel(tmp_path):
    from websockets.sync.client import connect

    with dashboard(tmp_path) as (port, token, server, remember):
        own = f"http://127.0.0.1:{port}"
        # The user opens the printed link (typed or pasted: Sec-Fetch-Site "none"): the one kernel.
        login = _request(port, f"/?token={token}", **_fetch("none"))
        assert login.status == 200
        cookie_line = next(v for k, v in login.getheaders() if k.lower() == "set-cookie" and v.startswith("username-"))
        assert re.search(r";\s*SameSite=Strict", cookie_line, re.I) and re.search(r";\s*HttpOnly", cookie_line, re.I)
        cookie = cookie_line.split(";", 1)[0]
        kernel = re.search(rb"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}", login.body).group().decode()
        assert len(_kernels(server)) == 1
        # the page holds its kernel (a held kernel is never culled), as the user's open tab does
        held = connect(f"ws://127.0.0.1:{port}/api/kernels/{kernel}/channels", origin=own,
                       additional_headers={"Cookie": cookie, **_fetch("same-origin", "websocket")}, open_timeout=60)
        try:
            remember()
            # Another local origin's page sets location.href to the dashboard, again and again: the
            # browser sends the cookie with a same-site navigation (ports do not count), never a kernel.
            for site in ["cross-site", "same-site"] * 4:
                for path in ("/", f"/?token={token}"):
                    refused = _request(port, path, Cookie=cookie, **_fetch(site))
                    assert refused.status == 403, (site, path, refused.status)
            assert len(_kernels(server)) == 1, "a page of another site started a kernel"
            # The kernels' API: the cookie is good (same-origin and no-header requests pass), but
            # another site's page cannot use it, nor can an older browser's request with its Origin.
            api = f"/api/kernels/{kernel}"
            assert _request(port, api, Cookie=cookie, **_fetch("same-origin", "cors")).status == 200
            assert _request(port, api, Cookie=cookie).status == 200  # curl with the cookie: as before
            for site in ("cross-site", "same-site"):
                assert _request(port, api, Cookie=cookie, **_fetch(site, "cors")).status == 403
            assert _request(port, api, Cookie=cookie, Origin="http://127.0.0.1:9").status == 403
            assert _request(port, f"/voila/api/shutdown/{kernel}", "POST", Cookie=cookie,
                            **_fetch("same-site", "cors")).status == 403
            # its websocket: only from the page's own origin, and not when the browser says another site
            assert _websocket_status(port, kernel, cookie, "http://127.0.0.1:9", None) == 403
            assert _websocket_status(port, kernel, cookie, "http://localhost:9", "same-site") == 403
            assert _websocket_status(port, kernel, cookie, own, "cross-site") == 403
            assert _websocket_status(port, kernel, cookie, own, "same-origin") == 101
            assert len(_kernels(server)) == 1
        finally:
            held.close()


@pytest.mark.parametrize("headers, why", [
    ({}, None),
    ({"Sec-Fetch-Site": "same-origin"}, None),
    ({"Sec-Fetch-Site": "none"}, None),  # typed into the address bar, a bookmark
    ({"Sec-Fetch-Site": "cross-site"}, "another site"),
    ({"Sec-Fetch-Site": "Same-Site"}, "another site"),  # another port of 127.0.0.1
    ({"Sec-Fetch-Site": "bogus"}, "another site"),
    ({"Origin": "http://127.0.0.1:8866"}, None),
    ({"Origin": "http://127.0.0.1:9"}, "another origin"),
    ({"Origin": "null"}, "another origin"),
    ({"Upgrade": "websocket", "Origin": "http://127.0.0.1:8866"}, None),
    ({"Upgrade": "websocket"}, "no Origin"),
    ({"Upgrade": "websocket", "Origin": "http://127.0.0.1:8866", "Sec-Fetch-Site": "same-site"}, "another site"),
    ({"Host": "evil.example:8866"}, "not this server's address"),
    ({"Host": "evil\x1b]0;x\x07"}, "evil\\x1b]0;x\\x07"),
])
def test_requests_of_other_sites_are_refused_by_the_one_rule(headers, why):
    found = refusal({"Host": "127.0.0.1:8866", **headers}, ALLOWED)
    assert found is None if why is None else why in found
    if found:
        assert found.isprintable()


def test_a_framed_page_may_come_from_another_site_but_not_its_websocket():
    """The 3D map's page is framed by the dashboard (another port, or localhost framing 127.0.0.1)."""
    map_port = 40123
    page = {"Host": f"127.0.0.1:{map_port}", "Sec-Fetch-Site": "cross-site", "Sec-Fetch-Dest": "iframe"}
    assert refusal(page, ALLOWED, map_port, framed=True) is None
    assert refusal(page, ALLOWED, map_port) is not None
    socket = {"Host": f"127.0.0.1:{map_port}", "Upgrade": "websocket", "Origin": f"http://127.0.0.1:{map_port}"}
    assert refusal({**socket, "Sec-Fetch-Site": "same-origin"}, ALLOWED, map_port, framed=True) is None
    assert refusal({**socket, "Sec-Fetch-Site": "same-site"}, ALLOWED, map_port, framed=True) is not None
    assert refusal({**socket, "Origin": "http://127.0.0.1:8866"}, ALLOWED, map_port, framed=True) is not None


TRAVERSALS = [
    "/voila/templates/fruitapp/static/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    "/voila/templates/fruitapp/static/%2e%2e/conf.json",
    "/voila/templates/fruitapp/static/%2E%2E%2F%2E%2E%2Fetc%2Fpasswd",
    "/voila/templates/fruitapp/static/a/%2e%2e",
    "/voila/templates/fruitapp/static/",
    "/voila/templates/fruitapp/static",
    "/voila/templates/%2e%2e/static/x",
    "/voila/templates/fruitapp/static/a%00b",
    "/voila/static/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
]


def test_encoded_traversals_of_static_files_answer_404_and_leak_nothing(tmp_path):
    with dashboard(tmp_path) as (port, _token, server, _remember):
        for path in TRAVERSALS:
            answer = _request(port, path)
            assert answer.status == 404, (path, answer.status)
            assert b"root:" not in answer.body
        # the handlers still serve their own files
        assert _request(port, "/voila/templates/fruitapp/static/voila.js").status == 200
        assert not _kernels(server)
