"""The batch simulator's figures (``make bench-batch``, part of ``make bench``), each beside the
reference engine's measured in the same run:

1. one assisted step per run at 1,000 runs in a batch (compiled and numpy), and the reference
   ``World.step`` of one run, warm, its set-up outside the clock (target: <= 0.2 µs per run);
2. *Suggest gains* over the 441-setting map, median of ``--repeat`` (target: <= 1 s), its
   parts, the picture drawn after it, and the first Suggest in a fresh process with and
   without the console's warm-up of the kernel;
3. ``--cases`` cases of the default method (baseline, 5 demonstrations, learning, the six
   Table 1 runs) swept with 2 loky workers on either engine side by side, with their ratio
   (target: 10,000 cases <= 10 min, i.e. >= 17 cases/s), and with ``--dask`` on a 2-worker
   Dask LocalCluster too (``--reference-cases``: fewer cases for the slower reference engine);
   ``--split`` adds the EM (vectorised against scikit-learn's) and where a block's time goes.

The machine's other load moves every figure: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import os
import pickle
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

from app.assist.presets import table1
from app.assist.reference import reference_for
from app.config import Scenario
from app.kinds import RecordingKind
from app.pipeline import make_controller, run_demo
from app.sim.batch import Engine
from app.sim.batch.assisted import AssistedBatch
from app.sim.batch.runs import target_table
from app.sim.world import World
from app.suggest import gain_map, grid_values, rule_gains
from app.suggest_map import map_rgb
from app.sweep.case import run_block
from app.sweep.engine import Backend
from app.sweep.run import run_sweep
from app.sweep.spec import make_cases, parse_spec

STEP_TARGET_US = 0.2
SUGGEST_TARGET_S = 1.0
CASES_TARGET = 10_000 / 600  # cases/s for 10,000 cases in 10 minutes
GAINS = ["T<N ST=1", "T<N ST=2", "T<N ST=3", "N<T SN=1", "N<T SN=2", "N<T SN=3"]


def _load() -> str:
    return f"load average {os.getloadavg()[0]:.2f}"


def _reference_step_us(scenario: Scenario, model, gains, repeat: int) -> float:
    """µs per ``World.step`` of one assisted run, warm: the World, its controller and reset
    built outside the clock (best of ``repeat`` runs; a first run untimed warms the caches)."""
    best = math.inf
    for i in range(repeat + 1):
        world = World(scenario)
        reference = reference_for(model, scenario.control.heading_speed)
        controller = make_controller(reference, gains, scenario.assistance, world.dt)
        world.reset(RecordingKind.ASSISTED, controller=controller)
        step, n = world.step, world._n_max
        start = time.process_time()
        while world.k < n:
            step()
            if world.placed_at is not None and world._ready_to_stop():
                break
        seconds = time.process_time() - start
        if i:
            best = min(best, seconds / world.k * 1e6)
    return best


def step_figures(scenario: Scenario, model, n_runs: int, repeat: int) -> None:
    """µs per run and step: the batch at ``n_runs`` runs against one reference run, each the
    best of ``repeat`` (CPU time of this process, so the other jobs' share of the core is not
    counted; the set-up of the batch and of the World is outside the clock)."""
    ks = grid_values(scenario, 32)
    runs = [(scenario, target_table(scenario, model), rule_gains(kt, kn)) for kt in ks
            for kn in ks][:n_runs]  # fmt: skip
    batch = AssistedBatch(runs)
    batch.run(compiled=True)  # the kernel compiled (or loaded from numba's cache)
    rows = []
    for label, compiled, times in (("batch, compiled (numba)", True, repeat),
                                   ("batch, numpy", False, 1)):  # fmt: skip
        best = math.inf
        for _ in range(times):
            start = time.process_time()
            out = batch.run(compiled=compiled)
            best = min(best, time.process_time() - start)
        rows.append((label, best / sum(r.n_samples for r in out) * 1e6))
    ref = _reference_step_us(scenario, model, runs[0][2], min(repeat, 3))
    print(f"\n### Assisted step per run, {len(runs)} runs in a batch ({_load()})\n")
    print("| engine | µs per run and step | × reference | target |")
    print("|---|---|---|---|")
    for label, us in rows:
        print(f"| {label} | {us:.3f} | {ref / us:.0f}× | ≤ {STEP_TARGET_US} µs |")
    print(f"| reference World.step (one run, warm, set-up excluded) | {ref:.2f} | 1× | |")


def suggest_figures(scenario: Scenario, model, repeat: int) -> None:
    """Seconds of the 441-setting map (wall clock, as the therapist waits), split into its
    parts, and of its picture; then the first Suggest of a fresh process, with and without
    the console's warm-up."""
    current = table1("T<N", 2)
    gain_map(scenario, model, current)
    map_rgb(gain_map(scenario, model, current))  # matplotlib's fonts loaded
    times, draw, parts = [], [], []
    for _ in range(repeat):
        with _parts() as part:
            start = time.perf_counter()
            gmap = gain_map(scenario, model, current)
            times.append(time.perf_counter() - start)
        parts.append(part)
        start = time.perf_counter()
        map_rgb(gmap)
        draw.append(time.perf_counter() - start)
    med = statistics.median(times)
    print(f"\n### Suggest gains over {gmap.size} settings, {repeat} times ({_load()})\n")
    print("| what | median | max | target |")
    print("|---|---|---|---|")
    print(f"| the map's previews | {med:.2f} s | {max(times):.2f} s | ≤ {SUGGEST_TARGET_S:g} s |")
    for name in PARTS:
        got = [p[name] for p in parts]
        print(f"| … of which {name} | {statistics.median(got):.3f} s | {max(got):.3f} s | |")
    print(f"| its picture (matplotlib, Agg) | {statistics.median(draw):.2f} s | {max(draw):.2f} s "
          "| |")  # fmt: skip
    print(f"\n{int(gmap.reaches.sum())} of {gmap.size} reach B; pick: "
          f"{gmap.pick.name if gmap.pick else 'none'}")  # fmt: skip
    print("\nThe first Suggest (previews + picture) in a fresh process, and its second:\n")
    print("| numba's cache | console start | first Suggest | second |")
    print("|---|---|---|---|")
    for cache, warm in ((False, False), (False, True), (True, False), (True, True)):
        first, second = _fresh_suggest(warm, cache)
        where = "on disk" if cache else "empty (a fresh install)"
        how = "warm-up thread, done before the press" if warm else "no warm-up"
        print(f"| {where} | {how} | {first:.2f} s | {second:.2f} s |")


