"""A session's samples as CSV: one row per sample, with the recording's phase and id.

Researchers open it in a spreadsheet or pandas. Columns carry their unit in the name; a signal a
recording does not have (the therapist's force in an assisted run, T-N signals before any model)
is an empty cell. Signals are stored as float32, so 7 significant digits hold all they have.

After ``phase`` and ``id`` each row carries its recording's help (:data:`HELP_COLUMNS`, the
same in every row of a run, empty for the baseline and the demonstrations): k along T and N
and the law (target, normal stiffness, fading rule or ``off``), so ``pandas.read_csv`` gives
every sample with the help it ran under; the damping, the mass and where a fading help came
from are in the metrics table (:mod:`app.metrics_table`), one row per recording, joined on
``phase`` and ``id``.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import TextIO

import numpy as np

from app.metrics_table import GAIN_COLUMNS, LAW_COLUMNS, cell, gain_values, law_values
from app.session import Recording, Session

# (column stem, recording field, axes, unit): every planar signal gives two columns
_PLANAR = (
    ("master", "master_xy", ("x", "y"), "m"),
    ("slave", "slave_xy", ("x", "y"), "m"),
    ("token", "token_xy", ("x", "y"), "m"),
    ("f_child", "f_child_xy", ("x", "y"), "N"),
    ("f_master", "f_master_xy", ("x", "y"), "N"),
    ("hand", "handle_xy", ("x", "y"), "m"),
    ("f_therapist", "f_therapist_xy", ("x", "y"), "N"),
    ("target", "target_xy", ("x", "y"), "m"),
    ("x_des", "x_des_xy", ("x", "y"), "m"),
    ("dev", "dev_tn", ("t", "n"), "m"),
    ("f_child", "f_child_tn", ("t", "n"), "N"),
    ("f_therapist", "f_therapist_tn", ("t", "n"), "N"),
)
# the recording's help, per row: k_T, k_N [N/m] and the law (app.metrics_table's names)
HELP_COLUMNS = GAIN_COLUMNS[:2] + LAW_COLUMNS[:3]
COLUMNS = ("phase", "id", *HELP_COLUMNS, "t_s") + tuple(
    f"{stem}_{axis}_{unit}" for stem, _, axes, unit in _PLANAR for axis in axes
)


def _rows(rec: Recording) -> np.ndarray:
    """The numeric columns of one recording, NaN where it has no such signal."""
    n = len(rec.t)
    data = np.full((n, 1 + 2 * len(_PLANAR)), np.nan)
    data[:, 0] = rec.t
    for j, (_, field, _, _) in enumerate(_PLANAR):
        signal = getattr(rec, field)
        if signal is not None:
            data[:, 1 + 2 * j : 3 + 2 * j] = signal
    return data


def write_session_csv(session: Session, out: TextIO) -> int:
    """Every recording of the session (baseline, trials, runs) as CSV into ``out``, one
    recording at a time: a stored session's recordings are read from their files one by one
    (through the bounded cache of :mod:`app.storage.folder`), so memory does not grow with the
    session. Returns the number of rows after the header."""
    out.write(",".join(COLUMNS) + "\n")
    rows = 0
    for _, lazy in session.recordings():
        rec = lazy.read_once()  # one recording in memory at a time, the cache left as it is
        buf = io.StringIO()
        np.savetxt(buf, _rows(rec), fmt="%.7g", delimiter=",")
        help_cells = [cell(v) for v in gain_values(rec)[:2] + law_values(rec)]  # k first
        prefix = ",".join([rec.kind.phase, str(rec.id), *help_cells]) + ","
        body = buf.getvalue().replace("nan", "")
        lines = body.splitlines()
        out.write("".join(prefix + line + "\n" for line in lines))
        rows += len(lines)
    return rows


def session_csv(session: Session) -> str:
    """Every recording of the session as one CSV text (see :func:`write_session_csv`)."""
    out = io.StringIO()
    write_session_csv(session, out)
    return out.getvalue()


def write_session_csv_zip(session: Session, path: Path, level: int = 1) -> int:
    """The CSV of :func:`write_session_csv` as ``<session>.csv`` inside a zip file at ``path``,
    streamed: memory stays that of one recording. Numeric CSV deflates about threefold (a
    300-recording session: 498 MiB of CSV, 159 MiB zipped at level 1). Returns the rows."""
    archive = zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=level)
    with archive, archive.open(f"{session.name}.csv", "w", force_zip64=True) as raw:
        out = io.TextIOWrapper(raw, encoding="utf-8", newline="")
        rows = write_session_csv(session, out)
        out.flush()
        out.detach()  # the archive closes the entry, not the wrapper
    return rows
