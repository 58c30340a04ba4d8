"""Sweep throughput: cases per second on 1 and 2 loky workers, and the sweep's overhead over
calling ``run_case`` in a loop (``make bench-sweep``).

Targets: 2 workers >= 1.8x one worker; the sweep <= 10 % slower than the bare loop. The cases
are the example spec's random draws (default scenario, stiffness and tremor drawn), all six
Table 1 settings, one demo seed. On a shared machine the figures move with the others' load:
the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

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

    t_direct, times = float("inf"), {1: float("inf"), 2: float("inf")}
    cold: dict[int, float] = {}
    for _ in range(args.repeat):  # the best of each: the others' load only ever slows a run
        t0 = time.perf_counter()
        with threadpool_limits(limits=1):
            direct = [run_case(c) for c in cases]
        t_direct = min(t_direct, time.perf_counter() - t0)
        with tempfile.TemporaryDirectory() as tmp:
            for workers in (1, 2):
                out = Path(tmp) / f"w{workers}"
                t0 = time.perf_counter()
                result = run_sweep(
                    sweep_spec, base, cases, out, workers=workers, backend=Backend.LOKY,
                    stderr=open(os.devnull, "w"),  # noqa: SIM115 - no progress line here
                )  # fmt: skip
                elapsed = time.perf_counter() - t0
                cold.setdefault(workers, elapsed)  # the first 2-worker run starts loky's workers
                times[workers] = min(times[workers], elapsed)
                assert len(result.rows) == sum(map(len, direct)), "rows lost"
            size = _size(Path(tmp) / "w1")
    rate = {w: len(cases) / t for w, t in times.items()}
    overhead = times[1] / t_direct - 1
    speedup = rate[2] / rate[1]
    print(f"run_case in a loop: {t_direct:.2f} s, {len(cases) / t_direct:.3f} cases/s")
    print(f"sweep, 1 worker:    {times[1]:.2f} s, {rate[1]:.3f} cases/s")
    print(
        f"sweep, 2 workers:   {times[2]:.2f} s, {rate[2]:.3f} cases/s (loky; the first run, "
        f"which started the workers: {cold[2]:.2f} s)"
    )
    ok = {True: "yes", False: "NO"}
    print(f"speed-up 2 vs 1 worker: {speedup:.2f}x (target >= 1.8x) {ok[speedup >= 1.8]}")
    print(f"overhead over the loop: {overhead * 100:+.1f} % (target <= 10 %) {ok[overhead <= 0.1]}")
    print(f"output folder: {size / 1e3:.0f} kB ({size / len(cases) / 1e3:.1f} kB per case)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
