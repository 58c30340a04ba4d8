"""The run's plots while it plays, and its progress beside the run controls.

The real-time loop calls :meth:`LivePlots.update` on the owner thread ``LIVE_RATE_HZ`` times a
second of wall clock (:attr:`RealTimeLoop.on_live`). Each update reads only the samples recorded
since the last one (``World.samples(start)``), keeps one in ``step`` of them (LIVE_SAMPLE_HZ per
simulated second), turns those into the T-N frame of the model the run follows (21)-(22), and
sends the plots their data so far. The x axis spans 0 to the run's time limit while it plays:
the line grows across the plot as the time is used, so the time left is read at a glance, and
the plot keeps its ranges (a change of range rebuilds the chart in the browser, see
:mod:`app.console.plots`). The y range only grows. When the run is stored, the replay panel
plots the stored recording over 0 to its end.

A T-N frame needs a learnt model: an assisted run uses the one it follows; the baseline and a
demonstration the session's current one (a demonstration at its time since the start, clipped to
the model's duration: the stored trial maps its whole duration onto the model's, which is not
known while it plays). Without a model the plots are emptied and only the progress is shown.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from app.assist.reference import ReferenceTrajectory, reference_for
from app.console.plots import TimePlot, fitted_range
from app.kinds import RecordingKind
from app.sim.field import TokenState

if TYPE_CHECKING:
    from app.console.loop import RunRequest
    from app.console.panels.replay import ReplayPanel
    from app.sim.world import World

LIVE_SAMPLE_HZ = 50.0  # samples drawn per simulated second while a run plays
TOKEN_WORDS = {
    TokenState.READY: "the token is in A",
    TokenState.CARRIED: "the token is carried",
    TokenState.PLACED: "the token was dropped",
}


def progress_words(kind: RecordingKind, t: float, limit: float, token: TokenState,
                   paused: bool = False) -> str:  # fmt: skip
    """The run's progress in a line: its kind, elapsed / limit [s], the token's state."""
    name = kind.noun.capitalize()
    state = "paused" if paused else "playing"
    return f"**{name} {state}**: {t:.1f} s of {limit:.0f} s — {TOKEN_WORDS[token]}"


class _Series:
    """The thinned samples of the live run so far, and the y ranges sent."""

    def __init__(self, n_max: int, n_lines: int) -> None:
        self.t = np.empty(n_max)
        self.lines = [np.empty((n_max, 2)) for _ in range(n_lines)]
        self.n = 0
        self.y: list[tuple[float, float] | None] = [None] * n_lines
        self.lo = np.full(n_lines, np.inf)  # the values' extremes so far, per plot
        self.hi = np.full(n_lines, -np.inf)

    def append(self, t: np.ndarray, *lines: np.ndarray) -> None:
        m = min(len(t), len(self.t) - self.n)
        self.t[self.n : self.n + m] = t[:m]
        for i, (buf, v) in enumerate(zip(self.lines, lines, strict=True)):
            buf[self.n : self.n + m] = v[:m]
            finite = v[:m][np.isfinite(v[:m])]
            if finite.size:
                self.lo[i] = min(self.lo[i], finite.min())
                self.hi[i] = max(self.hi[i], finite.max())
        self.n += m

    def grown(self, i: int, decimals: int) -> tuple[float, float]:
        """Plot ``i``'s y range: fitted to the values so far, never smaller than before."""
        extremes = np.round([self.lo[i], self.hi[i]], decimals)  # as the plot shows them
        lo, hi = fitted_range(extremes, decimals=decimals)
        old = self.y[i]
        y = (lo, hi) if old is None else (min(lo, old[0]), max(hi, old[1]))
        self.y[i] = y
        return y


class LivePlots:
    """The replay panel's plots during a live run (owner thread only)."""

    def __init__(self, panel: ReplayPanel) -> None:
        self.panel = panel
        self.request: RunRequest | None = None  # the run being drawn
        self.reference: ReferenceTrajectory | None = None
        self.k = 0  # raw samples read so far
        self.step = 1
        self.series: _Series | None = None
        self.updates = 0  # live updates of this run (for tests and the bench)

    @property
    def plots(self) -> tuple[TimePlot, ...]:
        """The plots the live run draws into (none before its first update)."""
        p, request = self.panel, self.request
        if request is None:
            return ()
        if request.kind is RecordingKind.DEMONSTRATION:
            return (p.plot_therapist,)
        return (p.plot_dev, p.plot_force)

    def active(self, plot: TimePlot) -> bool:
        """``plot`` shows the live run (a stored recording must not replace it meanwhile)."""
        return self.panel.console.loop.mode is not None and plot in self.plots

    def update(self, world: World, request: RunRequest) -> None:
        """(Owner, from the loop.) The plots and the progress line with the samples so far."""
        if request is not self.request:
            self._start(world, request)
        loop = self.panel.console.loop
        self.panel.progress.content = progress_words(
            request.kind, world.t, world.time_limit, world.field.state, loop.paused
        )  # fmt: skip
        new = world.samples(self.k)
        n_new = len(new["t"])
        if n_new == 0 or self.series is None:
            return
        first = (-self.k) % self.step  # keep the samples whose index is a multiple of step
        self.k += n_new
        pick = slice(first, None, self.step)
        t = new["t"][pick]
        if len(t) == 0:
            return
        master = new["master_xy"][pick]
        if request.kind is RecordingKind.DEMONSTRATION:
            forces = {"f": new["f_therapist_xy"][pick]}
            tm = np.minimum(t, self.reference.model.duration)
        else:
            forces = {"f": new["f_child_xy"][pick]}
            tm = new["phase"][pick] if "phase" in new else t  # as app.evaluate.model_time
        dev, tn = self.reference.to_tn(tm, master, forces)  # (21)-(22)
        if request.kind is RecordingKind.DEMONSTRATION:
            self.series.append(t, tn["f"])
        else:
            self.series.append(t, dev * 1e3, tn["f"])  # m -> mm
        self._send(world.time_limit)

    def _start(self, world: World, request: RunRequest) -> None:
        self.request, self.k, self.updates = request, 0, 0
        model = request.model or self.panel.console.state.model
        scenario = request.scenario
        self.reference = None if model is None else reference_for(
            model, scenario.control.heading_speed
        )  # fmt: skip
        self.step = max(1, int(round(1.0 / (LIVE_SAMPLE_HZ * world.dt))))
        n_max = int(np.ceil(world.time_limit / (world.dt * self.step))) + 2
        demo = request.kind is RecordingKind.DEMONSTRATION
        self.series = None if self.reference is None else _Series(n_max, 1 if demo else 2)
        for plot in self.plots:
            plot.clear()

    def _send(self, limit: float) -> None:
        s = self.series
        n, x = s.n, (0.0, float(limit))
        for i, plot in enumerate(self.plots):
            v = s.lines[i][:n]
            y = s.grown(i, plot.quantity.decimals)
            plot.show(s.t[:n], v[:, 0], v[:, 1], x=x, y=y)
        self.updates += 1
