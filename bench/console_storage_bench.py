"""The console on a session of 300 recordings (``make bench-storage``, after storage_bench.py).

The console runs in a process of its own (as ``python -m app serve`` does, recordings released
to their files once saved), a measuring websocket client in another (bench/console_client.py,
as a browser tab). Measured, with the targets of the long-session issue:

- opening the session to a usable console (the console built, its panels drawn) <= 1 s, and
  the console process's RSS then <= 300 MB;
- *Play* usable again after a run ends (from the loop leaving the run to the button enabled)
  <= 0.3 s;
- the samples CSV (zip) downloaded to the client while assisted runs play: the console's peak
  RSS meanwhile <= 400 MB, and scene updates at the client during the runs >= 45/s. The CSV is
  written by a process of its own (``python -m app export --samples``); its peak RSS is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from storage_bench import grown

CLIENT = Path(__file__).resolve().parent / "console_client.py"
MOVING_NODE = "/master/knob"
TARGETS = {"open": 1.0, "rss": 300.0, "usable": 0.3, "csv_rss": 400.0, "rate": 45.0}


def _mb(field: str) -> float:
    status = Path("/proc/self/status").read_text()
    return int(status.split(f"{field}:")[1].split()[0]) / 1024


def _reset_peak() -> None:
    Path("/proc/self/clear_refs").write_text("5")  # VmHWM := VmRSS (Linux)


# --- the console's process ---------------------------------------------------------------------
def serve(directory: str) -> None:
    """Open the session, then answer the parent's commands on stdin with one JSON line each."""
    from app.console.server import build_console, freeze_startup_objects
    from app.store import SessionStore

    t = time.perf_counter()
    console = build_console(SessionStore(directory, release=True), "bench", port=0)
    opened = time.perf_counter() - t
    freeze_startup_objects()
    print(json.dumps({"url": console.url, "open": opened, "rss": _mb("VmRSS")}),
          flush=True)  # fmt: skip
    try:
        for line in sys.stdin:
            command = line.split()
            if command[0] == "play":
                usable = [_play_usable(console) for _ in range(int(command[1]))]
                print(json.dumps({"usable": usable}), flush=True)
            elif command[0] == "csv":
                print(json.dumps(_csv_during_runs(console)), flush=True)
            elif command[0] == "runs":
                print(json.dumps({"windows": _runs(console, int(command[1]))}), flush=True)
            elif command[0] == "quit":
                break
    finally:
        console.close()
        console.server.stop()


def _play_usable(console) -> float:
    """Seconds from the loop leaving an assisted run (x4) to Play enabled again."""
    from app.console.loop import LoopState

    loop, play = console.loop, console.replay.play_button
    console.replay.speed.value = "×4"
    console.replay.play_assisted()
    while loop.state is LoopState.RUNNING:
        time.sleep(0.0005)
    ended = time.perf_counter()
    while play.disabled or loop.running:
        time.sleep(0.0005)
    usable = time.perf_counter() - ended
    loop.wait_idle(30)
    return usable


def _runs(console, n: int) -> list[tuple[float, float]]:
    """n assisted runs at x1, one after another: their start and end times."""
    console.replay.speed.value = "×1"
    windows = []
    for _ in range(n):
        console.replay.play_assisted()
        start = time.perf_counter()
        console.loop.wait_idle(60)
        windows.append((start, time.perf_counter()))
    return windows


def _csv_during_runs(console) -> dict:
    """Runs at x1, one after another, while the samples CSV goes to the first client."""
    console.replay.speed.value = "×1"
    client = next(iter(console.server.get_clients().values()))
    _reset_peak()
    done, error = threading.Event(), []

    def export() -> None:
        try:
            console.sessions.export_csv(client)
        except Exception as e:  # reported to the parent
            error.append(repr(e))
        finally:
            done.set()

    t0 = time.perf_counter()
    threading.Thread(target=export, daemon=True).start()
    windows = []
    while not done.is_set():
        console.replay.play_assisted()
        start = time.perf_counter()
        console.loop.wait_idle(60)
        windows.append((start, time.perf_counter()))
    import resource

    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # the export's process
    return {"export_s": time.perf_counter() - t0, "peak": _mb("VmHWM"), "child": child,
            "windows": windows, "error": error}  # fmt: skip


