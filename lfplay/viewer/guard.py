"""Who may talk to ``lfplay view``: its own pages, and with a token when it is not on loopback.

viser serves the page and its websocket on one port through ``websockets``; the handshake of
every request passes through :meth:`Guard.check` first (``Guard.serving`` wraps the
``process_request`` viser gives ``websockets.asyncio.server.serve``):

- a websocket upgrade whose ``Origin`` is not the viewer's own (``http://HOST:PORT``; on
  loopback also ``localhost``, ``127.0.0.1`` and ``[::1]`` with the port) is refused with HTTP
  403 and a log line that says why: another site's page cannot drive the viewer (cross-site
  websocket hijacking);
- with a token (any host other than loopback, unless ``--no-token``), every request needs it:
  the ``token`` query parameter of the printed URL, or the same-site cookie the page gets with
  it; anything else is HTTP 403.
"""

from __future__ import annotations

import contextlib
import hmac
import ipaddress
import logging
import secrets
import threading
from urllib.parse import parse_qs, urlsplit

LOG = logging.getLogger("lfplay.viewer")
COOKIE = "lfplay_view_token"
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "[::1]")
_PATCH_LOCK = threading.Lock()


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (``127.0.0.0/8``, ``::1``)."""
    h = host.strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    return secrets.token_urlsafe(24)


def token_ok(token: str, query: dict, cookie_header: str | None, cookie: str) -> bool:
    """Whether a request presents ``token``: its ``token`` query parameter (``query``, as
    ``parse_qs`` gives it), else the cookie named ``cookie`` in its ``Cookie`` header."""
    given = (query.get("token") or [None])[0]
    if given is None:
        for part in (cookie_header or "").split(";"):
            k, _, v = part.strip().partition("=")
            if k == cookie:
                given = v
    return given is not None and hmac.compare_digest(given.encode(), token.encode())


class Guard:
    """The viewer's checks for ``host``/``port`` (the port set once bound) and ``token`` (None: none)."""

    def __init__(self, host: str, port: int, token: str | None):
        self.host, self.port, self.token = host, int(port), token
        self.refused: list[str] = []  # why each refused request was refused (newest last)

    def origins(self, request_host: str | None) -> set[str]:
        """The Origins the viewer's own pages send."""
        names = {self.host if ":" not in self.host or self.host.startswith("[") else f"[{self.host}]"}
        if is_loopback(self.host):
            names.update(LOOPBACK_NAMES)
        out = {f"http://{n}:{self.port}" for n in names}
        if self.host in ("0.0.0.0", "::", "") and request_host:  # every interface: the address the page used
            out.add(f"http://{request_host}")
        return out

    def _token_ok(self, request) -> bool:
        return self.token is None or token_ok(self.token, parse_qs(urlsplit(request.path).query),
                                              request.headers.get("Cookie"), COOKIE)

    def check(self, request):
        """None to go on, or the reason (a string) to refuse ``request`` with 403."""
        upgrade = (request.headers.get("Upgrade") or "").lower() == "websocket"
        if upgrade:
            origin = request.headers.get("Origin")
            if origin not in self.origins(request.headers.get("Host")):
                return f"websocket from Origin {origin!r} refused: not the viewer's own ({self.host}:{self.port})"
        if not self._token_ok(request):
            return f"request for {urlsplit(request.path).path!r} refused: no valid token (open the URL printed at start)"
        return None

    def process_request(self, inner):
        """A ``process_request`` for websockets that runs :meth:`check` before ``inner``."""
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        def process(connection, request):
            why = self.check(request)
            if why is not None:
                self.refused.append(why)
                LOG.warning("lfplay view: %s", why)
                return Response(403, "Forbidden", Headers({"Content-Type": "text/plain; charset=utf-8"}),
                                f"403 Forbidden: {why}\n".encode())
            resp = inner(connection, request) if inner is not None else None
            given = parse_qs(urlsplit(request.path).query).get("token", [None])[0]
            if resp is not None and self.token is not None and given is not None:
                resp.headers["Set-Cookie"] = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
            return resp

        return process

    @contextlib.contextmanager
    def serving(self):
        """While viser starts its server in the block, its handshakes go through this guard."""
        import websockets.asyncio.server as ws

        with _PATCH_LOCK:
            original = ws.serve

            def serve(*args, **kw):
                kw["process_request"] = self.process_request(kw.get("process_request"))
                return original(*args, **kw)

            ws.serve = serve
            try:
                yield self
            finally:
                ws.serve = original
