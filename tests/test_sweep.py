"""Population sweeps: the spec and its errors, run_case against the pipeline, the output folder,
resume and Ctrl-C, and the same rows on every backend."""

from __future__ import annotations

import csv
import itertools
import json
import math
import statistics
import sys

import numpy as np
import pytest
from tolerances import METRIC_ABS, METRIC_REL

from app.__main__ import main
from app.config import Scenario
from app.metrics import Metrics
from app.pipeline import run_demo
from app.sim.batch import Engine
from app.sweep import run as sweep_run
from app.sweep.case import METRIC_COLUMNS, run_case, therapist_seed
from app.sweep.engine import Backend, EngineError, run_cases
from app.sweep.output import OutputError, SweepFolder, parse_cell, write_plots
from app.sweep.run import run_sweep
from app.sweep.spec import SpecError, inert_warnings, make_cases, parse_spec

EXAMPLE = {
    "base": "default",
    "grid": {"child.stiffness": [[20, 22], [60, 66]], "child.tremor_amplitude": [0.0, 1.5]},
    "random": {
        "n": 50,
        "seed": 7,
        "uniform": {"child.stiffness": [[5, 150], [5, 150]], "child.tremor_hz": [3, 8]},
    },
    "gains": ["T<N ST=1", "T<N ST=2", "T<N ST=3", "N<T SN=1", "N<T SN=2", "N<T SN=3"],
    "demo_seeds": [0],
}
# three small cases: two that learn, one too stiff for the scripted therapist to reach B
SMALL = {
    "grid": {"child.stiffness": [[20, 22], [300, 330]], "n_demonstrations": [2]},
    "random": {"n": 1, "seed": 3, "uniform": {"child.stiffness": [[15, 30], [15, 30]]}},
    "gains": ["T<N ST=2", "N<T SN=1"],
    "demo_seeds": [4],
    "seed": 11,
}


def cases_of(spec: dict):
    return make_cases(*parse_spec(spec))


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """SMALL run in this process, once."""
    out = tmp_path_factory.mktemp("sweep") / "serial"
    spec, base = parse_spec(SMALL)
    result = run_sweep(spec, base, make_cases(spec, base), out, stderr=sys.stderr)
    return out, result


# --- the spec ------------------------------------------------------------------------------


