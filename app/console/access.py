"""Who may open the console: its own page, opened with the secret ``serve`` printed; nothing else.

A browser lets any page it shows open a websocket to 127.0.0.1, and viser checks neither who
nor where from: any site open in the therapist's browser could read the session and press
buttons. So every HTTP request and every websocket is checked before viser sees it (a refusal
is an HTTP 403 with a short page; a refused websocket is sent no message):

- ``Host`` is one of the console's own names (127.0.0.1, localhost, [::1], or the host it was
  started on) with its port: a page that rebinds its DNS name to this machine is refused;
- ``Origin``, when sent (browsers always send it with a websocket), is the page's own,
  ``http://`` + ``Host``: a page of another site is refused;
- the request carries the launch's secret: ``?token=`` in the URL, or the cookie that loading
  that URL sets (HttpOnly, SameSite=Strict; the page is then sent on to the URL without it).

The page itself is viser's, sent with a Content-Security-Policy that forbids inline event
handlers (``CSP``), with the console's own script (``style.SCRIPT``) added as a file of this
server (``SCRIPT_PATH``), not as HTML.

viser 1.1.1 (pinned) has no hook for any of this. Its ``WebsockServer.start()``
(viser/infra/_infra.py) serves the page and the websocket on one port with
``websockets.asyncio.server.serve(ws_handler, host, port, process_request=viser_http_server,
...)``. ``gated_start`` replaces ``websockets.asyncio.server.serve`` while a ``ViserServer`` is
constructed (that is when ``start()`` runs) by one that puts ``Gate.process_request`` in front
of viser's; it raises if viser did not call it, so a changed viser fails closed (and
tests/test_access.py fails). The CSP's hashes come from viser's built page (``page_policy``).
"""

from __future__ import annotations

import contextlib
import enum
import gzip
import hashlib
import hmac
import html
import http
import http.cookies
import logging
import re
import secrets
import threading
from base64 import b64encode
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from urllib.parse import parse_qsl, urlencode, urlsplit

import numpy as np
import viser
import websockets.asyncio.server
import websockets.exceptions
import zstandard
from websockets.asyncio.server import ServerConnection
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from app.console.style import SCRIPT

log = logging.getLogger(__name__)

TOKEN_PARAM = "token"
SCRIPT_PATH = "/console-extras.js"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
WILDCARD_HOSTS = ("0.0.0.0", "::", "")
SECRET_BYTES = 32  # secrets.token_urlsafe: 43 characters, 256 bits
VISER_PAGE = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


class Refused(enum.Enum):
    """Why a request was refused (each is logged once per launch)."""

    HOST = "a Host that is not this console's"
    ORIGIN = "a page of another origin"
    SECRET = "no valid secret (token or cookie)"


def new_secret() -> str:
    """A secret for one launch of the console."""
    return secrets.token_urlsafe(SECRET_BYTES)


def cookie_name(port: int) -> str:
    """The cookie holding the secret: one per port (a browser sends a host's cookies to all its
    ports)."""
    return f"console-{port}"


def host_names(host: str) -> frozenset[str] | None:
    """The names a request's ``Host`` may give for a console bound to ``host`` (None: any, for a
    console listening on every interface)."""
    if host in WILDCARD_HOSTS:
        return None
    own = f"[{host}]" if ":" in host else host
    return frozenset(name.lower() for name in (*LOOPBACK_NAMES, own))


def _query_token(target: str) -> tuple[str | None, str]:
    """The ``token`` of a request target, and the target without it."""
    parts = urlsplit(target)
    pairs = parse_qsl(parts.query, keep_blank_values=True)
    token = next((v for k, v in pairs if k == TOKEN_PARAM), None)
    rest = urlencode([(k, v) for k, v in pairs if k != TOKEN_PARAM])
    return token, (parts.path or "/") + (f"?{rest}" if rest else "")


