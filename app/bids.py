"""A session as a Motion-BIDS dataset (BIDS 1.10, motion modality), for standard tools.

Layout (one subject, one session, one tracking system ``tracksys-robots``)::

    dataset_description.json  README.md  participants.tsv  participants.json
    task-pickplace_events.json
    sub-<child>/ses-<session>/sub-<child>_ses-<session>_scans.tsv
    sub-<child>/ses-<session>/motion/
        sub-<child>_ses-<session>_task-pickplace_tracksys-robots_acq-<phase>_run-<i>_motion.tsv
        and the same stem's _motion.json, _channels.tsv, _channels.json, _events.tsv

Every recording (the unassisted baseline, each demonstration, each assisted run) is one motion
file: ``acq-baseline``, ``acq-demonstration`` or ``acq-assisted`` tells the phase and ``run-<i>``
is the recording's id in the session plus one. Labels: BIDS labels are letters and digits only,
so the child's pseudonym and the session's name are mapped to labels by dropping every other
character (``child-07`` -> ``sub-child07``, ``demo_2`` -> ``ses-demo2``); the pseudonym itself is
kept in participants.tsv. The mapping is not one-to-one (``child-1`` and ``child_1`` both give
``child1``): an export holds one child, but merging exports of children whose pseudonyms differ
only in punctuation would mix them. Signals are written as text with 7 significant digits (the
session stores them as float32, so nothing is lost); the sample latencies to the microsecond.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from datetime import UTC, datetime, timedelta
from enum import StrEnum
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import NamedTuple

import numpy as np

from app.session import Recording, Session

BIDS_VERSION = "1.10.0"
TASK = "pickplace"
TRACKSYS = "robots"
_NOT_LABEL = re.compile(r"[^A-Za-z0-9]")


class ChannelType(StrEnum):
    """The Motion-BIDS channel types this export uses."""

    LATENCY = "LATENCY"
    POS = "POS"
    MISC = "MISC"


class Frame(StrEnum):
    """Levels of the channels' ``reference_frame`` column."""

    GLOBAL = "global"
    TN = "tn"


class Signal(NamedTuple):
    field: str  # Recording field, shape (N, 2)
    stem: str  # channel names are stem_x, stem_y (global) or stem_T, stem_N (tn)
    type: ChannelType
    tracked_point: str
    units: str
    frame: Frame
    description: str


POS, MISC = ChannelType.POS, ChannelType.MISC
GLOBAL, TN = Frame.GLOBAL, Frame.TN
# every planar signal a Recording may hold, in channel order
SIGNALS = (
    Signal("master_xy", "master", POS, "MasterHandle", "m", GLOBAL, "master handle position"),
    Signal("slave_xy", "slave", POS, "SlaveEndEffector", "m", GLOBAL, "slave end-effector"),
    Signal("token_xy", "token", POS, "Token", "m", GLOBAL, "token centre"),
    Signal("handle_xy", "hand", POS, "TherapistHand", "m", GLOBAL, "therapist's hand"),
    Signal("target_xy", "target", POS, "Target", "m", GLOBAL, "moving target mu_t of the GMR"),
    Signal("x_des_xy", "x_des", POS, "MasterSetpoint", "m", GLOBAL, "desired master position"),
    Signal("f_child_xy", "f_child", MISC, "MasterHandle", "N", GLOBAL, "child's force F_ch"),
    Signal("f_master_xy", "f_master", MISC, "MasterHandle", "N", GLOBAL, "master command F_m"),
    Signal("f_therapist_xy", "f_therapist", MISC, "TherapistHand", "N", GLOBAL, "force F_th"),
    Signal("dev_tn", "dev", MISC, "MasterHandle", "m", TN, "master position minus mu_t"),
    Signal("f_child_tn", "f_child", MISC, "MasterHandle", "N", TN, "child's force F_ch"),
    Signal("f_therapist_tn", "f_therapist", MISC, "TherapistHand", "N", TN, "force F_th"),
)
# the other channel types of the specification: their counts are 0 here
OTHER_TYPES = ("ACCEL", "ANGACCEL", "GYRO", "JNTANG", "MAGN", "ORNT", "VEL")
SCAN_COLUMNS = {
    "recording_id": "the recording's id in the session (run index minus one)",
    "preset": "the Table 1 assistance preset of an assisted run",
    "success": "whether the token was placed in box B (yes/no)",
}
CHANNEL_COLUMNS = (
    "name",
    "component",
    "type",
    "tracked_point",
    "units",
    "reference_frame",
    "description",
)
EVENT_COLUMNS = ("onset", "duration", "trial_type")
_FRAMES = {
    Frame.GLOBAL: {
        "SpatialAxes": "RF_",
        "Description": "the task frame: the table's centre is the origin, x to the child's "
        "right, y away from the child (forward); planar, no z",
    },
    Frame.TN: {
        "Description": "tangential (T) and normal (N) axes of the learnt GMR mean at each "
        "sample: T along the mean's direction of travel, N 90 degrees counter-clockwise of T"
    },
}


