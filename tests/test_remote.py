"""Remote sessions (``serve --remote``): accounts in a file with salted hashes, a login over
TLS only, failed logins throttled, logins that expire, an observer who can press only the
emergency stop, and every event naming who caused it (app/accounts.py, app/console/login.py).
The page in Chromium: tests/test_browser_remote.py."""

from __future__ import annotations

import base64
import contextlib
import http.client
import io
import json
import ssl
import time

import numpy as np
import pytest
import viser
from viser import _messages as vm
from viser_client import RawClient, wait_until
from websockets.exceptions import InvalidMessage, InvalidStatus
from websockets.sync.client import connect as ws_connect
from websockets.typing import Subprotocol

from app.accounts import (
    LOCAL,
    AccountsError,
    Role,
    Throttle,
    add_account,
    check_password,
    read_accounts,
)
from app.cli import main
from app.config import LoginConfig
from app.console.login import CHECK_S, LOGIN_PATH, LOGOUT_PATH, RemoteSetup, login_cookie
from app.console.server import build_console, serve
from app.console.tls import self_signed
from app.report.html import UNKNOWN_ACTOR, render_report
from app.session import Session
from app.store import SessionStore

PROTOCOL = Subprotocol(f"viser-v{viser.__version__}")
THERAPIST, OBSERVER = ("anna", "a-long-secret-1"), ("dad", "another-secret-2")
LOCKOUT_S = 2.0  # LoginConfig.lockout_s of these tests (the default is 300 s)


@contextlib.contextmanager
def remote_console(tmp_path, host: str = "127.0.0.1", port: int = 0):
    """A remote console on ``host`` with a therapist and an observer account and a self-signed
    certificate; yields (console, TLS context that trusts exactly that certificate)."""
    accounts = tmp_path / "accounts.json"
    add_account(accounts, *THERAPIST[:1], Role.THERAPIST, THERAPIST[1])
    add_account(accounts, *OBSERVER[:1], Role.OBSERVER, OBSERVER[1])
    cert, key = self_signed(tmp_path / "tls", host)
    setup = RemoteSetup(accounts, cert, key, LoginConfig(lockout_s=LOCKOUT_S))
    store = SessionStore(tmp_path / "sessions", release=True)
    console = build_console(store, "therapy", host=host, port=port, remote=setup)
    trust = ssl.create_default_context(cafile=str(cert))  # checks the name (127.0.0.1) too
    try:
        yield console, trust
    finally:
        console.close()
        console.server.stop()


@pytest.fixture
def remote(tmp_path):
    with remote_console(tmp_path) as made:
        yield made


def port(console) -> int:
    return console.server.get_port()


def https_get(console, trust, target: str, headers: dict[str, str] | None = None):
    """One HTTPS GET to the console: (status, headers, body)."""
    conn = http.client.HTTPSConnection("127.0.0.1", port(console), timeout=20, context=trust)
    try:
        conn.request("GET", target, headers=headers or {})
        r = conn.getresponse()
        return r.status, r.headers, r.read().decode("utf-8", "replace")
    finally:
        conn.close()


def log_in(console, trust, name: str, password: str):
    """What the login page's script does: (status, the error said, the login cookie or None)."""
    basic = base64.b64encode(f"{name}:{password}".encode()).decode()
    given = {"Authorization": f"Basic {basic}"}
    status, headers, body = https_get(console, trust, LOGIN_PATH, given)
    cookie = headers.get("Set-Cookie")
    return status, json.loads(body).get("error"), cookie.split(";")[0] if cookie else None


def client_for(console, trust, cookie: str | None, origin: str | None = None) -> RawClient:
    origin = origin or f"https://127.0.0.1:{port(console)}"
    extra = {"Cookie": cookie} if cookie else None
    # 20 s to open: a TLS handshake on a loaded 2-core machine once took over 5 s. The server
    # gives a handshake 10 s (websockets' open_timeout) and then closes it without an answer
    # (seen once in a full CI run): tried once more then, as viser's page reconnects by itself
    for attempt in (1, 2):
        try:
            return RawClient(
                console.url, ssl=trust, origin=origin, additional_headers=extra, open_timeout=20
            )
        except InvalidMessage:
            if attempt == 2:
                raise
    raise AssertionError("unreachable")


