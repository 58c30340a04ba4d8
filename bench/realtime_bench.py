"""The real-time loop's deadlines under load (``make bench-realtime``): the loop's own process
(free, and pinned to one CPU with everything else on the others) against the old in-thread
loop, in the same run.

For each loop the console runs in a process of its own (as ``python -m app serve`` does) on a
session grown to 300 recordings, with 3 tabs connected (websocket clients in processes of their
own, bench/console_client.py, decoding every scene update), and plays assisted runs at x1 one
after another while, at the same time, the model is re-learnt again and again (each learning
re-evaluates the trials and saves them into the 300-recording session: a save) and the samples
CSV is downloaded to a tab again and again. Each run's deadline figures are the loop's own
(``Recording.timing``: lateness of a period's start after it was due, on the monotonic clock).

Printed per loop: the runs' lateness p50 (median over runs), p99, p99.9 and max (the worst run),
periods more than 5 ms late and periods missed (summed), against the goals p99.9 <= 1 ms,
max <= 5 ms, none more than 5 ms late; and the hypervisor's steal time meanwhile (/proc/stat,
vmstat's st: time no priority inside the VM can win back). ``--write`` appends the table to
bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import contextlib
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


def cpu_times() -> list[int]:
    """The machine's CPU time counters (/proc/stat's first line: user ... steal) [ticks]."""
    with open("/proc/stat") as f:
        return [int(v) for v in f.readline().split()[1:9]]


def steal(before: list[int], after: list[int]) -> float:
    """The share of CPU time the hypervisor took away between two readings (vmstat's st)."""
    d = [b - a for a, b in zip(before, after, strict=True)]
    return d[7] / max(sum(d), 1)


def _family(pid: int) -> list[int]:
    """``pid`` and all its descendants."""
    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            parents.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(parents.get(p, []))
    return out


def _pin(pid: int, cpus: set[int]) -> None:
    """Every thread of process ``pid`` on ``cpus``."""
    for tid in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setaffinity(int(tid), cpus)


def pin(console: int, tabs: list[int]) -> str:
    """The loop's process (the console's SCHED_FIFO descendant) on the last CPU, the console,
    its other processes and the tabs on the others; what was done."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return "not pinned (one CPU)"
    loop_cpu, rest = {cpus[-1]}, set(cpus[:-1])
    family = _family(console)
    loops = [p for p in family if _fifo(p)]
    for p in family + tabs:
        _pin(p, loop_cpu if p in loops else rest)
    others = len(family) + len(tabs) - len(loops)
    return f"loop process(es) {loops} on CPU {cpus[-1]}, {others} others on {sorted(rest)}"


def _fifo(pid: int) -> bool:
    try:
        return os.sched_getscheduler(pid) == os.SCHED_FIFO
    except OSError:
        return False


def measure(directory: str, loop: str, runs: int, seconds: float) -> dict:
    pinned = loop == "pinned"
    loop = "process" if pinned else loop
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
        how = pin(console.pid, [t.pid for t in tabs]) if pinned else "not pinned"
        before = cpu_times()
        console.stdin.write("go\n")
        console.stdin.flush()
        answer = _answer(console)
        answer["steal"] = steal(before, cpu_times())
        answer["pinned"] = how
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
        "steal": answer["steal"],
        "pinned": answer["pinned"],
    }


def table(rows: dict[str, dict]) -> str:
    lines = [
        "| loop | runs (periods) | p50 | p99 | p99.9 | max | > 5 ms late | missed | "
        "learnt / CSVs meanwhile | steal | goals met |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for loop, s in rows.items():
        met = s["p999"] <= GOALS["p999"] and s["max"] <= GOALS["max"] and s["late"] == 0
        lines.append(
            f"| {loop} | {s['runs']} ({s['periods']}) | {s['p50'] * 1e3:.3f} ms | "
            f"{s['p99'] * 1e3:.3f} ms | {s['p999'] * 1e3:.3f} ms | {s['max'] * 1e3:.2f} ms | "
            f"{s['late']} | {s['missed']} | {s['learnt']} / {s['csv']} | "
            f"{s['steal'] * 100:.1f} % | {'yes' if met else 'no'} |"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--serve", metavar="DIR", help=argparse.SUPPRESS)
    parser.add_argument("--loop", default="process", help=argparse.SUPPRESS)
    parser.add_argument("--runs", type=int, default=3, help="assisted runs at x1 per loop")
    parser.add_argument("--recordings", type=int, default=300)
    parser.add_argument("--write", action="store_true", help="append the table to RESULTS.md")
    parser.add_argument("--loops", default="process,pinned,thread",
                        help="which loops, in order: process (the loop's own process), pinned "
                        "(the same, on the last CPU, everything else on the others), thread "
                        "(the old in-thread loop, the baseline)")  # fmt: skip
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
        for loop in args.loops.split(","):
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