def _cookie_token(headers: Headers, name: str) -> str | None:
    jar = http.cookies.SimpleCookie()
    for value in headers.get_all("Cookie"):
        with contextlib.suppress(http.cookies.CookieError):
            jar.load(value)
    morsel = jar.get(name)
    return morsel.value if morsel is not None else None


def _same(given: str | None, secret: str) -> bool:
    """Constant-time comparison (bytes: a non-ASCII text must not raise)."""
    return given is not None and hmac.compare_digest(given.encode(), secret.encode())


# --- the page and its policy ------------------------------------------------------------------
_BOOT = re.compile(
    r'<script data-p="([^"]*)" data-ss="(\d+)" data-cs="(\d+)">(.*?)</script>', re.DOTALL
)
_ALPHABET = (  # the page's own alphabet (its constant A)
    "!#$%()*+,-./0123456789:;=?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_abcdefghijklmnopqrstuvwxyz{|}~"
)


def _base88(text: str) -> bytes:
    """Decode viser's page payload (5 characters -> 4 bytes, big-endian base 88, as the page's
    own ``de`` function does)."""
    lookup = np.zeros(128, np.uint64)
    lookup[[ord(c) for c in _ALPHABET]] = np.arange(len(_ALPHABET), dtype=np.uint64)
    codes = lookup[np.frombuffer(text.encode("ascii"), np.uint8)]
    n, r = divmod(len(codes), 5)
    weights = np.uint64(88) ** np.arange(4, -1, -1, dtype=np.uint64)
    values = (codes[: 5 * n].reshape(n, 5) * weights).sum(axis=1)
    out = values.astype(">u4").tobytes()
    if r:
        v = 0
        for c in codes[5 * n :]:
            v = v * 88 + int(c)
        out += v.to_bytes(r - 1, "big")
    return out


def _sha256(text: str) -> str:
    return "'sha256-" + b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


@dataclass(frozen=True)
class Page:
    """viser's page with the console's script added, and the policy it is sent with."""

    body: bytes
    gzipped: bytes
    policy: str


@cache
def page_policy(page: Path = VISER_PAGE) -> Page:
    """viser's page and its Content-Security-Policy.

    viser 1.1.1's page is one inline script that unpacks the client (base 88, zstd) and runs it
    as a second inline script (a ``<script type=module>`` it creates): both are allowed by
    their SHA-256 hashes, nothing else inline. What the policy allows beyond the page's own
    files, and why (checked in Chromium by tests/test_access.py):

    - ``'unsafe-eval'``: the page unpacks the client with a WebAssembly zstd decoder (that
      alone needs only ``'wasm-unsafe-eval'``), and the client starts the WebAssembly sorter of
      Gaussian splats when it loads, whose Emscripten bindings build functions with
      ``new Function``: without it the console still works but every page logs a CSP EvalError.
      It does not allow inline scripts or event handlers;
    - ``style-src 'unsafe-inline'``: the client's components set inline styles (Mantine) and
      it adds its style sheet as a ``<style>`` element (without it the page shows nothing);
    - ``img-src data:``: the page's icon is a data: URL (without it: a CSP error on load);
    - ``worker-src blob:``: the client runs its workers from blob: URLs it makes itself
      (without it the page never connects);
    - ``connect-src 'self' data:``: the websocket back to this console only; the client
      fetches the sorter's WebAssembly from a data: URL (without it: a page error on load).

    Everything else falls back to ``default-src 'self'``: measured in Chromium 156 by taking
    out one source at a time, ``img-src blob:``, ``font-src data:`` and ``connect-src blob:``
    are not needed.
    """
    text = page.read_text(encoding="utf-8")
    boot = _BOOT.search(text)
    if boot is None or "</head>" not in text:
        raise RuntimeError(f"viser's page ({page}) changed: its start-up script was not found")
    payload, style_len, code_len = boot.group(1), int(boot.group(2)), int(boot.group(3))
    unpacked = zstandard.ZstdDecompressor().decompress(
        _base88(payload), max_output_size=style_len + code_len
    )
    code = unpacked[style_len : style_len + code_len].decode("utf-8")
    policy = "; ".join((
        "default-src 'self'",
        f"script-src 'self' {_sha256(boot.group(4))} {_sha256(code)} 'unsafe-eval'",
        "style-src 'self' 'unsafe-inline'",
        "img-src 'self' data:",
        "worker-src 'self' blob:",
        "connect-src 'self' data:",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'none'",
        "frame-ancestors 'none'",
    ))  # fmt: skip
    body = text.replace("</head>", f'<script src="{SCRIPT_PATH}" defer></script></head>', 1)
    data = body.encode("utf-8")
    return Page(data, gzip.compress(data), policy)


