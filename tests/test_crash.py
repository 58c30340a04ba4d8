"""Faults injected into real processes: SIGKILL of the console mid-demonstration, and SIGKILL of
a process in the middle of saving sessions. Nothing completed may be lost, no file may be torn."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from viser_client import RawClient, wait_until

from app.console import recovery
from app.store import SessionFileError, SessionStore, read_session

ROOT = Path(__file__).resolve().parents[1]


class Served:
    """``python -m app serve`` in a process of its own, with its printed lines."""

    def __init__(self, sessions: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app", "serve", "--no-browser", "--port", "0",
             "--sessions", str(sessions)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        self.lines: list[str] = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                raise AssertionError("serve ended early:\n" + "".join(self.lines))
            self.lines.append(line)
            found = re.search(r"console: (http://127\.0\.0\.1:(\d+)/\S*)", line)
            if found:
                self.url, self.port = found.group(1), int(found.group(2))
                break
        else:
            raise AssertionError("serve printed no address:\n" + "".join(self.lines))
        self.client = RawClient(self.url)

    def component(self, kind: str, label: str) -> dict:
        """The newest creation message of the GUI component of type ``kind`` with ``label``."""
        for m in reversed(self.client.received):
            if m["type"] == kind and m.get("props", {}).get("label") == label:
                return m
        raise LookupError(label)

    def has(self, kind: str, label: str) -> bool:
        try:
            self.component(kind, label)
            return True
        except LookupError:
            return False

    def click(self, label: str) -> None:
        uuid = self.component("GuiButtonMessage", label)["uuid"]
        self.client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})

    def markdown(self) -> list[str]:
        """Every markdown text the client was sent (creations and updates)."""
        out = []
        for m in self.client.received:
            if m["type"] == "GuiMarkdownMessage":
                out.append(m["props"].get("_markdown", "") or m["props"].get("content", ""))
            elif m["type"] == "GuiUpdateMessage":
                for key in ("_markdown", "content"):
                    if isinstance(m["updates"].get(key), str):
                        out.append(m["updates"][key])
        return out

    def kill(self) -> None:
        self.client.close()
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def mode_of(marker: Path) -> str | None:
    try:
        return json.loads(marker.read_text())["mode"]
    except (OSError, ValueError, KeyError):
        return None


def session_file(sessions: Path) -> Path:
    """The one session's index (a session is a folder: its index and a file per recording)."""
    (path,) = sessions.glob("*/session.json")
    return path


def test_sigkill_mid_demonstration_keeps_every_completed_trial(tmp_path):
    sessions = tmp_path / "sessions"
    first = Served(sessions)
    try:
        assert wait_until(lambda: first.has("GuiButtonMessage", "Scripted demonstrations (5)"))
        first.click("Scripted demonstrations (5)")
        name = session_file(sessions).parent.name
        marker = recovery.marker_path(SessionStore(sessions), name)
        assert wait_until(  # the batch has stored and learnt, and its marker is gone
            lambda: read_session(session_file(sessions)).model is not None and not marker.exists(),
            timeout=60,
        )
        first.click("Start trial")
        assert wait_until(lambda: marker.exists() and mode_of(marker) == "demonstration", 10)
        for i in range(20):  # the therapist drags the handle from A towards B, at 20 Hz
            first.client.send({"type": "TransformControlsUpdateMessage", "name": "/therapist/hand",
                               "wxyz": (1.0, 0.0, 0.0, 0.0),
                               "position": (-0.1 + 0.005 * i, -0.07, 0.08)})  # fmt: skip
            time.sleep(0.05)
    finally:
        first.kill()  # SIGKILL: no handler, no cleanup, no last save
    assert first.proc.returncode == -signal.SIGKILL
    session = read_session(session_file(sessions))  # valid, whole
    assert len(session.trials) == 5 and session.model is not None
    assert marker.exists() and not list(sessions.rglob(".*.tmp"))

    second = Served(sessions)
    try:
        printed = "".join(second.lines)
        assert f"stopped during a demonstration of session '{name}'" in printed
        label = f"Continue session {name}"
        assert wait_until(lambda: second.has("GuiButtonMessage", label), timeout=10)
        assert any("5 completed trial(s)" in text for text in second.markdown())
        second.click(label)
        assert wait_until(lambda: not marker.exists(), timeout=10)
        after = read_session(session_file(sessions))
        assert len(after.trials) == 5 and [e.kind for e in after.events] == ["interrupted"]
    finally:
        second.stop()


WRITER = """
import sys
from pathlib import Path
from app.store import write_atomic
texts = [Path(p).read_text() for p in sys.argv[2:]]
print("ready", flush=True)
i = 0
while True:
    write_atomic(Path(sys.argv[1]), texts[i % len(texts)])
    i += 1
"""


@pytest.mark.parametrize("seed", [0])
def test_sigkill_during_saves_never_tears_a_session_file(tmp_path, demo_session, seed):
    """12 kills at random moments of a process that saves two versions of a session in turn:
    the file is always one version or the other, whole."""
    small = demo_session.model_copy(update={"trials": demo_session.trials[:2], "model": None,
                                            "runs": []})  # fmt: skip
    versions = [demo_session.model_dump_json(), small.model_dump_json()]
    sources = []
    for i, text in enumerate(versions):
        sources.append(tmp_path / f"v{i}.json")
        sources[-1].write_text(text)
    target = tmp_path / "store" / "demo.json"
    target.parent.mkdir()
    target.write_text(versions[0])
    rng = random.Random(seed)
    seen = set()
    for _ in range(12):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(target), *map(str, sources)],
            cwd=ROOT, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(rng.uniform(0.0, 0.3))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        text = target.read_text()
        assert text in versions, "a torn or mixed file"
        seen.add(versions.index(text))
        try:
            read_session(target)
        except SessionFileError as e:  # pragma: no cover - the assertion above forbids it
            raise AssertionError(e) from None
        for tmp in target.parent.glob(".*.tmp"):  # left by the kill: hidden, never read
            assert tmp.name.startswith(".demo.json.")
            os.unlink(tmp)
    print(f"12 kills: the file held version(s) {sorted(seen)} afterwards, never a torn one")
    assert json.loads(target.read_text())["name"] == "demo"