PARTS = ("settings and target table", "batch set-up", "stepping", "run ends (pymunk)")


@contextmanager
def _parts():
    """Seconds spent in each part of :func:`gain_map` (wrapping the functions it calls)."""
    import app.sim.batch.runs as runs_mod
    import app.suggest as suggest_mod

    spent = dict.fromkeys(PARTS, 0.0)
    wrapped = [(suggest_mod, "rule_gains", PARTS[0]), (runs_mod, "target_table", PARTS[0]),
               (AssistedBatch, "__init__", PARTS[1]), (AssistedBatch, "run", PARTS[2]),
               (runs_mod, "finish_token", PARTS[3])]  # fmt: skip
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in wrapped]

    def timed(f, part):
        def g(*args, **kwargs):
            start = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                spent[part] += time.perf_counter() - start

        return g

    for (owner, name, part), (_, _, f) in zip(wrapped, saved, strict=True):
        setattr(owner, name, timed(f, part))
    try:
        yield spent
    finally:
        for owner, name, f in saved:
            setattr(owner, name, f)


_FRESH = """
import pickle, sys, time
from app.assist.presets import table1
from app.config import Scenario
from app.suggest import suggest_gains
from app.suggest_map import map_rgb
from app.sim.batch.runs import start_warm_up
model = pickle.load(open(sys.argv[1], "rb"))
if sys.argv[2] == "1":
    start_warm_up().join()  # the console's start; the press comes after it
for _ in range(2):
    start = time.perf_counter()
    map_rgb(suggest_gains(Scenario(), model, table1("T<N", 2), grid=True).map)
    print(time.perf_counter() - start)
"""