# --- the responses -----------------------------------------------------------------------------
COMMON_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}
REFUSAL = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>Console: not this way</title></head><body style="font: 16px sans-serif; margin: 3em">
<h1>This address does not open the console</h1>
<p>{why}.</p>
<p>Open the console with the address that <code>python -m app serve</code> printed when it
started (it ends with <code>?token=</code> and a long code); it also opens by itself in the
browser. A bookmark without that code, or the address of an earlier start, is refused: start
<code>serve</code> again if you no longer have it.</p></body></html>"""

ONWARD = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<meta http-equiv="refresh" content="0; url={url}"><title>Console</title></head>
<body><p>Opening the console&hellip; <a href="{url}">continue</a></p></body></html>"""


def _response(
    status: http.HTTPStatus, body: bytes, kind: str, extra: dict[str, str] | None = None
) -> Response:
    headers = Headers(COMMON_HEADERS)
    headers["Content-Type"] = kind
    headers["Content-Length"] = str(len(body))
    for key, value in (extra or {}).items():
        headers[key] = value
    return Response(status.value, status.phrase, headers, body)


def refusal(why: Refused) -> Response:
    """HTTP 403 with a page saying which address to use."""
    body = REFUSAL.format(why=html.escape(f"Refused: {why.value}")).encode()
    return _response(
        http.HTTPStatus.FORBIDDEN, body, "text/html; charset=utf-8",
        {"Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'; "
                                    "frame-ancestors 'none'"},
    )  # fmt: skip


