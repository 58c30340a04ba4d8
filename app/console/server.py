"""Launch: a viser server on 127.0.0.1 (unless told otherwise) with the console on it."""

from __future__ import annotations

import ipaddress
import logging
import threading
import time
import webbrowser

import viser

from app.console.app import Console
from app.console.state import ConsoleState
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


def build_console(
    store: SessionStore,
    session: str | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
) -> Console:
    """A viser server (share button off) with the console on the session ``session``."""
    state = ConsoleState.open(store, session)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    return Console(server, state)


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
            "other machines on the network; there is no login"
        )
    console = build_console(store, session, host, port)
    url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '::') else host}:{console.server.get_port()}"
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
