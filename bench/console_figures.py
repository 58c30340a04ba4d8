"""The console's figures for `make bench`, measured at a raw websocket client (no browser).

- scene updates per second the client receives while a replay plays and while a therapist drags
  (drags sent by the client at 20 Hz), with the largest gap between two updates;
- how far the real-time loop fell behind the wall clock while the client was connected;
- the latency from a gain slider change sent by the client to the new preview path arriving
  back at the client.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from viser_client import RawClient, wait_until  # noqa: E402

from app.console.scene import HAND_HEIGHT  # noqa: E402
from app.console.server import build_console, freeze_startup_objects  # noqa: E402
from app.store import SessionStore  # noqa: E402

MOVING_NODE = "/master/knob"  # moved in every frame of a run
PREVIEW_NODE = "/model/preview"


def _update_times(client: RawClient, since: int, name: str) -> list[float]:
    """Arrival times of the websocket messages that carry an update of node ``name``."""
    return [t for t, msgs in client.frames[since:] if any(m.get("name") == name for m in msgs)]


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
        client = RawClient(console.server.get_port())
        try:
            if not wait_until(lambda: len(console.server.get_clients()) == 1, 10):
                raise RuntimeError("the websocket client did not connect within 10 s")
            console.demonstrate.scripted_demonstrations()
            if not console.preview.wait_idle(20):
                raise RuntimeError("the first preview took over 20 s")
            _replays(console, client, rows, Row, replays)
            _drags(console, client, rows, Row)
            _latency(console, client, rows, Row, latencies)
        finally:
            client.close()
            console.close()
            console.server.stop()


def _replays(console, client, rows, Row, n: int) -> None:
    rates, gaps, lags, stalls = [], [], [], 0
    for _ in range(n):
        since = len(client.frames)
        console.replay.play_assisted()  # x1: the 7 s assistance phase in real time
        if not console.loop.wait_idle(30):
            raise RuntimeError("a replay did not end within 30 s")
        time.sleep(0.1)
        rate, gap = _rate(_update_times(client, since, MOVING_NODE))
        rates.append(rate)
        gaps.append(gap)
        lags.append(1e3 * console.loop.stats.max_lag_s)
        stalls += console.loop.stats.stalls
    rows.append(Row("console: scene updates received during a replay", "1/s", rates,
                    target=">= 30", met=statistics.median(rates) >= 30))  # fmt: skip
    rows.append(Row("  largest gap between two updates", "ms", gaps))
    rows.append(Row("  real-time loop: largest lag behind the wall clock", "ms", lags,
                    target="no stall", met=stalls == 0))  # fmt: skip


def _drags(console, client, rows, Row, seconds: float = 3.0) -> None:
    field = console.state.scenario.field
    console.demonstrate.start_trial()
    since = len(client.frames)
    (ax, ay), (bx, by) = field.box_a.center, field.box_b.center
    n = int(seconds * 20)
    for i in range(1, n + 1):  # the browser sends a drag about every 50 ms
        u = i / n
        position = (ax + u * (bx - ax), ay + u * (by - ay), HAND_HEIGHT)
        client.send({"type": "TransformControlsUpdateMessage", "name": "/therapist/hand",
                     "wxyz": (1.0, 0.0, 0.0, 0.0), "owner": "", "position": position})  # fmt: skip
        time.sleep(0.05)
    rate, gap = _rate(_update_times(client, since, MOVING_NODE))
    stats = console.loop.stats
    console.demonstrate.cancel_trial()
    rows.append(Row("console: scene updates received while dragging", "1/s", [rate],
                    target=">= 30", met=rate >= 30))  # fmt: skip
    rows.append(Row("  largest gap between two updates", "ms", [gap]))
    rows.append(Row("  real-time loop: largest lag behind the wall clock", "ms",
                    [1e3 * stats.max_lag_s], target="no stall", met=stats.stalls == 0))  # fmt: skip


def _latency(console, client, rows, Row, n: int) -> None:
    slider = console.gains.sliders["tangential", "k"]
    uuid = slider._impl.uuid
    out = []
    for i in range(n):
        value = 400.0 + 20.0 * (i + 1)
        since = len(client.frames)
        sent = time.perf_counter()
        client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

        def arrived(since=since) -> bool:
            return bool(_update_times(client, since, PREVIEW_NODE))

        if not wait_until(arrived, 5.0, step=0.002):
            raise RuntimeError("no preview arrived within 5 s of a slider change")
        out.append(1e3 * (_update_times(client, since, PREVIEW_NODE)[0] - sent))
        console.preview.wait_idle(5)
        time.sleep(0.05)
    rows.append(Row("console: gain slider -> new preview at the client", "ms", out,
                    target="<= 150", met=statistics.median(out) <= 150))  # fmt: skip
