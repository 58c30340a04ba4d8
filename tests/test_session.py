"""Session files: exact JSON round trip, array encoding, atomic writes, clear errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from app import arrays
from app.config import Scenario
from app.metrics import MOVEMENT_FIELDS
from app.session import SCHEMA_VERSION, Session, replace
from app.store import SessionFileError, SessionStore, parse_session, read_session, write_atomic


def _assert_same(a, b, path="session"):
    """Recursive equality of dumped models, arrays compared exactly."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), path
        assert a.shape == b.shape and np.array_equal(a, b), path
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{path}[{i}]")
    else:
        assert a == b, path


def test_demo_session_round_trips_exactly(demo_session, tmp_path):
    store = SessionStore(tmp_path)
    path = store.save(demo_session)
    assert path == tmp_path / "demo"  # a session folder: its index and one file per recording
    loaded = store.load("demo")
    _assert_same(demo_session.model_dump(), loaded.model_dump())
    # and the session written again is byte-identical, recording by recording
    assert loaded.model_dump_json() == demo_session.model_dump_json()
    for _, rec in loaded.recordings():
        assert rec.model_dump_json() == (path / rec.source.file).read_text()
    assert store.names() == ["demo"]


def test_session_holds_what_the_issue_lists(demo_session):
    d = json.loads(demo_session.model_dump_json())
    assert d["schema_version"] == SCHEMA_VERSION
    for key in ("scenario", "baseline", "trials", "model", "runs"):
        assert key in d
    for key in (
        "n_components",
        "priors",
        "means",
        "covariances",
        "duration",
        "log_likelihood",
        "converged",
        "covariance_rule",
        "tube",
    ):
        assert key in d["model"]
    assert set(d["model"]["tube"]) == {"t", "mean", "cov"}
    trial, run = d["trials"][0], d["runs"][0]
    for key in (
        "t",
        "master_xy",
        "slave_xy",
        "f_child_xy",
        "handle_xy",
        "f_therapist_xy",
        "dev_tn",
        "f_child_tn",
        "metrics",
    ):
        assert trial[key] is not None, key
    for key in (
        "t",
        "master_xy",
        "slave_xy",
        "f_child_xy",
        "target_xy",
        "x_des_xy",
        "dev_tn",
        "f_child_tn",
        "gains",
        "metrics",
    ):
        assert run[key] is not None, key
    assert run["gains"]["preset"] == "T<N ST=1"
    # full 1 kHz
    t = demo_session.runs[0].t
    assert np.allclose(np.diff(t), 1e-3, atol=1e-6)


def test_float32_signals_are_rounded_on_entry_so_the_file_is_exact():
    x = np.array([0.1, 1 / 3, np.pi])
    enc = arrays.encode(x, "<f4")
    back = arrays.decode(enc)
    assert np.array_equal(back, x.astype(np.float32).astype(float))
    assert np.array_equal(arrays.decode(arrays.encode(x)), x)  # float64 is exact


def test_plain_lists_are_accepted_and_bad_arrays_refused():
    assert np.array_equal(arrays.decode([[1, 2], [3, 4]]), np.array([[1.0, 2], [3, 4]]))
    with pytest.raises(ValueError, match="NaN"):
        arrays.decode([1.0, float("nan")])
    with pytest.raises(ValueError, match="rectangular"):
        arrays.decode([[1, 2], [3]])
    enc = arrays.encode(np.arange(6.0))
    with pytest.raises(ValueError, match="needs"):
        arrays.decode(enc | {"shape": [7]})
    with pytest.raises(ValueError, match="corrupt"):
        arrays.decode(enc | {"data": "!!!"})
    with pytest.raises(ValueError, match="unsupported"):
        arrays.decode(enc | {"dtype": "<i8"})
    with pytest.raises(ValueError, match="exceeds"):
        arrays.decode(enc | {"shape": [10**9]})


def test_atomic_write_leaves_no_temporary_files_and_keeps_the_old_file_on_failure(
    tmp_path, monkeypatch
):
    path = tmp_path / "s.json"
    write_atomic(path, "old")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["s.json"]

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError):
        write_atomic(path, "new")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["s.json"]


