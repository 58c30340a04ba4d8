"""The population report over sweep rows: series, runs needed, success rates, the slower
active children and paired comparisons, on rows whose answers are known."""

from __future__ import annotations

import pytest

from app.sweep.population import (
    compare,
    goal_lines,
    help_lower_when_it_worked,
    help_never_above_first,
    kept_pace,
    paired,
    report,
    runs_needed,
    series,
    slower_active,
)


def _row(case, phase, law=None, run=None, success=False, group="g", **extra):
    return {"case": case, "demo_seed": 0, "phase": phase, "gains": "T<N ST=1", "law": law,
            "run": run, "group": group, "success": success,
            "time_to_b_s": 5.0 + case if success else None, "n_learnt": 2,
            "rms_dev_n_m": 0.001 * (case + 1), "peak_f_child_n": 3.0 + case,
            "robot_work_share": 0.5, "time_against_child_s": 2.0 * (run or 1),
            "sparc": -2.0, "child.effort.strength": 0.0, "child.effort.pace": 6.0,
            "child.effort.delay": 0.2} | extra  # fmt: skip


def _rows():
    rows = []
    for case in range(4):  # case c succeeds from run c + 1 of the fading series (never if 3)
        rows.append(_row(case, "baseline"))
        rows.append(_row(case, "demonstration", success=True, time_to_b_s=5.0))
        rows.append(_row(case, "assisted", "paper", 1, success=case == 0))
        for run in range(1, 4):
            rows.append(_row(case, "assisted", "fading", run, success=run > case))
    return rows


def test_series_and_runs_needed():
    chains = series(_rows())
    assert [r["run"] for r in chains[2, 0, "T<N ST=1", "fading"]] == [1, 2, 3]
    assert [runs_needed(chains[c, 0, "T<N ST=1", "fading"]) for c in range(4)] == [1, 2, 3, None]


def test_compare_gives_the_rates_and_the_final_runs_medians():
    table = compare(_rows(), ["paper", "fading"])
    assert table["paper"]["children"] == 4 and table["paper"]["first run"] == 0.25
    assert table["fading"]["first run"] == 0.25 and table["fading"]["by last run"] == 0.75
    assert table["fading"]["runs needed"] == 2
    assert table["fading"]["time_to_b_s"] == pytest.approx(6.0)  # cases 0-2 succeed at the end
    assert table["fading"]["rms_dev_n_m"] == pytest.approx(0.0025)
    assert table["fading"]["time_against_child_s"] == 6.0  # the final (3rd) run


def test_not_learnt_children_are_left_out():
    rows = [r | {"n_learnt": 0} if r["case"] == 3 else r for r in _rows()]
    assert compare(rows, ["fading"])["fading"]["by last run"] == 1.0


def test_slower_active_children_and_paired_shares():
    rows = []
    for case, pace in ((0, 8.0), (1, 4.0), (2, 9.0)):
        active = {"child.effort.strength": 5.0, "child.effort.pace": pace}
        rows.append(_row(case, "baseline", **active))
        rows.append(_row(case, "demonstration", success=True, time_to_b_s=6.0, **active))
        rows.append(_row(case, "assisted", "paper", 1, True, peak_f_child_n=5.0, **active))
        lower = 4.0 if case == 0 else 6.0
        rows.append(_row(case, "assisted", "waiting", 1, True, peak_f_child_n=lower, **active))
    keep = slower_active(rows)
    chains = series(rows)
    assert [keep(chains[c, 0, "T<N ST=1", "paper"]) for c in range(3)] == [True, False, True]
    assert paired(rows, keep, "peak_f_child_n", "waiting", "paper") == 0.5
    text = report(rows, ["paper", "waiting"], {"paper": 1, "waiting": 1})
    assert "lower with `waiting` than with `paper` for 50.0 % of them" in text


