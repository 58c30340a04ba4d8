"""Motion-BIDS export: required files and fields, columns, values and events round-trip, CLI."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.__main__ import main
from app.bids import BidsExportError, export_bids, label
from app.config import Scenario
from app.kinds import RecordingKind
from app.pipeline import run_demo
from app.session import Recording, Session, replace
from app.store import SessionStore

# the specification's required columns of a motion channels.tsv, in this order
REQUIRED_CHANNEL_COLUMNS = ["name", "component", "type", "tracked_point", "units"]
CHANNEL_TYPES = {"ACCEL", "ANGACCEL", "GYRO", "JNTANG", "LATENCY", "MAGN", "MISC", "ORNT"}
CHANNEL_TYPES |= {"POS", "VEL"}
ENTITY = r"[A-Za-z0-9]+"
MOTION_NAME = re.compile(
    rf"sub-(?P<sub>{ENTITY})_ses-(?P<ses>{ENTITY})_task-(?P<task>{ENTITY})"
    rf"_tracksys-(?P<tracksys>{ENTITY})_acq-(?P<acq>{ENTITY})_run-(?P<run>[0-9]+)"
    r"_(?P<suffix>motion|channels|events)\.(?P<ext>tsv|json)"
)
BIDS_DATETIME = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d{1,6})?Z?")


@pytest.fixture(scope="module")
def session() -> Session:
    return run_demo(Scenario(n_demonstrations=2), seed=0, name="demo_1")


@pytest.fixture(scope="module")
def dataset(session, tmp_path_factory) -> tuple[Path, list[Path]]:
    out = tmp_path_factory.mktemp("bids") / "dataset"
    return out, export_bids(session, out)


def read_tsv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f, delimiter="\t"))


def recording_files(root: Path, rec: Recording) -> dict[str, Path]:
    folder = root / "sub-child1" / "ses-demo1" / "motion"
    stem = f"sub-child1_ses-demo1_task-pickplace_tracksys-robots_acq-{rec.kind.phase}_run-{rec.id}"
    return {
        kind: folder / f"{stem}_{kind}"
        for kind in ("motion.tsv", "motion.json", "channels.tsv", "events.tsv")
    }


def test_dataset_level_files(dataset, session):
    root, files = dataset
    assert sorted(p for p in root.rglob("*") if p.is_file()) == files
    desc = json.loads((root / "dataset_description.json").read_text())
    assert desc["Name"] and desc["DatasetType"] == "raw"
    major, minor, _ = map(int, desc["BIDSVersion"].split("."))
    assert (major, minor) >= (1, 9)  # the motion modality is in BIDS since 1.9
    assert desc["GeneratedBy"][0]["Name"] == "cp-play"
    rows = read_tsv(root / "participants.tsv")
    assert rows == [{"participant_id": "sub-child1", "pseudonym": session.scenario.child.pseudonym}]
    assert "pseudonym" in json.loads((root / "participants.json").read_text())
    assert (root / "README.md").read_text().strip()


def test_every_recording_has_its_files_and_required_fields(dataset, session):
    root, files = dataset
    recordings = [rec for _, rec in session.recordings()]
    motion = [p for p in files if p.name.endswith("_motion.tsv")]
    assert len(motion) == len(recordings) == 1 + 2 + 6
    for p in files:
        if p.parent.name == "motion":
            m = MOTION_NAME.fullmatch(p.name)
            assert m, p.name
            assert m["acq"] in {k.phase for k in RecordingKind} and m["task"] == "pickplace"
    for rec in recordings:
        paths = recording_files(root, rec)
        side = json.loads(paths["motion.json"].read_text())
        assert side["TaskName"] == "pickplace"
        assert side["SamplingFrequency"] == session.scenario.control.rate_hz
        assert side["TrackingSystemName"]
        channels = read_tsv(paths["channels.tsv"])
        assert list(channels[0])[:5] == REQUIRED_CHANNEL_COLUMNS
        assert side["MotionChannelCount"] == len(channels)
        for kind in ("POS", "MISC", "LATENCY"):
            count = side["MiscChannelCount" if kind == "MISC" else f"{kind}ChannelCount"]
            assert count == sum(c["type"] == kind for c in channels)
        assert side["TrackedPointsCount"] == len({c["tracked_point"] for c in channels}) - 1
        for c in channels:
            assert c["type"] in CHANNEL_TYPES
            if c["type"] == "POS":
                assert c["units"] == "m" and c["component"] == c["name"][-1] in "xy"
            if c["name"].startswith("f_"):
                assert c["type"] == "MISC" and c["units"] == "N"
            if c["name"].endswith(("_T", "_N")):
                assert c["component"] == "n/a" and c["reference_frame"] == "tn"
        names = [c["name"] for c in channels]
        assert len(set(names)) == len(names)
        assert ("dev_T" in names) == (rec.dev_tn is not None)
        assert ("hand_x" in names) == (rec.handle_xy is not None)


def test_motion_values_round_trip_against_the_session(dataset, session):
    root, _ = dataset
    for _, rec in session.recordings():
        paths = recording_files(root, rec)
        text = paths["motion.tsv"].read_text()
        first = text.splitlines()[0].split("\t")
        [float(v) for v in first]  # no header row: the first line is numbers
        data = np.loadtxt(paths["motion.tsv"], delimiter="\t", ndmin=2)
        channels = read_tsv(paths["channels.tsv"])
        assert data.shape == (len(rec.t), len(channels))
        np.testing.assert_allclose(data[:, 0], rec.t - rec.t[0], rtol=0, atol=5.1e-7)
        fields = {
            "master": rec.master_xy,
            "slave": rec.slave_xy,
            "token": rec.token_xy,
            "f_child": rec.f_child_xy,
            "f_master": rec.f_master_xy,
            "hand": rec.handle_xy,
            "f_therapist": rec.f_therapist_xy,
            "target": rec.target_xy,
            "x_des": rec.x_des_xy,
        }
        for j, c in enumerate(channels[1:], start=1):
            stem, axis = c["name"].rsplit("_", 1)
            if axis in "xy":
                expected = fields[stem][:, "xy".index(axis)]
            else:
                tn = {
                    "dev": rec.dev_tn,
                    "f_child": rec.f_child_tn,
                    "f_therapist": rec.f_therapist_tn,
                }
                expected = tn[stem][:, "TN".index(axis)]
            # 7 significant digits: relative error at most half a unit in the 7th digit
            np.testing.assert_allclose(data[:, j], expected, rtol=5.01e-7, atol=0, err_msg=c)


def test_events_are_the_pick_and_drop_times(dataset, session):
    root, _ = dataset
    for _, rec in session.recordings():
        path = recording_files(root, rec)["events.tsv"]
        times = (("pick", rec.pick_time), ("drop", rec.drop_time))
        expected = [(kind, t) for kind, t in times if t is not None]
        if not expected:
            assert not path.exists()
            continue
        rows = read_tsv(path)
        assert list(rows[0]) == ["onset", "duration", "trial_type"]
        assert [r["trial_type"] for r in rows] == [k for k, _ in expected]
        for r, (_, t) in zip(rows, expected, strict=True):
            assert float(r["onset"]) == pytest.approx(t - rec.t[0], abs=1e-6)
            assert float(r["duration"]) == 0.0
    levels = json.loads((root / "task-pickplace_events.json").read_text())["trial_type"]["Levels"]
    assert set(levels) == {"pick", "drop"}


def test_scans_list_every_recording(dataset, session):
    root, files = dataset
    ses = root / "sub-child1" / "ses-demo1"
    rows = read_tsv(ses / "sub-child1_ses-demo1_scans.tsv")
    assert sorted(ses / r["filename"] for r in rows) == sorted(
        p for p in files if p.name.endswith("_motion.tsv")
    )
    for r in rows:
        assert BIDS_DATETIME.fullmatch(r["acq_time"]), r["acq_time"]
    described = json.loads((ses / "sub-child1_ses-demo1_scans.json").read_text())
    assert set(rows[0]) - {"filename", "acq_time"} == set(described)


def test_the_official_validator_finds_no_error(dataset):
    exe = shutil.which("bids-validator-deno", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.skip("bids-validator-deno is not installed (pip install -e '.[test]')")
    root, _ = dataset
    done = subprocess.run(
        [exe, str(root), "--json"], capture_output=True, text=True, timeout=300, check=False
    )
    report = json.loads(done.stdout)
    errors = [i for i in report["issues"]["issues"] if i["severity"] == "error"]
    assert errors == []
    assert report["summary"]["modalities"] == ["motion"]
    assert report["summary"]["subjects"] == ["child1"]
    assert done.returncode == 0


def test_labels_keep_letters_and_digits_only(session, tmp_path):
    assert label("child-07") == "child07"
    assert label("lion cub.2") == "lioncub2"
    child = session.scenario.child.model_copy(update={"pseudonym": "lion cub.2"})
    renamed = replace(session, scenario=session.scenario.model_copy(update={"child": child}))
    files = export_bids(renamed, tmp_path / "ds")
    assert (tmp_path / "ds" / "sub-lioncub2" / "ses-demo1").is_dir()
    assert all("sub-lioncub2" in p.name for p in files if p.parent.name == "motion")
    with pytest.raises(BidsExportError, match="no letter or digit"):
        label("-._")


def test_refuses_a_folder_that_is_not_empty_and_leaves_nothing_on_failure(
    session, tmp_path, monkeypatch
):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(BidsExportError, match="busy: the folder is not empty"):
        export_bids(session, busy)
    assert [p.name for p in busy.iterdir()] == ["notes.txt"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(BidsExportError, match="is not a folder"):
        export_bids(session, tmp_path / "file")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert export_bids(session, empty)  # an empty folder is fine
    calls = []

    def failing_write(self, *args, **kwargs):
        calls.append(self)
        if len(calls) > 5:
            raise OSError(28, "No space left on device")
        return original(self, *args, **kwargs)

    original = Path.write_text
    monkeypatch.setattr(Path, "write_text", failing_write)
    with pytest.raises(OSError, match="No space"):
        export_bids(session, tmp_path / "half")
    monkeypatch.undo()
    assert not (tmp_path / "half").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy", "empty", "file"]


def test_cli_export(session, tmp_path, capsys):
    store = SessionStore(tmp_path / "sessions")
    path = store.save(session)
    assert main(["export", str(path), "--bids", str(tmp_path / "a")]) == 0
    assert "Motion-BIDS" in capsys.readouterr().out
    assert (tmp_path / "a" / "dataset_description.json").is_file()
    by_name = ["export", "demo_1", "--sessions", str(store.directory), "--bids"]
    assert main([*by_name, str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "participants.tsv").is_file()
    capsys.readouterr()
    assert main([*by_name, str(tmp_path / "a")]) == 1  # not empty
    err = capsys.readouterr().err
    assert "not empty" in err and "Traceback" not in err
    assert main(["export", "nosuch", "--sessions", str(store.directory), "--bids", "x"]) == 1
    assert "nosuch: no such session file, and no session 'nosuch'" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["export", str(bad), "--bids", str(tmp_path / "c")]) == 1
    assert "bad.json" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
    assert main(["export", str(path)]) == 1
    assert (
        "give --bids DIR, --c3d DIR and/or --samples FILE.csv|FILE.zip" in capsys.readouterr().err
    )