# --- accounts ---------------------------------------------------------------------------------
def test_the_accounts_file_round_trips_and_never_holds_a_password(tmp_path, monkeypatch, capsys):
    path = tmp_path / "cfg" / "accounts.json"
    for (name, password), role in ((THERAPIST, "therapist"), (OBSERVER, "observer")):
        monkeypatch.setattr("sys.stdin", io.StringIO(password + "\n"))
        assert main(["users", "add", name, "--role", role, "--password-stdin",
                     "--accounts", str(path)]) == 0  # fmt: skip
    assert path.stat().st_mode & 0o077 == 0  # this user's only
    text = path.read_text()
    assert THERAPIST[1] not in text and OBSERVER[1] not in text
    accounts = read_accounts(path)
    assert [(a.name, a.role) for a in accounts.accounts] == [("anna", Role.THERAPIST),
                                                            ("dad", Role.OBSERVER)]  # fmt: skip
    a, b = accounts.accounts
    assert a.password_hash.startswith("$argon2id$") and a.password_hash != b.password_hash
    assert check_password(accounts, "anna", THERAPIST[1]) == a
    assert check_password(accounts, "ANNA", THERAPIST[1]) == a  # names are case-blind
    assert check_password(accounts, "anna", OBSERVER[1]) is None
    assert check_password(accounts, "nobody", THERAPIST[1]) is None
    # the same password twice gives two hashes (a salt of its own)
    add_account(path, "colleague", Role.OBSERVER, THERAPIST[1])
    assert read_accounts(path).find("colleague").password_hash != a.password_hash
    capsys.readouterr()
    assert main(["users", "list", "--accounts", str(path)]) == 0
    listed = capsys.readouterr().out
    assert "anna\ttherapist" in listed and "dad\tobserver" in listed and "$argon2" not in listed
    assert main(["users", "remove", "colleague", "--accounts", str(path)]) == 0
    assert read_accounts(path).find("colleague") is None and read_accounts(path).find("dad")
    # what is refused, with its reason
    for name, password, said in (
        ("anna", "yet-another-one", "already an account"),
        ("local", "yet-another-one", "reserved"),
        ("a b", "yet-another-one", "not allowed"),
        ("eve", "short", "at least 10"),
    ):
        monkeypatch.setattr("sys.stdin", io.StringIO(password + "\n"))
        assert main(["users", "add", name, "--role", "observer", "--password-stdin",
                     "--accounts", str(path)]) == 1  # fmt: skip
        assert said in capsys.readouterr().err
    assert main(["users", "remove", "eve", "--accounts", str(path)]) == 1
    # a file holding a password instead of its hash is not read
    data = json.loads(path.read_text())
    data["accounts"][0]["password_hash"] = THERAPIST[1]
    path.write_text(json.dumps(data))
    with pytest.raises(AccountsError, match="not an Argon2 hash"):
        read_accounts(path)


def test_the_throttle_counts_per_account_and_per_address():
    now = [0.0]
    throttle = Throttle(LoginConfig(max_failed=5, lockout_s=60.0), clock=lambda: now[0])
    for _ in range(4):
        assert throttle.attempt("account:anna", "address:1") == 0.0
    assert throttle.attempt("account:anna", "address:1") == 0.0  # the 5th is still checked
    assert throttle.attempt("account:anna", "address:2") == pytest.approx(60.0)  # the account
    assert throttle.attempt("account:dad", "address:1") == pytest.approx(60.0)  # the address
    assert throttle.attempt("account:dad", "address:2") == 0.0
    now[0] = 59.0
    assert throttle.attempt("account:anna", "address:3") == pytest.approx(1.0)
    now[0] = 60.0
    assert throttle.attempt("account:anna", "address:3") == 0.0
    throttle.succeeded("account:anna", "address:3")  # a right password: counting starts again
    for _ in range(4):
        throttle.attempt("account:anna", "address:3")
    throttle.succeeded("account:anna", "address:3")
    assert throttle.attempt("account:anna", "address:3") == 0.0


