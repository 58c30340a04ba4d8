"""The simulated child with cerebral palsy: a two-spring array on the master handle (Fig. 6c).

Each spring i pulls the handle towards its anchor P_i with ``K_i (|x - P_i| - L_i)``; the sum is
F_ch, the child's force on the master, (3). An optional tremor adds a sinusoidal force. The array's
equilibrium is not box B, so unassisted the handle curves away from B (Fig. 7).
"""

from __future__ import annotations

import math

import numpy as np

from app.config import ChildConfig


class SpringChild:
    """Force of the spring array (and tremor) on the master handle."""

    def __init__(self, config: ChildConfig) -> None:
        self.config = config
        (self.p1x, self.p1y), (self.p2x, self.p2y) = config.anchors
        self.k1, self.k2 = config.stiffness
        self.l1, self.l2 = config.rest_lengths
        self._tremor_w = 2.0 * math.pi * config.tremor_hz
        self._tremor_x = config.tremor_amplitude * math.cos(config.tremor_direction)
        self._tremor_y = config.tremor_amplitude * math.sin(config.tremor_direction)

    def spring_force(self, x: float, y: float) -> tuple[float, float]:
        """Force of the two springs at handle position (x, y) [N]: sum K_i (d_i - L_i) u_i."""
        dx1, dy1 = self.p1x - x, self.p1y - y
        dx2, dy2 = self.p2x - x, self.p2y - y
        d1, d2 = math.hypot(dx1, dy1), math.hypot(dx2, dy2)
        pull1 = self.k1 * (d1 - self.l1) / d1 if d1 > 1e-12 else 0.0
        pull2 = self.k2 * (d2 - self.l2) / d2 if d2 > 1e-12 else 0.0
        return pull1 * dx1 + pull2 * dx2, pull1 * dy1 + pull2 * dy2

    def force(self, x: float, y: float, t: float) -> tuple[float, float]:
        """F_ch at time t: springs plus tremor [N]."""
        fx, fy = self.spring_force(x, y)
        if self._tremor_w > 0.0:
            s = math.sin(self._tremor_w * t)
            fx += self._tremor_x * s
            fy += self._tremor_y * s
        return fx, fy

    def interact(self, x: float, y: float, vx: float, vy: float, t: float) -> tuple[float, float]:
        """F_ch at time t as the world asks for it, once per control step: the spring child
        depends on the position and time only (:class:`~app.sim.active_child.ActiveChild`
        also on the velocity and its own history)."""
        return self.force(x, y, t)

    def reset(self) -> None:
        """A new run: the spring child keeps no state."""

    def potential(self, x: float, y: float) -> float:
        """Elastic energy of the array at (x, y) [J]."""
        e = 0.0
        for px, py, k, rest in (
            (self.p1x, self.p1y, self.k1, self.l1),
            (self.p2x, self.p2y, self.k2, self.l2),
        ):
            e += 0.5 * k * (math.hypot(px - x, py - y) - rest) ** 2
        return e

    def stiffness_matrix(self, x: float, y: float) -> np.ndarray:
        """-dF/dx of the springs at (x, y): ``sum K_i [(1 - L_i/d) I + (L_i/d) u u^T]`` [N/m]."""
        h = np.zeros((2, 2))
        for px, py, k, rest in (
            (self.p1x, self.p1y, self.k1, self.l1),
            (self.p2x, self.p2y, self.k2, self.l2),
        ):
            u = np.array([x - px, y - py])
            d = float(np.hypot(*u))
            if d > 1e-12:
                u /= d
                h += k * ((1 - rest / d) * np.eye(2) + (rest / d) * np.outer(u, u))
        return h

    def equilibrium(self) -> tuple[float, float]:
        """Where the springs balance (a minimum of the potential): Newton with backtracking."""
        k = self.k1 + self.k2
        x = (
            np.array(
                [self.k1 * self.p1x + self.k2 * self.p2x, self.k1 * self.p1y + self.k2 * self.p2y]
            )
            / k
        )
        for _ in range(100):
            f = np.array(self.spring_force(*x))
            if np.hypot(*f) < 1e-13:
                break
            h = self.stiffness_matrix(*x)
            convex = np.all(np.linalg.eigvalsh(h) > 1e-9)
            # Newton step on the potential; a gradient step where it is not convex
            dx = np.linalg.solve(h, f) if convex else f / k
            step, e0 = 1.0, self.potential(*x)
            while step > 1e-8 and self.potential(*(x + step * dx)) > e0 + 1e-18:
                step /= 2
            x = x + step * dx
        return float(x[0]), float(x[1])
