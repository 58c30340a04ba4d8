"""Remote sessions (``serve --remote``): the console over TLS, behind a login.

A remote console is reached over the network, so the launch's secret of app/console/access.py
(a URL to paste, sent in the clear) is not enough. Here every request goes through
:class:`LoginGate` instead of access.py's ``Gate``, on a server that speaks TLS only (a plain
``http://`` request fails its TLS handshake and is sent nothing):

- ``Host`` must be one of the console's names (as for the local console) and ``Origin``, when
  sent, the page's own ``https://`` origin;
- ``/login`` is a page with a name and a password; its script (``/login.js``, no inline script:
  the page's policy forbids it) sends them once, as an ``Authorization: Basic`` header of a
  ``fetch`` (websockets' HTTP parser takes GET requests only, so a form cannot POST), checked
  with app/accounts.py: throttled per account and per address, Argon2id in a worker thread (it
  takes tens of milliseconds) so that viser's event loop keeps running;
- a right password gets a login: a cookie (HttpOnly, Secure, SameSite=Strict) valid
  ``LoginConfig.session_s``; every other request (the page, its files, the websocket) needs it,
  else an HTTP page is sent on to ``/login`` and a websocket is refused (403) before any
  message;
- ``/logout`` ends the login (the server forgets it, its websockets are closed, the cookie is
  cleared) and sends the page on to ``/login``; every logged-in tab has a *Log out* link to it
  at the bottom of its panel (:func:`offer_log_out`), with the account it is logged in as;
- each accepted websocket keeps its login (:meth:`LoginGate.login_of`); every
  ``CHECK_S`` seconds a websocket whose login expired, or whose account was removed from the
  file, is closed.

viser 1.1.1 serves its page and websocket with ``websockets.asyncio.server.serve``;
:func:`tls_start` adds its ``ssl`` argument (inside access.py's ``gated_start``, which puts this
gate in front of viser's handler).
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import contextlib
import html
import http
import http.cookies
import json
import logging
import math
import ssl
import time
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

import websockets.asyncio.server
from websockets.asyncio.server import ServerConnection
from websockets.http11 import Request, Response

from app.accounts import (
    AccountsError,
    Login,
    Logins,
    Throttle,
    check_password,
    read_accounts,
)
from app.config import LoginConfig
from app.console.access import _cookie_token, console_files, http_response

log = logging.getLogger(__name__)

LOGIN_PATH = "/login"
LOGIN_SCRIPT_PATH = "/login.js"
LOGOUT_PATH = "/logout"
CHECK_S = 2.0  # how often open websockets are checked for an expired login or removed account
CLOSE_EXPIRED = 1008  # websocket close code (policy violation) for a login that ended


def login_cookie(port: int) -> str:
    """The cookie holding a login (one per port, as for the local console's secret)."""
    return f"console-login-{port}"


def tls_context(cert: Path, key: Path) -> ssl.SSLContext:
    """A server TLS context (TLS 1.2 at least) from a PEM certificate chain and its key; raises
    OSError saying which file is wrong."""
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    for given in (cert, key):
        if not Path(given).is_file():
            raise OSError(f"{given}: no such file (the console's TLS certificate and key)")
    try:
        context.load_cert_chain(certfile=str(cert), keyfile=str(key))
    except ssl.SSLError as e:
        raise OSError(
            f"{cert} / {key}: not a PEM certificate and its matching private key ({e.reason})"
        ) from None
    return context


@contextlib.contextmanager
def tls_start(context: ssl.SSLContext) -> Iterator[None]:
    """Construct a ``ViserServer`` inside this block (itself inside ``access.gated_start``): its
    websockets server speaks TLS with ``context``."""
    module = websockets.asyncio.server
    inner = module.serve

    def serve(*args, **kwargs):
        return inner(*args, ssl=context, **kwargs)

    module.serve = serve
    try:
        yield
    finally:
        module.serve = inner


LOGIN_PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Console: log in</title><script src="{script}" defer></script></head>
<body style="font: 16px sans-serif; margin: 3em; max-width: 28em">
<h1>Log in to the console</h1>
<p>With the name and password the therapist gave you. A parent or a colleague who watches
sees the robots, the plots and the table, can move their own view, and can press only the
emergency stop.</p>
<form id="login">
<p><label for="name">Name</label><br><input id="name" name="name" autocomplete="username"
required style="font-size: 16px; width: 100%"></p>
<p><label for="password">Password</label><br><input id="password" name="password"
type="password" autocomplete="current-password" required style="font-size: 16px; width: 100%"></p>
<p><button id="enter" type="submit" style="font-size: 16px">Log in</button></p>
</form>
<p id="said" role="status" aria-live="polite"></p>
</body></html>"""

LOGIN_SCRIPT = """"use strict";
document.getElementById("login").addEventListener("submit", async (event) => {
  event.preventDefault();
  const form = event.target, said = document.getElementById("said");
  const bytes = new TextEncoder().encode(form.elements.name.value + ":" +
                                         form.elements.password.value);
  let text = "";
  for (const b of bytes) text += String.fromCharCode(b);
  said.textContent = "Checking\\u2026";
  try {
    const reply = await fetch("LOGIN_PATH", {headers: {Authorization: "Basic " + btoa(text)},
                                     cache: "no-store", credentials: "same-origin"});
    const body = await reply.json();
    if (reply.ok) { location.replace("/"); return; }
    said.textContent = body.error;
    form.elements.password.value = "";
  } catch (error) {
    said.textContent = "The console did not answer (" + error + "): try again.";
  }
});
""".replace("LOGIN_PATH", LOGIN_PATH)

PAGE_POLICY = (
    "default-src 'none'; script-src 'self'; style-src 'unsafe-inline'; connect-src 'self'; "
    "form-action 'none'; base-uri 'none'; frame-ancestors 'none'"
)


def _json(status: http.HTTPStatus, body: dict, extra: dict[str, str] | None = None) -> Response:
    return http_response(status, json.dumps(body).encode(), "application/json", extra)


def _basic(value: str) -> tuple[str, str] | None:
    """Name and password of an ``Authorization: Basic`` header (UTF-8), or None."""
    scheme, _, encoded = value.partition(" ")
    if scheme.lower() != "basic":
        return None
    try:
        text = base64.b64decode(encoded.strip(), validate=True).decode("utf-8")
    except (binascii.Error, UnicodeDecodeError):
        return None
    name, sep, password = text.partition(":")
    return (name, password) if sep else None


@dataclass(frozen=True)
class RemoteSetup:
    """What a remote console needs: the accounts file, the TLS certificate and key, the login
    rules."""

    accounts: Path
    cert: Path
    key: Path
    config: LoginConfig = LoginConfig()


class LoginGate:
    """The check in front of viser's HTTP and websocket handling of a remote console (see the
    module's docstring). ``clock`` is for tests."""

    def __init__(
        self,
        accounts: Path,
        hosts: frozenset[str] | None,
        config: LoginConfig,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.accounts, self.hosts, self.config = Path(accounts), hosts, config
        self.throttle = Throttle(config, clock)
        self.logins = Logins(config, clock)
        self.installed = 0
        self._by_connection: weakref.WeakKeyDictionary[ServerConnection, Login] = (
            weakref.WeakKeyDictionary()
        )
        self._watching = False
        read_accounts(self.accounts)  # a broken file stops the start, with its reason

    def require_installed(self) -> None:
        """Raise RuntimeError unless viser's server was started with this check in front."""
        if self.installed == 0:
            raise RuntimeError(
                "viser did not start its server through websockets.asyncio.server.serve: the "
                "console's login could not be put in front of it (viser changed?)"
            )

    def login_of(self, connection: ServerConnection | None) -> Login | None:
        """The login an accepted websocket was opened with (None: not one of this gate's)."""
        return self._by_connection.get(connection) if connection is not None else None

    def _host(self, request: Request, port: int) -> str | None:
        hosts = request.headers.get_all("Host")
        if len(hosts) != 1:
            return None
        host = hosts[0].lower()
        if self.hosts is not None:
            allowed = {f"{name}:{port}" for name in self.hosts}
            if port == 443:
                allowed |= self.hosts
            if host not in allowed:
                return None
        return host

    def wrap(self, viser_handler: Callable | None) -> Callable:
        """The ``process_request`` given to websockets instead of viser's ``viser_handler``."""

        async def process_request(connection: ServerConnection, request: Request):
            return await self.process(connection, request, viser_handler)

        self.installed += 1
        return process_request

    async def process(
        self, connection: ServerConnection, request: Request, viser_handler
    ) -> Response | None:
        """One request: refused, the login page or its answer, or on to the console."""
        port = connection.local_address[1]
        host = self._host(request, port)
        if host is None:
            return _refused("a Host that is not this console's")
        origins = request.headers.get_all("Origin")
        if len(origins) > 1 or (origins and origins[0].lower() != f"https://{host}"):
            return _refused("a page of another origin")
        websocket = request.headers.get("Upgrade", "").lower() == "websocket"
        path = urlsplit(request.path).path
        if not websocket and path == LOGIN_PATH:
            given = request.headers.get("Authorization")
            if given is not None:
                return await self._log_in(connection, given, port)
            return http_response(
                http.HTTPStatus.OK, LOGIN_PAGE.format(script=LOGIN_SCRIPT_PATH).encode(),
                "text/html; charset=utf-8", {"Content-Security-Policy": PAGE_POLICY},
            )  # fmt: skip
        if not websocket and path == LOGIN_SCRIPT_PATH:
            return http_response(
                http.HTTPStatus.OK, LOGIN_SCRIPT.encode(), "text/javascript; charset=utf-8"
            )
        token = _cookie_token(request.headers, login_cookie(port))
        if not websocket and path == LOGOUT_PATH:
            self.log_out(token)
            return _to_login(clear=login_cookie(port))
        login = self.logins.find(token)
        if login is None:
            return _refused("no login, or an expired one") if websocket else _to_login()
        if websocket:
            self._by_connection[connection] = login
            if not self._watching:
                self._watching = True
                asyncio.get_running_loop().call_later(CHECK_S, self._watch)
            return None
        return console_files(connection, request, viser_handler)

    def log_out(self, token: str | None) -> None:
        """End the login of ``token`` (none: nothing) and close its websockets now (on viser's
        event loop), not at the next check."""
        login = self.logins.find(token)
        self.logins.end(token)
        if login is None:
            return
        log.info("console: %s logged out", login.name)
        loop = asyncio.get_running_loop()
        for connection, held in list(self._by_connection.items()):
            if held is login:
                self._by_connection.pop(connection, None)
                loop.create_task(connection.close(CLOSE_EXPIRED, "logged out"))

    async def _log_in(self, connection: ServerConnection, given: str, port: int) -> Response:
        pair = _basic(given)
        if pair is None:
            return _json(http.HTTPStatus.BAD_REQUEST, {"error": "Give a name and a password."})
        name, password = pair
        keys = (f"account:{name.lower()}", f"address:{connection.remote_address[0]}")
        wait = self.throttle.attempt(*keys)
        if wait > 0:
            minutes = math.ceil(wait / 60)
            log.warning("console: a login as %r refused: too many wrong passwords", name)
            return _json(
                http.HTTPStatus.TOO_MANY_REQUESTS,
                {"error": f"Too many wrong passwords: logging in is refused for {minutes} "
                          "more minute(s)."},
                {"Retry-After": str(math.ceil(wait))},
            )  # fmt: skip
        try:
            accounts = read_accounts(self.accounts)
        except AccountsError as e:
            log.error("console: %s", e)
            said = {"error": "The console cannot read its accounts: ask the therapist."}
            return _json(http.HTTPStatus.SERVICE_UNAVAILABLE, said)
        account = await asyncio.get_running_loop().run_in_executor(
            None, check_password, accounts, name, password
        )
        if account is None:
            log.warning("console: a wrong password for %r", name)
            return _json(http.HTTPStatus.UNAUTHORIZED, {"error": "Wrong name or password."})
        self.throttle.succeeded(*keys)
        cookie = http.cookies.SimpleCookie()
        cookie[login_cookie(port)] = self.logins.give(account)
        morsel = cookie[login_cookie(port)]
        morsel.update({"httponly": True, "secure": True, "samesite": "Strict", "path": "/",
                       "max-age": str(int(self.config.session_s))})  # fmt: skip
        log.info("console: %s logged in as %s", account.name, account.role)
        return _json(http.HTTPStatus.OK, {"role": str(account.role)},
                     {"Set-Cookie": morsel.OutputString()})  # fmt: skip

    def _watch(self) -> None:
        """Close websockets whose login has expired or whose account is gone; again in CHECK_S
        (a timer on viser's event loop, not a task: nothing is left pending when it stops)."""
        loop = asyncio.get_running_loop()
        try:
            names = {a.name for a in read_accounts(self.accounts).accounts}
        except AccountsError:
            names = None  # a file being edited: checked again next time
        for connection, login in list(self._by_connection.items()):
            if names is not None and login.name not in names:
                self.logins.end(name=login.name)
            if not self.logins.valid(login):
                self._by_connection.pop(connection, None)
                log.info("console: the login of %s ended: disconnected", login.name)
                loop.create_task(connection.close(CLOSE_EXPIRED, "login ended"))
        loop.call_later(CHECK_S, self._watch)


LOG_OUT_ORDER = 1e9  # after every folder: the bottom of the panel
LOG_OUT_HTML = (
    '<p style="margin: 0.5em 0; font-size: 0.875rem">Logged in as <b>{name}</b> ({role}). '
    '<a id="console-log-out" href="{path}" style="margin-left: 0.5em; padding: 0.25em 0.75em; '
    "border: 1px solid #868e96; border-radius: 4px; color: inherit; text-decoration: none; "
    'white-space: nowrap">Log out</a></p>'
)


def offer_log_out(server, login_of: Callable[[int], Login | None]) -> None:
    """Give each tab that connects with a login (``login_of(client_id)``) a *Log out* link at the
    bottom of its own panel, naming the account: following it (``LOGOUT_PATH``) ends the login
    and brings the page to the login page. A tab without a login (a local console) gets none."""

    def offer(client) -> None:
        login = login_of(client.client_id)
        if login is None:
            return
        text = LOG_OUT_HTML.format(
            name=html.escape(login.name), role=html.escape(str(login.role)), path=LOGOUT_PATH
        )
        try:
            client.gui.add_html(text, order=LOG_OUT_ORDER)
        except Exception:  # the tab left at once
            log.debug("log-out link to a gone client dropped")

    server.on_client_connect(offer)


def _refused(why: str) -> Response:
    body = (
        '<!doctype html><html lang="en"><head><meta charset="utf-8"><title>Console: refused'
        f"</title></head><body><h1>Refused</h1><p>{html.escape(why)}.</p>"
        f'<p><a href="{LOGIN_PATH}">Log in</a></p></body></html>'
    ).encode()
    return http_response(http.HTTPStatus.FORBIDDEN, body, "text/html; charset=utf-8",
                         {"Content-Security-Policy": "default-src 'none'"})  # fmt: skip


def _to_login(clear: str | None = None) -> Response:
    """Send the browser on to the login page (a same-origin 303), ending a cookie if asked."""
    extra = {"Location": LOGIN_PATH}
    if clear is not None:
        extra["Set-Cookie"] = f"{clear}=; Max-Age=0; Path=/; HttpOnly; Secure; SameSite=Strict"
    return http_response(http.HTTPStatus.SEE_OTHER, b"", "text/plain", extra)