def test_example_spec_validates_to_4_plus_50_cases():
    cases = cases_of(EXAMPLE)
    assert len(cases) == 54 and [c.index for c in cases] == list(range(54))
    grid = [(c.scenario.child.stiffness, c.scenario.child.tremor_amplitude) for c in cases[:4]]
    assert grid == list(itertools.product([(20.0, 22.0), (60.0, 66.0)], [0.0, 1.5]))
    rng = np.random.default_rng(7)  # element-wise draws, in the spec's key order
    for c in cases[4:]:
        k1, k2, hz = rng.uniform(5, 150), rng.uniform(5, 150), rng.uniform(3, 8)
        assert c.scenario.child.stiffness == (k1, k2) and c.scenario.child.tremor_hz == hz
        assert c.params == {
            "child.stiffness.0": k1,
            "child.stiffness.1": k2,
            "child.tremor_amplitude": 0.0,
            "child.tremor_hz": hz,
        }
        assert c.scenario.child.anchors == Scenario().child.anchors  # the rest is the base
    assert all(c.n_rows == 1 + 5 + 6 for c in cases)
    # valid as written, but the tremor has no effect: a frequency or an amplitude is missing
    warnings = inert_warnings(cases)
    assert "in 2 of 54 cases" in warnings[0] and "in 52 of 54 cases" in warnings[1]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"grid": {"child.stifness": [[1, 2]]}},
            "grid.child.stifness: no such field in the scenario (child has: pseudonym, stiffness",
        ),
        ({"grid": {"chld.stiffness": [1]}}, "grid.chld.stiffness: no such field in the scenario"),
        ({"grid": {"child": [1]}}, "grid.child: is a section, not a value"),
        (
            {"grid": {"child.stiffness": [[20, 22], [20, -1]]}},
            "grid.child.stiffness: [20, -1]: child.stiffness.1: Input should be greater than or "
            "equal to 0",
        ),
        (
            {"random": {"n": 2, "uniform": {"child.tremor_hz": [3, 80]}}},
            "random.uniform.child.tremor_hz: [3, 80]: child.tremor_hz: Input should be less than "
            "or equal to 20",
        ),
        (
            {"random": {"n": 2, "uniform": {"child.tremor_hz": [8, 3]}}},
            "random.uniform.child.tremor_hz: [8, 3]: the low end 8 is above the high end 3",
        ),
        (
            {"random": {"n": 2, "uniform": {"child.stiffness": [5, 150]}}},
            "random.uniform.child.stiffness: [5, 150]: give 2 ranges [[low, high], ...]",
        ),
        ({"random": {"n": 0, "uniform": {"child.tremor_hz": [3, 8]}}}, "random.n: Input should"),
        (
            {"gains": ["T<N ST=2", "T<N ST=4"]},
            "gains.1: 'T<N ST=4' is not a Table 1 setting; use one of: T<N ST=1, T<N ST=2, "
            "T<N ST=3, N<T SN=1, N<T SN=2, N<T SN=3",
        ),
        ({"grid": {"child.stiffness": [[0, 0]]}}, "case 0 (child.stiffness=[0, 0]): invalid"),
        ({"speed": 2}, "speed: Extra inputs are not permitted"),
        (
            {"grid": {"child.tremor_hz": list(range(20)), "child.tremor_amplitude": [0.0] * 9999}},
            "the spec makes 199980 cases; at most 100000 are allowed",
        ),
        ({"base": "missing.json"}, "base: missing.json: cannot be read"),
    ],
)
def test_a_bad_spec_is_refused_with_its_path(change, message):
    spec = {"grid": {}, "gains": ["T<N ST=2"]} | change
    with pytest.raises(SpecError) as e:
        cases_of(spec)
    assert message in str(e.value)


def test_the_cli_refuses_a_bad_spec_before_running(tmp_path, capsys):
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(EXAMPLE | {"gains": ["T<N ST=9"]}))
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "invalid sweep spec" in err and "gains.0: 'T<N ST=9'" in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()
    path.write_text("{'grid': }")
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 1
    assert "not valid JSON (line 1, column 2" in capsys.readouterr().err


def test_a_base_file_is_read_relative_to_the_spec(tmp_path):
    base = Scenario().model_dump(mode="json")
    base["child"]["stiffness"] = [30.0, 33.0]
    (tmp_path / "child.json").write_text(json.dumps(base))
    (tmp_path / "spec.json").write_text(json.dumps({"base": "child.json", "grid": {},
                                                    "gains": ["T<N ST=1"]}))  # fmt: skip
    from app.sweep.spec import load_spec

    (case,) = make_cases(*load_spec(tmp_path / "spec.json"))
    assert case.scenario.child.stiffness == (30.0, 33.0) and case.params == {}


def test_dask_missing_says_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import raises ImportError
    with pytest.raises(EngineError, match=r"pip install -e '\.\[cluster\]'"):
        run_cases(cases_of(SMALL), 2, Backend.DASK)
    spec, base = parse_spec(SMALL)
    with pytest.raises(EngineError, match="needs Dask distributed"):
        run_sweep(spec, base, make_cases(spec, base), tmp_path / "out", backend=Backend.DASK)
    assert not (tmp_path / "out").exists()  # refused before writing anything


# --- one case ------------------------------------------------------------------------------


def test_therapist_seed_is_the_case_seed_sequence():
    seq = np.random.SeedSequence(11, spawn_key=(2, 4))
    assert therapist_seed(11, 2, 4) == int(seq.generate_state(1, np.uint64)[0]) % 2**63
    assert len({therapist_seed(11, i, d) for i in range(20) for d in range(3)}) == 60


