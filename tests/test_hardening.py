"""Server hardening and privacy: session names cannot leave the session folder, the folder and
its files are private, pseudonyms only, and bad names get a clear message everywhere."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from messages import assert_says

from app.config import ChildConfig
from app.session import check_name
from app.store import SessionFileError, SessionStore, parse_session

ROOT = Path(__file__).resolve().parents[1]
BAD_NAMES = ["../x", "../../etc/passwd", "/etc/passwd", "a/b", "..", ".", ".hidden", "a\\b",
             "a\x00b", "name with space", "é", "x" * 65, "", "-flag", "a:b", "C:\\x", "~root",
             "a\nb", "$(rm -rf)", "*"]  # fmt: skip


@pytest.mark.parametrize("name", BAD_NAMES)
def test_a_session_name_is_a_plain_file_stem(tmp_path, name):
    with pytest.raises(ValueError, match="is not allowed"):
        check_name(name)
    store = SessionStore(tmp_path / "sessions")
    with pytest.raises(ValueError, match="is not allowed"):
        store.path(name)
    with pytest.raises(ValueError, match="is not allowed"):
        store.load(name)
    assert not (tmp_path / "x").exists() and list(tmp_path.rglob("*")) == []


@pytest.mark.parametrize("name", ["../evil", "/tmp/evil", "a/b"])
def test_an_imported_file_cannot_name_a_path(demo_session, name):
    d = json.loads(demo_session.model_dump_json())
    d["name"] = name
    with pytest.raises(SessionFileError, match="name: session name .* is not allowed"):
        parse_session(json.dumps(d), "upload.json")


@pytest.mark.parametrize("name", ["../evil", "/etc/passwd", "a b"])
def test_the_console_refuses_odd_session_names(console, name):
    with pytest.raises(ValueError, match="is not allowed"):
        console.state.new_session(name)
    assert console.state.session.name == "therapy"


@pytest.mark.parametrize("name", ["../evil", "/etc/passwd"])
def test_serve_refuses_a_session_name_that_is_a_path(tmp_path, name):
    done = subprocess.run(
        [sys.executable, "-m", "app", "serve", "--no-browser", "--port", "0",
         "--sessions", str(tmp_path / "s"), "--session", name],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode != 0 and "is not allowed" in done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "s").exists()


def test_the_session_folder_and_files_are_private(tmp_path, demo_session):
    store = SessionStore(tmp_path / "sessions")
    path = store.save(demo_session)
    assert store.directory.stat().st_mode & 0o077 == 0
    assert path.stat().st_mode & 0o077 == 0


@pytest.mark.parametrize("pseudonym", ["a@b.com", "<b>x</b>", "", "x" * 41, "line\nbreak",
                                       "[link](http://x)"])  # fmt: skip
def test_a_pseudonym_is_a_short_code(pseudonym):
    with pytest.raises(ValueError, match="never the child's real name"):
        ChildConfig(pseudonym=pseudonym)


def test_a_refused_pseudonym_reads_as_one_line_in_the_console(console):
    before = console.state.scenario.child.pseudonym
    console.demonstrate.child.pseudonym.value = "mail@example.org"
    console.callback(console.demonstrate.child.apply)(None)
    body = [m for m in console.messages if m.kind == "error"][-1].body
    assert_says(body, re.compile(r"^pseudonym: "), "'mail@example.org'", "not allowed")
    assert "\n" not in body
    assert console.state.scenario.child.pseudonym == before


def test_a_session_file_holds_no_identity_but_the_pseudonym(demo_session):
    """What a file holds about people: the pseudonym, the session name and times; no host, user
    or path (arrays' encoded bytes aside, every text in the file is checked)."""
    import getpass
    import socket

    texts: list[tuple[str, str]] = []

    def walk(node, path=""):
        if isinstance(node, dict):
            if set(node) == {"dtype", "shape", "encoding", "data"}:
                return  # an encoded array
            for key, value in node.items():
                walk(value, f"{path}.{key}" if path else key)
        elif isinstance(node, list):
            for i, value in enumerate(node):
                walk(value, f"{path}.{i}")
        elif isinstance(node, str):
            texts.append((path, node))

    walk(json.loads(demo_session.model_dump_json()))
    for secret in {getpass.getuser(), socket.gethostname(), str(Path.home()), str(ROOT)}:
        assert not any(secret in text for _, text in texts), secret
    kinds = {path.split(".")[-1] for path, _ in texts}
    assert kinds <= {
        "name",
        "created",
        "pseudonym",
        "kind",
        "elbow",
        "time_base",
        "preset",
        "covariance_rule",
        "time",
        "during",
        "detail",
        "by",
        "target",
        "normal_stiffness",
        "rule",
        "fade",
        "waiting",
        "after_miss",
        "turns",
        "after_series",
        "notes",
    }, kinds  # fmt: skip (notes: the therapist's; the others: names of laws and choices)


def test_the_console_binds_loopback_and_hides_the_share_button(console):
    from viser_client import RawClient, wait_until

    assert console.server.get_host() == "127.0.0.1"
    client = RawClient(console.url)
    try:
        assert wait_until(lambda: any(m["type"] == "ThemeConfigurationMessage"
                                      for m in client.received))  # fmt: skip
        (theme,) = [m for m in client.received if m["type"] == "ThemeConfigurationMessage"][-1:]
        assert theme["show_share_button"] is False
    finally:
        client.close()


def test_serve_to_another_host_needs_tls_and_a_login_and_then_speaks_https_only(tmp_path):
    """``serve --host 0.0.0.0`` without a login and a certificate does not start; ``serve
    --remote --self-signed`` with an account starts on https:// and prints the certificate's
    fingerprint, and its port answers no plain http."""
    import os
    import ssl
    import urllib.error
    import urllib.request

    env = {**os.environ, "CP_PLAY_ACCOUNTS": str(tmp_path / "cfg" / "accounts.json")}
    base = [sys.executable, "-m", "app", "serve", "--no-browser", "--port", "0",
            "--sessions", str(tmp_path / "s")]  # fmt: skip
    done = subprocess.run([*base, "--host", "0.0.0.0"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert done.returncode == 1
    assert_says(done.stderr, "remote console needs a login", "users add NAME --role therapist")
    subprocess.run([sys.executable, "-m", "app", "users", "add", "anna", "--role", "therapist",
                    "--password-stdin"], cwd=ROOT, env=env, input="a-long-secret-1\n",
                   check=True, capture_output=True, text=True, timeout=60)  # fmt: skip
    done = subprocess.run([*base, "--host", "0.0.0.0"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert done.returncode == 1
    assert_says(done.stderr, "over TLS only", "--cert FILE --key FILE", "--self-signed")
    proc = subprocess.Popen(
        [*base, "--remote", "--self-signed"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("console: "):
                break
        text = "".join(lines)
        assert_says(text, "remote console over TLS", "SHA-256 fingerprint")
        url = re.search(r"console: (https://127\.0\.0\.1:\d+/)", text).group(1)
        trust = ssl.create_default_context(cafile=str(tmp_path / "cfg" / "console-cert.pem"))
        with urllib.request.urlopen(url, context=trust, timeout=20) as reply:  # on to /login
            assert reply.url.endswith("/login") and 'type="password"' in reply.read().decode()
        with pytest.raises((urllib.error.URLError, ConnectionError, OSError)):
            urllib.request.urlopen(url.replace("https", "http"), timeout=20).read()
    finally:
        proc.terminate()
        proc.wait(10)