# --- the parent ----------------------------------------------------------------------------------
def _watched(console: subprocess.Popen, url: str, command: str, until: list[str]) -> dict:
    """The console's answer to ``command`` while a client watches the scene; the arrival
    times of the scene updates are put under "arrivals"."""
    watcher = subprocess.Popen([sys.executable, str(CLIENT), url, "watch", MOVING_NODE,
                                *until], stdout=subprocess.PIPE, text=True)  # fmt: skip
    if watcher.stdout.readline().strip() != "ready":
        raise RuntimeError("the measuring client did not start")
    console.stdin.write(command)
    console.stdin.flush()
    answer = _answer(console)
    answer["arrivals"] = json.loads(watcher.communicate(timeout=200)[0])
    return answer


def _rates(answer: dict) -> tuple[list[float], list[float]]:
    """Scene updates per second and the largest gap [ms] in each run of ``answer``."""
    rates, gaps = [], []
    for start, end in answer["windows"]:
        inside = [t for t in answer["arrivals"] if start + 0.2 <= t <= end - 0.2]
        if len(inside) > 1:
            rates.append((len(inside) - 1) / (inside[-1] - inside[0]))
            gaps.append(1e3 * max(b - a for a, b in zip(inside, inside[1:], strict=False)))
    return rates, gaps


def _answer(console: subprocess.Popen) -> dict:
    """The console's next JSON answer (viser prints its banner on the same stdout)."""
    for line in console.stdout:
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"the console ended (exit code {console.wait()})")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--serve", metavar="DIR", help=argparse.SUPPRESS)
    parser.add_argument("--recordings", type=int, default=300)
    parser.add_argument("--plays", type=int, default=5, help="runs timed for Play usable again")
    args = parser.parse_args()
    if args.serve:
        serve(args.serve)
        return 0
    from app.config import Scenario
    from app.pipeline import run_demo
    from app.store import SessionStore

    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        SessionStore(tmp).save(grown(run_demo(Scenario(), seed=0, name="bench"), args.recordings))
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        console = subprocess.Popen([sys.executable, __file__, "--serve", tmp], env=env, text=True,
                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE)  # fmt: skip
        try:
            first = _answer(console)
            console.stdin.write(f"play {args.plays}\n")
            console.stdin.flush()
            usable = _answer(console)["usable"]
            alone = _watched(console, first["url"], "runs 3\n", ["30"])
            csv = _watched(console, first["url"], "csv\n", ["150", "--until-download"])
            console.stdin.write("quit\n")
            console.stdin.flush()
            console.wait(30)
        finally:
            if console.poll() is None:
                console.kill()
    if csv["error"]:
        raise RuntimeError(f"the export failed: {csv['error']}")
    rates, gaps = _rates(csv)
    alone_rates, alone_gaps = _rates(alone)
    rate = min(rates) if rates else 0.0
    checks = [
        ("open to a usable console", first["open"], TARGETS["open"], "s", True),
        ("console RSS after opening", first["rss"], TARGETS["rss"], "MB", True),
        ("Play usable again after a run (median)", statistics.median(usable), TARGETS["usable"],
         "s", True),
        ("CSV download during runs: console peak RSS", csv["peak"], TARGETS["csv_rss"], "MB", True),
        ("  scene updates per second during the runs (lowest run)", rate, TARGETS["rate"], "1/s",
         False),
    ]  # fmt: skip
    print(f"\nthe console with {args.recordings} recordings:")
    ok = True
    for label, value, target, unit, at_most in checks:
        met = value <= target if at_most else value >= target
        ok &= met
        sign = "<=" if at_most else ">="
        print(f"  {label}: {value:.3f} {unit} (target {sign} {target:g} {unit}) "
              f"{'yes' if met else 'NO'}")  # fmt: skip
    print(f"  the same runs without the download: lowest {min(alone_rates, default=0):.1f} "
          f"updates/s, largest gap {max(alone_gaps, default=float('nan')):.0f} ms")  # fmt: skip
    print(
        f"  the export's own process (python -m app export --samples): peak RSS "
        f"{csv['child']:.0f} MB"
    )
    print(f"  Play usable again, each run: {', '.join(f'{u * 1e3:.0f} ms' for u in usable)}")
    print(f"  CSV download: {csv['export_s']:.1f} s, during {len(csv['windows'])} runs; largest "
          f"gap between two scene updates {max(gaps, default=float('nan')):.0f} ms")  # fmt: skip
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
