"""The assistance laws compared over a population sweep's rows (``runs.csv``): per law and
group of children, the success rate, the runs needed, the rate of success with control (placed
slower than ``trial.placement_speed``, not flung), and the final run's time to B, RMS normal
deviation, peak child force, the robot's share of the work, the time it pushes against the
child and SPARC; and the issue's goals checked. ``python -m app.sweep.population DIR`` prints
the tables (Markdown) of the sweep in DIR (see docs/assistance.md).
"""

from __future__ import annotations

import statistics
import sys
from collections import defaultdict
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from app.sweep.case import METRIC_COLUMNS

Row = dict[str, Any]
PAPER = "paper"
WAITING = "waiting"
FADING = "fading"
PACE, DELAY = "child.effort.pace", "child.effort.delay"
STRENGTH = "child.effort.strength"
SUCCESS, TIME_TO_B = METRIC_COLUMNS["success"], METRIC_COLUMNS["time_to_b"]
CONTROLLED = METRIC_COLUMNS["controlled"]  # placed, and slower than trial.placement_speed
FINAL = {  # column: (header, scale) of the final run's medians
    METRIC_COLUMNS["time_to_b"]: ("time to B [s]", 1.0),
    METRIC_COLUMNS["rms_dev_n"]: ("RMS N [mm]", 1e3),
    METRIC_COLUMNS["peak_f_child"]: ("peak F_ch [N]", 1.0),
    METRIC_COLUMNS["robot_work_share"]: ("robot work share", 1.0),
    METRIC_COLUMNS["time_against_child"]: ("pushing against [s]", 1.0),
    METRIC_COLUMNS["sparc"]: ("SPARC", 1.0),
}


def series(rows: Iterable[Row]) -> dict[tuple, list[Row]]:
    """The assisted rows by (case, demo seed, gains, law), each list in run order."""
    out: dict[tuple, list[Row]] = defaultdict(list)
    for r in rows:
        if r["phase"] == "assisted":
            out[r["case"], r["demo_seed"], r["gains"], r["law"]].append(r)
    return {k: sorted(v, key=lambda r: r["run"] or 0) for k, v in out.items()}


def demo_time(rows: Iterable[Row]) -> dict[tuple, float]:
    """The mean time to B of the demonstrations that placed the token, by (case, demo seed)."""
    times: dict[tuple, list[float]] = defaultdict(list)
    for r in rows:
        if r["phase"] == "demonstration" and r[SUCCESS]:
            times[r["case"], r["demo_seed"]].append(r[TIME_TO_B])
    return {k: statistics.fmean(v) for k, v in times.items()}


def runs_needed(runs: list[Row], col: str = SUCCESS) -> int | None:
    """The 1-based run of the series' first success (or first true ``col``), or None."""
    return next((r["run"] for r in runs if r.get(col)), None)


