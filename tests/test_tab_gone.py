"""A tab that vanishes mid-drag lets go of the therapist's hand within a second: closed (its
websocket ends) or frozen off the network (its pings go unanswered: a client process stopped
with SIGSTOP, as a laptop whose network dropped). The hand then holds no force on the slave,
the other tabs are told, and the trial goes on until a drag takes hold again."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from viser_client import RawClient, wait_until

from app.console.heartbeat import BEAT_S, PONG_WITHIN_S
from app.console.server import build_console
from app.store import SessionStore

HAND = "/therapist/square/hand"  # the therapist's handle (app/console/scene.py)
TESTS = Path(__file__).resolve().parent


@pytest.fixture
def console(tmp_path):
    console = build_console(SessionStore(tmp_path / "sessions"), "tabs", port=0)
    try:
        yield console
    finally:
        console.close()
        console.server.stop()


def _drag_message(i: int) -> dict:
    return {"type": "TransformControlsUpdateMessage", "name": HAND, "wxyz": (1.0, 0.0, 0.0, 0.0),
            "position": (-0.1 + 0.004 * i, -0.07, 0.08)}  # fmt: skip


def _holding(console) -> bool:
    return console.loop.process.latest.let_go is False


def _coupling_force_after(console, t0: float) -> np.ndarray:
    """|F_th| of the samples from simulated time t0 on (the ring, while the trial runs)."""
    s = console.loop.world.samples(0)
    return np.hypot(*s["f_therapist_xy"][s["t"] >= t0].T)


def test_a_closed_tab_lets_go_of_the_hand_within_a_second_and_the_trial_goes_on(console):
    watcher = RawClient(console.url)  # another tab: it is told
    dragger = RawClient(console.url)
    try:
        assert wait_until(lambda: len(console.server.get_clients()) == 2)
        console.demonstrate.start_trial()
        for i in range(15):  # 20 Hz, from A towards B
            dragger.send(_drag_message(i))
            time.sleep(0.05)
        assert wait_until(lambda: console.loop.sim_time() > 0.4 and _holding(console))
        assert _coupling_force_after(console, 0.3).max() > 0.1  # the hand pulls the slave
        closed = time.monotonic()
        dragger.close()
        assert wait_until(lambda: console.demonstrate.let_go_at is not None, timeout=2.0)
        assert console.demonstrate.let_go_at - closed <= 1.0
        assert wait_until(lambda: not _holding(console), timeout=1.0)
        let_go_t = console.loop.sim_time()
        assert wait_until(lambda: console.loop.sim_time() > let_go_t + 0.2)
        assert console.loop.mode == "demonstration"  # the trial goes on
        assert (_coupling_force_after(console, let_go_t + 0.021) == 0.0).all()  # F_th = 0
        assert wait_until(
            lambda: any(
                m["props"]["title"] == "The dragging tab is gone"
                for m in watcher.received if m["type"] == "NotificationShowMessage"
            ), timeout=2.0,
        )  # fmt: skip
        # a drag from the other tab takes hold again
        watcher.send(_drag_message(20))
        assert wait_until(lambda: _holding(console), timeout=1.0)
        console.demonstrate.cancel_trial()
    finally:
        watcher.close()


CLIENT = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {tests!r})
    from viser_client import RawClient
    client = RawClient(sys.argv[1])
    time.sleep(0.5)
    for i in range(12):
        client.send({{"type": "TransformControlsUpdateMessage", "name": {hand!r},
                     "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (-0.1 + 0.004 * i, -0.07, 0.08)}})
        time.sleep(0.05)
    print("dragged", flush=True)
    time.sleep(60)
    """
)


def test_a_tab_that_stops_answering_lets_go_within_a_second(console):
    """Off the network: the tab's process is stopped (SIGSTOP), its socket stays open; the
    heartbeat on the dragging tab (a ping BEAT_S after each pong, PONG_WITHIN_S to answer)
    finds it silent. It is not disconnected: resumed, its next drag takes hold again."""
    assert BEAT_S + PONG_WITHIN_S <= 0.8  # the worst case
    console.demonstrate.start_trial()
    code = CLIENT.format(tests=str(TESTS), hand=HAND)
    proc = subprocess.Popen([sys.executable, "-c", code, console.url], stdout=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        assert proc.stdout.readline().strip() == "dragged"
        assert wait_until(lambda: console.loop.sim_time() > 0.2 and _holding(console))
        os.kill(proc.pid, signal.SIGSTOP)
        stopped = time.monotonic()
        assert wait_until(lambda: console.demonstrate.let_go_at is not None, timeout=3.0)
        took = console.demonstrate.let_go_at - stopped
        assert took <= 1.0, f"let go {took:.2f} s after the tab stopped answering"
        assert wait_until(lambda: not _holding(console), timeout=1.0)
        assert len(console.server.get_clients()) == 1  # let go, not disconnected
        console.demonstrate.cancel_trial()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
