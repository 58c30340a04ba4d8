"""A child's progress over several sessions: the assisted runs by session date.

Success rate, time to B, RMS normal deviation and the assistance used (Table 1 preset,
stiffnesses) are plotted over the session dates; the progress table shows the session mean of
every numeric field of :class:`app.metrics.Metrics` (its columns are read from the model's
fields, so a metric added there appears here without a change).
"""

from __future__ import annotations

import re
import types
import typing
from dataclasses import dataclass
from datetime import UTC, datetime
from html import escape
from pathlib import Path

import numpy as np
from matplotlib.dates import AutoDateLocator, ConciseDateFormatter, date2num
from matplotlib.figure import Figure

from app.metrics import Metrics
from app.report import figures as fg
from app.report import html as page
from app.session import Recording, Session
from app.store import SessionFileError, SessionStore

_UNIT = re.compile(r"\[([^\]]+)\]\s*$")


@dataclass(frozen=True)
class MetricColumn:
    """A numeric field of Metrics as the progress table shows it."""

    name: str
    unit: str  # the unit shown (mm for a field stored in m)
    scale: float  # stored value times scale = shown value
    description: str


def numeric_metrics() -> list[MetricColumn]:
    """Every int or float field of :class:`Metrics` (optional or not), in the model's order."""
    out = []
    for name, info in Metrics.model_fields.items():
        args = set(typing.get_args(info.annotation)) or {info.annotation}
        kinds = args - {types.NoneType}
        if not kinds or not kinds <= {int, float}:  # bool (success) is no number here
            continue
        match = _UNIT.search(info.description or "")
        unit = match.group(1) if match else "-"
        scale = 1.0
        if unit == "m":  # deviations read in mm, as in the session report
            unit, scale = "mm", fg.MM
        out.append(MetricColumn(name, unit, scale, info.description or name))
    return out


def session_date(session: Session) -> datetime:
    """The session's creation time, in UTC (a time without zone is taken as UTC)."""
    created = datetime.fromisoformat(session.created)
    return created.replace(tzinfo=UTC) if created.tzinfo is None else created.astimezone(UTC)


def child_sessions(directory: str | Path, pseudonym: str) -> tuple[list[Session], list[str]]:
    """The sessions of the child ``pseudonym`` in the folder, by date, and the messages of the
    files that could not be read (skipped: they may be anybody's)."""
    store = SessionStore(directory)
    sessions, skipped = [], []
    for name in store.names():
        try:
            session = store.load(name)
        except SessionFileError as e:
            skipped.append(str(e))
            continue
        if session.scenario.child.pseudonym == pseudonym:
            sessions.append(session)
    sessions.sort(key=lambda s: (session_date(s), s.name))
    return sessions, skipped


@dataclass(frozen=True)
class SessionSummary:
    """One session's assisted runs, summarised."""

    session: Session
    date: datetime
    runs: list[Recording]

    @property
    def successes(self) -> int:
        return sum(r.metrics.success for r in self.runs)

    @property
    def success_rate(self) -> float | None:
        """Share of assisted runs that placed the token in B (None without runs)."""
        return self.successes / len(self.runs) if self.runs else None

    def mean(self, name: str) -> float | None:
        """Mean of a metric over the runs that have it (time to B: over the successes)."""
        values = [getattr(r.metrics, name) for r in self.runs]
        values = [v for v in values if v is not None]
        return float(np.mean(values)) if values else None

    def presets(self) -> list[str]:
        """The gains settings used, in order of first use."""
        return list(dict.fromkeys(fg.gains_label(r.gains) for r in self.runs))


def summarise(sessions: list[Session]) -> list[SessionSummary]:
    """A summary per session, in the given order."""
    return [SessionSummary(s, session_date(s), list(s.runs)) for s in sessions]