@dataclass
class Gate:
    """The check in front of viser's HTTP and websocket handling (see the module's docstring)."""

    secret: str
    hosts: frozenset[str] | None
    installed: int = 0  # how many times viser's server was given the check
    _logged: set[Refused] = field(default_factory=set)

    def __post_init__(self) -> None:
        if not self.secret or not self.secret.isascii() or not self.secret.isprintable():
            raise ValueError("the console's secret must be printable ASCII, not empty")

    def require_installed(self) -> None:
        """Raise RuntimeError unless viser's server was started with this check in front."""
        if self.installed == 0:
            raise RuntimeError(
                "viser did not start its server through websockets.asyncio.server.serve: the "
                "console's access check could not be put in front of it (viser changed?)"
            )

    def refused(self, request: Request, port: int) -> Refused | None:
        """Why ``request`` (to the console on ``port``) is refused, or None."""
        hosts, origins = request.headers.get_all("Host"), request.headers.get_all("Origin")
        if len(hosts) != 1:
            return Refused.HOST
        if len(origins) > 1:
            return Refused.ORIGIN
        host = hosts[0].lower()
        if self.hosts is not None:
            allowed = {f"{name}:{port}" for name in self.hosts}
            if port == 80:
                allowed |= self.hosts
            if host not in allowed:
                return Refused.HOST
        if origins and origins[0].lower() != f"http://{host}":
            return Refused.ORIGIN
        token, _ = _query_token(request.path)
        kept = _cookie_token(request.headers, cookie_name(port))
        if not (_same(token, self.secret) or _same(kept, self.secret)):
            return Refused.SECRET
        return None

    def wrap(self, viser_handler: Callable | None) -> Callable:
        """The ``process_request`` given to websockets instead of viser's ``viser_handler``."""

        def process_request(connection: ServerConnection, request: Request) -> Response | None:
            port = connection.local_address[1]
            why = self.refused(request, port)
            if why is not None:
                if why not in self._logged:
                    self._logged.add(why)
                    log.warning("console: refused a request with %s (shown once)", why.value)
                return refusal(why)
            if request.headers.get("Upgrade", "").lower() == "websocket":
                return None  # on to viser's websocket
            return self.http(connection, request, port, viser_handler)

        self.installed += 1
        return process_request

    def http(
        self, connection: ServerConnection, request: Request, port: int, viser_handler
    ) -> Response | None:
        """An accepted HTTP request: the secret moves to a cookie, the page gets its policy."""
        token, rest = _query_token(request.path)
        if token is not None:
            cookie = http.cookies.SimpleCookie()
            cookie[cookie_name(port)] = self.secret
            morsel = cookie[cookie_name(port)]
            morsel["httponly"] = True
            morsel["samesite"] = "Strict"
            morsel["path"] = "/"
            # a page that sends the browser on (not a 303: a redirect from a link on another
            # site would be cross-site, and the browser would not send the new cookie with it)
            return _response(
                http.HTTPStatus.OK, ONWARD.format(url=html.escape(rest)).encode(),
                "text/html; charset=utf-8",
                {"Set-Cookie": morsel.OutputString(),
                 "Content-Security-Policy": "default-src 'none'; frame-ancestors 'none'"},
            )  # fmt: skip
        path = urlsplit(request.path).path
        if path in ("/", "/index.html"):
            page = page_policy()
            zipped = "gzip" in request.headers.get("Accept-Encoding", "")
            return _response(
                http.HTTPStatus.OK, page.gzipped if zipped else page.body,
                "text/html; charset=utf-8",
                {"Content-Security-Policy": page.policy,
                 "Content-Encoding": "gzip" if zipped else "identity"},
            )  # fmt: skip
        if path == SCRIPT_PATH:
            return _response(http.HTTPStatus.OK, SCRIPT.encode(), "text/javascript; charset=utf-8")
        response = viser_handler(connection, request) if viser_handler else None
        if response is not None:
            for key, value in COMMON_HEADERS.items():
                response.headers[key] = value
        return response


_SERVE_LOCK = threading.Lock()


class _QuietHandshakes(logging.Filter):
    """Drop websockets' error log of a connection closed before it sent a request (a browser's
    speculative connection): viser adds the same filter, but only once its own handler runs."""

    def filter(self, record: logging.LogRecord) -> bool:
        error = record.exc_info[1] if record.exc_info else None
        return not (
            record.getMessage() == "opening handshake failed"
            and isinstance(error, websockets.exceptions.InvalidMessage)
        )  # an error of the check itself is still logged


logging.getLogger("websockets.server").addFilter(_QuietHandshakes())


@contextlib.contextmanager
def gated_start(gate: Gate) -> Iterator[None]:
    """Construct a ``ViserServer`` inside this block: its websockets server gets ``gate`` in
    front of viser's request handler (then call ``gate.require_installed()``)."""
    module = websockets.asyncio.server
    with _SERVE_LOCK:
        original = module.serve

        def serve(*args, process_request=None, **kwargs):
            return original(*args, process_request=gate.wrap(process_request), **kwargs)

        module.serve = serve
        try:
            yield
        finally:
            module.serve = original


def disable_share_tunnel(server: viser.ViserServer) -> None:
    """Remove viser's handlers that open (and close) a public share tunnel on a client's request:
    ``show_share_button=False`` only hides the button."""
    from viser import _messages

    interface = server._websock_server  # viser 1.1.1's WebsockServer: its handler table
    for kind in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
        if kind in interface._incoming_handlers:
            interface.unregister_handler(kind)

    def refused(*_args, **_kwargs) -> None:
        log.warning("console: a share tunnel was requested and refused")

    server.request_share_url = refused  # anything left that asks for a tunnel gets none
