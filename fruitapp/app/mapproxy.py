"""The 3D map through the dashboard's own server: ``/fruitapp-map/PORT/`` on the page's address passes
the map's page and its websocket on to the kernel's viser server on 127.0.0.1:PORT, so the map works
wherever the page does (an SSH tunnel, a server in the office, one port) and needs the page's token.

Only ports a dashboard kernel entered in the launch's registry (``hosts.register_map``) are reached;
any other is 404, so the path is no way into other local services. Both handlers are Jupyter
handlers: the identity provider (server.own_pages_only) checks the token's cookie and refuses what
another site sends, before anything is passed on.
"""

from __future__ import annotations

from ..core.hosts import MAP_PREFIX, map_registered

PASSED_HEADERS = ("Content-Type", "Cache-Control", "Last-Modified", "ETag")
MAX_MESSAGE_BYTES = 64 << 20
"""The largest websocket message passed on (a row's scene of a few thousand fruit is a few MB)."""


def _map_port(text: str) -> int:
    import tornado.web  # lazy: tornado is slow to import

    port = int(text)
    if not map_registered(port):
        raise tornado.web.HTTPError(404, "no 3D map is served on port %d", port)
    return port


def _upstream_headers(port: int) -> dict[str, str]:
    """What the map's own server checks (map3d's guard): its loopback address, its own page as origin."""
    return {"Host": f"127.0.0.1:{port}", "Origin": f"http://127.0.0.1:{port}"}


def handlers(server_url: str) -> list:
    """The two tornado handlers under ``server_url`` (Voila's base URL)."""
    import tornado.httpclient  # lazy: tornado is slow to import
    import tornado.web  # lazy: tornado is slow to import
    import tornado.websocket  # lazy: tornado is slow to import
    from jupyter_server.base.handlers import JupyterHandler  # lazy: jupyter_server is slow to import
    from jupyter_server.base.websocket import WebSocketMixin  # lazy: jupyter_server is slow to import
    from jupyter_server.utils import url_path_join  # lazy: jupyter_server is slow to import

    class MapPage(JupyterHandler):
        async def get(self, port: str, path: str) -> None:
            if self.current_user is None:  # no token: refused, not sent to the login page
                raise tornado.web.HTTPError(403)
            number = _map_port(port)
            request = tornado.httpclient.HTTPRequest(f"http://127.0.0.1:{number}/{path}", headers=_upstream_headers(number),
                                                     request_timeout=60)
            try:
                response = await tornado.httpclient.AsyncHTTPClient().fetch(request, raise_error=False)
            except OSError as exc:
                raise tornado.web.HTTPError(502, "the 3D map does not answer: %s", exc) from None
            self.set_status(response.code if response.code != 599 else 502)
            for name in PASSED_HEADERS:
                if name in response.headers:
                    self.set_header(name, response.headers[name])
            self.finish(response.body or b"")

    class MapSocket(WebSocketMixin, tornado.websocket.WebSocketHandler, JupyterHandler):
        upstream = None

        async def get(self, port: str) -> None:
            if self.current_user is None:
                raise tornado.web.HTTPError(403)
            self.port = _map_port(port)
            await super().get(port)

        def select_subprotocol(self, subprotocols):
            return subprotocols[0] if subprotocols else None  # viser's version, passed on as it is

        async def open(self, port: str) -> None:
            request = tornado.httpclient.HTTPRequest(f"ws://127.0.0.1:{self.port}/", headers=_upstream_headers(self.port))
            protocol = self.selected_subprotocol
            try:
                self.upstream = await tornado.websocket.websocket_connect(
                    request, on_message_callback=self._from_map, max_message_size=MAX_MESSAGE_BYTES,
                    subprotocols=[protocol] if protocol else None)
            except (OSError, tornado.websocket.WebSocketError, tornado.httpclient.HTTPClientError):
                self.close(1011, "the 3D map does not answer")

        def _from_map(self, message) -> None:
            if message is None:  # the map closed its side
                self.close()
                return
            try:
                self.write_message(message, binary=isinstance(message, bytes))
            except tornado.websocket.WebSocketClosedError:
                pass

        async def on_message(self, message) -> None:
            if self.upstream is not None:
                await self.upstream.write_message(message, binary=isinstance(message, bytes))

        def on_close(self) -> None:
            if self.upstream is not None:
                self.upstream.close()

    return [(url_path_join(server_url, rf"/{MAP_PREFIX}/(\d{{1,5}})/(.*)"), MapPage),
            (url_path_join(server_url, rf"/{MAP_PREFIX}/(\d{{1,5}})"), MapSocket)]