def _dump(demo_session) -> dict:
    return json.loads(demo_session.model_dump_json())


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.update(schema_version=99), r"schema_version: 99 .*newer version.*update"),
        (lambda d: d.update(schema_version=0), r"schema_version: 0 is not a version .*ever wrote"),
        (lambda d: d.pop("schema_version"), "not a session file"),
        (
            lambda d: d["trials"][0].update(master_xy=[[0, 0]] * 3),
            "trials.0: master_xy: has 3 samples, t has",
        ),
        (lambda d: d["scenario"]["slave"].update(mass=-1), "scenario.slave.mass"),
        (lambda d: d["model"].update(priors=[0.5] * 6), "priors"),
        (lambda d: d.update(name="../../etc/passwd"), "name"),
        (lambda d: d["runs"][0].update(kind="demonstration"), "runs.0"),
        (lambda d: d["baseline"]["t"].update(data="AAAA"), "baseline.t"),
        (lambda d: d.update(extra_field=1), "extra_field"),
    ],
)
def test_invalid_sessions_say_what_is_wrong(demo_session, mutate, match):
    d = _dump(demo_session)
    mutate(d)
    with pytest.raises(SessionFileError, match=match):
        parse_session(json.dumps(d), "f.json")


@pytest.mark.parametrize(
    "text, match",
    [
        ('{"schema_version": 1,', "not valid JSON \\(line 1"),
        ("[1, 2, 3]", "JSON object, not list"),
        ("", "not valid JSON"),
        (b"\xff\xfe\x00", "not"),
        ("[" * 100_000 + "]" * 100_000, "not"),
    ],
)
def test_corrupt_or_foreign_files(text, match):
    with pytest.raises(SessionFileError, match=match):
        parse_session(text, "f.json")


def test_missing_file_and_bad_names(tmp_path):
    with pytest.raises(SessionFileError, match="cannot be read"):
        read_session(tmp_path / "nope.json")
    store = SessionStore(tmp_path)
    for bad in ("../x", "/etc/passwd", "a b", "", ".hidden", "x" * 65):
        with pytest.raises(ValueError, match="not allowed"):
            store.path(bad)


def test_new_session_is_valid_and_saves(tmp_path, scenario):
    s = Session.new("child-1_2026-12-13", scenario)
    path = SessionStore(tmp_path).save(s)
    assert read_session(path).trials == []


def test_stored_model_rebuilds_the_same_regression(demo_session, tmp_path):
    from app.store import SessionStore

    rec = demo_session.model
    store = SessionStore(tmp_path)
    store.save(demo_session)
    model = store.load(demo_session.name).model  # the file's model computes as the learnt one
    tube = model.regress(rec.tube.t)
    assert tube.mean == pytest.approx(rec.tube.mean, abs=1e-15)
    assert tube.covariance == pytest.approx(rec.tube.cov, abs=1e-18)
    assert model.n_components == rec.n_components


def test_run_demo_saves_after_every_completed_step(tmp_path, scenario, monkeypatch):
    from app.pipeline import run_demo

    saved = []
    original = SessionStore.save

    def spy(self, session):
        path = original(self, session)
        back = read_session(path)  # every intermediate file is a valid session
        saved.append(
            (back.baseline is not None, len(back.trials), back.model is not None, len(back.runs))
        )
        return path

    monkeypatch.setattr(SessionStore, "save", spy)
    run_demo(scenario, seed=0, name="live", store=SessionStore(tmp_path))
    assert saved[0] == (True, 0, False, 0)
    assert [s[1] for s in saved[1:6]] == [1, 2, 3, 4, 5]
    assert saved[6] == (True, 5, True, 0)
    assert [s[3] for s in saved[7:]] == [1, 2, 3, 4, 5, 6]


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d["model"].update(trial_ids=[1, 99]), "trials \\[99\\] are not in the session"),
        (lambda d: d["runs"][0]["metrics"].update(success=True), "time_to_b"),
        (lambda d: d.update(schema_version="1"), "schema_version"),
        (lambda d: d.update(schema_version=True), "schema_version"),
        (lambda d: d["trials"][1].update(id=1), "ids must be unique"),
        (lambda d: d["model"].update(trial_ids=[1, 1, 2]), "trial_ids: must be unique"),
        (lambda d: d["model"].update(trial_ids=[]), "trial_ids"),
        (lambda d: d["runs"][1]["metrics"].update(time_to_b=-3.0), "time_to_b"),
        (lambda d: d["runs"][1].update(drop_time=-3.0), "drop_time"),
        (lambda d: d["trials"][0].update(created="yesterday-ish"), "not an ISO 8601 time"),
        (lambda d: d.update(created="soon"), "not an ISO 8601 time"),
        (lambda d: d["scenario"]["control"].update(rate_hz=500.0), "ms apart"),
        (lambda d: d["runs"][0].update(model_version=5), "newer than"),
        (lambda d: d["model"]["tube"].update(t=list(np.linspace(0, 100, 10))), "tube"),
        (
            lambda d: d["model"].update(covariances=[np.diag([1e-300] * 3).tolist()] * 6),
            "eigenvalue",
        ),
        (lambda d: d["trials"][0].update(t=[10**400] + [1.0] * 10), "not a rectangular"),
        (lambda d: d["trials"][0]["t"].update(dtype=["<f4"]), "unsupported array format"),
    ],
)
def test_inconsistent_sessions_are_refused(demo_session, mutate, match):
    d = _dump(demo_session)
    mutate(d)
    with pytest.raises(SessionFileError, match=match):
        parse_session(json.dumps(d), "f.json")


