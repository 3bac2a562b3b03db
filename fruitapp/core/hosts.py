"""Which names a local server answers to: the one check of a request's Host (and a websocket's
Origin) for the dashboard and its 3D map. A page served under another name is a DNS-rebinding
attempt, even when it reached 127.0.0.1; a websocket opened from another origin is a foreign web
site reaching into this machine."""

from __future__ import annotations

import re

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1", "[::1]")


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
