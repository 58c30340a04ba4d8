"""The assistance controller: the moving target mu_t from the GMR table plus the T-N impedance.

Per control step: look up mu_t, its velocity and the frame heading (the GMR query of the loop),
return ``x_des = mu_t + x~`` (29) with its velocity, which the master's PID tracks (Fig. 5), and
advance the deviation x~ under the child's force (23)-(24).
"""

from __future__ import annotations

import math

from app.assist.impedance import TNImpedance
from app.assist.reference import TargetTable
from app.config import AssistGains


class TNAssistController:
    """Implements the world's ``AssistController`` protocol."""

    def __init__(self, table: TargetTable, gains: AssistGains) -> None:
        self.table = table
        self.gains = gains
        self.impedance = TNImpedance(gains.tangential, gains.normal, table.dt)
        self.duration = table.duration
        self._rows, self._n, self._hold = table.rows, len(table.rows), table.hold

    @property
    def heading(self) -> float:
        """Angle theta_t of the T-N frame used in the last step [rad]."""
        return math.atan2(self._frame[1], self._frame[0])

    def reset(self, x: float, y: float) -> None:
        """Start with x_des at the handle (x, y): the deviation starts at x - mu_0 and the
        impedance spring then pulls it onto the target, so the robot never jumps at the start."""
        mx, my, _, _, c, s = self.table.rows[0]
        self.impedance.reset(x - mx, y - my)
        self._frame = (c, s)
        self.phase = 0.0

    def step(
        self, k: int, fx: float, fy: float, x: float = 0.0, y: float = 0.0
    ) -> tuple[float, float, float, float, float, float]:
        """x_des at time k dt, its velocity and the target; then advance under force (fx, fy).

        x_des(t_k) uses the deviation reached with the forces up to step k-1 (causal), and the
        child's force measured now drives the deviation over the coming period. The handle's
        position (x, y) is not used by the paper's law (the target runs with time).
        """
        rows = self._rows
        mx, my, mvx, mvy, c, s = rows[k] if k < self._n else self._hold
        imp = self.impedance
        ex, ey, evx, evy = imp.ex, imp.ey, imp.vx, imp.vy
        imp.step(c, s, fx, fy)  # (23)-(24) in the frame R_t of (19)
        self._frame = (c, s)
        self.phase = k * self.table.dt  # the target's model time: the run's time
        return mx + ex, my + ey, mvx + evx, mvy + evy, mx, my  # (29): x_des = mu_t + x~