# --- the login over TLS -------------------------------------------------------------------------
def test_five_wrong_passwords_lock_the_login_for_a_while(remote):
    console, trust = remote
    for i in range(5):
        status, said, cookie = log_in(console, trust, "anna", f"wrong-{i}")
        assert (status, said, cookie) == (401, "Wrong name or password.", None), i
    began = time.monotonic()
    status, said, cookie = log_in(console, trust, *THERAPIST)  # the right one, too late
    assert status == 429 and cookie is None and "Too many wrong passwords" in said
    status, said, _ = log_in(console, trust, *OBSERVER)  # this address is refused too
    assert status == 429
    time.sleep(max(0.0, LOCKOUT_S - (time.monotonic() - began)) + 0.2)
    status, said, cookie = log_in(console, trust, *THERAPIST)
    assert status == 200 and cookie.startswith(f"{login_cookie(port(console))}=")


def test_the_console_needs_a_login_and_plain_http_is_refused(remote):
    console, trust = remote
    assert console.url == f"https://127.0.0.1:{port(console)}/"
    status, headers, _ = https_get(console, trust, "/")
    assert status == 303 and headers["Location"] == LOGIN_PATH
    status, headers, page = https_get(console, trust, LOGIN_PATH)
    assert status == 200 and 'type="password"' in page
    assert "script-src 'self'" in headers["Content-Security-Policy"]
    _, _, cookie = log_in(console, trust, *THERAPIST)
    status, _, _ = https_get(console, trust, "/", {"Cookie": cookie})
    assert status == 200
    status, _, _ = https_get(console, trust, "/", {"Cookie": cookie + "x"})
    assert status == 303
    # plain HTTP to the same port: no HTTP answer, nothing of the console
    conn = http.client.HTTPConnection("127.0.0.1", port(console), timeout=10)
    with pytest.raises((http.client.HTTPException, ConnectionError, OSError)):
        conn.request("GET", "/")
        conn.getresponse().read()
    conn.close()
    with pytest.raises((InvalidStatus, OSError, EOFError, Exception)) as caught:
        ws_connect(f"ws://127.0.0.1:{port(console)}/", subprotocols=[PROTOCOL], open_timeout=5)
    assert not isinstance(caught.value, AssertionError)
    # the websocket: no login, or another origin, refused before any message
    for cookie_given, origin in ((None, None), (cookie, "https://evil.example")):
        with pytest.raises(InvalidStatus) as refused:
            client_for(console, trust, cookie_given, origin)
        assert refused.value.response.status_code == 403
    assert console.server.get_clients() == {}
    # /logout ends the login
    https_get(console, trust, "/logout", {"Cookie": cookie})
    assert https_get(console, trust, "/", {"Cookie": cookie})[0] == 303


def test_serving_to_the_network_without_tls_is_refused(tmp_path, capsys):
    store = SessionStore(tmp_path / "sessions")
    with pytest.raises(OSError, match="needs TLS and a login"):
        serve(store, host="0.0.0.0", port=0, open_browser=False)
    accounts = tmp_path / "accounts.json"
    args = ["serve", "--host", "0.0.0.0", "--port", "0", "--no-browser",
            "--sessions", str(tmp_path / "sessions"), "--accounts", str(accounts)]  # fmt: skip
    assert main(args) == 1
    assert "no therapist account yet" in capsys.readouterr().err
    add_account(accounts, "anna", Role.THERAPIST, THERAPIST[1])
    assert main(args) == 1
    assert "over TLS only" in capsys.readouterr().err
    assert main(["serve", "--remote", "--cert", str(tmp_path / "none.pem"), "--key",
                 str(tmp_path / "none.key"), *args[1:]]) == 1  # fmt: skip
    assert "no such file" in capsys.readouterr().err


# --- roles, and who did what ------------------------------------------------------------------
def _press(client: RawClient, handle, value) -> None:
    client.send(vm.GuiUpdateMessage(handle._impl.uuid, {"value": value}).as_serializable_dict())


