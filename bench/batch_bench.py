"""The batch simulator's figures (``make bench-batch``, part of ``make bench``), each beside the
reference engine's measured in the same run:

1. one assisted step per run at 1,000 runs in a batch (compiled and numpy), and the reference
   World's step (target: <= 0.2 µs per run);
2. *Suggest gains* over the 441-setting map, median of ``--repeat`` (target: <= 1 s), and the
   picture drawn after it;
3. ``--cases`` cases of the default method (baseline, 5 demonstrations, learning, the six
   Table 1 runs) swept with 2 loky workers on either engine (target: 10,000 cases <= 10 min,
   i.e. >= 17 cases/s), and with ``--dask`` on a 2-worker Dask LocalCluster too.

The machine's other load moves every figure: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import io
import os
import statistics
import sys
import tempfile
import time

from threadpoolctl import threadpool_limits

from app.assist.presets import table1
from app.config import Scenario
from app.pipeline import record_assisted, run_demo
from app.sim.batch import Engine
from app.sim.batch.assisted import AssistedBatch
from app.sim.batch.runs import target_table
from app.suggest import gain_map, grid_values, rule_gains
from app.suggest_map import map_rgb
from app.sweep.engine import Backend
from app.sweep.run import run_sweep
from app.sweep.spec import make_cases, parse_spec

STEP_TARGET_US = 0.2
SUGGEST_TARGET_S = 1.0
CASES_TARGET = 10_000 / 600  # cases/s for 10,000 cases in 10 minutes
GAINS = ["T<N ST=1", "T<N ST=2", "T<N ST=3", "N<T SN=1", "N<T SN=2", "N<T SN=3"]


def _load() -> str:
    return f"load average {os.getloadavg()[0]:.2f}"


def step_figures(scenario: Scenario, model, n_runs: int) -> None:
    """µs per run and step: the batch at ``n_runs`` runs against one reference run."""
    ks = grid_values(scenario, 32)
    runs = [(scenario, target_table(scenario, model), rule_gains(kt, kn)) for kt in ks
            for kn in ks][:n_runs]  # fmt: skip
    batch = AssistedBatch(runs)
    batch.run(compiled=True)  # the kernel compiled (or loaded from numba's cache)
    rows = []
    for label, compiled in (("batch, compiled (numba)", True), ("batch, numpy", False)):
        start = time.perf_counter()
        out = batch.run(compiled=compiled)
        seconds = time.perf_counter() - start
        rows.append((label, seconds / sum(r.n_samples for r in out) * 1e6))
    start = time.perf_counter()
    rec = record_assisted(scenario, model, runs[0][2])
    ref = (time.perf_counter() - start) / len(rec.t) * 1e6
    print(f"\n### Assisted step per run, {len(runs)} runs in a batch ({_load()})\n")
    print("| engine | µs per run and step | × reference | target |")
    print("|---|---|---|---|")
    for label, us in rows:
        print(f"| {label} | {us:.3f} | {ref / us:.0f}× | ≤ {STEP_TARGET_US} µs |")
    print(f"| reference World (one run) | {ref:.2f} | 1× | |")


def suggest_figures(scenario: Scenario, model, repeat: int) -> None:
    """Seconds of the 441-setting map, and of its picture."""
    current = table1("T<N", 2)
    gain_map(scenario, model, current)
    times, draw = [], []
    for _ in range(repeat):
        start = time.perf_counter()
        gmap = gain_map(scenario, model, current)
        times.append(time.perf_counter() - start)
        start = time.perf_counter()
        map_rgb(gmap)
        draw.append(time.perf_counter() - start)
    med = statistics.median(times)
    print(f"\n### Suggest gains over {gmap.size} settings, {repeat} times ({_load()})\n")
    print("| what | median | max | target |")
    print("|---|---|---|---|")
    print(f"| the map's previews | {med:.2f} s | {max(times):.2f} s | ≤ {SUGGEST_TARGET_S:g} s |")
    print(f"| its picture (matplotlib) | {statistics.median(draw):.2f} s | {max(draw):.2f} s | |")
    print(f"\n{int(gmap.reaches.sum())} of {gmap.size} reach B; pick: "
          f"{gmap.pick.name if gmap.pick else 'none'}")  # fmt: skip


def sweep_spec(n: int) -> dict:
    """``n`` cases of the default method (the docs' example's random part)."""
    return {
        "random": {
            "n": n,
            "seed": 7,
            "uniform": {"child.stiffness": [[5, 150], [5, 150]], "child.tremor_hz": [3, 8]},
        },
        "gains": GAINS,
        "demo_seeds": [0],
    }


def sweep_figures(n_cases: int, dask: bool) -> None:
    """Cases per second with 2 workers on either engine (and on Dask)."""
    spec, base = parse_spec(sweep_spec(n_cases))
    cases = make_cases(spec, base)
    backends = [Backend.LOKY] + ([Backend.DASK] if dask else [])
    print(f"\n### {n_cases} cases of the default method, 2 workers ({_load()})\n")
    print("| backend | engine | seconds | cases/s | per case (core s) | 10,000 cases | × ref |")
    print("|---|---|---|---|---|---|---|")
    for backend in backends:
        rate = {}
        for engine in (Engine.REFERENCE, Engine.BATCH):
            with tempfile.TemporaryDirectory() as out:
                start = time.perf_counter()
                run_sweep(spec, base, cases, out, workers=2, backend=backend, engine=engine,
                          stderr=io.StringIO())  # fmt: skip
                seconds = time.perf_counter() - start
            rate[engine] = n_cases / seconds
            ratio = rate[engine] / rate[Engine.REFERENCE]
            print(f"| {backend} | {engine} | {seconds:.1f} | {rate[engine]:.2f} | "
                  f"{2 * seconds / n_cases:.3f} | {10_000 / rate[engine] / 60:.0f} min | "
                  f"{ratio:.2f}× |")  # fmt: skip
    print(f"\ntarget: ≥ {CASES_TARGET:.1f} cases/s (10,000 cases ≤ 10 min)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000, help="runs in the step batch")
    parser.add_argument("--repeat", type=int, default=5, help="Suggest gains repetitions")
    parser.add_argument("--cases", type=int, default=10_000, help="sweep cases per engine")
    parser.add_argument("--dask", action="store_true", help="the sweep on Dask as well")
    parser.add_argument("--skip", nargs="*", default=[], choices=["step", "suggest", "sweep"])
    args = parser.parse_args()
    scenario = Scenario()
    with threadpool_limits(limits=1):
        model = run_demo(scenario, seed=0, name="bench").model
        if "step" not in args.skip:
            step_figures(scenario, model, args.runs)
        if "suggest" not in args.skip:
            suggest_figures(scenario, model, args.repeat)
    if "sweep" not in args.skip:
        sweep_figures(args.cases, args.dask)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
