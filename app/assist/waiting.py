"""Assistance laws beside the paper's: a target that waits for the child, and a normal stiffness
from the demonstrations' variability (see docs/method.md, "Beyond the paper").

**Progress target.** The target is taken at a phase s (a time on the model's time base) instead
of the run's time t. With the handle at x and the target's frame (19) at s, the child's lag
along the path is ``l = (mu(s) - x) . T(s)``. Each control period

    s_{k+1} = min(s_k + r_k dt, D),   r_k = clip((l_max - l_k) / (l_max - l_free), 0, 1)

so the phase runs at the demonstrated pace (r = 1) while the child is at most ``lag_free``
behind, slows linearly beyond, stops when the target leads by ``max_lead``, never runs
backwards (r >= 0) and ends at the model's duration D.

With ``waiting = "follow"`` (the default before ``"carry"``) the target also follows a child who
moves towards B on their own: while the child's speed along the path, low-passed
(``v_T``, time constant ``SPEED_TAU``), exceeds ``stall_speed`` and the child's force pushes
towards B (``F_ch . T(s) > 0``),

    r_k = min( r_k, clip(-l_k / l_free, 0, 1) )

the target stops at the child (it never leads, so it never pulls) and keeps the demonstrated
pace only once the child is ``lag_free`` ahead of it. When the child stops, the lag law above
takes over: the help comes back only when it is needed.

With ``waiting = "carry"`` (the default) the same, and while the hand moves towards B
(``v_T > stall_speed``) but the child's force pushes back against the path
(``F_ch . T(s) < 0``: their springs and spasticity stronger than their own effort) the target
does not wait for them, which would only carry them more slowly against the same resistance,
for longer:

    r_k = 1  if l_k < l_max,  else 0        while v_T,k > v_stall and F_ch,k . T(s_k) < 0

(the demonstrated pace, leading by at most ``max_lead``). A child who has stopped is waited for
by the lag law, as before. The target's velocity is
``mu'(s) r``. Mean, velocity and frame are interpolated linearly between the
:class:`~app.assist.reference.TargetTable` rows around s / dt (the heading is renormalised).

**Variance stiffness.** The normal input is divided by r(s) = k_N(s) / k_ref of
:mod:`app.assist.stiffness` (m, c and k scaled together), at the same phase.
"""

from __future__ import annotations

import math

import numpy as np

from app.assist.controller import TNAssistController
from app.assist.impedance import TNImpedance
from app.assist.reference import ReferenceTrajectory, TargetTable
from app.assist.stiffness import normal_stiffness_profile
from app.config import AssistanceConfig, AssistGains, NormalStiffness, TargetLaw
from app.config_assist import WaitingLaw

SPEED_TAU = 0.05  # [s] low-pass of the child's speed along the path: tremor does not flip it


def progress_rate(lag: float, lag_free: float, max_lead: float) -> float:
    """The phase's rate r in [0, 1] for a lag l along the path [m]."""
    return min(1.0, max(0.0, (max_lead - lag) / (max_lead - lag_free)))


def follow_rate(lag: float, lag_free: float) -> float:
    """The following target's rate while the child moves on their own: 0 when it would lead,
    1 once the child is ``lag_free`` ahead of it."""
    return min(1.0, max(0.0, -lag / lag_free)) if lag_free > 0 else float(lag <= 0.0)


def carry_rate(lag: float, max_lead: float) -> float:
    """The carrying target's rate while the child pushes back: the demonstrated pace until it
    leads by ``max_lead``, then it stops."""
    return 1.0 if lag < max_lead else 0.0


