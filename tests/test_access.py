"""Only the console's own page, opened with the secret ``serve`` printed, reaches the console
(app/console/access.py); the share tunnel cannot be opened; the page runs under a policy that
forbids inline scripts and event handlers."""

from __future__ import annotations

import functools
import http.client
import http.server
import inspect
import threading
import time
from urllib.parse import urlsplit

import pytest
import viser
import viser._viser
import viser.infra._infra
from browser import number_input
from browser import wait_until as wait_for
from viser import _messages as vm
from viser_client import RawClient, wait_until
from websockets.datastructures import Headers
from websockets.exceptions import InvalidStatus
from websockets.http11 import Request
from websockets.sync.client import connect as ws_connect
from websockets.typing import Subprotocol

from app.console import access
from app.console.access import Gate, Refused, cookie_name, host_names

PROTOCOL = Subprotocol(f"viser-v{viser.__version__}")


def port_of(console) -> int:
    return console.server.get_port()


def get(console, target: str, headers: dict[str, str] | None = None):
    """One HTTP GET to the console: (status, headers, body)."""
    conn = http.client.HTTPConnection("127.0.0.1", port_of(console), timeout=10)
    try:
        conn.request("GET", target, headers=headers or {})
        response = conn.getresponse()
        return response.status, response.headers, response.read().decode("utf-8", "replace")
    finally:
        conn.close()


def refused_websocket(url: str, **options) -> int:
    """The HTTP status a websocket to ``url`` was refused with (fails if it was accepted)."""
    try:
        ws = ws_connect(url, subprotocols=[PROTOCOL], open_timeout=5, **options)
    except InvalidStatus as e:
        return e.response.status_code
    ws.close()
    raise AssertionError(f"the websocket to {url} was accepted")


# --- without a browser ----------------------------------------------------------------------------
def test_a_websocket_with_another_origin_or_without_the_secret_is_refused_before_any_message(
    console,
):
    port, secret = port_of(console), urlsplit(console.url).query.split("=", 1)[1]
    own = f"ws://127.0.0.1:{port}/"
    cases = {
        "another site, with the secret": (f"{own}?token={secret}", "http://evil.example"),
        "another port of this machine": (f"{own}?token={secret}", "http://127.0.0.1:1"),
        "a sandboxed page": (f"{own}?token={secret}", "null"),
        "no secret": (own, None),
        "a wrong secret": (f"{own}?token={secret[:-1]}x", f"http://127.0.0.1:{port}"),
        "an empty secret": (f"{own}?token=", None),
        "a secret of another launch (cookie)": (own, None),
    }
    for what, (url, origin) in cases.items():
        extra = {"Cookie": f"{cookie_name(port)}=not-{secret}"} if "cookie" in what else None
        status = refused_websocket(url, origin=origin, additional_headers=extra)
        assert status == 403, (what, status)
    assert console.server.get_clients() == {}  # none of them ever counted as a client
    # the same, from the console's own origin with its secret, is a client and gets the scene
    client = RawClient(console.url)
    try:
        assert wait_until(lambda: len(console.server.get_clients()) == 1)
        assert wait_until(lambda: any(m["type"] == "ThemeConfigurationMessage"
                                      for m in client.received))  # fmt: skip
    finally:
        client.close()
    kept = {"Cookie": f"{cookie_name(port)}={secret}"}
    with ws_connect(f"ws://localhost:{port}/", subprotocols=[PROTOCOL],
                    origin=f"http://localhost:{port}", additional_headers=kept) as ws:  # fmt: skip
        assert ws.recv(timeout=5)  # the cookie the page keeps is enough, at localhost too


def test_the_url_without_its_secret_gets_a_refusal_page_and_with_it_a_cookie(console):
    status, _, body = get(console, "/")
    assert status == 403
    assert "python -m app serve" in body and "?token=" in body
    status, _, _ = get(console, "/", {"Cookie": f"{cookie_name(port_of(console))}=old"})
    assert status == 403  # a cookie of an earlier start
    for path in ("/console-extras.js", "/index.html", "/favicon.ico"):
        assert get(console, path)[0] == 403, path
    target = urlsplit(console.url)
    status, headers, body = get(console, f"{target.path}?{target.query}")
    assert status == 200
    cookie = headers["Set-Cookie"]
    name, value = cookie.split(";")[0].split("=", 1)
    assert name == cookie_name(port_of(console)) and value == target.query.split("=", 1)[1]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert 'http-equiv="refresh" content="0; url=/"' in body  # on to the address without it
    status, headers, page = get(console, "/", {"Cookie": f"{name}={value}"})
    assert status == 200
    policy = dict(p.strip().split(" ", 1) for p in headers["Content-Security-Policy"].split(";"))
    assert "'unsafe-inline'" not in policy["script-src"]
    assert policy["frame-ancestors"] == "'none'" and policy["object-src"] == "'none'"
    assert f'<script src="{access.SCRIPT_PATH}"' in page and "onerror" not in page
    status, headers, script = get(console, access.SCRIPT_PATH, {"Cookie": f"{name}={value}"})
    assert status == 200 and "cpNumberBoxes" in script
    assert headers["Content-Type"].startswith("text/javascript")


