"""Launch: a viser server on 127.0.0.1 (unless told otherwise) with the console on it."""

from __future__ import annotations

import contextlib
import gc
import io
import ipaddress
import logging
import socket
import threading
import time
import webbrowser
from collections.abc import Callable

import viser

from app.accounts import Login
from app.console.access import (
    Gate,
    disable_share_tunnel,
    gated_start,
    host_names,
    new_secret,
    page_policy,
)
from app.console.app import Console
from app.console.guard import guard_gui_updates, limit_uploads, restrict_roles
from app.console.login import LoginGate, RemoteSetup, offer_log_out, tls_context, tls_start
from app.console.loop import LoopKind
from app.console.state import IMPORT_LIMIT_BYTES, ConsoleState
from app.console.tls import fingerprint
from app.device import device_words
from app.store import SessionStore

log = logging.getLogger(__name__)


def is_loopback(host: str) -> bool:
    """True if ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_host(host: str) -> None:
    """Raise OSError with a clear message unless ``host`` is an address of this machine.

    viser takes any failure to bind for a busy port and tries the next one for ever, so a
    mistyped host would hang: it is tested first.
    """
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise OSError(f"--host {host}: not a known address ({e.strerror})") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        try:
            probe.bind(address)
        except OSError as e:
            raise OSError(f"--host {host}: cannot listen there ({e.strerror})") from None


def build_console(
    store: SessionStore,
    session: str | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    secret: str | None = None,
    remote: RemoteSetup | None = None,
    loop: LoopKind = LoopKind.PROCESS,
    device: str = "sim",
) -> Console:
    """A viser server (share tunnel removed, only its own page with ``secret`` let in:
    app/console/access.py) with the console on the session ``session`` (default: the most
    recent one in the store, or a new one). ``console.url`` is the address to open, with the
    secret (default: a new one).

    ``remote``: a remote console instead, over TLS and behind a login with accounts and roles
    (app/console/login.py); ``console.url`` is then its ``https://`` address, without a secret.
    """
    check_host(host)
    gate: Gate | LoginGate
    if remote is None:
        gate, tls = Gate(new_secret() if secret is None else secret, host_names(host)), None
    else:
        gate = LoginGate(remote.accounts, host_names(host), remote.config)
        tls = tls_start(tls_context(remote.cert, remote.key))
    # viser prints its address (without the secret, so refused) even when not verbose: not shown
    with (
        gated_start(gate),
        tls or contextlib.nullcontext(),
        contextlib.redirect_stdout(io.StringIO()),
    ):
        server = viser.ViserServer(host=host, port=port, verbose=False)
    try:
        gate.require_installed()
        page_policy()  # viser's page and its policy, once per process: a changed viser fails here
        disable_share_tunnel(server)
        guard_gui_updates(server)
        state = ConsoleState.open(store, session)
        console = Console(server, state, loop, device)
        limit_uploads(server, IMPORT_LIMIT_BYTES, console.upload_refused)
        address = url_of(host, server.get_port())
        console.gate = gate
        if isinstance(gate, LoginGate):
            console.account_of = _accounts_of(server, gate)
            controls = _controls(server, gate)
            restrict_roles(server, controls,
                           lambda: {b._impl.uuid for b in console.safety.stop_buttons},
                           lambda: console.view.own_view_uuids)  # fmt: skip
            offer_log_out(server, lambda client_id: _login(server, gate, client_id))
            server.on_client_connect(lambda client: controls(client.client_id) or console.notify(
                "Watching", OBSERVER_NOTICE, "info", client))  # fmt: skip
            console.url = "https" + address.removeprefix("http") + "/"
        else:
            console.url = f"{address}/?token={gate.secret}"
        return console
    except BaseException:
        server.stop()
        raise


OBSERVER_NOTICE = (
    "You are logged in as an observer: you see the session as it goes; only the emergency "
    "stop and your own view's buttons (Reset view, Top view) work here."
)


def _login(server: viser.ViserServer, gate: LoginGate, client_id: int) -> Login | None:
    connection = server._websock_server._live_connections.get(client_id)  # viser 1.1.1
    return gate.login_of(connection)


def _accounts_of(server: viser.ViserServer, gate: LoginGate) -> Callable[[int], str]:
    """A client's account name ("unknown" for a client this gate did not let in, which
    cannot happen to a connected one)."""

    def account_of(client_id: int) -> str:
        login = _login(server, gate, client_id)
        return login.name if login is not None else "unknown"

    return account_of


def _controls(server: viser.ViserServer, gate: LoginGate) -> Callable[[int], bool]:
    """True if a client's login is a therapist's that has not ended."""

    def controls(client_id: int) -> bool:
        login = _login(server, gate, client_id)
        return login is not None and login.role.controls and gate.logins.valid(login)

    return controls


def freeze_startup_objects() -> None:
    """Move the objects of the start-up (modules, the GUI, the session: ~120k) out of the
    garbage collector's reach. A full collection then takes ~1 ms instead of 60-90 ms, which
    would otherwise hold the real-time loop back by as much at random moments."""
    gc.collect()
    gc.freeze()


def url_of(host: str, port: int) -> str:
    """The address to open in a browser."""
    if host in ("0.0.0.0", "::", ""):
        host = "127.0.0.1"
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def serve(
    store: SessionStore,
    session: str | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    open_browser: bool = True,
    say=print,
    remote: RemoteSetup | None = None,
    device: str = "sim",
) -> None:
    """Run the console until interrupted (Ctrl-C); ``remote``: over TLS, behind a login;
    ``device``: what the runs drive (``sim`` or ``emulator:HOST:PORT``)."""
    if remote is None and not is_loopback(host):
        raise OSError(f"--host {host}: a console for other machines needs TLS and a login "
                      "(serve --remote)")  # fmt: skip
    console = build_console(store, session, host, port, remote=remote, device=device)
    freeze_startup_objects()
    url = console.url
    if remote is not None:
        say(f"remote console over TLS, logins from {remote.accounts}; certificate "
            f"{remote.cert}, SHA-256 fingerprint {fingerprint(remote.cert)}")  # fmt: skip
        if host in ("0.0.0.0", "::", ""):
            say("  from another machine: https://<this machine's name or address>:"
                f"{console.server.get_port()}/")  # fmt: skip
    for item in console.state.interrupted:
        say(f"{item.describe()} The console offers to continue it.")
    say(f"robots: {device_words(device)}")
    say(f"console: {url}  (session {console.state.session.name!r}, files in {store.directory})")
    if open_browser:
        threading.Thread(target=webbrowser.open, args=(url,), daemon=True).start()
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        say("stopping")
    finally:
        console.close()
        console.server.stop()
