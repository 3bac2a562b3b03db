"""The dashboard's and the 3D map's servers answer only this machine's own names and pages: a foreign
Host (DNS rebinding) or a websocket from another origin gets 403; Voila serves no files from its
root; the kernel cap holds when page loads arrive at once."""

from __future__ import annotations

import http.client
from types import SimpleNamespace

import pytest

from fruitapp.app.server import KernelSlots, configure, prelaunch
from fruitapp.core.hosts import origin_allowed


def _status(port: int, path: str = "/", **headers) -> int:
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    connection.request("GET", path, headers=headers)
    status = connection.getresponse().status
    connection.close()
    return status


@pytest.fixture(scope="module")
def fruit_map():
    from fruitapp.views.map3d import FruitMap

    shown = FruitMap()
    yield shown
    shown.stop()


def test_the_map_is_bound_to_this_machine_and_serves_its_own_page(fruit_map):
    assert fruit_map.host == "127.0.0.1"
    assert _status(fruit_map.port, Host=f"127.0.0.1:{fruit_map.port}") == 200
    assert _status(fruit_map.port, Host=f"localhost:{fruit_map.port}") == 200


@pytest.mark.parametrize("host", ["evil.example", "evil.example:{port}", "127.0.0.1.evil.example:{port}", "127.0.0.1:1"])
def test_the_map_refuses_a_foreign_host(fruit_map, host):
    assert _status(fruit_map.port, Host=host.format(port=fruit_map.port)) == 403


@pytest.mark.parametrize("origin, opens", [("http://127.0.0.1:{port}", True), ("http://localhost:{port}", True),
                                          ("http://evil.example", False), ("http://127.0.0.1:8866", False),
                                          ("null", False), (None, False)])
def test_the_maps_websocket_opens_only_from_its_own_page(fruit_map, origin, opens):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    port = fruit_map.port
    kwargs = {"origin": origin.format(port=port)} if origin else {}
    if opens:
        with connect(f"ws://127.0.0.1:{port}/", subprotocols=["viser-v1.1.1"], open_timeout=20, **kwargs):
            pass
    else:
        with pytest.raises(InvalidStatus) as refused:
            connect(f"ws://127.0.0.1:{port}/", subprotocols=["viser-v1.1.1"], open_timeout=20, **kwargs)
        assert refused.value.response.status_code == 403


def test_origins_are_matched_whole():
    assert origin_allowed("http://127.0.0.1:9000", ("127.0.0.1",), 9000)
    assert not origin_allowed("http://127.0.0.1:90001", ("127.0.0.1",), 9000)
    assert not origin_allowed("http://127.0.0.1", ("127.0.0.1",), 9000)
    assert not origin_allowed("http://127.0.0.1:9000.evil", ("127.0.0.1",), 9000)


def test_voila_serves_no_files_and_checks_the_host_on_every_handler(monkeypatch):
    from traitlets.config import Config

    monkeypatch.setenv("FRUITAPP_ALLOWED_HOSTS", "127.0.0.1,localhost,::1,[::1]")
    c = Config()
    configure(c)
    assert c.VoilaConfiguration.file_allowlist == []
    assert c.Voila.tornado_settings == {"allow_remote_access": False, "local_hostnames": ["127.0.0.1", "localhost", "::1", "::1"]}
    monkeypatch.setenv("FRUITAPP_ALLOWED_HOSTS", "127.0.0.1,localhost,0.0.0.0")
    c = Config()
    configure(c)  # bound to every address: the page's hook checks the names
    assert "tornado_settings" not in c.Voila


def test_page_loads_at_once_never_start_more_kernels_than_the_cap(monkeypatch):
    import tornado.web

    monkeypatch.setenv("FRUITAPP_MAX_KERNELS", "6")
    monkeypatch.setattr("fruitapp.app.server.SLOTS", KernelSlots())
    handler = SimpleNamespace(request=SimpleNamespace(host="127.0.0.1:1"),
                              kernel_manager=SimpleNamespace(list_kernel_ids=lambda: []))
    answers = []
    for _ in range(8):  # eight loads before any of their kernels is listed
        try:
            answers.append(prelaunch(handler, None, None))
        except tornado.web.HTTPError as exc:
            answers.append(exc.status_code)
    assert answers == [None] * 6 + [503, 503]


def test_a_slot_frees_when_its_kernel_is_gone_or_its_launch_failed():
    slots = KernelSlots()
    assert slots.reserve([], 2, now=0.0) is None
    assert slots.reserve([], 2, now=1.0) is None
    assert slots.reserve([], 2, now=2.0) == 2             # two launches starting
    assert slots.reserve(["k1", "k2"], 2, now=3.0) == 2   # both started: two live
    assert slots.reserve(["k2"], 2, now=4.0) is None      # one culled: its slot is free again
    assert slots.reserve(["k2"], 2, now=100.0) is None    # the launch at 4 s never came: freed after a minute


def test_the_maps_page_is_whole_and_hides_only_the_webgl_notice(fruit_map):
    connection = http.client.HTTPConnection("127.0.0.1", fruit_map.port, timeout=30)
    connection.request("GET", "/", headers={"Host": f"127.0.0.1:{fruit_map.port}", "Accept-Encoding": "gzip"})
    response = connection.getresponse()
    body = response.read()
    connection.close()
    assert response.status == 200 and len(response.msg.get_all("Content-Length")) == 1
    assert int(response.getheader("Content-Length")) == len(body) and b"Software WebGL" in body and b"</head>" in body
