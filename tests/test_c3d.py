"""C3D export round-trip (skipped when the optional ezc3d is not installed)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from app.__main__ import main
from app.c3d import C3DExportError, export_c3d
from app.config import Scenario
from app.pipeline import run_demo
from app.session import Session
from app.store import SessionStore


@pytest.fixture(scope="module")
def session() -> Session:
    return run_demo(Scenario(n_demonstrations=1), seed=1, name="c3d")


def test_round_trip(session, tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    files = export_c3d(session, tmp_path / "c3d")
    recordings = [rec for _, rec in session.recordings()]
    assert len(files) == len(recordings) == 1 + 1 + 6
    assert sorted(p.name for p in (tmp_path / "c3d").iterdir()) == sorted(p.name for p in files)
    for path, rec in zip(files, recordings, strict=True):
        c = ezc3d.c3d(str(path))
        params = c["parameters"]
        assert params["POINT"]["RATE"]["value"][0] == session.scenario.control.rate_hz
        assert params["POINT"]["UNITS"]["value"] == ["m"]
        labels = list(params["POINT"]["LABELS"]["value"])
        assert labels[:3] == ["master", "slave", "token"]
        assert ("hand" in labels) == (rec.handle_xy is not None)
        assert ("target" in labels) == (rec.target_xy is not None)
        points = c["data"]["points"]
        assert points.shape == (4, len(labels), len(rec.t))
        fields = {"master": rec.master_xy, "slave": rec.slave_xy, "token": rec.token_xy}
        fields |= {"hand": rec.handle_xy, "target": rec.target_xy, "x_des": rec.x_des_xy}
        for i, name in enumerate(labels):
            np.testing.assert_allclose(points[:2, i].T, fields[name], rtol=1e-6, atol=1e-9)
            assert np.all(points[2, i] == 0)
        analog_labels = list(params["ANALOG"]["LABELS"]["value"])
        assert set(params["ANALOG"]["UNITS"]["value"]) == {"N"}
        analogs = c["data"]["analogs"][0]
        forces = {"f_child": rec.f_child_xy, "f_master": rec.f_master_xy}
        forces |= {"f_therapist": rec.f_therapist_xy}
        tn = {"f_child": rec.f_child_tn, "f_therapist": rec.f_therapist_tn}
        for j, name in enumerate(analog_labels):
            stem, axis = name.rsplit("_", 1)
            signal = (forces if axis in "xy" else tn)[stem]
            k = ("xy" if axis in "xy" else "TN").index(axis)
            np.testing.assert_allclose(analogs[j], signal[:, k], rtol=1e-6, atol=1e-9)
        assert ("f_therapist_x" in analog_labels) == (rec.f_therapist_xy is not None)
        assert ("f_child_T" in analog_labels) == (rec.f_child_tn is not None)
        event = params["EVENT"]
        events = dict(zip(event["LABELS"]["value"], event["TIMES"]["value"].T, strict=True))
        times = (("pick", rec.pick_time), ("drop", rec.drop_time))
        expected = {kind: t for kind, t in times if t is not None}
        assert set(events) == set(expected)
        for kind, (minutes, seconds) in events.items():
            assert 60 * minutes + seconds == pytest.approx(expected[kind] - rec.t[0], abs=1e-5)
        assert params["SUBJECTS"]["NAMES"]["value"] == [session.scenario.child.pseudonym]


def test_refuses_to_overwrite(session, tmp_path):
    pytest.importorskip("ezc3d")
    export_c3d(session, tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    with pytest.raises(C3DExportError, match="already holds c3d_baseline-1.c3d"):
        export_c3d(session, tmp_path)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == before


def test_without_ezc3d_says_how_to_install_it(session, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ezc3d", None)  # import ezc3d now raises ImportError
    with pytest.raises(C3DExportError, match=r"pip install -e '\.\[c3d\]'"):
        export_c3d(session, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_export_c3d(session, tmp_path, capsys):
    pytest.importorskip("ezc3d")
    path = SessionStore(tmp_path / "sessions").save(session)
    assert main(["export", str(path), "--c3d", str(tmp_path / "c3d")]) == 0
    assert "written as C3D" in capsys.readouterr().out
    assert len(list((tmp_path / "c3d").glob("c3d_*.c3d"))) == 8
    assert main(["export", str(path), "--c3d", str(tmp_path / "c3d")]) == 1  # would overwrite
    assert "already holds" in capsys.readouterr().err