def test_run_case_rows_are_the_pipeline_metrics(small):
    """Case 0 against run_demo on its scenario with its therapist seed (all demos in B)."""
    _, result = small
    case = cases_of(SMALL)[0]
    rows = [r for r in result.rows if r["case"] == 0]
    seed = therapist_seed(11, 0, 4)
    session = run_demo(case.scenario, seed=seed, name="check")
    assert all(t.metrics.success for t in session.trials)  # so it learnt from the same trials
    expected = [("baseline", None, None, session.baseline.metrics)]
    expected += [("demonstration", t.id, None, t.metrics) for t in session.trials]
    runs = {r.gains.preset: r.metrics for r in session.runs}
    expected += [("assisted", None, g, runs[g]) for g in SMALL["gains"]]
    assert len(rows) == len(expected) == case.n_rows
    for row, (phase, trial, gains, metrics) in zip(rows, expected, strict=True):
        assert (row["phase"], row["trial"], row["gains"]) == (phase, trial, gains)
        assert row["therapist_seed"] == seed and row["demo_seed"] == 4
        assert row["child.stiffness.0"] == 20.0 and row["n_demonstrations"] == 2
        for name, value in metrics.model_dump().items():
            assert row[METRIC_COLUMNS[name]] == value, name  # the same steps, bit for bit


def test_metric_columns_come_from_the_metrics_model():
    assert set(METRIC_COLUMNS) == set(Metrics.model_fields)
    assert METRIC_COLUMNS["time_to_b"] == "time_to_b_s"
    assert METRIC_COLUMNS["rms_dev_n"] == "rms_dev_n_m"
    assert METRIC_COLUMNS["peak_f_child"] == "peak_f_child_n"  # magnitude, in N
    assert METRIC_COLUMNS["peak_f_child_n"] == "peak_f_child_n_n"  # along N, in N
    assert METRIC_COLUMNS["work_child"] == "work_child_j"
    assert METRIC_COLUMNS["path_length_ratio"] == "path_length_ratio"  # [-]


def test_a_case_that_cannot_learn_gives_failed_runs_with_a_note(small):
    _, result = small
    rows = [r for r in result.rows if r["case"] == 1]  # K = 300, 330 N/m
    assert [r["phase"] for r in rows] == ["baseline"] + ["demonstration"] * 2 + ["assisted"] * 2
    demos = [r for r in rows if r["phase"] == "demonstration"]
    assert all(not r["success"] and r["note"] == "did not place the token in B" for r in demos)
    for r in rows[3:]:
        assert r["success"] is False and r["n_learnt"] == 0 and r["rms_dev_n_m"] is None
        assert r["note"] == "no demonstration placed the token in B: nothing to learn"


# --- the folder ----------------------------------------------------------------------------


def test_the_folder_holds_sorted_rows_spec_summary_and_plots(small):
    out, result = small
    assert json.loads((out / "spec.json").read_text()) == parse_spec(SMALL)[0].model_dump()
    assert Scenario.model_validate_json((out / "scenario.json").read_text()) == Scenario()
    lines = read_csv(out / "runs.csv")
    assert len(lines) == len(result.rows) == 5 + 5 + 8  # 1 + 2 demos + 2 gains; 1 + 5 + 2
    assert [int(r["case"]) for r in lines] == sorted(int(r["case"]) for r in lines)
    assert lines[0]["success"] == "false" and lines[0]["gains"] == ""
    assert float(lines[1]["time_to_b_s"]) == result.rows[1]["time_to_b_s"]  # repr round-trips
    assert (out / "rms_dev_n_by_gains.png").read_bytes()[:4] == b"\x89PNG"
    # three scalars vary (the random case has the base's 5 demonstrations): no success map
    assert not (out / "success_map.png").exists()
    # the summary, recomputed from the rows
    summary = (out / "summary.txt").read_text()
    sel = [r for r in result.rows if r["gains"] == "T<N ST=2"]
    rate = 100 * sum(r["success"] for r in sel) / len(sel)
    med = statistics.median(r["rms_dev_n_m"] for r in sel if r["rms_dev_n_m"] is not None)
    line = next(s for s in summary.splitlines() if s.startswith("T<N ST=2"))
    assert f"{rate:.0f}%" in line and f"{med * 1e3:.2f}" in line
    # success with control beside success; the CSV's controlled cells read back as booleans
    assert {r["controlled"] for r in lines} <= {"true", "false", ""}  # "": no recording
    assert parse_cell("controlled", "false") is False and parse_cell("controlled", "true") is True
    controlled = 100 * sum(bool(r["controlled"]) for r in sel) / len(sel)
    assert line.split()[3:5] == [f"{rate:.0f}%", f"{controlled:.0f}%"]