def test_negative_tube_covariance_is_refused(demo_session):
    d = _dump(demo_session)
    tube = demo_session.model.tube
    d["model"]["tube"]["cov"] = (-tube.cov).tolist()
    with pytest.raises(SessionFileError, match="positive semi-definite"):
        parse_session(json.dumps(d), "f.json")


def test_a_renamed_file_is_not_loaded_as_another_session(tmp_path, demo_session):
    store = SessionStore(tmp_path)
    path = store.save(demo_session)
    path.rename(tmp_path / "someone-else")
    with pytest.raises(SessionFileError, match="holds session 'demo'"):
        store.load("someone-else")


def test_session_files_are_private_to_their_owner(tmp_path, demo_session):
    path = SessionStore(tmp_path).save(demo_session)
    assert path.stat().st_mode & 0o077 == 0
    assert all(p.stat().st_mode & 0o077 == 0 for p in path.iterdir())


def as_version_1(d: dict) -> dict:
    """A session dump as the version-1 program wrote it (before the safety layer)."""
    d = json.loads(json.dumps(d))
    safety = d["scenario"].pop("safety")
    d["scenario"]["control"]["master_force_limit"] = safety["master_force_limit"]
    d.pop("events")
    d.pop("models_learnt")
    for rec in [d["baseline"], *d["trials"], *d["runs"]]:
        rec["id"] -= 1  # ids counted from 0 before version 3
    d["model"]["trial_ids"] = [i - 1 for i in d["model"]["trial_ids"]]
    d["model"].pop("notes")
    d["schema_version"] = 1
    return d


def test_a_version_1_file_is_migrated(demo_session):
    v1 = as_version_1(_dump(demo_session))
    v1["scenario"]["control"]["master_force_limit"] = 12.5
    migrated = parse_session(json.dumps(v1), "old.json")
    assert migrated.schema_version == SCHEMA_VERSION
    assert migrated.scenario.safety.master_force_limit == 12.5
    assert migrated.events == [] and migrated.models_learnt == demo_session.models_learnt
    same = replace(migrated, scenario=demo_session.scenario)
    assert same.model_dump_json() == demo_session.model_dump_json()


def test_a_version_1_file_without_models_learnt_counts_its_versions(demo_session):
    d = as_version_1(_dump(demo_session))
    d["model"]["version"] = 3
    assert parse_session(json.dumps(d), "f.json").models_learnt == 3


def test_a_version_1_file_is_still_validated_after_its_migration(demo_session):
    d = as_version_1(_dump(demo_session))
    d["scenario"]["control"]["master_force_limit"] = -4
    with pytest.raises(SessionFileError, match="scenario.safety.master_force_limit"):
        parse_session(json.dumps(d), "f.json")


def test_an_old_style_scenario_says_where_the_force_limit_went():
    with pytest.raises(ValidationError, match="moved to safety.master_force_limit"):
        Scenario.model_validate({"control": {"master_force_limit": 3.0}})


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d["runs"][0]["metrics"].update(rms_dev_n=-1.0), "rms_dev_n"),
        (lambda d: d["trials"][0]["metrics"].update(peak_f_master=-0.5), "peak_f_master"),
        (lambda d: d["trials"][0].update(seed=-1), "trials.0.seed"),
        (lambda d: d["runs"][0]["metrics"].update(sparc=0.5), "sparc"),
        (lambda d: d["runs"][0]["metrics"].update(share_in_tube=1.5), "share_in_tube"),
        (lambda d: d["runs"][0]["metrics"].update(n_speed_peaks=0), "n_speed_peaks"),
        (lambda d: d["trials"][0].update(id=10**30), "trials.0.id"),
        (lambda d: d.update(models_learnt=10**30), "models_learnt"),
    ],
)
def test_counts_and_magnitudes_cannot_be_negative_or_absurd(demo_session, mutate, match):
    d = _dump(demo_session)
    mutate(d)
    with pytest.raises(SessionFileError, match=match):
        parse_session(json.dumps(d), "f.json")


V1_FILE = Path(__file__).parent / "data" / "session_v1.json"  # written by the version-1 program


