"""A session as C3D files (the biomechanics exchange format), one file per recording.

Needs the optional extra ``[c3d]`` (ezc3d). Each file holds, at the control rate:

- points (POINT, in m, z = 0 on the planar table): master, slave and token, and the therapist's
  hand, the moving target mu_t and the desired master position when the recording has them;
- analog channels (ANALOG, in N, one sample per frame): the child's force and the master's
  command in x, y, the therapist's force when present, and the T-N forces once a model exists;
- events (EVENT): ``pick`` and ``drop`` at their times from the first frame;
- SUBJECTS:NAMES: the child's pseudonym.

Files are named ``<session>_<phase>-<id>.c3d`` (phase: baseline, demonstration, assisted),
like the runs of the BIDS export. C3D stores float32, as the session does: values round-trip.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.session import Recording, Session

# (Recording field, label) in file order; a field the recording lacks is left out
POINTS = (
    ("master_xy", "master"),
    ("slave_xy", "slave"),
    ("token_xy", "token"),
    ("handle_xy", "hand"),
    ("target_xy", "target"),
    ("x_des_xy", "x_des"),
)
ANALOGS = (
    ("f_child_xy", ("f_child_x", "f_child_y")),
    ("f_master_xy", ("f_master_x", "f_master_y")),
    ("f_therapist_xy", ("f_therapist_x", "f_therapist_y")),
    ("f_child_tn", ("f_child_T", "f_child_N")),
    ("f_therapist_tn", ("f_therapist_T", "f_therapist_N")),
)


class C3DExportError(ValueError):
    """The C3D export cannot run or cannot write where asked."""


def _ezc3d():
    try:
        import ezc3d
    except ImportError:
        raise C3DExportError(
            "C3D export needs the ezc3d package: pip install -e '.[c3d]'"
        ) from None
    return ezc3d


def recording_c3d(session: Session, rec: Recording):
    """One recording as an ``ezc3d.c3d`` object (not yet written)."""
    ezc3d = _ezc3d()
    rate = session.scenario.control.rate_hz
    c = ezc3d.c3d()
    points = [(label, getattr(rec, f)) for f, label in POINTS if getattr(rec, f) is not None]
    xyz1 = np.zeros((4, len(points), len(rec.t)))  # homogeneous x, y, z, 1 per point and frame
    for i, (_, xy) in enumerate(points):
        xyz1[:2, i] = xy.T
    xyz1[3] = 1.0
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(label for label, _ in points)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    c["data"]["points"] = xyz1
    analogs = [
        (label, getattr(rec, f)[:, k])
        for f, labels in ANALOGS
        if getattr(rec, f) is not None
        for k, label in enumerate(labels)
    ]
    c["parameters"]["ANALOG"]["RATE"]["value"] = [rate]  # one analog sample per frame
    c["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(label for label, _ in analogs)
    c["parameters"]["ANALOG"]["UNITS"]["value"] = tuple("N" for _ in analogs)
    c["data"]["analogs"] = np.array([[values for _, values in analogs]])
    t0 = float(rec.t[0])
    for kind, t in (("pick", rec.pick_time), ("drop", rec.drop_time)):
        if t is not None:
            minutes, seconds = divmod(t - t0, 60.0)  # C3D event times: [minutes, seconds]
            c.add_event([int(minutes), seconds], context="General", label=kind)
    c.add_parameter("SUBJECTS", "NAMES", [session.scenario.child.pseudonym])
    return c


def export_c3d(session: Session, out_dir: str | Path) -> list[Path]:
    """Write every recording of ``session`` as a C3D file in ``out_dir``; returns the files.

    Refuses to overwrite: a file of the same name in ``out_dir`` is an error.
    """
    _ezc3d()
    out = Path(out_dir)
    names = [
        (out / f"{session.name}_{rec.kind.phase}-{rec.id}.c3d", rec)
        for _, rec in session.recordings()
    ]
    taken = [p.name for p, _ in names if p.exists()]
    if taken:
        raise C3DExportError(f"{out}: already holds {', '.join(taken)}: choose another folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise C3DExportError(f"{out}: cannot create the folder ({e.strerror})") from None
    for path, rec in names:
        tmp = path.with_name(f".{path.stem}.tmp.c3d")
        recording_c3d(session, rec).write(str(tmp))
        tmp.replace(path)  # a reader never sees half a file
    return [p for p, _ in names]