def test_the_success_map_is_drawn_over_two_swept_scalars(tmp_path):
    cols = {"child.stiffness.0": 0, "child.stiffness.1": 0, "child.tremor_hz": 5.0}
    rows = [
        cols | {"case": i, "child.stiffness.0": float(i), "child.stiffness.1": float(i % 2),
                "phase": "assisted", "gains": g, "success": i % 3 == 0, "rms_dev_n_m": 1e-3 * i}
        for i, g in itertools.product(range(4), ["T<N ST=1", "N<T SN=3"])
    ]  # fmt: skip
    written = write_plots(tmp_path, rows, list(cols), ["T<N ST=1", "N<T SN=3"])
    assert [p.name for p in written] == ["rms_dev_n_by_gains.png", "success_map.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in written)


def test_parquet_holds_the_same_rows(small):
    pq = pytest.importorskip("pyarrow.parquet")
    out, result = small
    assert pq.read_table(out / "runs.parquet").to_pylist() == result.rows


def test_resume_runs_only_the_missing_cases(small, tmp_path):
    out, full = small
    spec, base = parse_spec(SMALL)
    cases = make_cases(spec, base)
    part = tmp_path / "part"
    part.mkdir()
    for name in ("spec.json", "scenario.json"):
        (part / name).write_bytes((out / name).read_bytes())
    text = (out / "runs.csv").read_text().splitlines(keepends=True)
    kept = [ln for ln in text if not ln.startswith("2,")]  # case 2 never finished ...
    kept += [ln for ln in text if ln.startswith("1,")][:2]  # ... case 1 half-written again
    kept.append(text[-1][:25])  # and a line cut short by the kill
    (part / "runs.csv").write_text("".join(kept))
    with pytest.raises(OutputError, match="already holds a sweep"):
        run_sweep(spec, base, cases, part)
    result = run_sweep(spec, base, cases, part, resume=True)
    assert sorted(result.ran) == [1, 2] and result.skipped == 1
    assert (part / "runs.csv").read_bytes() == (out / "runs.csv").read_bytes()
    again = run_sweep(spec, base, cases, part, resume=True)
    assert again.ran == [] and again.skipped == 3
    reordered = {"grid": dict(reversed(SMALL["grid"].items()))}  # other case indices
    for change in ({"seed": 12}, reordered):
        other, _ = parse_spec(SMALL | change)
        with pytest.raises(OutputError, match="another spec than the one given"):
            run_sweep(other, base, make_cases(other, base), part, resume=True)


def test_ctrl_c_keeps_the_finished_cases(small, tmp_path, monkeypatch):
    out, _ = small
    spec, base = parse_spec(SMALL)
    cases = make_cases(spec, base)

    def interrupted(todo, *_args):
        yield 2, run_case(todo[2])
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_run, "run_cases", interrupted)
    result = run_sweep(spec, base, cases, tmp_path / "s")
    assert result.interrupted and result.ran == [2]
    assert {int(r["case"]) for r in read_csv(tmp_path / "s" / "runs.csv")} == {2}
    monkeypatch.undo()
    result = run_sweep(spec, base, cases, tmp_path / "s", resume=True)
    assert sorted(result.ran) == [0, 1]
    assert (tmp_path / "s" / "runs.csv").read_bytes() == (out / "runs.csv").read_bytes()


def test_resume_refuses_a_folder_without_a_sweep(tmp_path):
    spec, base = parse_spec(SMALL)
    with pytest.raises(OutputError, match="has no spec.json"):
        SweepFolder(tmp_path, spec, base, []).open(make_cases(spec, base), resume=True)