def test_an_observer_changes_nothing_but_the_emergency_stop_which_works(remote):
    console, trust = remote
    _, _, dad = log_in(console, trust, *OBSERVER)
    _, _, anna = log_in(console, trust, *THERAPIST)
    watcher = client_for(console, trust, dad)
    assert wait_until(lambda: len(console.server.get_clients()) == 1, 10)
    assert wait_until(lambda: [m.title for m in console.messages] == ["Watching"], 5)
    safety = console.safety
    force = safety.force.value
    before = console.state.session
    _press(watcher, safety.force, force / 2)  # a slider
    _press(watcher, safety.apply_button, True)  # Apply the limits
    _press(watcher, console.demonstrate.start_button, True)  # Start trial
    time.sleep(1.0)
    assert safety.force.value == force and console.state.session is before
    assert console.loop.mode is None or not console.loop.running
    # its page is sent the server's value back
    assert wait_until(lambda: any(
        m.get("type") == "GuiUpdateMessage" and m.get("uuid") == safety.force._impl.uuid
        and m["updates"].get("value") == force for m in watcher.received), 5)  # fmt: skip
    # the emergency stop works, and names who pressed it
    _press(watcher, safety.stop_buttons[0], True)
    assert wait_until(console.state.latch.is_set, 5)
    assert wait_until(lambda: [e.kind for e in console.state.session.events] == ["estop"], 5)
    assert console.state.session.events[-1].by == "dad"
    # the observer cannot release it; the therapist can, and can change the limits
    release = safety.release_buttons[0]
    _press(watcher, release, True)
    time.sleep(0.5)
    assert console.state.latch.is_set()
    therapist = client_for(console, trust, anna)
    assert wait_until(lambda: len(console.server.get_clients()) == 2, 10)
    assert [m.title for m in console.messages].count("Watching") == 1  # she is not told
    _press(therapist, release, True)
    assert wait_until(lambda: not console.state.latch.is_set(), 5)
    _press(therapist, safety.force, force / 2)
    assert wait_until(lambda: safety.force.value == force / 2, 5)
    _press(therapist, safety.apply_button, True)
    assert wait_until(lambda: len(console.state.session.events) == 3, 5)
    events = console.state.session.events
    assert [(e.kind, e.by) for e in events] == [
        ("estop", "dad"), ("estop_released", "anna"), ("limits_changed", "anna")]  # fmt: skip
    html = render_report(console.state.session)  # the report's events table says who
    assert html.count("<td>dad</td>") == 1 and html.count("<td>anna</td>") == 2
    watcher.close()
    therapist.close()


def _camera_positions(client: RawClient, since: int) -> list[tuple[float, ...]]:
    """The camera positions the console sent ``client`` after its ``since``-th message."""
    return [tuple(m["position"]) for m in client.received[since:]
            if m.get("type") == "SetCameraPositionMessage"]  # fmt: skip


def test_an_observer_s_view_buttons_move_its_own_camera_and_nothing_else(remote):
    """Reset view and Top view move the pressing tab's camera; an observer may press them (they
    change nothing for anyone else), and still cannot change a gain."""
    from app.console import camera
    from app.console.camera import View

    console, trust = remote
    _, _, dad = log_in(console, trust, *OBSERVER)
    _, _, anna = log_in(console, trust, *THERAPIST)
    watcher = client_for(console, trust, dad)
    assert wait_until(lambda: len(console.server.get_clients()) == 1, 10)
    watcher_id = next(iter(console.server.get_clients()))
    therapist = client_for(console, trust, anna)
    assert wait_until(lambda: len(console.server.get_clients()) == 2, 10)
    therapist_id = next(c for c in console.server.get_clients() if c != watcher_id)
    clients = console.server.get_clients()
    time.sleep(1.0)  # the connection's own camera set-up has been sent
    buttons, scenario = console.view.buttons, console.state.scenario
    top, task = camera.view_of(scenario, View.TOP), camera.view_of(scenario, View.TASK)
    seen = (len(watcher.received), len(therapist.received))
    gain = next(iter(console.gains.sliders.values()))
    before = gain.value
    _press(watcher, buttons, "Top view")
    assert wait_until(lambda: np.allclose(clients[watcher_id].camera.position, top.position), 5)
    assert wait_until(lambda: any(np.allclose(p, top.position)
                                  for p in _camera_positions(watcher, seen[0])), 5)  # fmt: skip
    _press(watcher, buttons, "Reset view")
    assert wait_until(lambda: np.allclose(clients[watcher_id].camera.position, task.position), 5)
    _press(watcher, gain, before / 2 if before else 1.0)  # a gain: still dropped
    time.sleep(1.0)
    assert gain.value == before
    assert _camera_positions(therapist, seen[1]) == []  # the therapist's view did not move
    assert not np.allclose(clients[therapist_id].camera.position, top.position)
    assert console.state.session.events == []  # nothing recorded
    # the therapist's own press moves hers, not the observer's
    seen = (len(watcher.received), len(therapist.received))
    _press(therapist, buttons, "Top view")
    assert wait_until(lambda: np.allclose(clients[therapist_id].camera.position, top.position), 5)
    time.sleep(0.5)
    assert _camera_positions(watcher, seen[0]) == []
    watcher.close()
    therapist.close()