def _fresh_suggest(warm: bool, cache: bool) -> tuple[float, float]:
    """Seconds of the first and second Suggest (previews and picture) in a new interpreter;
    without ``cache``, numba's cache is an empty folder (what a fresh install has)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "model.pkl")
        with open(path, "wb") as f:
            pickle.dump(_MODEL[0], f)
        env = os.environ | {"OPENBLAS_NUM_THREADS": "1"}
        if not cache:
            env["NUMBA_CACHE_DIR"] = os.path.join(tmp, "numba")
        out = subprocess.run([sys.executable, "-c", _FRESH, path, "1" if warm else "0"],
                             capture_output=True, text=True, env=env, check=True)  # fmt: skip
    first, second = (float(v) for v in out.stdout.split()[-2:])
    return first, second


_MODEL: list = []  # the bench's model, for the fresh processes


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


# where a block's time goes: label -> the functions (file suffix, name) whose cumulative time
# it is, in the order of a case; "learning" and "evaluation" overlap the phases that call them
SPLIT = {
    "baselines + demonstrations stepped (batch: recorded_runs)": [
        ("batch/runs.py", "recorded_runs")
    ],
    "learning + baseline and demonstrations evaluated (learn_records)": [
        ("app/pipeline.py", "learn_records")
    ],
    "  learning (data set D (5), checks, EM, tube)": [("app/evaluate.py", "learn")],
    "    EM (6)-(9)": [("learn/gmm.py", "fit")],
    "assisted runs: target tables + stepping (assisted_runs)": [("batch/runs.py", "assisted_runs")],
    "  target tables (GMR on the 1 kHz grid)": [("batch/runs.py", "target_table")],
    "assisted runs evaluated (add_run)": [("app/pipeline.py", "add_run")],
    "rows built": [("sweep/case.py", "_row"), ("sweep/case.py", "_metric_cells")],
    "in all recordings: movement metrics": [("app/metrics.py", "movement_metrics")],
    "in all recordings and tables: GMR (12)-(16)": [("learn/gmr.py", "gmr")],
}


def _split(stats: pstats.Stats) -> dict[str, float]:
    """Cumulative seconds of SPLIT's functions (a function called from itself counted once)."""
    out = dict.fromkeys(SPLIT, 0.0)
    for (path, _line, name), (_cc, _nc, _tt, cum, _callers) in stats.stats.items():
        for label, functions in SPLIT.items():
            if any(path.endswith(f) and name == n for f, n in functions):
                out[label] += cum
    return out


def block_split(n_cases: int = 8) -> None:
    """Where a block of ``n_cases`` cases' CPU time goes on the batch engine (cProfile timing
    this process's CPU time; its overhead inflates Python-heavy parts)."""
    spec, base = parse_spec(sweep_spec(n_cases + 2))
    cases = make_cases(spec, base)
    with threadpool_limits(limits=1):
        run_block(cases[:2], Engine.BATCH)  # imports, numba's kernel loaded
        profile = cProfile.Profile(time.process_time)  # CPU time: the machine's load aside
        start, cpu = time.perf_counter(), time.process_time()
        profile.enable()
        run_block(cases[2:], Engine.BATCH)
        profile.disable()
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    stats = pstats.Stats(profile)
    total = stats.total_tt
    print(f"\n### Where a block of {n_cases} cases goes, batch engine, one process ({_load()})\n")
    print(f"{wall:.2f} s wall, {cpu:.2f} s CPU ({cpu / n_cases:.3f} core-s per case) under the "
          "profiler\n")  # fmt: skip
    print("| part | seconds | share |")
    print("|---|---|---|")
    for label, seconds in _split(stats).items():
        print(f"| {label} | {seconds:.2f} | {seconds / total:.0%} |")