# --- backends ------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("backend", [Backend.LOKY, Backend.DASK])
def test_two_workers_give_the_same_rows_as_one(small, tmp_path, backend):
    if backend is Backend.DASK:
        pytest.importorskip("dask.distributed")
    out, _ = small
    spec, base = parse_spec(SMALL)
    result = run_sweep(spec, base, make_cases(spec, base), tmp_path, workers=2, backend=backend)
    assert sorted(result.ran) == [0, 1, 2]
    assert_same_rows(tmp_path / "runs.csv", out / "runs.csv")


def assert_same_rows(got_path, want_path):
    """Two runs.csv written by different processes: the same columns, rows and row order, every
    text cell (phase, gains, note, booleans, ids, counts) the same, and every number within the
    metrics' tolerance (tests/tolerances.py): another process may use another BLAS kernel or
    thread count, which changes last bits, never a count, an order or a success."""
    got, want = read_csv(got_path), read_csv(want_path)
    assert len(got) == len(want) and list(got[0]) == list(want[0])
    for i, (g, w) in enumerate(zip(got, want, strict=True)):
        for column, expected in w.items():
            if g[column] == expected:
                continue
            try:
                a, b = float(g[column]), float(expected)
            except ValueError:
                raise AssertionError(
                    f"row {i}, {column}: {g[column]!r}, not {expected!r}"
                ) from None
            assert math.isclose(a, b, rel_tol=METRIC_REL, abs_tol=METRIC_ABS), (i, column, a, b)


def test_the_cli_runs_a_sweep_and_prints_the_summary(tmp_path, capsys):
    path = tmp_path / "spec.json"
    path.write_text(json.dumps({"grid": {"n_demonstrations": [2]}, "gains": ["T<N ST=3"]}))
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("setting") and "T<N ST=3" in out and "4 rows of 1 cases" in out
    assert "sweep: 1/1 cases" in err
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 1
    assert "already holds a sweep (runs.csv): add --resume" in capsys.readouterr().err
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--resume"]) == 0
    assert "1 of 1 cases were done before (--resume)" in capsys.readouterr().out


# --- laws and series ----------------------------------------------------------------------

LAWS = {
    "grid": {"child.stiffness": [[60, 66]], "n_demonstrations": [2]},
    "gains": ["T<N ST=1"],
    "laws": {
        "paper": {},
        "waiting": {"assistance": {"target": "progress"}},
        "fading": {"assistance": {"adapt": {"enabled": True}}, "runs": 3},
    },
}


def test_laws_and_series_give_one_row_per_run_with_its_level():
    (case,) = cases_of(LAWS)
    assert case.n_rows == 1 + 2 + 1 + 1 + 3
    rows = run_case(case)
    assisted = [r for r in rows if r["phase"] == "assisted"]
    assert [(r["law"], r["run"]) for r in assisted] == [
        ("paper", 1), ("waiting", 1), ("fading", 1), ("fading", 2), ("fading", 3)]  # fmt: skip
    paper, waiting, *fading = assisted
    assert paper["k_t_n_per_m"] == 200.0 and paper["k_n_n_per_m"] == 400.0
    # the first run of the fading series is the paper's run, bit for bit
    first = {k: v for k, v in fading[0].items() if k not in ("law", "run")}
    assert first == {k: v for k, v in paper.items() if k not in ("law", "run")}
    assert not paper["success"]  # T<N ST=1 on springs of 60 and 66 N/m falls short of B
    assert fading[1]["k_t_n_per_m"] > 200.0  # more help after the miss
    assert waiting["success"] == (waiting["time_to_b_s"] is not None)
    assert case.law_scenario("waiting").assistance.target == "progress"
    assert case.law_scenario("paper") == case.scenario


def test_a_bad_law_is_reported_with_its_place():
    bad = LAWS | {"laws": {"x": {"assistance": {"target": "sometimes"}}}}
    with pytest.raises(SpecError, match=r"laws\.x\.assistance\.target: Input should be"):
        cases_of(bad)
    with pytest.raises(SpecError, match=r"laws\.y\.assistance\.adapt\.k_min"):
        cases_of(LAWS | {"laws": {"y": {"assistance": {"adapt": {"k_min": -1}}}}})
    with pytest.raises(SpecError, match=r"laws\.z\.runs"):
        cases_of(LAWS | {"laws": {"z": {"runs": 0}}})


