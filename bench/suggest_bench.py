"""*Suggest gains* latency (``make bench-suggest``): the current setting and the six Table 1
settings previewed for one child and model, and the pick, timed 10 times.

Two children: the default one (one of the seven settings runs to the 12 s limit) and a child
twice as stiff (four of them do: the slowest case). The current setting is the console's
default, T<N ST=2. Target: at most 2 s, median and max. ``--search`` times the suggestion
with the least-help search as well (``suggest_gains(..., search=True)``: the seven settings
and about five previews of the T<N family's scales; target 4 s). Figures move with the
machine's other load: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import time

from app.assist.presets import table1
from app.config import Scenario
from app.pipeline import add_trial, current_model, record_scripted_trial, relearn
from app.session import Session
from app.suggest import suggest_gains

TARGET_S = 2.0
TARGET_SEARCH_S = 4.0


def _child(stiffness: tuple[float, float] | None) -> Scenario:
    data = Scenario().model_dump()
    if stiffness is not None:
        data["child"]["stiffness"] = stiffness
    return Scenario.model_validate(data)


def measure(scenario: Scenario, repeat: int, search: bool = False) -> tuple[list[float], str, int]:
    """Seconds of ``repeat`` suggestions; the pick's name; how many settings reach B."""
    session = Session.new("bench", scenario)
    for i in range(scenario.n_demonstrations):
        session = add_trial(session, record_scripted_trial(scenario, 0, i), seed=0)
    model = current_model(relearn(session))
    current = table1("T<N", 2)
    times, suggestion = [], None
    for _ in range(repeat):
        gc.collect()
        start = time.perf_counter()
        suggestion = suggest_gains(scenario, model, current, search=search)
        times.append(time.perf_counter() - start)
    reaching = sum(c.reaches_b for c in suggestion.candidates)
    return times, suggestion.pick.name if suggestion.pick else "none", reaching


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--search", action="store_true", help="with the least-help search")
    args = parser.parse_args()
    target = TARGET_SEARCH_S if args.search else TARGET_S
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    print("| child | median | max | settings reaching B | pick | target | met |")
    print("|---|---|---|---|---|---|---|")
    for label, stiffness in (
        ("default (K 20, 22 N/m)", None),
        ("stiffer (K 40, 44 N/m)", (40.0, 44.0)),
    ):
        times, pick, reaching = measure(_child(stiffness), args.repeat, args.search)
        med, top = statistics.median(times), max(times)
        met = "yes" if top <= target else "no"
        n = 8 if args.search else 7
        print(f"| {label} | {med:.2f} s | {top:.2f} s | {reaching} of {n} | {pick} | "
              f"≤ {target:g} s | {met} |")  # fmt: skip
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
