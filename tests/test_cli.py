"""The command line: demo, check and scenario, with clear errors and exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from app.__main__ import format_table, main, summary_rows
from app.store import SessionStore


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
    assert "cannot learn" in err and "K = 30 is too large" in err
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
    assert "warning: demonstrations [1, 2] did not place the token" in capsys.readouterr().err
