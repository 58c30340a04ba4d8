"""Sweep throughput: cases per second on 1 and 2 loky workers, and the sweep's overhead over
calling ``run_case`` in a loop (``make bench-sweep``).

Targets: 2 workers >= 1.8x one worker; the sweep <= 10 % slower than the bare loop. The cases
are the example spec's random draws (default scenario, stiffness and tremor drawn), all six
Table 1 settings, one demo seed. On a shared machine the figures move with the others' load:
the load average is printed with them.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from joblib.externals.loky import get_reusable_executor
from threadpoolctl import threadpool_limits

from app.sweep.case import run_case
from app.sweep.engine import Backend
from app.sweep.run import run_sweep
from app.sweep.spec import make_cases, parse_spec

GAINS = ["T<N ST=1", "T<N ST=2", "T<N ST=3", "N<T SN=1", "N<T SN=2", "N<T SN=3"]


def spec(n: int) -> dict:
    """``n`` cases of the default spec shape (the docs' example, its random part)."""
    return {
        "random": {
            "n": n,
            "seed": 7,
            "uniform": {"child.stiffness": [[5, 150], [5, 150]], "child.tremor_hz": [3, 8]},
        },
        "gains": GAINS,
        "demo_seeds": [0],
    }


def _children_cpu() -> float:
    """User + system CPU time of this process's finished children [s]."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.iterdir())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=12, help="cases per measurement (default 12)")
    parser.add_argument("--repeat", type=int, default=2, help="repetitions, best kept (default 2)")
    args = parser.parse_args()
    sweep_spec, base = parse_spec(spec(args.cases))
    cases = make_cases(sweep_spec, base)
    print(
        f"{len(cases)} cases, {len(GAINS)} gains settings, 5 demonstrations each; "
        f"best of {args.repeat}"
    )
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")

    best = {"loop": math.inf, 1: math.inf, 2: math.inf, "warm": math.inf}  # wall times [s]
    cpu = {"loop": math.inf, 1: math.inf}  # this process's CPU time [s]
    cores = 0.0  # CPU seconds of the 2 workers per wall second: the cores the machine gave
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeat):  # the best of each: others' load only slows a run
            w0, c0 = time.perf_counter(), time.process_time()
            with threadpool_limits(limits=1):
                direct = [run_case(c) for c in cases]
            best["loop"] = min(best["loop"], time.perf_counter() - w0)
            cpu["loop"] = min(cpu["loop"], time.process_time() - c0)
            for workers in (1, 2):
                out = Path(tmp) / f"{rep}-{workers}"
                w0, c0, k0 = time.perf_counter(), time.process_time(), _children_cpu()
                result = run_sweep(
                    sweep_spec, base, cases, out, workers=workers, backend=Backend.LOKY,
                    stderr=open(os.devnull, "w"),  # noqa: SIM115 - no progress line here
                )  # fmt: skip
                wall = time.perf_counter() - w0
                assert len(result.rows) == sum(map(len, direct)), "rows lost"
                best[workers] = min(best[workers], wall)
                if workers == 1:
                    cpu[1] = min(cpu[1], time.process_time() - c0)
                else:  # stop loky's workers so that their CPU time is counted (and each
                    # repetition starts them again: the 2-worker time includes that)
                    get_reusable_executor().shutdown(wait=True)
                    cores = max(cores, (_children_cpu() - k0) / wall)
                    # the same with the workers started already (a long sweep's rate)
                    run_sweep(sweep_spec, base, cases[:2], Path(tmp) / f"{rep}-warm-up",
                              workers=2, backend=Backend.LOKY,
                              stderr=open(os.devnull, "w"))  # noqa: SIM115  # fmt: skip
                    w0 = time.perf_counter()
                    run_sweep(sweep_spec, base, cases, Path(tmp) / f"{rep}-warm", workers=2,
                              backend=Backend.LOKY,
                              stderr=open(os.devnull, "w"))  # noqa: SIM115  # fmt: skip
                    best["warm"] = min(best["warm"], time.perf_counter() - w0)
                    get_reusable_executor().shutdown(wait=True)
        size = _size(Path(tmp) / "0-1")
    rate = {k: len(cases) / t for k, t in best.items()}
    overhead, overhead_cpu = best[1] / best["loop"] - 1, cpu[1] / cpu["loop"] - 1
    speedup, warm = rate[2] / rate[1], rate["warm"] / rate[1]
    ok = {True: "yes", False: "NO"}
    print(f"run_case in a loop: {best['loop']:.2f} s, {rate['loop']:.3f} cases/s")
    print(f"sweep, 1 worker:    {best[1]:.2f} s, {rate[1]:.3f} cases/s")
    print(
        f"sweep, 2 workers:   {best[2]:.2f} s, {rate[2]:.3f} cases/s (loky, starting its workers)"
    )
    print(f"sweep, 2 workers:   {best['warm']:.2f} s, {rate['warm']:.3f} cases/s (loky, workers "
          "started already)")  # fmt: skip
    print(
        f"speed-up 2 vs 1 worker: {warm:.2f}x with the workers started (target >= 1.8x) "
        f"{ok[warm >= 1.8]}; {speedup:.2f}x counting their start for {len(cases)} cases"
    )
    print(f"  the 2 workers got {cores:.2f} cores' worth of CPU time (2.00 on an idle machine)")
    print(f"overhead over the loop: {overhead * 100:+.1f} % wall, {overhead_cpu * 100:+.1f} % CPU "
          f"(target <= 10 %) {ok[overhead <= 0.1]}")  # fmt: skip
    print(f"output folder: {size / 1e3:.0f} kB ({size / len(cases) / 1e3:.1f} kB per case)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