def test_a_file_the_version_1_program_wrote_loads(tmp_path):
    raw = json.loads(V1_FILE.read_text())
    assert raw["schema_version"] == 1 and "safety" not in raw["scenario"]
    session = read_session(V1_FILE)
    assert session.scenario.safety.master_force_limit == 30.0
    assert session.events == [] and len(session.trials) == 2 and len(session.runs) == 6
    for rec, stored in zip(session.runs, raw["runs"], strict=True):
        dumped = rec.metrics.model_dump()
        assert {name: dumped[name] for name in stored["metrics"]} == stored["metrics"]
        assert [dumped[name] for name in MOVEMENT_FIELDS] == [None] * len(MOVEMENT_FIELDS)
    store = SessionStore(tmp_path)
    store.save(session)  # written back as the current version
    again = json.loads((store.path(session.name) / "session.json").read_text())
    assert again["schema_version"] == SCHEMA_VERSION
    assert store.load(session.name).model_dump_json() == session.model_dump_json()


V2_FILE = Path(__file__).parent / "data" / "session_v2.json"  # written by the version-2 program
V4_METRICS = ("robot_work_share", "time_against_child")
DROP_METRICS = ("controlled", "drop_speed", "token_travel")  # filled from the arrays on reading


def test_a_file_the_version_2_program_wrote_loads_without_movement_metrics(tmp_path):
    raw = json.loads(V2_FILE.read_text())
    assert raw["schema_version"] == 2 and [t["id"] for t in raw["trials"]] == [0, 1]
    session = read_session(V2_FILE)
    assert [t.id for t in session.trials] == [1, 2] and session.model.trial_ids == [1, 2]
    recordings = [session.baseline, *session.trials, *session.runs]
    stored = [raw["baseline"], *raw["trials"], *raw["runs"]]
    for rec, old in zip(recordings, stored, strict=True):
        dumped = rec.metrics.model_dump()
        assert {name: dumped[name] for name in old["metrics"]} == old["metrics"]
        new = {*MOVEMENT_FIELDS, *V4_METRICS}  # new in versions 3 and 4
        assert set(dumped) - set(old["metrics"]) == new | set(DROP_METRICS)
        assert [dumped[name] for name in new] == [None] * len(new)
        if not rec.metrics.success:
            assert (dumped["controlled"], dumped["drop_speed"]) == (False, None)
            continue
        i = int(np.flatnonzero(np.isclose(rec.t, rec.drop_time))[0])  # the drop's sample
        v = np.gradient(rec.slave_xy, rec.t, axis=0)[i]
        assert dumped["drop_speed"] == pytest.approx(np.hypot(*v), rel=1e-9)
        steps = np.diff(rec.token_xy[i:], axis=0)
        assert dumped["token_travel"] == pytest.approx(np.hypot(*steps.T).sum(), rel=1e-9)
        limit = session.scenario.trial.placement_speed
        assert dumped["controlled"] is (dumped["drop_speed"] < limit)
    store = SessionStore(tmp_path)
    store.save(session)
    again = json.loads((store.path(session.name) / "session.json").read_text())
    assert again["schema_version"] == SCHEMA_VERSION
    assert again["runs"][0]["metrics"]["sparc"] is None
    assert store.load(session.name).model_dump_json() == session.model_dump_json()


def test_version_1_values_version_2_forbids_are_migrated_and_noted():
    raw = json.loads(V1_FILE.read_text())
    raw["scenario"]["control"]["master_force_limit"] = 200.0  # version 1 allowed up to 500 N
    raw["scenario"]["child"]["pseudonym"] = "Léa #2"
    session = parse_session(json.dumps(raw), "old.json")
    assert session.scenario.safety.master_force_limit == 100.0
    code = session.scenario.child.pseudonym
    assert code.startswith("child-") and len(code) == 12
    again = parse_session(json.dumps(raw), "old.json").scenario.child.pseudonym
    assert again != code  # random: a code derived from the name could be reversed by guessing
    (event,) = session.events
    assert event.kind == "migrated" and "lowered to 100 N" in event.detail
    assert f"replaced by {code}" in event.detail
    assert "Léa" not in session.model_dump_json()  # maybe a real name: not kept anywhere


def test_the_session_schema_loads_neither_the_learner_nor_the_simulator():
    """Reading or checking a session needs the schema only: no scikit-learn, no pymunk, no
    simulator and no viser are imported (measured in a fresh interpreter)."""
    import subprocess
    import sys

    code = (
        "import sys, app.session, app.store\n"
        "heavy = [m for m in ('sklearn', 'pymunk', 'viser', 'app.sim.world', 'app.learn.gmm',"
        " 'scipy.signal') if m in sys.modules]\n"
        "print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