class BidsExportError(ValueError):
    """The export cannot be written where asked; the message says why."""


def label(text: str) -> str:
    """A BIDS label from a pseudonym or a session name: its letters and digits only."""
    out = _NOT_LABEL.sub("", text)
    if not out:
        raise BidsExportError(f"{text!r} has no letter or digit to make a BIDS label from")
    return out


def _software_version() -> str:
    try:
        return version("app")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def _tsv(rows: list[tuple], header: tuple[str, ...] | None = None) -> str:
    lines = [] if header is None else ["\t".join(header)]
    lines += ["\t".join("n/a" if v is None else str(v) for v in row) for row in rows]
    return "\n".join(lines) + "\n"


def _json(obj: dict) -> str:
    return json.dumps(obj, indent=2, ensure_ascii=False) + "\n"


def _bids_time(t: datetime) -> str:
    """A time as BIDS writes it: UTC, ``YYYY-MM-DDThh:mm:ss[.ffffff]Z``."""
    t = (t if t.tzinfo else t.replace(tzinfo=UTC)).astimezone(UTC)
    return t.replace(tzinfo=None).isoformat() + "Z"


def _channels(rec: Recording) -> list[tuple[Signal | None, tuple]]:
    """The channels of one recording: (signal or None for the latency, channels.tsv row)."""
    latency = (
        "latency",
        "n/a",
        ChannelType.LATENCY,
        "n/a",
        "s",
        "n/a",
        "time from the first sample",
    )
    rows: list[tuple[Signal | None, tuple]] = [(None, latency)]
    for s in SIGNALS:
        if getattr(rec, s.field) is None:
            continue
        axes = ("x", "y") if s.frame == Frame.GLOBAL else ("T", "N")
        for axis in axes:
            component = axis if s.frame == Frame.GLOBAL else "n/a"
            name = f"{s.stem}_{axis}"
            rows.append(
                (s, (name, component, s.type, s.tracked_point, s.units, s.frame, s.description))
            )
    return rows


def motion_table(rec: Recording) -> np.ndarray:
    """The recording's samples, one column per channel of :func:`channel_rows`."""
    cols = [rec.t - rec.t[0]]
    for s in SIGNALS:
        signal = getattr(rec, s.field)
        if signal is not None:
            cols += [signal[:, 0], signal[:, 1]]
    return np.column_stack(cols)


def channel_rows(rec: Recording) -> list[tuple]:
    """The rows of the recording's channels.tsv (without its header)."""
    return [row for _, row in _channels(rec)]


def _motion_tsv(rec: Recording) -> str:
    data = motion_table(rec)
    latency = [f"{v:.6f}" for v in data[:, 0]]  # LATENCY: s[.000000]
    rest = [("\t".join(f"{v:.7g}" for v in row)) for row in data[:, 1:]]
    return "".join(f"{a}\t{b}\n" for a, b in zip(latency, rest, strict=True))


def _sidecar(session: Session, rec: Recording) -> dict:
    channels = _channels(rec)
    count = {t: sum(row[2] == t for _, row in channels) for t in ChannelType}
    points = {s.tracked_point for s, _ in channels if s is not None}
    fs = session.scenario.control.rate_hz
    return {
        "TaskName": TASK,
        "TaskDescription": "move the token from box A to box B with the master robot; the "
        "slave robot carries it (baseline without help, a therapist's demonstration, or an "
        "assisted run with tangential-normal impedance)",
        "Instructions": "move the token from box A into box B",
        "SamplingFrequency": fs,
        "SamplingFrequencyEffective": fs,
        "TrackingSystemName": "master and slave robots (cp-play simulator)",
        "Manufacturer": "cp-play",
        "ManufacturersModelName": "simulated planar master and slave robots",
        "SoftwareVersions": _software_version(),
        "RecordingDuration": round(len(rec.t) / fs, 6),
        "MotionChannelCount": len(channels),
        "POSChannelCount": count[ChannelType.POS],
        "MiscChannelCount": count[ChannelType.MISC],
        "LATENCYChannelCount": count[ChannelType.LATENCY],
        **{f"{t}ChannelCount": 0 for t in OTHER_TYPES},
        "TrackedPointsCount": len(points),
        "SubjectArtefactDescription": "n/a",
        "MissingValues": "n/a",  # every signal written has every sample
    }


def _channels_json() -> dict:
    return {
        "reference_frame": {
            "Description": "the frame of the channel's axes",
            "Levels": {frame.value: desc for frame, desc in _FRAMES.items()},
        }
    }


