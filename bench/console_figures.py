"""The console's figures for `make bench`, measured at a websocket client in a process of its own
(`bench/console_client.py`, as a browser would be; no browser):

- scene updates per second the client receives while a replay plays and while it drags the
  therapist's handle at 20 Hz, with the largest gap between two updates;
- how far the real-time loop fell behind the wall clock meanwhile;
- the latency from a gain slider change sent by the client to the new preview path arriving
  back at it.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from app.console.scene import HAND_HEIGHT
from app.console.server import build_console, freeze_startup_objects
from app.store import SessionStore

CLIENT = Path(__file__).resolve().parent / "console_client.py"
MOVING_NODE = "/master/knob"  # moved in every frame of a run
PREVIEW_NODE = "/model/preview"


class Client:
    """The measuring client's process: started, waited for, its one JSON answer read."""

    def __init__(self, console, *args: str) -> None:
        self.process = subprocess.Popen(
            [sys.executable, str(CLIENT), console.url, *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        if self.process.stdout.readline().strip() != "ready":
            raise RuntimeError(f"the measuring client did not start: {self.result_error()}")
        end = time.monotonic() + 10
        while len(console.server.get_clients()) < 1 and time.monotonic() < end:
            time.sleep(0.01)

    def result(self, timeout: float = 60.0) -> list[float]:
        out, err = self.process.communicate(timeout=timeout)
        if self.process.returncode != 0:
            raise RuntimeError(f"the measuring client failed: {err.strip()[-300:]}")
        return json.loads(out)

    def result_error(self) -> str:
        self.process.kill()
        return self.process.communicate()[1].strip()[-300:]


def _rate(times: list[float]) -> tuple[float, float]:
    """Updates per second and the largest gap [ms] over a list of arrival times."""
    if len(times) < 2:
        return 0.0, float("inf")
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    return (len(times) - 1) / (times[-1] - times[0]), 1e3 * max(gaps)


def console_figures(rows: list, Row, replays: int = 3, latencies: int = 15) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        console = build_console(SessionStore(tmp), "bench", port=0)
        freeze_startup_objects()  # as `serve` does
        try:
            console.demonstrate.scripted_demonstrations()
            if not console.preview.wait_idle(20):
                raise RuntimeError("the first preview took over 20 s")
            _replays(console, rows, Row, replays)
            _learning_during_replays(console, rows, Row)
            _drags(console, rows, Row)
            _latency(console, rows, Row, latencies)
        finally:
            console.close()
            console.server.stop()


def _replays(console, rows, Row, n: int) -> None:
    rates, gaps, lags, stalls = [], [], [], 0
    for _ in range(n):
        client = Client(console, "watch", MOVING_NODE, "7.5")
        console.replay.play_assisted()  # x1: the 7 s assistance phase in real time
        if not console.loop.wait_idle(30):
            raise RuntimeError("a replay did not end within 30 s")
        rate, gap = _rate(client.result())
        rates.append(rate)
        gaps.append(gap)
        lags.append(1e3 * console.loop.stats.max_lag_s)
        stalls += console.loop.stats.stalls
    rows.append(Row("console: scene updates received during a replay", "1/s", rates,
                    target=">= 30", met=statistics.median(rates) >= 30))  # fmt: skip
    rows.append(Row("  largest gap between two updates", "ms", gaps))
    rows.append(Row("  real-time loop: largest lag behind the wall clock", "ms", lags,
                    target="no stall", met=stalls == 0))  # fmt: skip


def _learning_during_replays(console, rows, Row, n: int = 3) -> None:
    """The loop's largest lag during an x1 replay while the model is re-learnt again and again
    on the job thread: with EM limited to one BLAS thread (as the console runs it) and, for
    comparison, with BLAS free to use every core (as before the limit)."""
    import contextlib

    from app.learn import model as learn_model

    real = learn_model.threadpool_limits
    unlimited = lambda *a, **k: contextlib.nullcontext()  # noqa: E731
    for label, limit in (("one BLAS thread (now)", real),
                         ("BLAS threads unlimited (before)", unlimited)):  # fmt: skip
        lags, fits, stalls = [], [], 0
        learn_model.threadpool_limits = limit
        try:
            for _ in range(n):
                console.replay.play_assisted()
                count = 0
                while console.loop.running:
                    console.state.learn()  # waits for the fit and its application
                    count += 1
                if not console.loop.wait_idle(30):
                    raise RuntimeError("a replay did not end within 30 s")
                lags.append(1e3 * console.loop.stats.max_lag_s)
                stalls += console.loop.stats.stalls
                fits.append(count)
        finally:
            learn_model.threadpool_limits = real
        rows.append(Row(f"  real-time loop: largest lag while learning, {label}", "ms", lags,
                        peer=f"{statistics.median(fits):.0f} fits per replay",
                        target="no stall", met=stalls == 0))  # fmt: skip


def _drags(console, rows, Row, seconds: float = 3.0) -> None:
    field = console.state.scenario.field
    console.demonstrate.start_trial()
    (ax, ay), (bx, by) = field.box_a.center, field.box_b.center
    name = console.scene.hand_control.name
    args = (name, *(str(v) for v in (ax, ay, bx, by, HAND_HEIGHT, seconds)), MOVING_NODE)
    client = Client(console, "drag", *args)
    rate, gap = _rate(client.result())
    stats = console.loop.stats
    console.demonstrate.cancel_trial()
    rows.append(Row("console: scene updates received while dragging", "1/s", [rate],
                    target=">= 30", met=rate >= 30))  # fmt: skip
    rows.append(Row("  largest gap between two updates", "ms", [gap]))
    rows.append(Row("  real-time loop: largest lag behind the wall clock", "ms",
                    [1e3 * stats.max_lag_s], target="no stall", met=stats.stalls == 0))  # fmt: skip


def _latency(console, rows, Row, n: int) -> None:
    uuid = console.gains.sliders["tangential", "k"]._impl.uuid
    out = Client(console, "latency", uuid, PREVIEW_NODE, str(n)).result()
    rows.append(Row("console: gain slider -> new preview at the client", "ms", out,
                    target="<= 150", met=statistics.median(out) <= 150))  # fmt: skip
