"""Every run's help where people look (issue 19, item 6): the console's run table and its
legend, the metrics CSV and the samples export name each run's gains and law, and where a
fading help came from; a series of fading help can hold after a miss and end on the last help
that worked."""

from __future__ import annotations

import csv
import io

import pytest

from app.assist.adapt import succeeded
from app.assist.presets import table1
from app.assist.run_help import faded_from, law_short
from app.config import Scenario
from app.config_assist import AfterMiss, FadeTurns, SeriesEnd
from app.console.panels.replay import TABLE_HEAD, law_keys, settings_legend, table_row
from app.export import COLUMNS as SAMPLE_COLUMNS
from app.export import session_csv
from app.metrics_table import COLUMNS, metrics_csv
from app.pipeline import record_series, starting_gains
from app.session import replace


def _fading(session, runs=(), **adapt):
    """``session`` with ``runs`` only, its law's help fading quickly (and ``adapt``)."""
    law = session.scenario.assistance.model_dump()
    law["adapt"].update(enabled=True, fade="quickly", **adapt)
    scenario = Scenario.model_validate({**session.scenario.model_dump(), "assistance": law})
    return replace(session, runs=list(runs), scenario=scenario)


@pytest.fixture(scope="module")
def series(demo_session):
    """The paper's Table 1 runs, then six runs of fading help from T<N ST=1 that choose to end
    on the last help that worked: the gentle start misses, the help rises, fades, misses…
    (both directions fading together, so that the sixth run misses)"""
    end = SeriesEnd.LAST_SUCCESS.value
    return record_series(_fading(demo_session, demo_session.runs, after_series=end,
                                 turns=FadeTurns.TOGETHER.value),
                         table1("T<N", 1), 6)  # fmt: skip


def _series_runs(session):
    return [r for r in session.runs if r.assistance.adapt.enabled]


def test_a_series_ends_on_the_last_help_that_worked(series):
    runs = _series_runs(series)
    limit = series.scenario.trial.time_limit
    worked = [succeeded(r.metrics, r.assistance.adapt, limit) for r in runs]
    assert any(worked) and not worked[-1]  # the scene: a success, and the last run missed
    last_ok = max(i for i, ok in enumerate(worked) if ok)
    assert starting_gains(series) == runs[last_ok].gains != runs[-1].gains
    # the default keeps today's behaviour: the last run's gains, whether they worked or not
    last = series.runs[-1]
    law = last.assistance.model_copy(update={"adapt": last.assistance.adapt.model_copy(
        update={"after_series": SeriesEnd.LAST})})  # fmt: skip
    plain = [*series.runs[:-1], replace(last, assistance=law)]
    assert starting_gains(replace(series, runs=plain)) == runs[-1].gains


def test_hold_keeps_the_level_after_a_miss(demo_session):
    held = record_series(_fading(demo_session, after_miss=AfterMiss.HOLD.value),
                         table1("T<N", 1), 2).runs  # fmt: skip
    assert not held[0].metrics.success  # the gentle setting misses with the paper's child
    assert held[1].gains == held[0].gains  # held, where the rule would have raised it
    raised = record_series(_fading(demo_session), table1("T<N", 1), 2).runs
    assert raised[1].gains.tangential.k > raised[0].gains.tangential.k


def _csv(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def test_the_metrics_csv_names_each_runs_gains_and_law(series):
    rows = _csv(metrics_csv(series))
    assert tuple(rows[0]) == COLUMNS and COLUMNS[-1] == "placement"
    help_columns = ("k_t_N_per_m", "k_n_N_per_m", "c_t_N_s_per_m", "c_n_N_s_per_m", "m_t_kg",
                    "m_n_kg", "target", "normal_stiffness", "adapt", "faded_from")  # fmt: skip
    for row in rows:
        if row["phase"] != "assisted":  # the baseline and the demonstrations: empty cells
            assert all(row[c] == "" for c in help_columns), row["phase"]
    runs = {str(r.id): r for r in series.runs}
    for row in (r for r in rows if r["phase"] == "assisted"):
        run = runs[row["id"]]
        g, law = run.gains, run.assistance
        for side, axis in (("tangential", "t"), ("normal", "n")):
            imp = getattr(g, side)
            assert float(row[f"k_{axis}_N_per_m"]) == imp.k  # all the digits
            assert float(row[f"c_{axis}_N_s_per_m"]) == imp.c
            assert float(row[f"m_{axis}_kg"]) == imp.m
        assert row["target"] == law.target.value == "time"
        assert row["normal_stiffness"] == law.normal_stiffness.value == "fixed"
        assert row["adapt"] == ("progressive" if law.adapt.enabled else "off")
        before = faded_from(series, run)
        assert row["faded_from"] == ("" if before is None else str(before.id))
    faded = [r for r in rows if r["faded_from"]]
    assert len(faded) == 5  # the series' runs after its first


def test_the_samples_export_carries_each_runs_gains_and_law(series):
    rows = _csv(session_csv(series))
    assert tuple(rows[0]) == SAMPLE_COLUMNS
    by_recording = {}
    for row in rows:
        key = (row["phase"], row["id"])
        cells = (row["k_t_N_per_m"], row["k_n_N_per_m"], row["target"], row["normal_stiffness"],
                 row["adapt"])  # fmt: skip
        assert by_recording.setdefault(key, cells) == cells  # the same in every row of a run
    runs = {str(r.id): r for r in series.runs}
    for (phase, rid), (k_t, k_n, target, normal, adapt) in by_recording.items():
        if phase != "assisted":
            assert (k_t, k_n, target, normal, adapt) == ("",) * 5
            continue
        run = runs[rid]
        # 7 significant digits: the float32 precision every sample is written with
        assert float(k_t) == pytest.approx(run.gains.tangential.k, rel=1e-6)
        assert float(k_n) == pytest.approx(run.gains.normal.k, rel=1e-6)
        assert (target, normal) == ("time", "fixed")
        assert adapt == ("progressive" if run.assistance.adapt.enabled else "off")
    assert sum(p == "assisted" for p, _ in by_recording) == len(series.runs)


def test_the_run_table_names_each_runs_gains_law_and_where_it_faded_from(series):
    shown = sorted(series.runs, key=lambda r: r.id, reverse=True)[:10]
    keys = law_keys(shown)
    assert len(keys) == 2  # the series' fading law and the paper's of the Table 1 runs
    columns = len(TABLE_HEAD[1].strip("|").split("|"))
    legend = settings_legend(shown, series.model.version, series)
    for rec in shown:
        row = table_row(rec, series.model.version, keys)
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert len(cells) == columns
        g = rec.gains
        assert cells[1] == f"{g.tangential.k:.0f}/{g.normal.k:.0f}"  # k T/N [N/m]
        key = cells[2]
        assert f"Law {key}: {law_short(rec.assistance)}" in legend
        before = faded_from(series, rec)
        if before is not None:  # a faded run says where its help came from
            bg = before.gains
            assert (f"Run {rec.id}: faded from k_T {bg.tangential.k:.0f}, k_N "
                    f"{bg.normal.k:.0f} N/m (run {before.id})") in legend  # fmt: skip
    assert "own values" not in legend
    assert "fading progressive (quickly)" in legend and "fading off" in legend
    assert "target the paper's, across the path fixed" in legend
    first = _series_runs(series)[0]  # the series' first run: the Table 1 setting it started from
    assert f"Run {first.id}: Guide along the path, gentle (T<N\u00a0ST=1)" in legend
    baseline = table_row(series.baseline, series.model.version, keys)
    assert baseline.startswith("| alone | – | – |")  # no gains, no law
