"""One session as one self-contained HTML document for the child's file: on the first page a
plain summary, the child's profile and the therapist's notes (:mod:`app.report.record`), then
the help of every run, then Figs. 7-11, the metrics and the model's fit.

Figures are embedded as PNG data URIs (no external asset, no script); every text from the
session (names, pseudonym, event details, preset names) goes through :func:`html.escape`. The
print stylesheet puts each section on its own A4 page. Tables carry the exact stored value of
every number in a ``data-value`` attribute beside the rounded text a reader sees.
"""

from __future__ import annotations

import base64
import io
from collections.abc import Iterable, Sequence
from html import escape

from matplotlib.figure import Figure

from app.report import figures as fg
from app.report import record
from app.session import Recording, Session, now_iso

MULTIPLES_PER_FIGURE = 6  # rows of the small multiples of Fig. 11 per figure (fits one A4 page)

CSS = """
body { font-family: "DejaVu Sans", Arial, sans-serif; font-size: 10pt; color: #111;
       max-width: 190mm; margin: 1em auto; padding: 0 1em; }
h1 { font-size: 16pt; } h2 { font-size: 13pt; border-bottom: 1px solid #999; }
figure { margin: 0.5em 0; break-inside: avoid; page-break-inside: avoid; }
figure img { width: 100%; max-width: 178mm; height: auto; display: block; }
figcaption { font-size: 9pt; color: #333; margin-top: 0.3em; }
table { border-collapse: collapse; font-size: 8pt; margin: 0.5em 0; }
th, td { border: 1px solid #bbb; padding: 2px 4px; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.stale td { background: #fff3cd; }
p.missing { background: #f3f3f3; border-left: 4px solid #c33; padding: 0.4em 0.6em; }
dl.facts { display: grid; grid-template-columns: max-content auto; gap: 0 1em; }
dl.facts dt { font-weight: bold; } dl.facts dd { margin: 0; }
div.notes { white-space: pre-wrap; border-left: 4px solid #369; padding: 0.4em 0.6em; }
@page { size: A4; margin: 16mm; }
@media print {
  body { max-width: none; margin: 0; padding: 0; }
  section { break-before: page; page-break-before: always; }
  section#summary-page { break-before: auto; page-break-before: auto; }
  nav { display: none; }
}
"""

MISSING = {
    "baseline": "This session has no unassisted baseline, so Fig. 7 cannot be drawn. Record one "
    "in the console (Assisted replay: Play unassisted baseline) or run python -m app demo.",
    "trials": "This session has no demonstrations, so Fig. 8 cannot be drawn. Record them in "
    "the console (Demonstrate: Start trial, or Scripted demonstrations).",
    "model": "This session has no learnt model: the GMM ellipses and the GMR mean and tube "
    "cannot be drawn, and there are no T-N signals. Learn from the demonstrations (console: "
    "Learn, or python -m app learn FILE).",
    "tn": "No demonstration has its therapist's force in T-N (they are taken against a learnt "
    "model), so Fig. 9 cannot be drawn. Learn from the demonstrations (console: Learn, or "
    "python -m app learn FILE).",
    "runs": "This session has no assisted runs, so Figs. 10 and 11 cannot be drawn. Learn a "
    "model, then run the assistance (console: Assisted replay: Play assisted).",
    "recordings": "This session has no recordings yet.",
}

# (Metrics field, column header, display scale, decimals): the metrics table's columns
METRIC_COLUMNS = (
    ("success", "success", None, None),
    ("time_to_b", "time to B [s]", 1.0, 2),
    ("rms_dev_t", "RMS dev. T [mm]", fg.MM, 2),
    ("rms_dev_n", "RMS dev. N [mm]", fg.MM, 2),
    ("peak_f_child", "peak F child [N]", 1.0, 2),
    ("peak_f_therapist", "peak F therapist [N]", 1.0, 2),
    ("peak_f_master", "peak F master [N]", 1.0, 2),
    ("work_child", "work child [J]", 1.0, 3),
    ("work_robot", "work robot [J]", 1.0, 3),
    ("path_length_ratio", "path ratio [-]", 1.0, 2),
)


