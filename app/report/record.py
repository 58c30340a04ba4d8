"""The session report's first pages, for the child's file: a plain-language summary, the child's
profile in words, the therapist's notes and goals, and the help of every assisted run (its
gains, its law, and where it faded from).

The help's level in words (*light*, *moderate*, *firm*), the gains and where a fading help came
from are :mod:`app.assist.run_help`'s, shared with the console and the CSV.
"""

from __future__ import annotations

from collections.abc import Sequence
from html import escape

from app.assist.presets import law_words
from app.assist.run_help import (
    faded_from,
    faded_words,
    help_level,
    help_words,
    run_law,
)
from app.config import ChildConfig, Side
from app.report import figures as fg
from app.session import Session


def _mean(values: Sequence[float]) -> float:
    return sum(values) / len(values)


def summary_sentences(session: Session) -> list[str]:
    """The session in a few plain sentences."""
    out = []
    if session.baseline is not None:
        alone = "reached B" if session.baseline.metrics.success else "did not reach B"
        out.append(f"Alone, without help, the child {alone}.")
    if session.trials:
        placed = sum(t.metrics.success for t in session.trials)
        learnt = f"; the path was learnt from {len(session.model.trial_ids)} of them" if (
            session.model) else "; no path learnt yet"  # fmt: skip
        out.append(f"{len(session.trials)} demonstration(s), {placed} placed the token in B"
                   f"{learnt}.")  # fmt: skip
    runs = list(session.runs)
    if not runs:
        out.append("No assisted run yet.")
        return out
    ok = [r for r in runs if r.metrics.success]
    text = f"With help, the child reached B in {len(ok)} of {len(runs)} run(s)"
    if ok:
        times = [r.metrics.time_to_b for r in ok]
        text += f" (time to B {min(times):.1f}-{max(times):.1f} s, mean {_mean(times):.1f} s)"
    out.append(text + ".")
    first, last = runs[0].gains, runs[-1].gains
    if len({help_words(r.gains) for r in runs}) == 1:
        out.append(f"The help was {help_words(first)} in every run.")
    else:
        out.append(f"The help went from {help_words(first)} to {help_words(last)}.")
    return out


def profile_items(child: ChildConfig) -> list[tuple[str, str]]:
    """The child's profile in words: (what, how)."""
    left, right = child.pull(Side.LEFT), child.pull(Side.RIGHT)
    side = child.stiff_side
    pulls = f"pull towards the left {left:g} N/m, towards the right {right:g} N/m"
    items = [("pseudonym", child.pseudonym),
             ("stiffer side", f"{side.value if side else 'both alike'} ({pulls})")]  # fmt: skip
    if child.tremor_amplitude > 0 and child.tremor_hz > 0:
        items.append(("tremor", f"{child.tremor_amplitude:g} N at {child.tremor_hz:g} Hz"))
    else:
        items.append(("tremor", "none"))
    e = child.effort
    if e.strength > 0:
        weak = f", {100 * e.weakness:.0f} % of it lost to weakness" if e.weakness else ""
        items.append(("own effort", f"moves towards B on their own, pushing up to "
                      f"{e.strength:g} N{weak}; about {e.pace:g} s from A to B, starting "
                      f"{e.delay:g} s after the run starts"))  # fmt: skip
        tires = (f"loses {100 * e.fatigue:.0f} % of their own strength per minute of effort "
                 f"({e.prior_effort:.0f} s of effort so far in this session)"
                 if e.fatigue else "does not tire")  # fmt: skip
        items.append(("tiring", tires))
    else:
        items.append(("own effort", "none: moved only by the springs (the paper's child)"))
    sp = child.spasticity
    items.append(("resistance to fast movement", f"{sp.damping:g} N s/m above "
                  f"{sp.threshold * 1e3:g} mm/s" if sp.damping else "none"))  # fmt: skip
    return items


def _facts(items: list[tuple[str, str]], dl_id: str) -> str:
    body = "".join(f"<dt>{escape(k)}</dt><dd>{escape(v)}</dd>" for k, v in items)
    return f'<dl class="facts" id="{dl_id}">{body}</dl>'


def summary_section(session: Session) -> list[str]:
    """The first page: the summary, the child's profile and the therapist's notes."""
    sentences = "".join(f"<li>{escape(s)}</li>" for s in summary_sentences(session))
    parts = [f'<ul id="summary">{sentences}</ul>', "<h3>The child</h3>",
             _facts(profile_items(session.scenario.child), "profile"),
             "<h3>Notes and goals</h3>"]  # fmt: skip
    if session.notes.strip():
        parts.append(f'<div id="notes" class="notes">{escape(session.notes)}</div>')
    else:
        parts.append('<p id="notes">No notes were written for this session (console: Notes and '
                     "goals).</p>")  # fmt: skip
    return parts


def help_table(session: Session) -> str:
    """One row per assisted run: the help in words and numbers, the law, the outcome."""
    rows = []
    for rec in session.runs:
        g, law = rec.gains, run_law(rec)
        before = faded_from(session, rec)
        faded = faded_words(before) if before else ""
        m = rec.metrics
        cells = [
            f'<td data-value="{rec.id}">{rec.id}</td>',
            f"<td>{escape(fg.gains_label(g))}</td>",
            f"<td>{escape(help_level(g))}</td>",
            f'<td class="num" data-value="{g.tangential.k!r}">{g.tangential.k:.0f}</td>',
            f'<td class="num" data-value="{g.normal.k!r}">{g.normal.k:.0f}</td>',
            f"<td>{escape(law_words(law))}</td>",
            f"<td>{escape(faded)}</td>",
            f"<td>{'yes' if m.success else 'no'}</td>",
            "<td>–</td>" if m.time_to_b is None else f'<td class="num">{m.time_to_b:.2f}</td>',
        ]
        rows.append(f'<tr data-id="{rec.id}">{"".join(cells)}</tr>')
    header = ["run", "setting", "help", "k_T [N/m]", "k_N [N/m]", "how the help works",
              "faded", "reached B", "time to B [s]"]  # fmt: skip
    head = "".join(f"<th>{escape(h)}</th>" for h in header)
    caption = ("The help of every assisted run: its stiffness along the path (k_T) and across "
               "it (k_N), its law (the target, the stiffness across the path, fading help) and "
               "where a fading help came from.")  # fmt: skip
    return (f'<table id="help-table"><caption>{escape(caption)}</caption><thead><tr>{head}'
            f"</tr></thead><tbody>{''.join(rows)}</tbody></table>")  # fmt: skip


def help_section(session: Session) -> list[str]:
    """The help of every run, or what to do to get one."""
    if not session.runs:
        return ['<p id="no-help">No assisted run yet: learn a model, then run the assistance '
                "(console: Assisted replay: Play assisted).</p>"]  # fmt: skip
    return [help_table(session)]