def _median(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.median(kept) if kept else None


def law_summary(chains: list[list[Row]]) -> dict[str, Any]:
    """Success rates, runs needed and the final run's medians over the series ``chains``."""
    n = len(chains)
    needed = [runs_needed(c) for c in chains]
    final = [c[-1] for c in chains]
    out: dict[str, Any] = {
        "children": n,
        "first run": sum(bool(c[0][SUCCESS]) for c in chains) / n if n else None,
        "by last run": sum(k is not None for k in needed) / n if n else None,
        "runs needed": _median(None if k is None else float(k) for k in needed),
        "controlled 1st run": sum(bool(c[0].get(CONTROLLED)) for c in chains) / n if n else None,
        "controlled by last run": (
            sum(runs_needed(c, CONTROLLED) is not None for c in chains) / n if n else None
        ),
    }
    for col in FINAL:
        values = [r[col] for r in final if col != TIME_TO_B or r[SUCCESS]]
        out[col] = _median(values)
    return out


def eligible(chain: list[Row]) -> bool:
    """A child whose scripted demonstrations placed the token (a model was learnt)."""
    return bool(chain[0]["n_learnt"])


def compare(
    rows: list[Row], laws: list[str], keep: Callable[[list[Row]], bool] = eligible
) -> dict[str, dict[str, Any]]:
    """law -> :func:`law_summary` over the series that ``keep`` accepts."""
    chains = series(rows)
    return {
        law: law_summary([c for (_, _, _, name), c in chains.items() if name == law and keep(c)])
        for law in laws
    }


def _cell(v: Any, scale: float = 1.0, share: bool = False) -> str:
    if v is None:
        return "-"
    if share:
        return f"{100 * v:.1f} %"
    return f"{v * scale:.2f}" if isinstance(v, float) else str(v)


def markdown(table: dict[str, dict[str, Any]], n_runs: dict[str, int]) -> str:
    """One Markdown row per law."""
    head = ["law", "runs", "children", "success 1st run", "success by last run", "runs needed"]
    head += ["controlled 1st run", "controlled by last run"]  # success, not flung
    head += [h for h, _ in FINAL.values()]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for law, s in table.items():
        cells = [law, str(n_runs.get(law, 1)), str(s["children"]),
                 _cell(s["first run"], share=True), _cell(s["by last run"], share=True),
                 _cell(s["runs needed"]), _cell(s["controlled 1st run"], share=True),
                 _cell(s["controlled by last run"], share=True)]  # fmt: skip
        cells += [_cell(s[col], scale) for col, (_, scale) in FINAL.items()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def slower_active(rows: list[Row]) -> Callable[[list[Row]], bool]:
    """Accepts the series of active children (voluntary effort) whose own reach (delay + pace)
    ends later than their demonstrations did on average."""
    demo = demo_time(rows)
    params = {(r["case"], r["demo_seed"]): r for r in rows if r["phase"] == "baseline"}

    def keep(chain: list[Row]) -> bool:
        r = chain[0]
        key = (r["case"], r["demo_seed"])
        p = params.get(key, r)
        if not eligible(chain) or not p.get(STRENGTH) or key not in demo:
            return False
        return p[PACE] + p[DELAY] > demo[key]

    return keep


def paired(rows: list[Row], keep: Callable, col: str, law: str, against: str) -> float | None:
    """The share of the children ``keep`` accepts whose final run under ``law`` has a lower
    ``col`` than under ``against``."""
    chains = series(rows)
    by_child: dict[tuple, dict[str, Row]] = defaultdict(dict)
    for (case, seed, gains, name), chain in chains.items():
        if keep(chain):
            by_child[case, seed, gains][name] = chain[-1]
    pairs = [(c[law][col], c[against][col]) for c in by_child.values() if law in c and against in c
             and c[law][col] is not None and c[against][col] is not None]  # fmt: skip
    return sum(a < b for a, b in pairs) / len(pairs) if pairs else None


def report(rows: list[Row], laws: list[str], n_runs: dict[str, int]) -> str:
    """The Markdown tables and the goals of docs/assistance.md."""
    groups = sorted({r["group"] for r in rows if r["group"]})
    parts = ["### All children whose demonstrations placed the token", ""]
    parts += [markdown(compare(rows, laws), n_runs), ""]
    for g in groups:
        keep = lambda c, g=g: eligible(c) and c[0]["group"] == g  # noqa: E731
        parts += [f"### Group {g}", "", markdown(compare(rows, laws, keep), n_runs), ""]
    default = [c for (_, _, _, law), c in series(rows).items() if law == PAPER
               and c[0]["group"] is None]  # fmt: skip
    for chain in default:  # the grid case: the default scenario
        r = chain[0]
        shown = ", ".join(f"{h} {_cell(r[col], scale)}" for col, (h, scale) in FINAL.items())
        parts.append(f"- default child, `{PAPER}` law, {r['gains']}: success {r[SUCCESS]} "
                     f"(controlled {r.get(CONTROLLED)}), {shown}")  # fmt: skip
    slow = slower_active(rows)
    parts += ["", "### Active children slower than their demonstrations", ""]
    parts += [markdown(compare(rows, laws, slow), n_runs), ""]
    for col in (METRIC_COLUMNS["peak_f_child"], METRIC_COLUMNS["time_against_child"]):
        share = paired(rows, slow, col, WAITING, PAPER)
        parts.append(f"- {FINAL[col][0]}: lower with `{WAITING}` than with `{PAPER}` for "
                     f"{_cell(share, share=True)} of them")  # fmt: skip
    parts += ["", "### The goals of help as needed", "", *goal_lines(rows, laws)]
    return "\n".join(parts)


# --- help as needed (issue 20): the goals of the progressive rule and the following target ----
FADING_ERROR = "fading (error rule)"  # the only rule before, named in population_wide.json
K_T, K_N = "k_t_n_per_m", "k_n_n_per_m"
KEEP_PACE = 0.8  # slow active children keep their pace: time to B in run 5 >= 80 % of run 1's


def _share(flags: list[bool]) -> str:
    n = sum(flags)
    return f"{_cell(n / len(flags), share=True)} ({n} of {len(flags)})" if flags else "- (none)"


def _by_child(rows: list[Row], law: str, keep: Callable = eligible) -> dict[tuple, list[Row]]:
    return {(c, s, g): chain for (c, s, g, name), chain in series(rows).items()
            if name == law and keep(chain)}  # fmt: skip


def help_never_above_first(chain: list[Row]) -> bool:
    """Every later run's k_T and k_N at most run 1's."""
    first = chain[0]
    return all(r[K_T] <= first[K_T] and r[K_N] <= first[K_N] for r in chain[1:])


def help_lower_at_end(chain: list[Row]) -> bool:
    """The last run's k_T and k_N both below run 1's."""
    return chain[-1][K_T] < chain[0][K_T] and chain[-1][K_N] < chain[0][K_N]


def help_lower_when_it_worked(chain: list[Row], both: bool) -> bool:
    """The series' last run that placed the token had less help than run 1: k_T and k_N at
    most run 1's and below it in both (``both``) or in at least one."""
    worked = [r for r in chain[1:] if r[SUCCESS]]
    if not worked:
        return False
    last, first = worked[-1], chain[0]
    lower = [last[K] < first[K] for K in (K_T, K_N)]
    return help_never_above_first([first, last]) and (all(lower) if both else any(lower))


def demo_peak(rows: Iterable[Row]) -> dict[tuple, float]:
    """The largest peak child force of the demonstrations that placed the token, by (case,
    demo seed): what bringing this child to B cost under the therapist's hands [N]."""
    peaks: dict[tuple, list[float]] = defaultdict(list)
    force = METRIC_COLUMNS["peak_f_child"]
    for r in rows:
        if r["phase"] == "demonstration" and r[SUCCESS] and r[force] is not None:
            peaks[r["case"], r["demo_seed"]].append(r[force])
    return {k: max(v) for k, v in peaks.items()}


def kept_pace(chain: list[Row]) -> bool:
    """The last run's time to B at least KEEP_PACE of run 1's (run 1 succeeded); a last run
    that missed B is not a child pushed faster."""
    last = chain[-1]
    return not last[SUCCESS] or last[TIME_TO_B] >= KEEP_PACE * chain[0][TIME_TO_B]


def goal_lines(rows: list[Row], laws: list[str], fading: str = FADING) -> list[str]:
    """The goals of docs/assistance.md ("help as needed") over the laws the sweep ran."""
    if fading not in laws:
        return [f"- (no law named `{fading}`: no goals of the fading help)"]
    chains = _by_child(rows, fading)
    reached = [runs_needed(c) is not None for c in chains.values()]
    out = [f"- `{fading}`: reach B by the last run: {_share(reached)} (goal >= 95 %)"]
    first = [c for c in chains.values() if c[0][SUCCESS] and c[0][K_T] is not None]
    out.append("- placed the token in run 1, help in every later run at most run 1's: "
               + _share([help_never_above_first(c) for c in first]) + " (goal 100 %)")  # fmt: skip
    out.append("- placed the token in run 1, help lower by the last run: "
               + _share([help_lower_at_end(c) for c in first]) + " (goal >= 90 %)")  # fmt: skip
    for both, words in ((True, "in both k_T and k_N"), (False, "in k_T or k_N, neither higher")):
        out.append(f"  - the last run that placed the token with less help than run 1, {words}: "
                   + _share([help_lower_when_it_worked(c, both) for c in first]))  # fmt: skip
    paper = _by_child(rows, PAPER)
    force = METRIC_COLUMNS["peak_f_child"]
    pairs = [(chains[k][-1][force], paper[k][-1][force]) for k in chains if k in paper]
    out.append(f"- peak child force in the last run at most the `{PAPER}` law's: "
               + _share([a <= b for a, b in pairs]) + " (goal >= 90 %)")  # fmt: skip
    placed = [(chains[k][-1][force], paper[k][-1][force]) for k in chains
              if k in paper and paper[k][-1][SUCCESS]]  # fmt: skip
    out.append(f"  - of the children the `{PAPER}` law brought to B: "
               + _share([a <= b for a, b in placed]))  # fmt: skip
    short = [(chains[k][-1][force], paper[k][-1][force]) for k in chains
             if k in paper and not paper[k][-1][SUCCESS]]  # fmt: skip
    out.append(f"  - of the children the `{PAPER}` law left short of B: "
               + _share([a <= b for a, b in short]))  # fmt: skip
    demo = demo_peak(rows)
    costs = [(c[-1][force], demo[k[:2]]) for k, c in chains.items() if k[:2] in demo
             and c[-1][force] is not None]  # fmt: skip
    out.append("  - at most the child's largest peak force in the demonstrations that placed "
               "the token (what reaching B cost under the therapist's hands): "
               + _share([a <= b for a, b in costs]))  # fmt: skip
    work = METRIC_COLUMNS["robot_work_share"]
    if FADING_ERROR in laws:
        table = compare(rows, [fading, FADING_ERROR])
        a, b = table[fading][work], table[FADING_ERROR][work]
        out.append(f"- robot's share of the work, median of the last run: {_cell(a)} against "
                   f"{_cell(b)} for `{FADING_ERROR}` (goal: lower)")  # fmt: skip
    slow = slower_active(rows)
    paced = [c for c in _by_child(rows, fading, slow).values() if c[0][SUCCESS]]
    out.append(
        "- slower active children who placed the token in run 1, time to B in the last "
        f"run >= {KEEP_PACE:.0%} of run 1's: " + _share([kept_pace(c) for c in paced])
    )
    if WAITING in laws:
        against = METRIC_COLUMNS["time_against_child"]
        waiting, paper_slow = _by_child(rows, WAITING, slow), _by_child(rows, PAPER, slow)
        pairs = [(waiting[k][-1][against], paper_slow[k][-1][against]) for k in waiting
                 if k in paper_slow and waiting[k][-1][against] is not None
                 and paper_slow[k][-1][against] is not None]  # fmt: skip
        below, at_most = _share([a < b for a, b in pairs]), _share([a <= b for a, b in pairs])
        out.append(f"- slower active children, time pushing against them with `{WAITING}` "
                   f"below the `{PAPER}` law's: {below} (goal >= 80 %); at most it: "
                   f"{at_most}")  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the report of the sweep folder given."""
    import json

    from app.sweep.output import RUNS, SweepFolder
    from app.sweep.spec import SweepSpec, param_columns

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m app.sweep.population SWEEP_DIR", file=sys.stderr)
        return 1
    out = Path(argv[0])
    try:
        spec = SweepSpec.model_validate(json.loads((out / "spec.json").read_text()))
        from app.config import Scenario

        base = Scenario.model_validate_json((out / "scenario.json").read_text())
        rows = SweepFolder(out, spec, base, param_columns(spec, base)).read_rows()
    except (OSError, ValueError) as e:
        print(f"{out}: not a finished sweep folder ({e}); run python -m app sweep first, "
              f"it writes {RUNS}", file=sys.stderr)  # fmt: skip
        return 1
    print(report(rows, list(spec.laws), {k: v.runs for k, v in spec.laws.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