def _events(rec: Recording) -> list[tuple]:
    t0 = float(rec.t[0])
    events = [("pick", rec.pick_time), ("drop", rec.drop_time)]
    return [(f"{t - t0:.6f}", "0", kind) for kind, t in events if t is not None]


def _files(session: Session) -> dict[str, str]:
    """Every file of the dataset: relative path -> text."""
    sub, ses = label(session.scenario.child.pseudonym), label(session.name)
    base = f"sub-{sub}/ses-{ses}"
    files = {
        "dataset_description.json": _json(
            {
                "Name": f"cp-play session {session.name}",
                "BIDSVersion": BIDS_VERSION,
                "DatasetType": "raw",
                "GeneratedBy": [
                    {
                        "Name": "cp-play",
                        "Version": _software_version(),
                        "Description": "robot-assisted play learnt from a therapist's "
                        "demonstration (GMM/GMR, tangential-normal impedance)",
                    }
                ],
            }
        ),
        "README.md": f"# cp-play session {session.name}\n\nOne child (pseudonym "
        f"{session.scenario.child.pseudonym}) moving a token from box A to box B with a "
        "master-slave robot pair: an unassisted baseline (acq-baseline), a therapist's "
        "demonstrations (acq-demonstration) and assisted runs (acq-assisted). Positions in m in "
        "the task frame, forces in N; T-N signals in the frame of the learnt GMR mean.\n",
        "participants.tsv": _tsv(
            [(f"sub-{sub}", session.scenario.child.pseudonym)], ("participant_id", "pseudonym")
        ),
        "participants.json": _json(
            {"pseudonym": {"Description": "the child's pseudonym in the session (never a name)"}}
        ),
        f"task-{TASK}_events.json": _json(
            {
                "trial_type": {
                    "Description": "what happened",
                    "Levels": {"pick": "the token was picked in box A", "drop": "it was dropped"},
                },
                "onset": {"Description": "time from the first sample", "Units": "s"},
                "duration": {"Description": "instantaneous events", "Units": "s"},
                "StimulusPresentation": {
                    "SoftwareName": "cp-play",
                    "SoftwareVersion": _software_version(),
                },
            }
        ),
    }
    scans = []
    for _, rec in session.recordings():
        stem = (
            f"sub-{sub}_ses-{ses}_task-{TASK}_tracksys-{TRACKSYS}_acq-{rec.kind.phase}_run-{rec.id}"
        )
        motion = f"motion/{stem}_motion.tsv"
        files[f"{base}/{motion}"] = _motion_tsv(rec)
        files[f"{base}/motion/{stem}_motion.json"] = _json(_sidecar(session, rec))
        files[f"{base}/motion/{stem}_channels.tsv"] = _tsv(channel_rows(rec), CHANNEL_COLUMNS)
        files[f"{base}/motion/{stem}_channels.json"] = _json(_channels_json())
        events = _events(rec)
        if events:
            files[f"{base}/motion/{stem}_events.tsv"] = _tsv(events, EVENT_COLUMNS)
        duration = timedelta(seconds=len(rec.t) / session.scenario.control.rate_hz)
        started = datetime.fromisoformat(rec.created) - duration  # created: when it finished
        scans.append(
            (
                motion,
                _bids_time(started),
                rec.id,
                rec.gains.preset if rec.gains is not None else None,
                "yes" if rec.metrics.success else "no",
            )
        )
    files[f"{base}/sub-{sub}_ses-{ses}_scans.tsv"] = _tsv(
        scans, ("filename", "acq_time", *SCAN_COLUMNS)
    )
    files[f"{base}/sub-{sub}_ses-{ses}_scans.json"] = _json(
        {name: {"Description": text} for name, text in SCAN_COLUMNS.items()}
    )
    return files


def export_bids(session: Session, out_dir: str | Path) -> list[Path]:
    """Write ``session`` as a Motion-BIDS dataset in ``out_dir``; returns the files written.

    The dataset is written into a temporary folder beside ``out_dir`` and renamed into place,
    so a failed export leaves nothing half-written. ``out_dir`` must not exist or be empty. The
    folder is private to the user (mode 0700, as the session store's): it holds a child's data;
    share it on purpose.
    """
    out = Path(out_dir)
    if out.exists():
        if not out.is_dir():
            raise BidsExportError(f"{out}: exists and is not a folder: choose a new folder")
        if any(out.iterdir()):
            raise BidsExportError(
                f"{out}: the folder is not empty: choose a new or empty folder (an export never "
                "writes over other files)"
            )
    files = _files(session)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    except OSError as e:
        raise BidsExportError(f"{out.parent}: cannot create the folder ({e.strerror})") from None
    try:
        for rel, text in files.items():
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        if out.exists():
            out.rmdir()  # empty, checked above
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sorted(out / rel for rel in files)