def em_figures() -> None:
    """The default model's EM: this package's vectorised EM against scikit-learn's."""
    from app.learn.dataset import common_time_base
    from app.learn.gmm import EM, TrajectoryGMM

    scenario = Scenario()
    with threadpool_limits(limits=1):
        session = run_demo(scenario, seed=0, name="bench")
        data = common_time_base([(r.t, r.master_xy) for r in session.trials],
                                scenario.learn.fit_rate_hz).data  # fmt: skip
        rows = {}
        for em in (EM.NUMPY, EM.SKLEARN):
            gmm = TrajectoryGMM(em=em)
            times = []
            for _ in range(7):
                start = time.process_time()
                gmm.fit(data)
                times.append(time.process_time() - start)
            rows[em] = (statistics.median(times), gmm.n_iter_)
    print(f"\n### EM of the default model, {len(data)} samples, K = 6 ({_load()})\n")
    print("| EM | ms (CPU, median of 7) | iterations | × scikit-learn |")
    print("|---|---|---|---|")
    for em, (seconds, n_iter) in rows.items():
        print(f"| {em} | {seconds * 1e3:.1f} | {n_iter} | {rows[EM.SKLEARN][0] / seconds:.1f}× |")


def _sweep_seconds(spec, base, cases, backend: Backend, engine: Engine) -> float:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run_sweep(spec, base, cases, out, workers=2, backend=backend, engine=engine,
                  stderr=io.StringIO())  # fmt: skip
        return time.perf_counter() - start


def sweep_figures(n_cases: int, dask: bool, n_reference: int | None = None) -> None:
    """Cases per second with 2 workers on either engine, side by side (and on Dask); the
    reference engine on the first ``n_reference`` cases (default all: it is ~6x slower)."""
    n_reference = n_cases if n_reference is None else min(n_reference, n_cases)
    spec, base = parse_spec(sweep_spec(n_cases))
    cases = make_cases(spec, base)
    backends = [Backend.LOKY] + ([Backend.DASK] if dask else [])
    load = _load()
    print(f"\n### {n_cases} cases of the default method, 2 workers ({load} at the start)\n")
    print(f"Each figure includes the workers' start-up; the reference engine ran "
          f"{n_reference} of the cases; 2 x s per case: a case's core-seconds when both "
          "cores are the workers' alone.\n")  # fmt: skip
    print(
        "| backend | batch: s | cases/s | 2 x s per case | 10,000 cases | reference: "
        "cases/s | 2 x s per case | batch × ref | target |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for backend in backends:
        batch = _sweep_seconds(spec, base, cases, backend, Engine.BATCH)
        ref = _sweep_seconds(spec, base, cases[:n_reference], backend, Engine.REFERENCE)
        b_rate, r_rate = n_cases / batch, n_reference / ref
        print(f"| {backend} | {batch:.1f} | {b_rate:.2f} | {2 * batch / n_cases:.3f} | "
              f"{10_000 / b_rate / 60:.1f} min | {r_rate:.2f} | {2 * ref / n_reference:.3f} | "
              f"{b_rate / r_rate:.2f}× | ≥ {CASES_TARGET:.1f} cases/s |")  # fmt: skip
    print(f"\n({_load()} at the end; target: 10,000 cases ≤ 10 min, i.e. ≥ "
          f"{CASES_TARGET:.1f} cases/s)")  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000, help="runs in the step batch")
    parser.add_argument("--repeat", type=int, default=5, help="Suggest gains repetitions")
    parser.add_argument("--cases", type=int, default=10_000, help="sweep cases per engine")
    parser.add_argument("--dask", action="store_true", help="the sweep on Dask as well")
    parser.add_argument("--reference-cases", type=int, help="cases on the reference engine "
                        "(default --cases)")  # fmt: skip
    parser.add_argument(
        "--split",
        action="store_true",
        help="the sweep part: also where a block's time goes, and the EM",
    )
    parser.add_argument("--skip", nargs="*", default=[], choices=["step", "suggest", "sweep"])
    args = parser.parse_args()
    scenario = Scenario()
    with threadpool_limits(limits=1):
        model = run_demo(scenario, seed=0, name="bench").model
        _MODEL.append(model)
        if "step" not in args.skip:
            step_figures(scenario, model, args.runs, args.repeat)
        if "suggest" not in args.skip:
            suggest_figures(scenario, model, args.repeat)
    if "sweep" not in args.skip:
        if args.split:
            em_figures()
            block_split()
        sweep_figures(args.cases, args.dask, args.reference_cases)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
