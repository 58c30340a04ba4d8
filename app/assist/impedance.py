"""T-N impedance of the assistance phase, (23)-(29).

Sign convention (the paper writes -F_ch without defining F_ch's sign): F_ch is the force the child
applies to the handle, and ``m x~'' + c x~' + k x~ = F_ch`` in each of T and N, so a push in +T
moves the desired position in +T: the robot yields the way it is pushed.

Rotating frame: the deviation x~ = x_des - mu_t is a physical vector in the plane. It is kept in
X1-X2; each step its T-N components are taken in the current frame R_t (19), advanced there, and
mapped back with R_t^T (29). This is the same as integrating in X1-X2 with R_t^T diag(m_T, m_N) R_t
(and likewise c, k). Each direction is advanced by the exact zero-order-hold discretisation of its
mass-spring-damper, so the step response is exact for any gains and period.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from app.config import ImpedanceGains


def zoh_transition(
    gains: ImpedanceGains, dt: float
) -> tuple[float, float, float, float, float, float]:
    """Exact discretisation of ``m x'' + c x' + k x = F`` with F held over dt.

    Returns (a11, a12, a21, a22, g1, g2): ``[x, v]_next = A [x, v] + g F``.
    """
    a = np.array(
        [[0.0, 1.0, 0.0], [-gains.k / gains.m, -gains.c / gains.m, 1.0 / gains.m], [0.0, 0.0, 0.0]]
    )
    phi = expm(a * dt)  # Van Loan: the input column integrates the forcing exactly
    return (
        float(phi[0, 0]),
        float(phi[0, 1]),
        float(phi[1, 0]),
        float(phi[1, 1]),
        float(phi[0, 2]),
        float(phi[1, 2]),
    )


class TNImpedance:
    """The deviation state of (23)-(24), kept as a vector in X1-X2."""

    def __init__(self, tangential: ImpedanceGains, normal: ImpedanceGains, dt: float) -> None:
        self.tangential, self.normal, self.dt = tangential, normal, dt
        self._t = zoh_transition(tangential, dt)
        self._n = zoh_transition(normal, dt)
        self.reset()

    def reset(self, ex: float = 0.0, ey: float = 0.0) -> None:
        """Deviation (ex, ey) in X1-X2 [m] at rest."""
        self.ex, self.ey = ex, ey
        self.vx = self.vy = 0.0

    def step(
        self, cos_t: float, sin_t: float, fx: float, fy: float, normal_scale: float = 1.0
    ) -> tuple[float, float, float, float]:
        """Advance one period under child force (fx, fy) in the frame at heading (cos, sin).

        ``normal_scale`` multiplies the normal force: 1 / r when the normal m, c and k are all
        scaled by r (:mod:`app.assist.stiffness`); 1 (exact, no change) for the paper's law.
        Returns the new deviation and its rate in X1-X2.
        """
        # (21)/(25): X1-X2 -> T-N with R_t = [[c, s], [-s, c]] (19)
        et = cos_t * self.ex + sin_t * self.ey
        en = -sin_t * self.ex + cos_t * self.ey
        vt = cos_t * self.vx + sin_t * self.vy
        vn = -sin_t * self.vx + cos_t * self.vy
        ft = cos_t * fx + sin_t * fy
        fn = (-sin_t * fx + cos_t * fy) * normal_scale
        # (23) tangential, (24) normal: m x~'' + c x~' + k x~ = F_ch
        a11, a12, a21, a22, g1, g2 = self._t
        et, vt = a11 * et + a12 * vt + g1 * ft, a21 * et + a22 * vt + g2 * ft
        a11, a12, a21, a22, g1, g2 = self._n
        en, vn = a11 * en + a12 * vn + g1 * fn, a21 * en + a22 * vn + g2 * fn
        # (29): back to X1-X2 with R_t^T
        self.ex = cos_t * et - sin_t * en
        self.ey = sin_t * et + cos_t * en
        self.vx = cos_t * vt - sin_t * vn
        self.vy = sin_t * vt + cos_t * vn
        return self.ex, self.ey, self.vx, self.vy
