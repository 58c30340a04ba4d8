"""The live plots' figures: what one update of the run's plots costs the owner thread (the loop's
own count, ``LoopStats.live_s / live_updates``, and each call timed), how many updates a second
of wall clock a x1 assisted run gets, and how far the real-time loop fell behind the wall clock
with and without them. No client is connected (viser serialises the messages on its own
thread). Usage: ``OPENBLAS_NUM_THREADS=1 python bench/live_plots_bench.py [runs]``.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from app.console.server import build_console
from app.store import SessionStore


def main(runs: int = 3) -> None:
    folder = Path(tempfile.mkdtemp())
    console = build_console(SessionStore(folder / "sessions", release=True), "bench", port=0)
    try:
        console.demonstrate.scripted_demonstrations()
        console.preview.wait_idle(30)
        loop, replay = console.loop, console.replay
        hook = loop.on_live
        calls: list[float] = []

        def timed(world, request) -> None:
            start = time.perf_counter()
            hook(world, request)
            calls.append(time.perf_counter() - start)

        rows = []
        for live in [True, False] * runs:
            loop.on_live = timed if live else None
            replay.speed.value = "×1"
            start = time.perf_counter()
            replay.play_assisted()
            loop.wait_idle(60)
            wall = time.perf_counter() - start
            s = loop.stats
            rows.append((live, wall, s.live_updates, s.live_s, s.max_lag_s, s.stalls))
        loop.on_live = hook
        with_live = [r for r in rows if r[0]]
        without = [r for r in rows if not r[0]]
        per_update = [r[3] / r[2] for r in with_live if r[2]]
        rate = [r[2] / r[1] for r in with_live]
        ms = sorted(1e3 * c for c in calls)
        print(f"live plot update, owner thread: median {statistics.median(ms):.2f} ms, "
              f"p95 {ms[int(0.95 * (len(ms) - 1))]:.2f} ms, max {ms[-1]:.2f} ms "
              f"({len(ms)} updates); loop's count per run "
              + ", ".join(f"{1e3 * v:.2f}" for v in per_update) + " ms")  # fmt: skip
        print("updates per second of wall clock (x1): " + ", ".join(f"{v:.1f}" for v in rate))
        for name, group in (("with live plots", with_live), ("without", without)):
            lags = ", ".join(f"{1e3 * r[4]:.1f}" for r in group)
            print(f"loop's largest lag {name}: {lags} ms; stalls {sum(r[5] for r in group)}")
        with open("/proc/loadavg") as f:
            print(f"load average: {f.read().split()[0]}")
    finally:
        console.close()
        console.server.stop()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
