"""The real-time loop's deadlines under load (``make bench-realtime``): the loop's own process
against the old in-thread loop, in the same run.

For each loop the console runs in a process of its own (as ``python -m app serve`` does) on a
session grown to 300 recordings, with 3 tabs connected (websocket clients in processes of their
own, bench/console_client.py, decoding every scene update), and plays assisted runs at x1 one
after another while, at the same time, the model is re-learnt again and again (each learning
re-evaluates the trials and saves them into the 300-recording session: a save) and the samples
CSV is downloaded to a tab again and again. Each run's deadline figures are the loop's own
(``Recording.timing``: lateness of a period's start after it was due, on the monotonic clock).

Printed per loop: the runs' lateness p50 (median over runs), p99, p99.9 and max (the worst run),
periods more than 5 ms late and periods missed (summed), against the goals p99.9 <= 1 ms,
max <= 5 ms, none more than 5 ms late. ``--write`` appends the table to bench/RESULTS.md.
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
from datetime import UTC, datetime
from pathlib import Path

from storage_bench import grown

HERE = Path(__file__).resolve().parent
CLIENT = HERE / "console_client.py"
RESULTS = HERE / "RESULTS.md"
GOALS = {"p999": 1e-3, "max": 5e-3}
TABS = 3


# --- the console's process -----------------------------------------------------------------------
def serve(directory: str, loop: str, runs: int) -> None:
    """The console on the session in ``directory`` with ``loop``; once the tabs are connected
    (a line on stdin), ``runs`` assisted runs at x1 under load; one JSON line of figures."""
    from app.console.server import build_console, freeze_startup_objects
    from app.store import SessionStore

    console = build_console(SessionStore(directory, release=True), "bench", port=0, loop=loop)
    freeze_startup_objects()
    print(json.dumps({"url": console.url}), flush=True)
    sys.stdin.readline()  # the tabs are connected
    try:
        print(json.dumps(_under_load(console, runs)), flush=True)
    finally:
        console.close()
        console.server.stop()


def _under_load(console, runs: int) -> dict:
    stop = threading.Event()
    counts = {"learnt": 0, "csv": 0, "errors": []}

    def learning() -> None:
        while not stop.is_set():
            try:
                console.state.learn()  # waits for the fit and its save to be handed on
                counts["learnt"] += 1
            except Exception as e:
                counts["errors"].append(f"learn: {e!r}")
                time.sleep(0.5)

    def exporting() -> None:
        while not stop.is_set():
            try:
                client = next(iter(console.server.get_clients().values()))
                console.sessions.export_csv(client)
                counts["csv"] += 1
            except Exception as e:
                counts["errors"].append(f"csv: {e!r}")
                time.sleep(0.5)

    workers = [threading.Thread(target=f, daemon=True) for f in (learning, exporting)]
    for w in workers:
        w.start()
    time.sleep(1.0)  # both under way
    console.replay.speed.value = "×1"
    figures = []
    for _ in range(runs):
        n = len(console.state.session.runs)
        console.replay.play_assisted()
        console.loop.wait_idle(120)
        stored = console.state.session.runs[n:]
        timing = stored[-1].timing if stored else console.loop.last_timing
        figures.append(timing.model_dump())
    stop.set()
    for w in workers:
        w.join(120)
    counts["errors"] = sorted(set(counts["errors"]))
    counts["tabs_left"] = len(console.server.get_clients())
    return {"runs": figures, **counts}


# --- the parent ----------------------------------------------------------------------------------
def _answer(proc: subprocess.Popen) -> dict:
    for line in proc.stdout:
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"the console ended (exit code {proc.wait()})")


def measure(directory: str, loop: str, runs: int, seconds: float) -> dict:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    console = subprocess.Popen(
        [sys.executable, __file__, "--serve", directory, "--loop", loop, "--runs", str(runs)],
        env=env, text=True, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
    )  # fmt: skip
    tabs = []
    try:
        url = _answer(console)["url"]
        for _ in range(TABS):  # each decodes every scene update, as a browser tab would
            tab = subprocess.Popen([sys.executable, str(CLIENT), url, "watch", "/master/knob",
                                    str(seconds)], stdout=subprocess.PIPE, text=True)  # fmt: skip
            if tab.stdout.readline().strip() != "ready":
                raise RuntimeError("a tab did not connect")
            tabs.append(tab)
        console.stdin.write("go\n")
        console.stdin.flush()
        answer = _answer(console)
        console.wait(60)
    finally:
        for p in (console, *tabs):
            if p.poll() is None:
                p.kill()
    return answer


def summary(answer: dict) -> dict:
    runs = answer["runs"]
    return {
        "runs": len(runs),
        "p50": statistics.median(r["p50"] for r in runs),
        "p99": max(r["p99"] for r in runs),
        "p999": max(r["p999"] for r in runs),
        "max": max(r["max"] for r in runs),
        "late": sum(r["late"] for r in runs),
        "missed": sum(r["missed"] for r in runs),
        "periods": sum(r["periods"] for r in runs),
        "learnt": answer["learnt"],
        "csv": answer["csv"],
        "errors": answer["errors"][:3],
        "tabs_left": answer["tabs_left"],
    }


def table(rows: dict[str, dict]) -> str:
    lines = [
        "| loop | runs (periods) | p50 | p99 | p99.9 | max | > 5 ms late | missed | "
        "learnt / CSVs meanwhile | goals met |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for loop, s in rows.items():
        met = s["p999"] <= GOALS["p999"] and s["max"] <= GOALS["max"] and s["late"] == 0
        lines.append(
            f"| {loop} | {s['runs']} ({s['periods']}) | {s['p50'] * 1e3:.3f} ms | "
            f"{s['p99'] * 1e3:.3f} ms | {s['p999'] * 1e3:.3f} ms | {s['max'] * 1e3:.2f} ms | "
            f"{s['late']} | {s['missed']} | {s['learnt']} / {s['csv']} | "
            f"{'yes' if met else 'no'} |"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--serve", metavar="DIR", help=argparse.SUPPRESS)
    parser.add_argument("--loop", default="process", help=argparse.SUPPRESS)
    parser.add_argument("--runs", type=int, default=3, help="assisted runs at x1 per loop")
    parser.add_argument("--recordings", type=int, default=300)
    parser.add_argument("--write", action="store_true", help="append the table to RESULTS.md")
    args = parser.parse_args()
    if args.serve:
        serve(args.serve, args.loop, args.runs)
        return 0
    from app.config import Scenario
    from app.pipeline import run_demo
    from app.store import SessionStore

    load = os.getloadavg()[0]
    print(f"load average before: {load:.2f} on {os.cpu_count()} CPUs")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        SessionStore(tmp).save(grown(run_demo(Scenario(), seed=0, name="bench"), args.recordings))
        seconds = 1200.0  # the tabs stay until the console is done (then they are ended)
        for loop in ("process", "thread"):
            rows[loop] = summary(measure(tmp, loop, args.runs, seconds))
            print(loop, json.dumps(rows[loop]), flush=True)
    after = os.getloadavg()[0]
    text = table(rows)
    print(text)
    print(f"load average after: {after:.2f}")
    if args.write:
        stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        with RESULTS.open("a", encoding="utf-8") as f:
            f.write(f"\n## Real-time loop under load, {stamp} (`make bench-realtime`)\n\n"
                    f"Load average {load:.2f} before, {after:.2f} after, on "
                    f"{os.cpu_count()} CPUs.\n\n{text}\n")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
