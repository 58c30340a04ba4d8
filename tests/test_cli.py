"""The command line: demo, check and scenario, with clear errors and exit codes."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from messages import assert_says

from app.cli import main
from app.metrics_table import format_table, summary_rows
from app.session import SCHEMA_VERSION, replace
from app.store import SessionStore, read_session

V2_FILE = Path(__file__).parent / "data" / "session_v2.json"  # written by the version-2 program


def test_demo_json_and_check(tmp_path, capsys):
    out = tmp_path / "run1.json"
    assert main(["demo", "--out", str(out), "--seed", "0", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    rows = printed["runs"]
    assert [r["run"] for r in rows][:2] == ["unassisted", "demonstration 1"]
    assert len(rows) == 12 and rows[0]["success"] is False
    assert {r["run"] for r in rows if r["kind"] == "assisted"} == {
        "T<N ST=1",
        "T<N ST=2",
        "T<N ST=3",
        "N<T SN=1",
        "N<T SN=2",
        "N<T SN=3",
    }
    assert out.exists()
    assert main(["check", str(out)]) == 0
    text = capsys.readouterr().out
    assert "valid session" in text and "K = 6" in text and "T<N ST=2" in text


def test_table_lists_one_row_per_run(demo_session):
    table = format_table(summary_rows(demo_session))
    lines = table.splitlines()
    assert len(lines) == 2 + 12
    assert lines[2].split()[:2] == ["unassisted", "no"]


def test_check_reports_a_corrupt_file(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 1, "name": "x"')
    assert main(["check", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and "not valid JSON" in err


def test_check_reports_a_foreign_json_file(tmp_path, capsys):
    other = tmp_path / "package.json"
    other.write_text('{"name": "left-pad", "version": "1.0.0"}')
    assert main(["check", str(other)]) == 1
    assert "not a session file" in capsys.readouterr().err


def test_bad_scenario_file_names_the_field(tmp_path, capsys):
    scen = tmp_path / "s.json"
    scen.write_text(json.dumps({"control": {"rate_hz": 0}}))
    assert main(["demo", "--scenario", str(scen), "--out", str(tmp_path / "o.json")]) == 1
    err = capsys.readouterr().err
    assert "control.rate_hz" in err and "greater than or equal to 250" in err


def test_bad_output_name(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "bad name.json")]) == 1
    assert "not allowed" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path / "x.txt")]) == 1


def test_scenario_command_prints_a_loadable_scenario(tmp_path, capsys):
    assert main(["scenario"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "s.json"
    path.write_text(text)
    from app.config import Scenario

    assert Scenario.model_validate_json(text) == Scenario()


def test_no_traceback_from_a_real_process(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\x00\x01garbage")
    proc = subprocess.run(
        [sys.executable, "-m", "app", "check", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr and proc.stderr.startswith("error:")


def test_store_of_demo_sessions_lists_them(tmp_path, demo_session):
    store = SessionStore(tmp_path)
    store.save(demo_session)
    assert store.names() == ["demo"]


@pytest.mark.parametrize("seed", ["-1", "abc", str(2**64)])
def test_bad_seed_is_refused_by_the_parser(seed, capsys):
    with pytest.raises(SystemExit) as e:
        main(["demo", "--seed", seed])
    assert e.value.code == 2
    assert "--seed" in capsys.readouterr().err


def test_scenario_that_is_not_text(tmp_path, capsys):
    scen = tmp_path / "s.json"
    scen.write_bytes(b"\xff\xfe\x00")
    assert main(["demo", "--scenario", str(scen), "--out", str(tmp_path / "o.json")]) == 1
    assert "not a UTF-8 text file" in capsys.readouterr().err


def test_output_names_and_folders_are_checked_before_simulating(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / ".json")]) == 1
    assert "not allowed" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["demo", "--out", str(afile / "x.json")]) == 1
    assert "cannot create folder" in capsys.readouterr().err


def test_learning_error_is_reported(tmp_path, capsys):
    scen = tmp_path / "s.json"
    scen.write_text(
        json.dumps({"learn": {"fit_rate_hz": 10, "n_components": 30}, "trial": {"time_limit": 1.0}})
    )
    out = tmp_path / "o.json"
    assert main(["demo", "--scenario", str(scen), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert_says(err, "cannot learn", "K = 30", "too large")
    # what was recorded before learning failed is kept
    from app.store import read_session

    assert len(read_session(out).trials) == 5


def test_output_that_is_a_folder(tmp_path, capsys):
    (tmp_path / "x.json").mkdir()
    assert main(["demo", "--out", str(tmp_path / "x.json")]) == 1
    assert "is a folder" in capsys.readouterr().err


def test_failed_demonstrations_are_warned_about(tmp_path, capsys):
    scen = tmp_path / "s.json"
    scen.write_text(json.dumps({"trial": {"time_limit": 2.0}, "n_demonstrations": 2}))
    assert main(["demo", "--scenario", str(scen), "--out", str(tmp_path / "o.json")]) == 0
    assert_says(capsys.readouterr().err, "warning:", "demonstrations [1, 2]", "did not place")


# --- learn -----------------------------------------------------------------------------------
# the CLI prints a one-trial model's note: what the tube shows, its width, what to do
ONE_TRIAL_NOTE = (
    "note: one trial",
    "regularisation width",
    "reg_position = 1.00 mm",
    "more trials",
)


def _saved(tmp_path, session, **changes):
    """The session (changed, validated) saved as the folder tmp_path/<name>; its path."""
    return SessionStore(tmp_path).save(replace(session, **changes))


def _faster(rec, n=8):
    """A trial n times as fast (every n-th sample, still 1 ms apart), as placed as it was."""
    arrays = {
        name: getattr(rec, name)[::n]
        for name, value in rec
        if isinstance(value, np.ndarray) and name != "t"
    }
    drop = rec.drop_time / n
    return replace(
        rec, t=np.arange(len(rec.t[::n])) * 1e-3, pick_time=rec.pick_time / n, drop_time=drop,
        metrics=rec.metrics.model_copy(update={"time_to_b": drop}), **arrays,
    )  # fmt: skip


def _missed(rec):
    """The trial as if the token had not been placed in B."""
    missed = {"success": False, "time_to_b": None, "controlled": False, "drop_speed": None,
              "token_travel": None}  # fmt: skip
    metrics = rec.metrics.model_copy(update=missed)
    return replace(rec, metrics=metrics, drop_time=None)


def test_learn_relearns_the_model_and_saves_it(tmp_path, demo_session, capsys):
    path = _saved(tmp_path, demo_session)
    assert main(["learn", str(path), "--k", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert_says(lines[0], "learnt", "trials 1, 2, 3, 4, 5", "'demo'")
    assert_says(lines[1], "model", "K = 3", "version 2", "duration")
    sd = re.search(r"tube: .*normal ([\d.]+) to ([\d.]+) mm", lines[2])
    assert_says(lines[2], "regularisation width 1.00 mm")
    assert sd and 1.0 <= float(sd[1]) <= float(sd[2])  # (13): never below reg_position
    assert len(lines) == 4  # 5 different trials: nothing to note
    assert_says(lines[3], "saved", str(path))
    saved = read_session(path)
    assert saved.model.n_components == 3 and saved.model.version == 2
    assert saved.scenario.learn.n_components == 3 and saved.model.trial_ids == [1, 2, 3, 4, 5]
    assert saved.trials[0].dev_tn is not None  # re-evaluated against the new model


def test_learn_from_one_trial_says_what_the_tube_shows(tmp_path, demo_session, capsys):
    path = _saved(tmp_path, demo_session, trials=demo_session.trials[:1], model=None, runs=[])
    assert main(["learn", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert_says(out[0], "learnt", "trial 1 ", "'demo'")
    assert_says(out[-2], *ONE_TRIAL_NOTE)
    assert_says(out[-1], "saved", str(path))
    assert read_session(path).model.trial_ids == [1]


def test_learn_skips_trials_that_missed_b_and_saves_to_out(tmp_path, demo_session, capsys):
    missed = _missed(demo_session.trials[4])
    path = _saved(tmp_path, demo_session, trials=[*demo_session.trials[:4], missed])
    before = (path / "session.json").read_bytes()
    out = tmp_path / "copies" / "other.json"
    assert main(["learn", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert_says(
        text.splitlines()[0], "learnt", "trials 1, 2, 3, 4 ", "'other'",
        re.compile(r"not from trial\(s\) 5\b"), "did not place the token in B",
    )  # fmt: skip
    assert (path / "session.json").read_bytes() == before  # the input is left alone
    copy = SessionStore(out.parent).load("other")  # named after its file, as a store wants
    assert copy.model.trial_ids == [1, 2, 3, 4] and len(copy.trials) == 5


def _refusal_cases(session):
    no_b = [_missed(t) for t in session.trials]
    fast = replace(session.scenario, learn=session.scenario.learn.model_copy(
        update={"fit_rate_hz": 10.0}))  # fmt: skip
    faster = [_faster(t) for t in session.trials]
    t_bar = np.mean([f.t[-1] - f.t[0] for f in faster])  # the mean duration of (5)
    n = round(t_bar * 10.0) + 1  # samples of the common time base at 10 Hz
    assert n == 9
    return {
        "no trials": (
            dict(trials=[], model=None, runs=[]),
            [],
            ("no demonstration", "record trials", "python -m app serve", "python -m app demo"),
        ),
        "none in B": (
            dict(trials=no_b),
            [],
            ("none of the 5 trial(s)", "placed the token in B", "record one that reaches B"),
        ),
        "K too large": (  # ~0.8 s trials on a 10 Hz time base: 9 samples, K <= 4
            dict(trials=faster, scenario=fast, model=None, runs=[]),
            ["--k", "6"],
            (
                "cannot learn",
                "K = 6",
                "too large",
                f"{n} samples",
                f"{t_bar * 1e3:.1f} ms at 10 Hz",
                f"at most K = {n // 2}",
                f"K <= {n // 2}",
                "record longer demonstrations",
            ),
        ),  # fmt: skip
    }


@pytest.mark.parametrize("case", ["no trials", "none in B", "K too large"])
def test_learn_refusals_leave_the_file_alone(case, tmp_path, demo_session, capsys):
    changes, extra, facts = _refusal_cases(demo_session)[case]
    path = _saved(tmp_path, demo_session, **changes)
    before = (path / "session.json").read_bytes()
    assert main(["learn", str(path), *extra]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith(f"error: {path}: ") and captured.err.count("\n") == 1
    assert_says(captured.err, *facts)
    assert (path / "session.json").read_bytes() == before


def test_learn_refuses_an_unreadable_file_and_a_bad_k(tmp_path, demo_session, capsys):
    missing = tmp_path / "missing.json"
    assert main(["learn", str(missing)]) == 1
    assert_says(capsys.readouterr().err, f"error: {missing}: ", "cannot be read", "No such file")
    path = _saved(tmp_path, demo_session)
    before = (path / "session.json").read_bytes()
    assert main(["learn", str(path), "--k", "0"]) == 1
    assert_says(
        capsys.readouterr().err, re.compile(r"^error: --k 0: learn\.n_components: "),
        "greater than or equal to 1", "(got 0)",
    )  # fmt: skip
    assert main(["learn", str(path), "--out", str(tmp_path / "x.txt")]) == 1
    assert "must end in .json" in capsys.readouterr().err
    assert (path / "session.json").read_bytes() == before


def test_learn_error_from_a_real_process_has_no_traceback(tmp_path, demo_session):
    path = _saved(tmp_path, demo_session, trials=[], model=None, runs=[])
    proc = subprocess.run(
        [sys.executable, "-m", "app", "learn", str(path)], capture_output=True, text=True,
        timeout=60,
    )  # fmt: skip
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr.startswith("error:") and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_check_says_which_version_a_file_was_written_in(capsys):
    from pathlib import Path

    v1 = Path(__file__).parent / "data" / "session_v1.json"
    assert main(["check", str(v1)]) == 0
    out = capsys.readouterr().out
    assert_says(out, "valid session", "schema version 1", f"read as {SCHEMA_VERSION}")


def test_table_shows_the_smoothness_and_the_share_in_the_tube(demo_session):
    lines = format_table(summary_rows(demo_session)).splitlines()
    assert lines[0].split()[-5:] == ["[N]", "SPARC", "in", "tube", "[%]"]
    for line, rec in zip(lines[2:], [demo_session.baseline, *demo_session.trials], strict=False):
        m = rec.metrics
        assert line.split()[-2:] == [f"{m.sparc:.2f}", f"{100 * m.share_in_tube:.1f}"]
    old = summary_rows(read_session(V2_FILE))  # no movement metrics before schema version 3
    assert format_table(old).splitlines()[2].split()[-2:] == ["-", "-"]


def test_metrics_command_writes_every_metric_of_every_recording(demo_session, tmp_path, capsys):
    from app.metrics import Metrics
    from app.metrics_table import COLUMNS, DERIVED_COLUMNS, HELP_COLUMNS, RECORDING_COLUMNS

    SessionStore(tmp_path).save(demo_session)
    out = tmp_path / "tables" / "metrics.csv"
    assert main(["metrics", "demo", "--sessions", str(tmp_path), "--csv", str(out)]) == 0
    assert_says(capsys.readouterr().out, "12 recordings", "demo", str(out))
    header, *rows = list(csv.reader(out.read_text().splitlines()))
    assert tuple(header) == COLUMNS and len(set(header)) == len(header)
    n_fields = len(Metrics.model_fields)
    fixed = len(RECORDING_COLUMNS) + len(HELP_COLUMNS) + len(DERIVED_COLUMNS)
    assert len(header) == fixed + n_fields
    # the SI unit of each field, as its description gives it, ends the column's name
    named = {"time_to_b_s", "rms_dev_n_m", "peak_f_child_N", "work_robot_J", "sparc",
             "peak_speed_m_per_s", "initial_direction_error_rad", "share_in_tube"}  # fmt: skip
    assert named <= set(header)
    recordings = [demo_session.baseline, *demo_session.trials, *demo_session.runs]
    assert len(rows) == len(recordings)
    for row, rec in zip(rows, recordings, strict=True):
        cells = dict(zip(header, row, strict=True))
        assert (cells["phase"], int(cells["id"])) == (rec.kind.phase, rec.id)
        assert cells["preset"] == (rec.gains.preset if rec.gains else "")
        values = rec.metrics.model_dump().values()
        assert cells["placement"] == ("placed" if rec.metrics.success else "not placed")
        metric_columns = header[len(RECORDING_COLUMNS) : len(RECORDING_COLUMNS) + n_fields]
        for name, value in zip(metric_columns, values, strict=True):
            if value is None:
                assert cells[name] == ""
            elif isinstance(value, bool):
                assert cells[name] == ("true" if value else "false")
            else:
                assert float(cells[name]) == value  # every digit
    assert main(["metrics", str(tmp_path / "demo")]) == 0  # a folder, to the standard output
    assert capsys.readouterr().out == out.read_text()


def test_metrics_command_says_when_there_is_no_such_session(tmp_path, capsys):
    assert main(["metrics", "nosuch", "--sessions", str(tmp_path)]) == 1
    assert_says(capsys.readouterr().err, "nosuch", "no such session file", "--sessions")


def test_learn_gives_an_older_file_its_movement_metrics(tmp_path, capsys):
    path = tmp_path / "old.json"
    path.write_bytes(V2_FILE.read_bytes())
    assert read_session(path).trials[0].metrics.sparc is None
    assert main(["learn", str(path)]) == 0
    session = read_session(path)
    for rec in (session.baseline, *session.trials):  # re-evaluated against the new model
        assert rec.metrics.sparc is not None and rec.metrics.share_in_tube is not None
    assert session.runs[0].metrics.sparc is None  # a run keeps what it was recorded with


def test_export_samples_as_csv_or_zip_has_one_row_per_sample(tmp_path, demo_session, capsys):
    import zipfile

    from app.export import COLUMNS

    store = SessionStore(tmp_path / "sessions")
    store.save(demo_session)
    base = ["export", "demo", "--sessions", str(store.directory), "--samples"]
    assert main([*base, str(tmp_path / "s.csv")]) == 0
    samples = sum(len(r.t) for _, r in demo_session.recordings())
    assert f"{samples} samples written" in capsys.readouterr().out
    rows = list(csv.reader((tmp_path / "s.csv").open()))
    assert tuple(rows[0]) == COLUMNS and len(rows) == samples + 1
    last = demo_session.runs[-1]
    assert rows[-1][:2] == ["assisted", str(last.id)]
    assert float(rows[-1][COLUMNS.index("t_s")]) == pytest.approx(last.t[-1])
    assert main([*base, str(tmp_path / "s.zip")]) == 0
    with zipfile.ZipFile(tmp_path / "s.zip") as archive:
        assert archive.read("demo.csv") == (tmp_path / "s.csv").read_bytes()
    assert main([*base, str(tmp_path / "s.txt")]) == 1
    assert_says(capsys.readouterr().err, "must end in .csv or .zip")
    assert main([*base, str(tmp_path / "no" / "s.csv")]) == 1
    assert_says(capsys.readouterr().err, "cannot write it")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.csv", "s.zip", "sessions"]
