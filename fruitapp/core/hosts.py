"""Which requests a local server answers: the one check (:func:`refusal`) of a request's Host, Origin
and Sec-Fetch-Site for the dashboard and its 3D map. A page served under another name is a
DNS-rebinding attempt, even when it reached 127.0.0.1; a request that another web site's page made
(a websocket opened from it, a navigation it started) is a foreign site reaching into this machine,
and a page on another port of this machine is as foreign as any (a browser calls it same-site)."""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path

from .printable import printable

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1", "[::1]")
OWN_FETCHES = ("same-origin", "none")
"""The Sec-Fetch-Site values of a request this server's own page made, or the user did (typed into the
address bar, a bookmark). "same-site" is not one: a page on another port of 127.0.0.1 is same-site."""


def host_allowed(host_header: str, allowed: tuple[str, ...], port: int | None = None) -> bool:
    """Whether a Host header (``name`` or ``name:port``) names this server: one of ``allowed``, and on
    ``port`` when given."""
    found = re.fullmatch(r"(\[[0-9a-f:.]+\]|[^:\[\]]+)(?::(\d{1,5}))?", host_header.strip().lower())
    if found is None or found.group(1) not in allowed:
        return False
    return port is None or found.group(2) in (None, str(port))


def origin_allowed(origin: str | None, allowed: tuple[str, ...], port: int) -> bool:
    """Whether an Origin header is this server's own page (``http://NAME:PORT``, NAME in ``allowed``)."""
    found = re.fullmatch(r"https?://(.+)", (origin or "").strip().lower())
    return found is not None and host_allowed(found.group(1), allowed, port) and f":{port}" in found.group(1)


def refusal(headers: Mapping[str, str], allowed: tuple[str, ...], port: int | None = None, *,
            framed: bool = False) -> str | None:
    """Why a request is refused (None: it is this server's own page's, or no page's):

    - its Host is not one of ``allowed`` (on ``port`` when given);
    - a browser says another site made it: Sec-Fetch-Site is neither same-origin nor none;
    - it carries an Origin other than this server's own (``port``'s, or the Host's when no port is
      given: a page reached through a forwarded port); a websocket must carry its own, as every browser
      sends one.

    A request with neither header (curl, a script, an old browser's navigation) is judged by its Host
    alone. ``framed``: this server's page is shown inside another's (the 3D map in the dashboard), so a
    page request may come from another site; its websocket may not."""
    host = (headers.get("Host") or "").strip()
    if not host_allowed(host, allowed, port):
        return f"Host {printable(host) or '(none)'} is not this server's address"
    websocket = (headers.get("Upgrade") or "").strip().lower() == "websocket"
    fetched = headers.get("Sec-Fetch-Site")
    if fetched is not None and fetched.strip().lower() not in OWN_FETCHES and (websocket or not framed):
        return f"a request from another site (Sec-Fetch-Site: {printable(fetched)})"
    origin = headers.get("Origin")
    if origin is None:
        return "a websocket from no page (no Origin)" if websocket else None
    own = origin_allowed(origin, allowed, port) if port is not None else _same_origin(origin, host)
    return None if own else f"a request from another origin ({printable(origin)})"


def _same_origin(origin: str, host: str) -> bool:
    found = re.fullmatch(r"https?://([^/?#@]+)", origin.strip().lower())
    return found is not None and found.group(1) == host.lower()


MAP_REGISTRY_ENV = "FRUITAPP_MAP_REGISTRY"
"""A folder (``fruitapp app`` makes one per launch, only its user can read it) where each dashboard
kernel's 3D map writes its port: the dashboard's server passes requests on to those ports and no
other (app/mapproxy.py), so the map is reached through the page's own address and token."""
MAP_PREFIX = "fruitapp-map"


def register_map(port: int, on: bool = True) -> None:
    """Enter (or, ``on`` False, remove) a 3D map's port in the launch's registry, when there is one."""
    folder = os.environ.get(MAP_REGISTRY_ENV)
    if not folder:
        return
    entry = Path(folder) / str(int(port))
    if on:
        entry.touch()
    else:
        entry.unlink(missing_ok=True)


def map_registered(port: int) -> bool:
    folder = os.environ.get(MAP_REGISTRY_ENV)
    return bool(folder) and 0 < port < 65536 and (Path(folder) / str(int(port))).is_file()


def map_address(port: int, direct: str) -> str:
    """Where the page shows the 3D map on ``port``: through the dashboard's own server (the path
    ``/fruitapp-map/PORT/``, on the page's address and token) under ``fruitapp app``, else ``direct``."""
    return f"/{MAP_PREFIX}/{int(port)}/" if map_registered(port) else direct