def test_a_request_naming_another_host_is_refused(console):
    """A site whose name is made to point at this machine (DNS rebinding) is same-origin with
    itself: the Host it sends is not one of the console's."""
    target = urlsplit(console.url)
    status, _, _ = get(console, f"/?{target.query}", {"Host": f"evil.example:{port_of(console)}"})
    assert status == 403
    status, _, _ = get(console, f"/?{target.query}", {"Host": f"localhost:{port_of(console)}"})
    assert status == 200


def test_the_gate_s_rules_for_each_bind():
    def request(host: str, origin: str | None = None, path: str = "/?token=s3cret") -> Request:
        headers = Headers({"Host": host})
        if origin is not None:
            headers["Origin"] = origin
        return Request(path, headers)

    loopback = Gate("s3cret", host_names("127.0.0.1"))
    assert loopback.refused(request("127.0.0.1:8080", "http://127.0.0.1:8080"), 8080) is None
    assert loopback.refused(request("[::1]:8080"), 8080) is None
    assert loopback.refused(request("127.0.0.1:8081"), 8080) is Refused.HOST
    assert loopback.refused(request("192.168.1.5:8080"), 8080) is Refused.HOST
    assert loopback.refused(request("localhost:8080", "http://127.0.0.1:8080"), 8080) is (
        Refused.ORIGIN  # the page's origin must be the address it was loaded from
    )
    assert loopback.refused(request("127.0.0.1:8080", path="/?token=s3cre"), 8080) is (
        Refused.SECRET
    )
    assert loopback.refused(request("127.0.0.1:8080", path="/?token=s3crét"), 8080) is (
        Refused.SECRET  # not ASCII: refused, not an error
    )
    twice = Headers([("Host", "127.0.0.1:8080"), ("Host", "evil.example")])
    assert loopback.refused(Request("/?token=s3cret", twice), 8080) is Refused.HOST
    anywhere = Gate("s3cret", host_names("0.0.0.0"))  # listening on every interface
    assert anywhere.refused(request("192.168.1.5:8080", "http://192.168.1.5:8080"), 8080) is None
    assert anywhere.refused(request("192.168.1.5:8080", "http://evil.example"), 8080) is (
        Refused.ORIGIN
    )
    named = Gate("s3cret", host_names("192.168.1.5"))
    assert named.refused(request("192.168.1.5:8080"), 8080) is None
    with pytest.raises(ValueError, match="secret"):
        Gate("", None)


def test_share_url_request_opens_no_tunnel(console, monkeypatch):
    tunnels, asked = [], []
    monkeypatch.setattr(viser._viser, "ViserTunnel", lambda *a, **k: tunnels.append(a))
    handlers = console.server._websock_server._incoming_handlers
    assert vm.ShareUrlRequest not in handlers and vm.ShareUrlDisconnect not in handlers
    monkeypatch.setattr(console.server, "request_share_url", lambda *a, **k: asked.append(a))
    threads = set(threading.enumerate())
    client = RawClient(console.url)
    try:
        assert wait_until(lambda: len(console.server.get_clients()) == 1)
        client.send(vm.ShareUrlRequest().as_serializable_dict())
        client.send(vm.ShareUrlDisconnect().as_serializable_dict())
        time.sleep(1.0)
        assert asked == [] and tunnels == []
        assert not any(m["type"] == "ShareUrlUpdated" for m in client.received)
        started = {t.name for t in set(threading.enumerate()) - threads}
        assert not any("tunnel" in name.lower() for name in started), started
        assert len(console.server.get_clients()) == 1  # the client was not thrown out either
    finally:
        client.close()


def test_the_same_share_request_reaches_a_plain_viser_server(monkeypatch):
    """The control: what the test above sends does ask a server viser left as it is."""
    asked = []
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        monkeypatch.setattr(server, "request_share_url", lambda *a, **k: asked.append(a))
        client = RawClient(f"http://127.0.0.1:{server.get_port()}/")
        try:
            assert wait_until(lambda: len(server.get_clients()) == 1)
            client.send(vm.ShareUrlRequest().as_serializable_dict())
            assert wait_until(lambda: asked == [()], timeout=5)
        finally:
            client.close()
    finally:
        server.stop()