# --- engines -------------------------------------------------------------------------------


def test_the_batch_and_the_reference_engines_give_the_same_rows(small, tmp_path):
    """SMALL on the reference World: every row as on the batch engine (the default), within
    the metrics' tolerance."""
    out, _ = small
    spec, base = parse_spec(SMALL)
    run_sweep(spec, base, make_cases(spec, base), tmp_path, engine=Engine.REFERENCE)
    assert_same_rows(tmp_path / "runs.csv", out / "runs.csv")


def test_a_block_mixes_batched_runs_with_laws_the_batch_does_not_step():
    """The paper's law on the batch, a waiting target and a series on the reference, in one
    block of two cases: the same rows as each case alone on the reference engine."""
    from app.sweep.case import run_block

    laws = {"paper": {}, "waiting": {"assistance": {"target": "progress"}},
            "series": {"runs": 2, "assistance": {"adapt": {"enabled": True}}}}  # fmt: skip
    spec = {"grid": {"child.stiffness": [[20, 22], [25, 27]], "n_demonstrations": [2]},
            "gains": ["T<N ST=2"], "demo_seeds": [1], "laws": laws}  # fmt: skip
    cases = cases_of(spec)
    batch = run_block(cases, Engine.BATCH)
    for (index, rows), case in zip(batch, cases, strict=True):
        assert index == case.index
        want = run_case(case, Engine.REFERENCE)
        assert len(rows) == len(want)
        for a, b in zip(rows, want, strict=True):
            assert a.keys() == b.keys()
            for key in a:
                if isinstance(a[key], float) and isinstance(b[key], float):
                    assert a[key] == pytest.approx(b[key], rel=METRIC_REL, abs=METRIC_ABS), key
                else:
                    assert a[key] == b[key], key
    assert any(r["success"] for _, rows in batch for r in rows if r["phase"] == "assisted")


def test_learning_from_records_gives_the_step_by_step_session():
    """``learn_records`` (each recording evaluated once, the sweep's) against set_baseline,
    add_trial and learn_placed (the console's and the CLI's steps): the same model and the
    same metrics, with one trial that missed B left out of the learning."""
    from tolerances import MODEL_TOL

    from app.pipeline import (
        add_trial,
        learn_placed,
        learn_records,
        record_baseline,
        record_scripted_trial,
        set_baseline,
    )
    from app.session import Session

    scenario = Scenario()
    baseline = record_baseline(scenario)
    trials = [record_scripted_trial(scenario, 3, i) for i in range(3)]
    trials[1].token_in_b = False  # as if it had missed: not learnt from, still stored
    steps = set_baseline(Session.new("steps", scenario), baseline)
    for trial in trials:
        steps = add_trial(steps, trial, seed=3)
    steps = learn_placed(steps)
    once, error = learn_records(Session.new("once", scenario), baseline, trials, seed=3)
    assert error is None and once.model.trial_ids == steps.model.trial_ids == [1, 3]
    assert once.models_learnt == steps.models_learnt == 1
    for name, tol in MODEL_TOL.items():
        np.testing.assert_allclose(getattr(once.model, name), getattr(steps.model, name),
                                   rtol=0, atol=tol)  # fmt: skip
    pairs = [(once.baseline, steps.baseline), *zip(once.trials, steps.trials, strict=True)]
    for a, b in pairs:
        assert (a.id, a.seed) == (b.id, b.seed)
        for name, value in b.metrics.model_dump().items():
            got = getattr(a.metrics, name)
            if isinstance(value, float):
                assert got == pytest.approx(value, rel=METRIC_REL, abs=METRIC_ABS), name
            else:
                assert got == value, name
    none, error = learn_records(Session.new("none", scenario), baseline, [trials[1]])
    assert none.model is None and "placed" in str(error)
