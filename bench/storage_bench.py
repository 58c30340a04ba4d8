"""Storage figures of a growing session (``make bench-storage``): storing one more run, opening
it, the memory of a process holding it, and the CSV export, at 12 to 300 recordings.

The session is the default demo (baseline, 5 demonstrations, model, 6 runs) grown with copies of
its runs under new ids (each copy is a new file: its id is in its content). Targets at 300
recordings: one more run stored in <= 50 ms, opened in <= 1 s, RSS of a process holding the
opened session <= 300 MB, CSV export peak RSS <= 400 MB. The single file of the previous store
(the whole session re-encoded at every change) is measured alongside for the issue's table.
Figures move with the machine's other load: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from app.config import Scenario
from app.pipeline import run_demo
from app.session import replace
from app.storage.exchange import export_size
from app.storage.files import write_atomic
from app.store import SessionStore, parse_session

SIZES = (12, 50, 100, 200, 300)
TARGETS = {"save": 0.050, "load": 1.0, "rss": 300.0, "csv_rss": 400.0}

# VmHWM: the peak RSS of this process's own memory (ru_maxrss keeps the parent's across exec)
PEAK = "int(open('/proc/self/status').read().split('VmHWM:')[1].split()[0]) / 1024"
HOLD = """
import sys, time
from app.store import SessionStore
t = time.perf_counter()
session = SessionStore(sys.argv[1]).load(sys.argv[2])
opened = time.perf_counter() - t
rows = [(r.id, r.metrics.success, r.metrics.rms_dev_n) for _, r in session.recordings()]
print(opened, PEAK, len(rows))
""".replace("PEAK", PEAK)
CSV = """
import sys
from app.export import write_session_csv
from app.store import SessionStore
session = SessionStore(sys.argv[1]).load(sys.argv[2])
with open(sys.argv[3], "w", encoding="utf-8") as f:
    rows = write_session_csv(session, f)
print(rows, PEAK)
""".replace("PEAK", PEAK)


def grown(session, n: int):
    """The session with copies of its runs appended until it holds ``n`` recordings."""
    runs, next_id = list(session.runs), max(r.id for r in session.runs) + 1
    while len(session.recordings()) - len(session.runs) + len(runs) < n:
        source = session.runs[len(runs) % len(session.runs)]
        runs.append(source.model_copy(update={"id": next_id}))  # arrays shared, not copied
        next_id += 1
    return replace(session, runs=runs)


def child(code: str, *args: str) -> list[float]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         check=True, env=env)  # fmt: skip
    return [float(x) for x in out.stdout.split()]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="saves timed per size (median)")
    parser.add_argument("--old", action="store_true", help="time the single file up to 300 too")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    demo = run_demo(Scenario(), seed=0, name="bench")
    rows, ok = [], True
    with tempfile.TemporaryDirectory() as tmp:
        store = SessionStore(Path(tmp) / "sessions", release=True)  # as the console's
        for n in SIZES:
            session = grown(demo, n - 1)
            store.save(session)  # everything but the last run is stored already
            times = []
            for _ in range(args.repeat):
                more = grown(session, n)  # a new copy: a new Recording, as after a run
                t = time.perf_counter()
                store.save(more)
                times.append(time.perf_counter() - t)
                store.save(session)  # back to n - 1 (the run's file goes a save later)
            store.save(more)
            folder = store.folder("bench")
            size = sum(p.stat().st_size for p in folder.iterdir())
            opened, rss, _ = child(HOLD, str(store.directory), "bench")
            old_save = old_load = None
            if n <= 100 or args.old:  # the single file of the previous store, for the table
                text = more.model_dump_json()
                path = Path(tmp) / "old.json"
                t = time.perf_counter()
                write_atomic(path, more.model_dump_json())
                old_save = time.perf_counter() - t
                t = time.perf_counter()
                parse_session(text, "old")
                old_load = time.perf_counter() - t
                del text
            rows.append((n, size, export_size(more), statistics.median(times), opened, rss,
                         old_save, old_load))  # fmt: skip
        csv_path = Path(tmp) / "bench.csv"
        csv_rows, csv_rss = child(CSV, str(store.directory), "bench", str(csv_path))
        csv_size = csv_path.stat().st_size
    print("\n| recordings | folder | as one file | store one more run | open | RSS holding it "
          "| single file: save / load |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for n, size, one, save, opened, rss, old_save, old_load in rows:
        old = "" if old_save is None else f"{old_save * 1e3:.0f} ms / {old_load * 1e3:.0f} ms"
        print(f"| {n} | {size / 2**20:.1f} MiB | {one / 2**20:.1f} MiB | {save * 1e3:.1f} ms "
              f"| {opened * 1e3:.0f} ms | {rss:.0f} MB | {old} |")  # fmt: skip
    n, _, _, save, opened, rss, _, _ = rows[-1]
    checks = [("store one more run", save, TARGETS["save"], "s"),
              ("open", opened, TARGETS["load"], "s"), ("RSS holding it", rss, TARGETS["rss"], "MB"),
              ("CSV export peak RSS", csv_rss, TARGETS["csv_rss"], "MB")]  # fmt: skip
    print(f"\nat {n} recordings:")
    for label, value, target, unit in checks:
        met = value <= target
        ok &= met
        print(
            f"  {label}: {value:.3f} {unit} (target <= {target:g} {unit}) {'yes' if met else 'NO'}"
        )
    print(f"  CSV export: {int(csv_rows)} rows, {csv_size / 2**20:.0f} MiB")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