def test_success_with_control_is_counted_beside_success():
    # the fading series of case c succeeds from run c + 1; its first success is flung (not
    # controlled) for case 1, so that child places with control only from run 3
    rows = []
    for r in _rows():
        flung = r["case"] == 1 and r["run"] == 2
        rows.append(r | {"controlled": bool(r["success"]) and not flung})
    table = compare(rows, ["paper", "fading"])
    fading = table["fading"]
    assert (fading["by last run"], fading["controlled by last run"]) == (0.75, 0.75)
    assert fading["controlled 1st run"] == 0.25  # case 0 only
    chains = series(rows)
    assert runs_needed(chains[1, 0, "T<N ST=1", "fading"], "controlled") == 3
    # a flung success in a first run: success 1st run 25 %, controlled 1st run 0 %
    flung_first = [r | {"controlled": False} if r["law"] == "paper" else r for r in rows]
    paper = compare(flung_first, ["paper"])["paper"]
    assert (paper["first run"], paper["controlled 1st run"]) == (0.25, 0.0)
    text = report(flung_first, ["paper"], {"paper": 1})
    head = text.splitlines()[2]
    assert "controlled 1st run" in head and "controlled by last run" in head
    assert "| 25.0 % | 25.0 % | 1.00 | 0.0 % | 0.0 % |" in text


def _goal_rows():
    """Case 0 succeeds from run 1 and its help falls; case 1 succeeds from run 1 but its help
    rises in run 2 (the error rule's fault); case 2 misses run 1, reaches B in run 2, with more
    force than the paper's run."""
    rows = []
    ks = {0: [200, 140, 98], 1: [200, 600, 420], 2: [200, 600, 420]}
    for case, k in ks.items():
        rows.append(_row(case, "baseline"))
        rows.append(_row(case, "demonstration", success=True, time_to_b_s=5.0))
        rows.append(_row(case, "assisted", "paper", 1, success=case < 2, peak_f_child_n=10.0))
        for run, k_t in enumerate(k, start=1):
            ok = case < 2 or run > 1
            rows.append(_row(case, "assisted", "fading", run, success=ok, k_t_n_per_m=k_t,
                             k_n_n_per_m=2 * k_t, time_to_b_s=8.0 - run if ok else None,
                             peak_f_child_n=9.0 if case < 2 else 12.0))  # fmt: skip
    return rows


def test_the_goals_of_help_as_needed_are_counted_per_child():
    lines = goal_lines(_goal_rows(), ["paper", "fading"])
    text = "\n".join(lines)
    assert "reach B by the last run: 100.0 % (3 of 3)" in text
    assert "at most run 1's: 50.0 % (1 of 2)" in text  # case 1's help rose
    assert "help lower by the last run: 50.0 % (1 of 2)" in text
    assert "at most the `paper` law's: 66.7 % (2 of 3)" in text  # case 2: 12 N against 10 N
    assert help_never_above_first([{"k_t_n_per_m": 2, "k_n_n_per_m": 2}] * 2)
    fast = [{"success": True, "time_to_b_s": 10.0}, {"success": True, "time_to_b_s": 7.9}]
    assert not kept_pace(fast) and kept_pace([fast[0], fast[0] | {"time_to_b_s": 8.0}])


def test_less_help_in_the_last_run_that_worked_and_the_cost_of_reaching_b():
    """In turn: run 3 works with k_N lower than run 1's, k_T as run 1's; the peak force is
    also set against the paper's for the children it left short of B, and against the child's
    own demonstrations."""
    chain = [{"success": True, "k_t_n_per_m": 200, "k_n_n_per_m": 400},
             {"success": False, "k_t_n_per_m": 140, "k_n_n_per_m": 280},
             {"success": True, "k_t_n_per_m": 200, "k_n_n_per_m": 280}]  # fmt: skip
    assert help_lower_when_it_worked(chain, both=False)
    assert not help_lower_when_it_worked(chain, both=True)
    assert not help_lower_when_it_worked(chain[:2], both=False)  # nothing worked after run 1
    rows = [r | {"peak_f_child_n": 12.0} if r["case"] == 2 and r["phase"] == "demonstration"
            else r for r in _goal_rows()]  # fmt: skip
    text = "\n".join(goal_lines(rows, ["paper", "fading"]))
    assert "law left short of B: 0.0 % (0 of 1)" in text  # case 2: 12 N against 10 N
    # cases 0 and 1: 9 N against their demonstrations' 3 and 4 N; case 2: 12 N against 12 N
    assert "what reaching B cost under the therapist's hands): 33.3 % (1 of 3)" in text
    assert "in k_T or k_N, neither higher: 50.0 % (1 of 2)" in text  # case 0 (98 < 200)
