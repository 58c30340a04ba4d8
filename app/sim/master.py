"""Master robot: a planar 2-link arm (Quanser-Rehab-like) with configuration-dependent inertia.

Joint-space form of (1): ``M(q) q'' + C(q, q') q' + B q' = J(q)^T (F_m + F_ch)``, with no gravity in
the horizontal plane (G = 0). Links are uniform rods (centre of mass at mid-length). The state is
kept in plain floats: one step is a few dozen flops, well inside the 1 kHz budget.
"""

from __future__ import annotations

import math

import numpy as np

from app.config import MasterConfig


class PlanarArm:
    """A 2-link planar arm integrated with semi-implicit Euler."""

    def __init__(self, config: MasterConfig) -> None:
        self.config = config
        self.bx, self.by = config.base
        self.l1, self.l2 = config.link_lengths
        m1, m2 = config.link_masses
        lc1, lc2 = self.l1 / 2, self.l2 / 2
        i1, i2 = m1 * self.l1**2 / 12, m2 * self.l2**2 / 12
        # Constant parts of the inertia matrix M(q) (Craig's textbook form).
        self._a = i1 + i2 + m1 * lc1**2 + m2 * (self.l1**2 + lc2**2)
        self._b = m2 * self.l1 * lc2
        self._d = i2 + m2 * lc2**2
        self.b1, self.b2 = config.joint_friction
        self.q1 = self.q2 = self.dq1 = self.dq2 = 0.0
        self.x = self.y = self.vx = self.vy = 0.0

    # --- kinematics -------------------------------------------------------------------------
    def inverse_kinematics(self, x: float, y: float) -> tuple[float, float]:
        """Joint angles that put the handle at (x, y) on the configured elbow side."""
        dx, dy = x - self.bx, y - self.by
        r2 = dx * dx + dy * dy
        c2 = (r2 - self.l1**2 - self.l2**2) / (2 * self.l1 * self.l2)
        if not -1.0 <= c2 <= 1.0:
            raise ValueError(f"the master handle cannot reach ({x:.3f}, {y:.3f}) m")
        s2 = math.sqrt(1.0 - c2 * c2) * (1.0 if self.config.elbow == "left" else -1.0)
        q2 = math.atan2(s2, c2)
        q1 = math.atan2(dy, dx) - math.atan2(self.l2 * s2, self.l1 + self.l2 * c2)
        return q1, q2

    def forward_kinematics(self, q1: float, q2: float) -> tuple[float, float]:
        """Handle position for joint angles (q1, q2)."""
        return (
            self.bx + self.l1 * math.cos(q1) + self.l2 * math.cos(q1 + q2),
            self.by + self.l1 * math.sin(q1) + self.l2 * math.sin(q1 + q2),
        )

    def elbow_position(self) -> tuple[float, float]:
        """Elbow joint position (for drawing)."""
        return self.bx + self.l1 * math.cos(self.q1), self.by + self.l1 * math.sin(self.q1)

    def jacobian(self, q1: float, q2: float) -> np.ndarray:
        """Handle Jacobian dx/dq."""
        s1, c1 = math.sin(q1), math.cos(q1)
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        return np.array(
            [
                [-self.l1 * s1 - self.l2 * s12, -self.l2 * s12],
                [self.l1 * c1 + self.l2 * c12, self.l2 * c12],
            ]
        )

    def mass_matrix(self, q2: float) -> np.ndarray:
        """Joint-space inertia M(q) of (1); it depends on the elbow angle only."""
        c2 = math.cos(q2)
        m12 = self._d + self._b * c2
        return np.array([[self._a + 2 * self._b * c2, m12], [m12, self._d]])

    def cartesian_mass(self) -> np.ndarray:
        """Handle inertia M_x(q) = (J M^-1 J^T)^-1 of (1) at the current pose."""
        j = self.jacobian(self.q1, self.q2)
        return np.linalg.inv(j @ np.linalg.solve(self.mass_matrix(self.q2), j.T))

    # --- state ------------------------------------------------------------------------------
    def reset_at(self, x: float, y: float) -> None:
        """Place the handle at (x, y) at rest."""
        self.q1, self.q2 = self.inverse_kinematics(x, y)
        self.dq1 = self.dq2 = 0.0
        self._update_handle()

    def _update_handle(self) -> None:
        l1, l2 = self.l1, self.l2
        s1, c1 = math.sin(self.q1), math.cos(self.q1)
        q12 = self.q1 + self.q2
        s12, c12 = math.sin(q12), math.cos(q12)
        self.x = self.bx + l1 * c1 + l2 * c12
        self.y = self.by + l1 * s1 + l2 * s12
        self.vx = -(l1 * s1 + l2 * s12) * self.dq1 - l2 * s12 * self.dq2
        self.vy = (l1 * c1 + l2 * c12) * self.dq1 + l2 * c12 * self.dq2

    def kinetic_energy(self) -> float:
        """0.5 q'^T M(q) q' [J]."""
        dq = np.array([self.dq1, self.dq2])
        return 0.5 * float(dq @ self.mass_matrix(self.q2) @ dq)

    def step(self, fx: float, fy: float, dt: float) -> None:
        """Advance one period under the total handle force (F_m + F_ch), (1)."""
        l1, l2 = self.l1, self.l2
        q1, q2, dq1, dq2 = self.q1, self.q2, self.dq1, self.dq2
        s1, c1 = math.sin(q1), math.cos(q1)
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        s2, c2 = math.sin(q2), math.cos(q2)
        # tau = J^T F - B q'
        t1 = (-(l1 * s1) - l2 * s12) * fx + (l1 * c1 + l2 * c12) * fy - self.b1 * dq1
        t2 = -l2 * s12 * fx + l2 * c12 * fy - self.b2 * dq2
        # Coriolis and centrifugal torques C(q, q') q'
        h = self._b * s2
        t1 += h * (2.0 * dq1 * dq2 + dq2 * dq2)
        t2 -= h * dq1 * dq1
        m11 = self._a + 2.0 * self._b * c2
        m12 = self._d + self._b * c2
        m22 = self._d
        det = m11 * m22 - m12 * m12
        ddq1 = (m22 * t1 - m12 * t2) / det  # q'' = M(q)^-1 (tau - C q' - B q'), (1)
        ddq2 = (m11 * t2 - m12 * t1) / det
        self.dq1 = dq1 + ddq1 * dt
        self.dq2 = dq2 + ddq2 * dt
        self.q1 = q1 + self.dq1 * dt
        self.q2 = q2 + self.dq2 * dt
        self._update_handle()
