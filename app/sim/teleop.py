"""Position loops of the teleoperator: Cartesian PIDs with force saturation.

Demonstration (Fig. 2, direct force reflection): the slave PID-tracks the master and the
therapist's force F_th is reflected to the master. Assistance (Fig. 5, unilateral, (30)): the master
PID-tracks x_des from the T-N impedance, the slave PID-tracks the master, nothing is fed back.
"""

from __future__ import annotations

import math

from app.config import PIDGains


class CartesianPID:
    """``F = kp e + ki integral(e) + kd e'`` in X1 and X2, saturated in magnitude.

    Anti-windup by conditional integration: while the output is clipped, the integral is not
    advanced by errors that would push further into the limit (``e . F > 0``); errors that unwind
    it are integrated. ``saturated`` tells whether the last command was clipped.
    """

    def __init__(self, gains: PIDGains, force_limit: float) -> None:
        self.kp, self.ki, self.kd = gains.kp, gains.ki, gains.kd
        self.limit = force_limit
        self.ix = self.iy = 0.0
        self.saturated = False

    def reset(self) -> None:
        """Clear the integral."""
        self.ix = self.iy = 0.0
        self.saturated = False

    def command(
        self, ex: float, ey: float, dex: float, dey: float, dt: float
    ) -> tuple[float, float]:
        """Force for position error (ex, ey) and its rate (dex, dey)."""
        ix, iy = self.ix + ex * dt, self.iy + ey * dt
        fx = self.kp * ex + self.ki * ix + self.kd * dex
        fy = self.kp * ey + self.ki * iy + self.kd * dey
        n = math.hypot(fx, fy)
        self.saturated = n > self.limit
        if not self.saturated or ex * fx + ey * fy <= 0.0:
            self.ix, self.iy = ix, iy
        if self.saturated:
            fx, fy = fx * self.limit / n, fy * self.limit / n
        return fx, fy
