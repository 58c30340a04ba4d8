"""A session's metrics as tables, one row per recording: every :class:`~app.metrics.Metrics`
field as CSV, for a spreadsheet or pandas (``python -m app metrics``); and the main ones as the
text table ``python -m app demo`` and ``check`` print.

A column is named after its field with the field's SI unit appended, as in the samples CSV of
:mod:`app.export` (``time_to_b_s``, ``peak_speed_m_per_s``; a ratio or a count has none); the
unit is read from the field's description, so the table follows the schema. A metric a
recording does not have (no model, no movement, a file older than schema version 3) is an empty
cell. Numbers are written with all their digits (``repr``), so the table holds what the file
holds. Then the help of a run (:data:`HELP_COLUMNS`, empty for the baseline and the
demonstrations): its gains (m, c, k along T and N, as in (23)/(24)), its law (``target``,
``normal_stiffness``, ``adapt``: the fading rule or ``off``) and ``faded_from``, the run whose
gains its fading help started from (:func:`app.assist.run_help.faded_from`). A last column,
``placement``, says in words how the token ended (:class:`~app.metrics.Placement`):
``placed``, ``flung`` (dropped in B while the slave moved faster than
``trial.placement_speed``), ``not placed``.
"""

from __future__ import annotations

import csv
import io
import re

from app.assist.run_help import adapt_value, faded_from, run_law
from app.config import ImpedanceGains
from app.kinds import RecordingKind
from app.metrics import Metrics, flung_words, placement
from app.session import Recording, Session

_UNIT = re.compile(r"\[([^\]]+)\]\s*$")  # a description ends in its unit: "... [m/s]"
RECORDING_COLUMNS = ("phase", "id", "preset", "model_version")


def unit(name: str, model: type = Metrics) -> str | None:
    """The SI unit of the field ``name`` of ``model`` as its description states it, or None
    (a yes/no field)."""
    found = _UNIT.search(model.model_fields[name].description or "")
    return found[1] if found else None


def suffix(u: str | None) -> str:
    """What a unit becomes in a column name: '' for none or a dimensionless '-', else '_N',
    '_m_per_s', '_N_s_per_m'."""
    return "" if u in (None, "-") else "_" + u.replace("/", "_per_").replace(" ", "_")


def column(name: str) -> str:
    """The column of the Metrics field ``name``: the name with its unit (``duration_s``)."""
    return name + suffix(unit(name))


METRIC_COLUMNS = tuple(column(name) for name in Metrics.model_fields)
_AXES = (("tangential", "t"), ("normal", "n"))
# a run's gains: m, c, k of each direction with their unit (k_t_N_per_m, c_n_N_s_per_m, m_t_kg)
GAIN_COLUMNS = tuple(
    f"{name}_{axis}{suffix(unit(name, ImpedanceGains))}"
    for name in ("k", "c", "m")
    for _, axis in _AXES
)
LAW_COLUMNS = ("target", "normal_stiffness", "adapt", "faded_from")
HELP_COLUMNS = GAIN_COLUMNS + LAW_COLUMNS
DERIVED_COLUMNS = ("placement",)
COLUMNS = RECORDING_COLUMNS + METRIC_COLUMNS + HELP_COLUMNS + DERIVED_COLUMNS


def cell(value: object) -> str:
    """A CSV cell: '' for None, true/false, the shortest repr that reads back to the float."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def recordings(session: Session) -> list[Recording]:
    """The session's recordings in the order they were made: baseline, trials, runs."""
    return ([session.baseline] if session.baseline else []) + session.trials + session.runs


def gain_values(rec: Recording) -> list[float | None]:
    """A run's k, c, m along T and N, in the order of :data:`GAIN_COLUMNS` (None: no run)."""
    if rec.kind is not RecordingKind.ASSISTED or rec.gains is None:
        return [None] * len(GAIN_COLUMNS)
    return [
        getattr(getattr(rec.gains, side), name) for name in ("k", "c", "m") for side, _ in _AXES
    ]


def law_values(rec: Recording) -> list[str | None]:
    """A run's target, normal stiffness and fading rule ('off'), as stored (None: no run)."""
    if rec.kind is not RecordingKind.ASSISTED:
        return [None] * 3
    law = run_law(rec)
    return [law.target.value, law.normal_stiffness.value, adapt_value(law)]


def help_values(session: Session, rec: Recording) -> list[object]:
    """The cells of :data:`HELP_COLUMNS` of one recording (empty for a non-run)."""
    before = faded_from(session, rec)
    return [*gain_values(rec), *law_values(rec), before.id if before else None]


def metrics_rows(session: Session) -> list[list[str]]:
    """One row of cells per recording, in the order of :data:`COLUMNS`."""
    rows = []
    for rec in recordings(session):
        preset = rec.gains.preset if rec.gains is not None else None
        head = [rec.kind.phase, rec.id, preset, rec.model_version]
        values = head + list(rec.metrics.model_dump().values()) + help_values(session, rec)
        rows.append([cell(v) for v in [*values, placement(rec.metrics)]])
    return rows


def metrics_csv(session: Session) -> str:
    """The session's metrics as CSV text, a header and one row per recording."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    writer.writerows(metrics_rows(session))
    return out.getvalue()


# --- the main ones, as text ---------------------------------------------------------------------


def success_words(m: Metrics) -> str:
    """'yes', 'no', or for a token flung into B 'yes (flung, 1.0 m/s)'."""
    if not m.success:
        return "no"
    flung = flung_words(m)
    return "yes" if flung is None else f"yes ({flung})"


def _label(rec: Recording) -> str:
    if rec.kind is RecordingKind.UNASSISTED:
        return "unassisted"
    if rec.kind is RecordingKind.DEMONSTRATION:
        return f"demonstration {rec.id}"
    return rec.gains.preset or f"assisted {rec.id}"


def summary_rows(session: Session) -> list[dict]:
    """One row per recording: the figures the demo table shows."""
    rows = []
    for rec in recordings(session):
        m = rec.metrics
        rows.append(
            {
                "run": _label(rec),
                "kind": rec.kind,
                "success": m.success,
                "controlled": m.controlled,
                "drop_speed_m_per_s": m.drop_speed,
                "placed": success_words(m),
                "time_to_b_s": m.time_to_b,
                "rms_dev_t_m": m.rms_dev_t,
                "rms_dev_n_m": m.rms_dev_n,
                "peak_f_child_n": m.peak_f_child,
                "sparc": m.sparc,
                "share_in_tube": m.share_in_tube,
            }
        )
    return rows


def format_table(rows: list[dict]) -> str:
    """The rows as a fixed-width text table (deviations in mm, the share in the tube in %)."""

    def num(v: float | None, scale: float = 1.0, fmt: str = "{:.2f}") -> str:
        return "-" if v is None else fmt.format(v * scale)

    w = max([7] + [len(r["placed"]) for r in rows])  # 'yes (flung, 1.0 m/s)' widens it
    head = (
        f"{'run':<16} {'success':>{w}} {'time to B [s]':>13} {'RMS T [mm]':>10} "
        f"{'RMS N [mm]':>10} {'peak F_ch [N]':>13} {'SPARC':>6} {'in tube [%]':>11}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['run']:<16} {r['placed']:>{w}} {num(r['time_to_b_s']):>13} "
            f"{num(r['rms_dev_t_m'], 1e3):>10} {num(r['rms_dev_n_m'], 1e3):>10} "
            f"{num(r['peak_f_child_n']):>13} {num(r['sparc']):>6} "
            f"{num(r['share_in_tube'], 100, '{:.1f}'):>11}"
        )
    return "\n".join(lines)
