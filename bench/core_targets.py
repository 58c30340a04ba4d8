"""Figures for the headless core's speed and size targets (issue 2), printed as a table.

    .venv/bin/python bench/core_targets.py [--repeat N]

Medians and spreads over N repetitions on this machine. (The peer comparison with the gmr
package and the console figures belong to `make bench`, which builds on this.)
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
import timeit

from app.assist.controller import TNAssistController
from app.assist.presets import table1
from app.assist.reference import ReferenceTrajectory
from app.config import Scenario
from app.pipeline import record_scripted_trial, run_demo
from app.records import learn, model_record, to_recording
from app.sim.world import World
from app.store import SessionStore, read_session


def _stats(values: list[float]) -> tuple[float, float, float]:
    return statistics.median(values), min(values), max(values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    n = parser.parse_args().repeat
    sc = Scenario()
    trials = [to_recording(sc, record_scripted_trial(sc, 0, i), i) for i in range(5)]
    rows: list[tuple[str, str, tuple[float, float, float], str]] = []

    def timed(fn, repeat=n):
        out = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
        return out

    def fit():
        model = learn(sc, trials)
        ReferenceTrajectory(model, sc.control.heading_speed).table(sc.control.dt)
        model_record(model, range(5))

    rows.append(
        (
            "learning: 5 demos -> model, 1 kHz table, tube",
            "ms",
            _stats([1e3 * v for v in timed(fit)]),
            "<= 100",
        )
    )
    model = learn(sc, trials)
    table = ReferenceTrajectory(model, sc.control.heading_speed).table(sc.control.dt)
    count = 200_000
    query = [
        1e6 * v / count for v in timeit.repeat(lambda: table.row(3000), number=count, repeat=n)
    ]
    rows.append(("GMR query in the loop (table row)", "us", _stats(query), "<= 2"))
    ctl = TNAssistController(table, table1("T<N", 2))
    ctl.reset(*sc.field.box_a.center)
    step = [
        1e6 * v / count
        for v in timeit.repeat(lambda: ctl.step(3000, 1.0, 2.0), number=count, repeat=n)
    ]
    rows.append(("controller step (query + T-N impedance)", "us", _stats(step), ""))

    sc10 = sc.model_copy(update={"trial": sc.trial.model_copy(update={"time_limit": 10.0})})
    world = World(sc10)

    def assisted_loop():
        world.reset("assisted", controller=TNAssistController(table, table1("T<N", 1)))
        while not world.done:
            world.step()

    per_step = [1e6 * v / 10_000 for v in timed(assisted_loop)]
    rows.append(
        ("assisted step at 1 kHz (10 s run, failing: full length)", "us", _stats(per_step), "<= 10")
    )
    rows.append(
        (
            "real-time factor of the assisted loop",
            "x",
            _stats([sc.control.dt * 1e6 / v for v in per_step]),
            "",
        )
    )

    def demonstration():
        record_scripted_trial(sc, 0, 0, world)

    demo_steps = len(record_scripted_trial(sc, 0, 0, world).t)
    rows.append(
        (
            "demonstration step (scripted therapist)",
            "us",
            _stats([1e6 * v / demo_steps for v in timed(demonstration)]),
            "",
        )
    )

    session = run_demo(sc, seed=0, name="bench")
    with tempfile.TemporaryDirectory() as tmp:
        store = SessionStore(tmp)
        saves = timed(lambda: store.save(session))
        path = store.path("bench")
        loads = timed(lambda: read_session(path))
        size = os.path.getsize(path) / 1e6
    rows.append(("session save (default demo)", "ms", _stats([1e3 * v for v in saves]), ""))
    rows.append(("session load + validate", "ms", _stats([1e3 * v for v in loads]), ""))
    rows.append(
        (
            "session save + load",
            "ms",
            _stats([1e3 * (a + b) for a, b in zip(saves, loads, strict=True)]),
            "<= 500",
        )
    )
    rows.append(("session file size", "MB", (size, size, size), "<= 10"))

    print(f"{'figure':<58} {'unit':>4} {'median':>10} {'min':>10} {'max':>10} {'target':>8}")
    for name, unit, (med, lo, hi), target in rows:
        print(f"{name:<58} {unit:>4} {med:>10.3f} {lo:>10.3f} {hi:>10.3f} {target:>8}")


if __name__ == "__main__":
    main()