def test_logging_out_ends_the_login_and_closes_its_websocket_at_once(remote):
    console, trust = remote
    _, _, cookie = log_in(console, trust, *OBSERVER)
    _, _, other = log_in(console, trust, *OBSERVER)  # the same account in another browser
    watcher = client_for(console, trust, cookie)
    assert wait_until(lambda: len(console.server.get_clients()) == 1, 10)
    status, headers, _ = https_get(console, trust, LOGOUT_PATH, {"Cookie": cookie})
    assert status == 303 and headers["Location"] == LOGIN_PATH
    assert "Max-Age=0" in headers["Set-Cookie"] and headers["Set-Cookie"].startswith(
        f"{login_cookie(port(console))}=;"
    )
    began = time.monotonic()
    assert watcher.closed.wait(5)
    # closed by the log-out itself, not at the next check (every CHECK_S = 2 s) of ended logins
    assert time.monotonic() - began < CHECK_S / 2
    with pytest.raises(InvalidStatus) as refused:  # the old cookie opens no websocket
        client_for(console, trust, cookie)
    assert refused.value.response.status_code == 403
    assert https_get(console, trust, "/", {"Cookie": cookie})[0] == 303
    assert https_get(console, trust, "/", {"Cookie": other})[0] == 200  # only that login ended


def test_a_login_that_expires_or_whose_account_goes_disconnects(remote, tmp_path):
    console, trust = remote
    _, _, cookie = log_in(console, trust, *OBSERVER)
    watcher = client_for(console, trust, cookie)
    assert wait_until(lambda: len(console.server.get_clients()) == 1, 10)
    logins = console.gate.logins
    later = time.monotonic() + LoginConfig().session_s + 1.0
    logins.clock = lambda: later  # the login's time is over
    assert watcher.closed.wait(10)  # closed by the console within CHECK_S
    assert https_get(console, trust, "/", {"Cookie": cookie})[0] == 303
    logins.clock = time.monotonic
    _, _, cookie = log_in(console, trust, *OBSERVER)
    watcher = client_for(console, trust, cookie)
    assert wait_until(lambda: len(console.server.get_clients()) == 1, 10)
    assert main(["users", "remove", "dad", "--accounts", str(console.gate.accounts)]) == 0
    assert watcher.closed.wait(10)
    assert log_in(console, trust, *OBSERVER)[0] == 401


def test_events_of_a_local_console_say_local_and_of_old_files_unknown(console, demo_session):
    console.emergency_stop()
    assert wait_until(lambda: console.state.session.events, 5)
    assert console.state.session.events[-1].by == LOCAL
    data = json.loads(demo_session.model_dump_json())
    data["events"] = [{"time": "2025-01-01T00:00:00+00:00", "kind": "estop", "detail": "old"}]
    old = Session.model_validate(data)  # a file from before accounts: no "by"
    assert old.events[0].by is None
    assert UNKNOWN_ACTOR in render_report(old)


def _html_of(client: RawClient) -> str:
    return " ".join(m["props"]["content"] for m in client.received
                    if m.get("type") == "GuiHtmlMessage")  # fmt: skip


def test_only_a_logged_in_tab_is_offered_log_out(remote, console):
    """A remote tab's panel has a *Log out* link naming its account; a local console (no
    login) has none."""
    remote_console_, trust = remote
    _, _, cookie = log_in(remote_console_, trust, *OBSERVER)
    watcher = client_for(remote_console_, trust, cookie)
    assert wait_until(lambda: 'href="/logout"' in _html_of(watcher), 10)
    assert "<b>dad</b> (observer)" in _html_of(watcher)
    local = RawClient(console.url)
    assert wait_until(lambda: len(console.server.get_clients()) == 1, 10)
    time.sleep(1.0)  # the panels have been sent
    assert "Colour key" in str(local.received) and "/logout" not in _html_of(local)
    watcher.close()
    local.close()