def test_viser_still_starts_its_server_where_the_check_is_put():
    """access.py relies on viser 1.1.1's private code: this fails when viser changes it."""
    assert viser.__version__ == "1.1.1"
    source = inspect.getsource(viser.infra._infra.WebsockServer._background_worker)
    assert "websockets.asyncio.server.serve(" in source and "process_request=" in source
    assert "ShareUrlRequest" in inspect.getsource(viser.ViserServer.__init__)
    gate = Gate("s3cret", None)
    with access.gated_start(gate):
        pass  # no ViserServer constructed: the check was never given to a server
    with pytest.raises(RuntimeError, match="access check"):
        gate.require_installed()
    page = access.page_policy()
    assert page.policy.count("'sha256-") == 2  # viser's start-up script and the client it runs


# --- in Chromium --------------------------------------------------------------------------------
FOREIGN = """<!doctype html><html><body><script>
window.result = {opened: false, messages: 0, closed: null};
const ws = new WebSocket("ws://127.0.0.1:%(port)d/?token=%(token)s", "%(protocol)s");
ws.onopen = () => { window.result.opened = true; };
ws.onmessage = () => { window.result.messages += 1; };
ws.onclose = (e) => { window.result.closed = e.code; };
</script></body></html>"""


@pytest.fixture
def foreign_site(tmp_path):
    """A page of another origin (another port of this machine) that opens a websocket to the
    console; it is given the console's port and (worst case) its secret."""
    pages: dict[str, str] = {}
    (tmp_path / "site").mkdir()
    handler = functools.partial(http.server.SimpleHTTPRequestHandler,
                                directory=str(tmp_path / "site"))  # fmt: skip
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()

    def page(console) -> str:
        token = urlsplit(console.url).query.split("=", 1)[1]
        html = FOREIGN % {"port": port_of(console), "token": token, "protocol": PROTOCOL}
        (tmp_path / "site" / "index.html").write_text(html)
        pages["url"] = f"http://127.0.0.1:{httpd.server_address[1]}/index.html"
        return pages["url"]

    yield page
    httpd.shutdown()
    httpd.server_close()


def test_a_page_of_another_origin_cannot_connect(chromium, console, foreign_site):
    context = chromium.new_context()
    try:
        page = context.new_page()
        page.goto(console.url)  # the console is open in this browser: its cookie is set
        wait_for(lambda: len(console.server.get_clients()) == 1, 30, "the console's page")
        page.close()
        wait_for(lambda: console.server.get_clients() == {}, 30, "the console's page to go")
        evil = context.new_page()
        evil.goto(foreign_site(console))
        wait_for(lambda: evil.evaluate("window.result.closed") is not None, 20, "the refusal")
        result = evil.evaluate("window.result")
        assert result == {"opened": False, "messages": 0, "closed": 1006}, result
        assert console.server.get_clients() == {}
    finally:
        context.close()


def test_the_console_opens_with_its_url_and_works_under_its_policy(chromium, console):
    context = chromium.new_context(viewport={"width": 1440, "height": 900})
    messages: list[str] = []
    try:
        page = context.new_page()
        page.on("console", lambda m: messages.append(f"{m.type}: {m.text}"))
        page.on("pageerror", lambda e: messages.append(f"pageerror: {e}"))
        refused = page.goto(console.url.split("?")[0])
        assert refused.status == 403
        page.get_by_text("This address does not open the console").wait_for(timeout=5_000)
        page.goto(console.url)
        wait_for(lambda: len(console.server.get_clients()) == 1, 30, "the page to connect")
        assert "token" not in page.evaluate("location.href")  # the address bar: no secret
        # the number boxes' script (style.py), now a file of the console, still runs
        page.get_by_text("Gains", exact=True).first.wait_for(timeout=20_000)
        box = number_input(page, "Stiffness along the path")
        box.scroll_into_view_if_needed()
        before, k = box.input_value(), console.state.gains.tangential.k
        box.click()
        box.press("Control+a")
        box.press_sequentially("abc")
        box.press("Tab")
        wait_for(lambda: box.input_value() == before, 5, "the box to show its number again")
        page.get_by_text("is not a number: kept").first.wait_for(timeout=5_000)
        assert console.state.gains.tangential.k == k
        page.wait_for_timeout(1000)
        violations = [m for m in messages if "Content Security Policy" in m or "pageerror" in m]
        assert violations == [], violations
        # and an inline event handler put into the page does not run
        ran = page.evaluate("""() => new Promise(done => {
            document.addEventListener('securitypolicyviolation', () => done('blocked'));
            const img = document.createElement('div');
            img.innerHTML = '<img src="data:," onerror="window.cpInjected = 1">';
            document.body.appendChild(img);
            setTimeout(() => done(window.cpInjected ? 'ran' : 'silent'), 3000);
        })""")
        assert ran == "blocked"
    finally:
        context.close()