class PhaseController:
    """Implements the world's ``AssistController`` protocol with a progress target and/or a
    variance normal stiffness. ``phase`` is the model time of the target in the last step."""

    def __init__(
        self,
        table: TargetTable,
        gains: AssistGains,
        config: AssistanceConfig,
        normal_scale: np.ndarray | None = None,
    ) -> None:
        """``normal_scale``: r(t) = k_N(t) / k_ref on the table's rows (None: 1, fixed k_N)."""
        self.table, self.gains, self.config = table, gains, config
        self.impedance = TNImpedance(gains.tangential, gains.normal, table.dt)
        self.dt = table.dt
        self.progress = config.target is TargetLaw.PROGRESS
        self.follow = self.progress and config.waiting in (WaitingLaw.FOLLOW, WaitingLaw.CARRY)
        self.carry = self.progress and config.waiting is WaitingLaw.CARRY
        self._alpha = 1.0 - math.exp(-table.dt / SPEED_TAU)  # the speed's low-pass
        self._rows = table.rows + [table.hold]  # row n + 1: the held end, for interpolation
        self._last = len(table.rows) - 1
        scale = np.ones(len(table.rows)) if normal_scale is None else np.asarray(normal_scale)
        if scale.shape != (len(table.rows),) or np.any(scale <= 0):
            raise ValueError("normal_scale: one positive factor per row of the target table")
        inv = (1.0 / scale).tolist()
        self._inv_scale = inv + [inv[-1]]
        self.reset(*table.rows[0][:2])

    @property
    def heading(self) -> float:
        """Angle theta of the T-N frame used in the last step [rad]."""
        return math.atan2(self._frame[1], self._frame[0])

    @property
    def duration(self) -> float:
        """When the target came to the end of the path [s]: the model's duration for the time
        target; for the progress target the time the phase reached it (infinite until then)."""
        if not self.progress:
            return self.table.duration
        return math.inf if self.arrived_at is None else self.arrived_at

    def reset(self, x: float, y: float) -> None:
        """Start with x_des at the handle (no jump), the phase at 0."""
        mx, my, _, _, c, s = self.table.rows[0]
        self.impedance.reset(x - mx, y - my)
        self._frame = (c, s)
        self._u = 0.0  # phase in rows (s / dt)
        self.phase = 0.0
        self.rate = 1.0
        self.arrived_at: float | None = None
        self._handle = (x, y)
        self._v_t = 0.0  # the child's speed along the path, low-passed [m/s]
        self.following = False  # the last step followed a child moving on their own

    def _at(self, u: float) -> tuple[float, ...]:
        """Row at fractional index u: mean, velocity, (cos, sin), 1/r, interpolated."""
        i = min(int(u), self._last + 1)
        f = u - i
        a = self._rows[i]
        inv = self._inv_scale[i]
        if f <= 0.0 or i > self._last:
            return (*a, inv)
        b, g = self._rows[i + 1], 1.0 - f
        row = [g * p + f * q for p, q in zip(a, b, strict=True)]
        norm = math.hypot(row[4], row[5])
        row[4], row[5] = row[4] / norm, row[5] / norm
        return (*row, g * inv + f * self._inv_scale[i + 1])

    def step(
        self, k: int, fx: float, fy: float, x: float = 0.0, y: float = 0.0
    ) -> tuple[float, float, float, float, float, float]:
        """x_des at step k (target at the phase), its velocity and the target; then advance
        the deviation under (fx, fy) and the phase with the handle at (x, y)."""
        u = self._u if self.progress else float(k)
        mx, my, mvx, mvy, c, s, inv = self._at(u)
        rate = 1.0
        if self.progress:
            lag = (mx - x) * c + (my - y) * s  # l = (mu(s) - x) . T(s)
            rate = progress_rate(lag, self.config.lag_free, self.config.max_lead)
            if self.follow:
                px, py = self._handle
                v_t = ((x - px) * c + (y - py) * s) / self.dt  # handle's speed along T(s)
                self._v_t += self._alpha * (v_t - self._v_t)
                self._handle = (x, y)
                push = fx * c + fy * s  # F_ch . T(s)
                moving = self._v_t > self.config.stall_speed  # towards B
                own = moving and push > 0.0
                self.following = own
                if own:  # moving towards B on their own: the target does not lead
                    rate = min(rate, follow_rate(lag, self.config.lag_free))
                elif self.carry and moving and push < 0.0:  # carried against their pull
                    rate = carry_rate(lag, self.config.max_lead)  # not waited for
            if u >= self._last:
                rate = 0.0  # at the end of the path the target rests
            mvx, mvy = mvx * rate, mvy * rate  # d mu / dt = mu'(s) ds/dt
        imp = self.impedance
        ex, ey, evx, evy = imp.ex, imp.ey, imp.vx, imp.vy
        imp.step(c, s, fx, fy, inv)  # (23)-(24); normal input / r(s) for the variance law
        self._frame = (c, s)
        self.phase, self.rate = u * self.dt, rate
        if self.progress:
            self._u = min(u + rate, float(self._last))  # never backwards, ends at D
            if self._u >= self._last and self.arrived_at is None:
                self.arrived_at = (k + 1) * self.dt
        return mx + ex, my + ey, mvx + evx, mvy + evy, mx, my  # (29) at the phase


def make_controller(
    reference: ReferenceTrajectory,
    gains: AssistGains,
    config: AssistanceConfig,
    dt: float,
) -> TNAssistController | PhaseController:
    """The controller of the law ``config`` asks for: the paper's :class:`TNAssistController`
    for a time target with a fixed k_N, else a :class:`PhaseController`."""
    table = reference.table(dt)
    if config.is_paper:
        return TNAssistController(table, gains)
    scale = None
    if config.normal_stiffness is NormalStiffness.VARIANCE:
        scale = normal_stiffness_profile(reference, gains, config, table.t) / gains.normal.k
    return PhaseController(table, gains, config, scale)
