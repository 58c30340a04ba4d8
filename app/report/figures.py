"""The paper's figures 7-11 of one session, as matplotlib Figures (Agg canvas, no display).

Each function takes a session and returns a :class:`~matplotlib.figure.Figure`, or None when the
session lacks what the figure shows (:mod:`app.report.html` then says what is missing and what
to do). Positions are drawn in metres in the task frame, deviations in mm, forces in N, time in
seconds from each recording's start. Every data line carries a ``gid`` naming what it shows
(``baseline``, ``trial:<id>``, ``run:<id>``, ``tube-mean``, ``tube-left``, ``ellipse:<n>:<k>``...)
so that tests and readers can find it; the legend uses its label.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from app.assist.presets import table1
from app.assist.reference import reference_for
from app.config import AssistGains, FieldConfig
from app.kinds import RecordingKind
from app.pipeline import current_model
from app.session import Recording, Session

WIDTH_IN = 7.0  # 178 mm: the width of A4 less 16 mm margins
DPI = 150
TUBE_SIGMA = 2.0  # tube borders at 2 sigma_N (Fig. 8c, Fig. 10)
ELLIPSE_SIGMAS = (1.0, 2.0)  # component outlines at 1 and 2 sigma (Fig. 8b)
FIG11_PRESET = table1("T<N", 2).preset  # the setting the paper shows in Fig. 11 (ST = 2)
PANEL_ORDER = ("N<T", "T<N")  # Fig. 10 (a) soft normal, (b) soft tangential; others after
MM = 1e3


def new_figure(height_in: float, **subplots) -> tuple[Figure, np.ndarray]:
    """A Figure of the report's width on an Agg canvas and its axes (always a 2-D array)."""
    fig = Figure(figsize=(WIDTH_IN, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(squeeze=False, **subplots)
    return fig, axes


def pixel_size(fig: Figure) -> tuple[int, int]:
    """Width and height in pixels of the figure's PNG at the report's DPI."""
    return round(fig.get_figwidth() * DPI), round(fig.get_figheight() * DPI)


def recording_label(rec: Recording) -> str:
    """How the report names a recording (trials and runs numbered from 1, as the console does)."""
    if rec.kind is RecordingKind.UNASSISTED:
        return "unassisted baseline"
    if rec.kind is RecordingKind.DEMONSTRATION:
        return f"demonstration {rec.id}"
    return f"run {rec.id}: {gains_label(rec.gains)}"


def gains_label(gains: AssistGains) -> str:
    """The Table 1 preset's name, else the stiffnesses."""
    if gains.preset:
        return gains.preset
    return f"k_T {gains.tangential.k:g}, k_N {gains.normal.k:g} N/m"


def is_stale(session: Session, rec: Recording) -> bool:
    """An assisted run that followed an older model than the session's (or a removed one)."""
    if rec.model_version is None:
        return False
    return session.model is None or rec.model_version < session.model.version


def fig11_run(session: Session, run_id: int | None = None) -> Recording | None:
    """The run Fig. 11 shows: ``run_id`` if given, else the last ST = 2 run, else the last run."""
    if run_id is not None:
        found = [r for r in session.runs if r.id == run_id]
        if not found:
            raise ValueError(f"there is no assisted run with id {run_id}")
        return found[0]
    st2 = [r for r in session.runs if r.gains is not None and r.gains.preset == FIG11_PRESET]
    return (st2 or session.runs or [None])[-1]


def _draw_field(ax: Axes, field: FieldConfig) -> None:
    """The table's outline and boxes A and B, with equal axes in metres."""
    w, d = field.table_size
    ax.add_patch(Rectangle((-w / 2, -d / 2), w, d, fill=False, ec="0.6", lw=0.8, zorder=0))
    for name, box in (("A", field.box_a), ("B", field.box_b)):
        (cx, cy), h = box.center, box.half_size
        ax.add_patch(Rectangle((cx - h, cy - h), 2 * h, 2 * h, fc="0.9", ec="0.3", zorder=0))
        ax.text(cx - 0.8 * h, cy - 0.8 * h, name, ha="left", va="bottom", fontsize=9, zorder=1)
    ax.set_aspect("equal")
    ax.set_xlabel("$X_1$ [m]")
    ax.set_ylabel("$X_2$ [m]")
    ax.grid(True, lw=0.3, alpha=0.5)


def _zoom(ax: Axes, field: FieldConfig, paths: Sequence[np.ndarray], margin: float = 0.02) -> None:
    """Limits around the boxes and the paths (within the table)."""
    corners = [
        np.array(b.center) + s * b.half_size for b in (field.box_a, field.box_b) for s in (-1, 1)
    ]
    pts = np.vstack([np.asarray(corners)] + [p for p in paths if len(p)])
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    half = np.array(field.table_size) / 2
    lo, hi = np.maximum(lo, -half), np.minimum(hi, half)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


def _seconds(rec: Recording) -> np.ndarray:
    return rec.t - rec.t[0]


def _zero(ax: Axes) -> None:
    ax.axhline(0.0, color="0.5", lw=0.6, gid="zero")


def _draw_tube(ax: Axes, session: Session) -> list[np.ndarray]:
    """The GMR mean of the stored tube (16) and its borders at TUBE_SIGMA along the normal
    of the frame (19); returns the drawn curves (nothing without a model)."""
    model = current_model(session)
    if model is None:
        return []
    mean = session.model.tube.mean
    ref = reference_for(model, session.scenario.control.heading_speed)
    left, right = ref.tube_borders(TUBE_SIGMA)  # same grid as the stored tube
    outline = np.vstack([left, right[::-1]])
    ax.fill(*outline.T, color="0.6", alpha=0.25, lw=0, gid="tube-area")
    ax.plot(*left.T, color="0.45", lw=0.8, gid="tube-left", label=f"tube ±{TUBE_SIGMA:g}σ")
    ax.plot(*right.T, color="0.45", lw=0.8, gid="tube-right")
    ax.plot(*mean.T, color="k", lw=1.4, ls="--", gid="tube-mean", label="GMR mean")
    return [left, right, mean]


def fig7_baseline(session: Session) -> Figure | None:
    """Fig. 7: the slave's X1-X2 path of the unassisted baseline on the table."""
    rec = session.baseline
    if rec is None:
        return None
    fig, axes = new_figure(4.2)
    ax = axes[0, 0]
    field = session.scenario.field
    _draw_field(ax, field)
    ax.plot(*rec.slave_xy.T, color="tab:red", lw=1.5, gid="baseline", label="slave, unassisted")
    ax.plot(*rec.slave_xy[0], "o", color="tab:red", ms=4, gid="start", label="start")
    ax.plot(*rec.slave_xy[-1], "s", color="tab:red", ms=4, gid="end", label="end")
    _zoom(ax, field, [rec.slave_xy])
    ax.legend(loc="best", fontsize=8)
    ax.set_title("in B" if rec.metrics.success else "token not placed in B", fontsize=9)
    return fig


def fig8_demonstrations(session: Session) -> Figure | None:
    """Fig. 8: (a) the demonstrations' master paths (what the GMM learns, (5)), (b) the GMM
    components projected on X1-X2 at 1 and 2 sigma, (c) the GMR mean and its tube.

    Without a model only (a) is drawn.
    """
    if not session.trials:
        return None
    model = current_model(session)
    field = session.scenario.field
    paths = [t.master_xy for t in session.trials]
    fig, axes = new_figure(2.6 if model is None else 7.4, nrows=1 if model is None else 3)
    panels = dict(zip("abc", axes[:, 0], strict=False))
    learnt = set(session.model.trial_ids) if session.model else set()
    ax = panels["a"]
    _draw_field(ax, field)
    for rec in session.trials:
        style = "-" if rec.id in learnt or not learnt else ":"
        ax.plot(*rec.master_xy.T, ls=style, lw=1.0, gid=f"trial:{rec.id}", label=f"{rec.id}")
    _zoom(ax, field, paths)
    ax.legend(title="trial", fontsize=7, title_fontsize=7, loc="lower center", ncol=5)
    ax.set_title("(a) demonstrations (master handle)", fontsize=9)
    if model is None:
        return fig
    ax = panels["b"]
    _draw_field(ax, field)
    for rec in session.trials:
        ax.plot(*rec.master_xy.T, color="0.75", lw=0.6, gid=f"trial-b:{rec.id}")
    for n_sigma, style in zip(ELLIPSE_SIGMAS, ("-", "--"), strict=True):
        for k, outline in enumerate(model.ellipses(n_sigma)):
            closed = np.vstack([outline, outline[:1]])
            ax.plot(*closed.T, ls=style, lw=0.9, color=f"C{k % 10}", gid=f"ellipse:{n_sigma:g}:{k}")
    ax.plot(*session.model.means[:, :2].T, "k+", ms=6, gid="component-means")
    _zoom(ax, field, paths)
    ax.set_title(f"(b) GMM, K = {model.n_components}: 1σ (solid), 2σ (dashed)", fontsize=9)
    ax = panels["c"]
    _draw_field(ax, field)
    for rec in session.trials:
        ax.plot(*rec.master_xy.T, color="0.7", lw=0.6, gid=f"trial-c:{rec.id}")
    curves = _draw_tube(ax, session)
    _zoom(ax, field, paths + curves)
    ax.legend(loc="lower center", fontsize=8, ncol=2)
    ax.set_title("(c) GMR mean and variability", fontsize=9)
    return fig


def fig9_therapist_forces(session: Session, trial_id: int | None = None) -> Figure | None:
    """Fig. 9: the therapist's force in T (a) and N (b) over time, for each demonstration with
    T-N signals (evaluated against a model) or for the trial ``trial_id`` only."""
    trials = session.trials
    if trial_id is not None:
        trials = [t for t in trials if t.id == trial_id]
        if not trials:
            raise ValueError(f"there is no demonstration with id {trial_id}")
    trials = [t for t in trials if t.f_therapist_tn is not None]
    if not trials:
        return None
    fig, axes = new_figure(5.0, nrows=2, sharex=True)
    for row, (axis, name) in enumerate((("T", "tangential"), ("N", "normal"))):
        ax = axes[row, 0]
        _zero(ax)
        for rec in trials:
            ax.plot(
                _seconds(rec),
                rec.f_therapist_tn[:, row],
                lw=0.9,
                gid=f"trial:{rec.id}",
                label=f"trial {rec.id}",
            )
        ax.set_ylabel(f"$F_{{th,{axis}}}$ [N]")
        ax.set_title(f"({'ab'[row]}) therapist's force, {name} direction", fontsize=9)
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[0, 0].legend(fontsize=7, ncol=min(len(trials), 5), loc="best")
    axes[1, 0].set_xlabel("time [s]")
    return fig


def _family(rec: Recording) -> str:
    preset = rec.gains.preset or ""
    family = preset.split(" ")[0]
    return family if family in PANEL_ORDER else "other gains"


def fig10_panels(session: Session) -> dict[str, list[Recording]]:
    """The runs of each panel of Fig. 10, in panel order: N<T, T<N, other gains."""
    groups: dict[str, list[Recording]] = {}
    for rec in session.runs:
        groups.setdefault(_family(rec), []).append(rec)
    return {f: groups[f] for f in (*PANEL_ORDER, "other gains") if f in groups}


def fig10_assisted(session: Session) -> Figure | None:
    """Fig. 10: the slave's X1-X2 path of every assisted run over the tube, one panel per
    Table 1 family (N<T: softer normal, T<N: softer tangential) and one for other gains."""
    if not session.runs:
        return None
    groups = fig10_panels(session)
    order = list(groups)
    fig, axes = new_figure(3.0 * len(order) + 0.2, nrows=len(order))
    field = session.scenario.field
    for i, family in enumerate(order):
        ax = axes[i, 0]
        _draw_field(ax, field)
        curves = _draw_tube(ax, session)
        for rec in groups[family]:
            label = gains_label(rec.gains)
            if not rec.metrics.success:
                label += " (not in B)"
            if is_stale(session, rec):
                label += f" (stale: model v{rec.model_version})"
            ax.plot(*rec.slave_xy.T, lw=1.1, gid=f"run:{rec.id}", label=label)
        _zoom(ax, field, curves + [r.slave_xy for r in groups[family]])
        ax.legend(loc="best", fontsize=7)
        ax.set_title(f"({'abc'[i]}) {family}", fontsize=9)
    return fig


def _draw_tn(axes: Sequence[Axes], rec: Recording, small: bool = False) -> None:
    """Deviation in T, in N (mm) and the child's force in T-N (N) of one run, on three axes."""
    t = _seconds(rec)
    for ax in axes:
        _zero(ax)
        ax.grid(True, lw=0.3, alpha=0.5)
    if rec.dev_tn is not None:
        axes[0].plot(t, rec.dev_tn[:, 0] * MM, color="tab:blue", lw=0.9, gid=f"dev-t:{rec.id}")
        axes[1].plot(t, rec.dev_tn[:, 1] * MM, color="tab:green", lw=0.9, gid=f"dev-n:{rec.id}")
    if rec.f_child_tn is not None:
        for j, (axis, color) in enumerate((("T", "tab:blue"), ("N", "tab:green"))):
            axes[2].plot(
                t,
                rec.f_child_tn[:, j],
                color=color,
                lw=0.9,
                gid=f"f-child-{axis.lower()}:{rec.id}",
                label=f"$F_{{ch,{axis}}}$",
            )
    if not small:
        axes[0].set_ylabel("$e_T$ [mm]")
        axes[1].set_ylabel("$e_N$ [mm]")
        axes[2].set_ylabel("$F_{ch}$ [N]")
        axes[2].legend(fontsize=7, loc="best")


def fig11_deviations(session: Session, run_id: int | None = None) -> Figure | None:
    """Fig. 11: deviation from mu_t (22) along T (a) and N (b) and the child's force in T-N
    (c) over time, for one assisted run (default: the ST = 2 run, see :func:`fig11_run`)."""
    rec = fig11_run(session, run_id)
    if rec is None:
        return None
    fig, axes = new_figure(6.0, nrows=3, sharex=True)
    _draw_tn(axes[:, 0], rec)
    titles = ("(a) deviation tangent to the path", "(b) deviation normal to the path")
    for ax, title in zip(axes[:2, 0], titles, strict=True):
        ax.set_title(title, fontsize=9)
    axes[2, 0].set_title("(c) child's force in T-N", fontsize=9)
    axes[2, 0].set_xlabel("time [s]")
    fig.suptitle(recording_label(rec), fontsize=10)
    return fig


def fig11_small_multiples(session: Session, run_ids: Sequence[int] | None = None) -> Figure | None:
    """Fig. 11 for several runs side by side: one row per run (all runs by default), columns
    deviation T, deviation N, child's force T-N, with shared scales per column."""
    runs = session.runs if run_ids is None else [r for r in session.runs if r.id in run_ids]
    if not runs:
        return None
    fig, axes = new_figure(
        1.35 * len(runs) + 0.6, nrows=len(runs), ncols=3, sharex=True, sharey="col"
    )
    for row, rec in enumerate(runs):
        _draw_tn(axes[row], rec, small=True)
        axes[row, 0].set_ylabel(gains_label(rec.gains), fontsize=7)
    titles = ("$e_T$ [mm]", "$e_N$ [mm]", "$F_{ch,T}$ (blue), $F_{ch,N}$ (green) [N]")
    for col, title in enumerate(titles):
        axes[0, col].set_title(title, fontsize=8)
        axes[-1, col].set_xlabel("time [s]", fontsize=8)
        for ax in axes[:, col]:
            ax.tick_params(labelsize=6)
    return fig
