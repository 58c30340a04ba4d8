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

import viser

from app.console.access import (
    Gate,
    disable_share_tunnel,
    gated_start,
    host_names,
    new_secret,
    page_policy,
)
from app.console.app import Console
from app.console.guard import guard_gui_updates, limit_uploads
from app.console.loop import LoopKind
from app.console.state import IMPORT_LIMIT_BYTES, ConsoleState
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
    loop: LoopKind = LoopKind.PROCESS,
) -> Console:
    """A viser server (share tunnel removed, only its own page with ``secret`` let in:
    app/console/access.py) with the console on the session ``session`` (default: the most
    recent one in the store, or a new one). ``console.url`` is the address to open, with the
    secret (default: a new one)."""
    check_host(host)
    gate = Gate(new_secret() if secret is None else secret, host_names(host))
    # viser prints its address (without the secret, so refused) even when not verbose: not shown
    with gated_start(gate), contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host=host, port=port, verbose=False)
    try:
        gate.require_installed()
        page_policy()  # viser's page and its policy, once per process: a changed viser fails here
        disable_share_tunnel(server)
        guard_gui_updates(server)
        state = ConsoleState.open(store, session)
        console = Console(server, state, loop)
        limit_uploads(server, IMPORT_LIMIT_BYTES, console.upload_refused)
        console.url = f"{url_of(host, server.get_port())}/?token={gate.secret}"
        return console
    except BaseException:
        server.stop()
        raise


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
) -> None:
    """Run the console until interrupted (Ctrl-C)."""
    if not is_loopback(host):
        say(
            f"warning: --host {host} exposes the console (and the session files it opens) to "
            "other machines on the network; there is no login yet (only the secret in the "
            "address below, sent unencrypted)"
        )
    console = build_console(store, session, host, port)
    freeze_startup_objects()
    url = console.url
    for item in console.state.interrupted:
        say(f"{item.describe()} The console offers to continue it.")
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