def png_data_uri(fig: Figure) -> str:
    """The figure as a base64 PNG data URI at the report's DPI (its pixel size is fixed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fg.DPI)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def figure_html(fig: Figure, fig_id: str, caption: str) -> str:
    """A ``<figure>`` with the embedded PNG and its caption."""
    w, h = fg.pixel_size(fig)
    text = escape(caption)
    return (
        f'<figure id="{escape(fig_id)}"><img src="{png_data_uri(fig)}" width="{w}" '
        f'height="{h}" alt="{text}"><figcaption>{text}</figcaption></figure>'
    )


def missing(key: str) -> str:
    """The paragraph saying what is missing and what to do."""
    return f'<p class="missing" data-missing="{key}">{escape(MISSING[key])}</p>'


def number_cell(
    value: float | int | bool | None, scale: float | None = 1.0, digits: int = 2
) -> str:
    """A table cell: the rounded number (scaled to the column's unit), the exact stored value
    in ``data-value``; a dash for None, yes/no for a flag."""
    if value is None:
        return '<td class="none" data-value="">–</td>'
    if isinstance(value, bool):
        return f'<td data-value="{str(value).lower()}">{"yes" if value else "no"}</td>'
    if isinstance(value, int):
        return f'<td class="num" data-value="{value}">{value}</td>'
    shown = value * (1.0 if scale is None else scale)
    return f'<td class="num" data-value="{value!r}">{shown:.{digits}f}</td>'


def text_cell(text: str) -> str:
    """A table cell of escaped text."""
    return f"<td>{escape(text)}</td>"


def table(table_id: str, header: Sequence[str], rows: Iterable[str], caption: str) -> str:
    """A ``<table>`` with escaped headers; ``rows`` are ready ``<tr>`` strings."""
    head = "".join(f"<th>{escape(h)}</th>" for h in header)
    return (
        f'<table id="{escape(table_id)}"><caption>{escape(caption)}</caption>'
        f"<thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def document(title: str, parts: Iterable[str]) -> str:
    """The whole HTML page: one file, its stylesheet inline."""
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{escape(title)}</title><style>{CSS}</style></head><body>\n"
        + "\n".join(parts)
        + "\n</body></html>\n"
    )


def section(section_id: str, title: str, body: Iterable[str]) -> str:
    """A report section (its own page in print)."""
    return (
        f'<section id="{escape(section_id)}"><h2>{escape(title)}</h2>'
        + "".join(body)
        + "</section>"
    )


def _header(session: Session) -> str:
    model = session.model
    facts = (
        ("session", session.name),
        ("child (pseudonym)", session.scenario.child.pseudonym),
        ("created", session.created),
        ("baseline", "yes" if session.baseline else "no"),
        ("demonstrations", str(len(session.trials))),
        ("model", f"version {model.version}, K = {model.n_components}" if model else "none"),
        ("assisted runs", str(len(session.runs))),
        ("report written", now_iso()),
    )
    items = "".join(f"<dt>{escape(k)}</dt><dd>{escape(v)}</dd>" for k, v in facts)
    links = "".join(
        f'<li><a href="#{i}">{escape(t)}</a></li>'
        for i, t in (
            ("summary-page", "Summary, the child, notes and goals"),
            ("help", "The help of every run"),
            ("baseline", "Fig. 7 baseline"),
            ("demonstrations", "Fig. 8 demonstrations and model"),
            ("therapist-forces", "Fig. 9 therapist's force"),
            ("assisted", "Fig. 10 assisted paths"),
            ("deviations", "Fig. 11 deviations and child's force"),
            ("metrics", "Metrics"),
            ("fit", "Model fit"),
        )
    )
    return (
        f"<header><h1>Session report: {escape(session.name)}</h1>"
        f'<dl class="facts">{items}</dl><nav><ul>{links}</ul></nav></header>'
    )


def _fig7(session: Session) -> list[str]:
    fig = fg.fig7_baseline(session)
    if fig is None:
        return [missing("baseline")]
    outcome = "placed the token in B" if session.baseline.metrics.success else "missed box B"
    caption = (
        f"Fig. 7. The slave's X1-X2 path with the child alone (unassisted baseline): the "
        f"child {outcome}."
    )
    return [figure_html(fig, "fig7", caption)]


def _fig8(session: Session) -> list[str]:
    fig = fg.fig8_demonstrations(session)
    if fig is None:
        return [missing("trials")]
    parts = []
    if session.model is None:
        parts.append(missing("model"))
        caption = "Fig. 8. (a) The demonstrations' master-handle paths (no model learnt)."
    else:
        learnt = ", ".join(map(str, session.model.trial_ids))
        caption = (
            f"Fig. 8. (a) The demonstrations' master-handle paths (dotted: not learnt from), "
            f"(b) the GMM components projected on X1-X2 at 1 and 2 sigma, (c) the GMR mean "
            f"and its tube (borders at {fg.TUBE_SIGMA:g} sigma along the normal). Learnt from "
            f"trials {learnt}."
        )
    parts.append(figure_html(fig, "fig8", caption))
    return parts


def _fig9(session: Session, trial_id: int | None) -> list[str]:
    if not session.trials:
        return [missing("trials")]
    fig = fg.fig9_therapist_forces(session, trial_id)
    if fig is None:
        return [missing("tn")]
    which = "each demonstration" if trial_id is None else f"demonstration {trial_id}"
    caption = (
        f"Fig. 9. The therapist's force along T (a) and N (b) of the GMR mean's frame over "
        f"time, for {which}."
    )
    return [figure_html(fig, "fig9", caption)]


def _fig10(session: Session) -> list[str]:
    fig = fg.fig10_assisted(session)
    if fig is None:
        return [missing("runs")]
    parts = [] if session.model is not None else [missing("model")]
    meaning = {
        "N<T": "N<T, more flexibility in the normal direction",
        "T<N": "T<N, more flexibility in the tangential direction",
        "other gains": "gains outside Table 1",
    }
    panels = ", ".join(
        f"({'abc'[i]}) {meaning[family]}" for i, family in enumerate(fg.fig10_panels(session))
    )
    caption = (
        "Fig. 10. The slave's X1-X2 path of each assisted run, labelled with its gains "
        f"setting, over the GMR mean and tube: {panels}."
    )
    parts.append(figure_html(fig, "fig10", caption))
    return parts


def _fig11(session: Session, run_id: int | None) -> list[str]:
    rec = fg.fig11_run(session, run_id)
    if rec is None:
        return [missing("runs")]
    parts = []
    if run_id is None and (rec.gains.preset or "") != fg.FIG11_PRESET:
        parts.append(
            f"<p>There is no {escape(fg.FIG11_PRESET)} run (the paper's Fig. 11): the last run "
            "is shown.</p>"
        )
    caption = (
        f"Fig. 11. {fg.recording_label(rec)}: deviation from the moving target along T (a) "
        "and N (b), and the child's force in T-N (c), over time."
    )
    parts.append(figure_html(fg.fig11_deviations(session, rec.id), "fig11", caption))
    ids = [r.id for r in session.runs]
    chunks = [ids[i : i + MULTIPLES_PER_FIGURE] for i in range(0, len(ids), MULTIPLES_PER_FIGURE)]
    for n, chunk in enumerate(chunks, start=1):
        caption = (
            f"Fig. 11 for every assisted run ({n} of {len(chunks)}): deviation along T, along N "
            "and the child's force in T-N; shared scales per column."
        )
        fig = fg.fig11_small_multiples(session, chunk)
        parts.append(figure_html(fig, f"fig11-multiples-{n}", caption))
    return parts


def _recordings(session: Session) -> list[Recording]:
    return [rec for _, rec in session.recordings()]


def metrics_table(session: Session) -> str:
    """One row per recording with its stored metrics; stale runs marked."""
    rows = []
    for rec in _recordings(session):
        m = rec.metrics
        cells = [text_cell(fg.recording_label(rec)), text_cell(rec.kind), number_cell(rec.id)]
        for name, _, scale, digits in METRIC_COLUMNS:
            cells.append(number_cell(getattr(m, name), scale, digits or 0))
        stale = fg.is_stale(session, rec)
        version = "" if rec.model_version is None else f"v{rec.model_version}"
        cells.append(text_cell(version + (" (stale)" if stale else "")))
        rows.append(
            f'<tr class="{"stale" if stale else ""}" data-kind="{escape(rec.kind)}" '
            f'data-id="{rec.id}">{"".join(cells)}</tr>'
        )
    header = ["recording", "kind", "id", *(h for _, h, _, _ in METRIC_COLUMNS), "model"]
    caption = (
        "Metrics of every recording (deviations and T-N forces against the model each was "
        "evaluated with; a stale run followed an older model than the current one)."
    )
    return table("metrics-table", header, rows, caption)


def _metrics(session: Session) -> list[str]:
    if not _recordings(session):
        return [missing("recordings")]
    return [metrics_table(session)]


def fit_rows(session: Session) -> list[tuple[str, str, object, str]]:
    """(key, label, stored value, shown text) of the model's fit."""
    m = session.model
    return [
        ("n_components", "K (Gaussians)", m.n_components, str(m.n_components)),
        ("trial_ids", "trials learnt", m.trial_ids, ", ".join(map(str, m.trial_ids))),
        ("log_likelihood", "log-likelihood", m.log_likelihood, f"{m.log_likelihood:.1f}"),
        ("converged", "converged", m.converged, "yes" if m.converged else "no"),
        ("n_iter", "EM iterations", m.n_iter, str(m.n_iter)),
        ("covariance_rule", "covariance rule", m.covariance_rule, m.covariance_rule),
        ("version", "model version", m.version, str(m.version)),
        ("duration", "time base [s]", m.duration, f"{m.duration:.3f}"),
    ]


def _fit(session: Session) -> list[str]:
    if session.model is None:
        return [missing("model")]
    rows = []
    for key, label, value, shown in fit_rows(session):
        stored = ",".join(map(str, value)) if isinstance(value, list) else value
        if isinstance(stored, bool):
            stored = str(stored).lower()
        data = repr(stored) if isinstance(stored, float) else str(stored)
        rows.append(
            f'<tr data-key="{key}"><th>{escape(label)}</th>'
            f'<td data-value="{escape(data)}">{escape(shown)}</td></tr>'
        )
    parts = [table("fit-table", ["", "value"], rows, "The learnt GMM/GMR model")]
    stale = [r for r in session.runs if fg.is_stale(session, r)]
    if stale:
        names = ", ".join(fg.recording_label(r) for r in stale)
        parts.append(
            f'<p id="stale-runs">Stale runs (they followed an older model than version '
            f"{session.model.version}): {escape(names)}.</p>"
        )
    elif session.runs:
        parts.append('<p id="stale-runs">Every assisted run followed the current model.</p>')
    notes = session.model.notes  # stored with the model when it was learnt
    if notes:
        items = "".join(f"<li>{escape(n)}</li>" for n in notes)
        parts.append(f'<p>What the fit does not show:</p><ul id="fit-notes">{items}</ul>')
    return parts


UNKNOWN_ACTOR = "unknown (recorded before accounts)"  # an event of a file without ``by``


def _events(session: Session) -> list[str]:
    rows = [
        f"<tr>{text_cell(e.time)}{text_cell(e.kind)}{text_cell(e.during or '')}"
        f"{text_cell(e.detail)}{text_cell(e.by or UNKNOWN_ACTOR)}</tr>"
        for e in session.events
    ]
    return [table("events-table", ["time", "event", "during", "detail", "by"], rows, "Events")]


def render_report(session: Session, trial_id: int | None = None, run_id: int | None = None) -> str:
    """The session's report as one HTML document.

    ``trial_id`` limits Fig. 9 to one demonstration, ``run_id`` picks the run of Fig. 11 (by
    their stored ids); unknown ids raise ValueError.
    """
    parts = [
        _header(session),
        section("summary-page", "Summary", record.summary_section(session)),
        section("help", "The help of every run", record.help_section(session)),
        section("baseline", "Unassisted baseline (Fig. 7)", _fig7(session)),
        section("demonstrations", "Demonstrations and the learnt model (Fig. 8)", _fig8(session)),
        section("therapist-forces", "The therapist's force (Fig. 9)", _fig9(session, trial_id)),
        section("assisted", "Assisted runs (Fig. 10)", _fig10(session)),
        section("deviations", "Deviation and the child's force (Fig. 11)", _fig11(session, run_id)),
        section("metrics", "Metrics", _metrics(session)),
        section("fit", "Model fit", _fit(session)),
    ]
    if session.events:
        parts.append(section("events", "Events", _events(session)))
    return document(f"Session report: {session.name}", parts)