def fig_progress(summaries: list[SessionSummary]) -> Figure:
    """Over the session dates: (a) success rate, (b) time to B, (c) RMS normal deviation,
    (d) the assistance's stiffness k_T and k_N; per-run points and the session means."""
    fig, axes = fg.new_figure(8.0, nrows=4, sharex=True)
    x = date2num([s.date for s in summaries])
    rate = [np.nan if s.success_rate is None else 100.0 * s.success_rate for s in summaries]
    ax = axes[0, 0]
    ax.plot(x, rate, "o-", color="tab:blue", gid="success_rate")
    ax.set_ylim(-5, 105)
    ax.set_ylabel("success [%]")
    ax.set_title("(a) assisted runs that placed the token in B", fontsize=9)
    for ax, name, scale, label, title in (
        (axes[1, 0], "time_to_b", 1.0, "time to B [s]", "(b) time to B"),
        (axes[2, 0], "rms_dev_n", fg.MM, "RMS $e_N$ [mm]", "(c) RMS normal deviation"),
    ):
        px = [xi for xi, s in zip(x, summaries, strict=True) for _ in s.runs]
        py = [getattr(r.metrics, name) for s in summaries for r in s.runs]
        py = [np.nan if v is None else v * scale for v in py]
        ax.plot(px, py, ".", color="0.5", gid=f"{name}:runs", label="runs")
        means = [np.nan if s.mean(name) is None else s.mean(name) * scale for s in summaries]
        ax.plot(x, means, "o-", color="tab:blue", gid=f"{name}:mean", label="session mean")
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, loc="best")
    ax = axes[3, 0]
    for axis, style, color in (("tangential", "o", "tab:orange"), ("normal", "x", "tab:green")):
        px = [xi for xi, s in zip(x, summaries, strict=True) for _ in s.runs]
        py = [getattr(r.gains, axis).k for s in summaries for r in s.runs]
        letter = axis[0].upper()
        ax.plot(
            px, py, style, mfc="none", ms=7, color=color, gid=f"k_{letter}", label=f"$k_{letter}$"
        )
    ax.set_ylabel("stiffness [N/m]")
    ax.set_title("(d) assistance used (virtual stiffness of each run)", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    for row in axes[:, 0]:
        row.grid(True, lw=0.3, alpha=0.5)
    locator = AutoDateLocator()
    axes[3, 0].xaxis.set_major_locator(locator)
    axes[3, 0].xaxis.set_major_formatter(ConciseDateFormatter(locator))
    if len(x) == 1:  # one date: give the axis a day's width
        axes[3, 0].set_xlim(x[0] - 0.5, x[0] + 0.5)
    return fig


def _range(values: list[float]) -> str:
    if not values:
        return "–"
    lo, hi = min(values), max(values)
    return f"{lo:g}" if lo == hi else f"{lo:g}-{hi:g}"


def progress_table(summaries: list[SessionSummary]) -> str:
    """Rows: the session facts and the session mean of every numeric metric; one column per
    session, by date."""
    rows = []

    def row(key: str, label: str, cells: list[str]) -> None:
        rows.append(f'<tr data-key="{escape(key)}"><th>{escape(label)}</th>{"".join(cells)}</tr>')

    row("session", "session", [page.text_cell(s.session.name) for s in summaries])
    row("runs", "assisted runs", [page.number_cell(len(s.runs)) for s in summaries])
    row("successes", "placed in B", [page.number_cell(s.successes) for s in summaries])
    row(
        "success_rate",
        "success rate [%]",
        [page.number_cell(s.success_rate, 100.0, 0) for s in summaries],
    )
    row("presets", "assistance", [page.text_cell(", ".join(s.presets())) for s in summaries])
    for axis in ("tangential", "normal"):
        cells = [
            page.text_cell(_range([getattr(r.gains, axis).k for r in s.runs])) for s in summaries
        ]
        row(f"k_{axis[0]}", f"k_{axis[0].upper()} [N/m]", cells)
    for col in numeric_metrics():
        cells = [page.number_cell(s.mean(col.name), col.scale, 3) for s in summaries]
        row(col.name, f"mean {col.name} [{col.unit}]", cells)
    header = ["", *(s.date.strftime("%Y-%m-%d %H:%M") for s in summaries)]
    caption = (
        "Per session (columns, by date): the assisted runs and the mean of every numeric "
        "metric over them (time to B over the runs that placed the token)."
    )
    return page.table("progress-table", header, rows, caption)


def runs_table(summaries: list[SessionSummary]) -> str:
    """One row per assisted run: date, session, setting, stiffnesses and the headline metrics."""
    rows = []
    for s in summaries:
        for r in s.runs:
            m = r.metrics
            cells = [
                page.text_cell(s.date.strftime("%Y-%m-%d %H:%M")),
                page.text_cell(s.session.name),
                page.text_cell(fg.recording_label(r)),
                page.number_cell(r.gains.tangential.k, 1.0, 0),
                page.number_cell(r.gains.normal.k, 1.0, 0),
                page.number_cell(m.success),
                page.number_cell(m.time_to_b),
                page.number_cell(m.rms_dev_n, fg.MM),
            ]
            rows.append(f'<tr data-session="{escape(s.session.name)}">{"".join(cells)}</tr>')
    header = ["date", "session", "run", "k_T [N/m]", "k_N [N/m]", "success", "time to B [s]",
              "RMS dev. N [mm]"]  # fmt: skip
    return page.table("runs-table", header, rows, "Every assisted run")


def render_progress(pseudonym: str, sessions: list[Session], skipped: list[str] = ()) -> str:
    """The progress page of one child from their sessions (any order; shown by date)."""
    summaries = summarise(sorted(sessions, key=lambda s: (session_date(s), s.name)))
    with_runs = [s for s in summaries if s.runs]
    head = (
        f"<header><h1>Progress: {escape(pseudonym)}</h1><p>{len(summaries)} session(s), "
        f"{sum(len(s.runs) for s in summaries)} assisted run(s).</p></header>"
    )
    body = []
    if with_runs:
        caption = (
            "Progress over the session dates: success rate, time to B and RMS normal deviation "
            "of the assisted runs, and the assistance used."
        )
        body.append(page.figure_html(fig_progress(summaries), "progress-figure", caption))
    else:
        body.append(
            '<p class="missing" data-missing="runs">None of these sessions has assisted runs: '
            "learn a model and run the assistance (console: Assisted replay: Play assisted).</p>"
        )
    body.append(progress_table(summaries))
    parts = [head, page.section("progress", "Assisted runs by session", body)]
    parts.append(page.section("runs", "Every assisted run", [runs_table(summaries)]))
    if skipped:
        items = "".join(f"<li>{escape(m)}</li>" for m in skipped)
        parts.append(page.section("skipped", "Files not read", [f'<ul id="skipped">{items}</ul>']))
    return page.document(f"Progress: {pseudonym}", parts)
