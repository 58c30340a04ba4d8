"""The therapist: a hand coupled to the slave by a spring-damper, and the scripted hand (the dragged
hand of the console is in :mod:`app.sim.dragged`).

F_th is the force the therapist's hand applies to the slave,
``F_th = k_c (x_hand - x_s) + c_c (v_hand - v_s)``, limited in magnitude. The paper's (4) writes the
slave's external force as ``-F_th - F_e``, i.e. with F_th the slave's reaction on the therapist;
we keep the physical sign (a push in +T is +F_th,T), the one in which Fig. 9 is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.config import FieldConfig, Scenario, TherapistConfig


class TherapistCoupling:
    """Spring-damper between the therapist's hand and the slave end-effector."""

    def __init__(self, config: TherapistConfig) -> None:
        self.k = config.coupling_stiffness
        self.c = config.coupling_damping
        self.limit = config.force_limit

    def force(
        self,
        hx: float,
        hy: float,
        hvx: float,
        hvy: float,
        sx: float,
        sy: float,
        svx: float,
        svy: float,
    ) -> tuple[float, float]:
        """F_th on the slave [N], saturated at the hand's force limit."""
        fx = self.k * (hx - sx) + self.c * (hvx - svx)
        fy = self.k * (hy - sy) + self.c * (hvy - svy)
        n = math.hypot(fx, fy)
        if n > self.limit:
            fx, fy = fx * self.limit / n, fy * self.limit / n
        return fx, fy


def minimum_jerk(tau: float) -> tuple[float, float]:
    """Phase s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and ds/dtau, clamped to [0, 1]."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


@dataclass(frozen=True)
class ScriptedTherapist:
    """A hand that moves from box A to box B along a bent minimum-jerk path.

    The path is a quadratic Bezier curve whose mid-point is pushed sideways (towards the child's
    pull, so the child's curved motion is kept); along it the hand follows a minimum-jerk phase.
    A human therapist also corrects the slave's lag: the hand target is shifted by the integral of
    the error between the plan and the slave, with time constant ``correction_time``.
    """

    start: tuple[float, float]
    control: tuple[float, float]
    end: tuple[float, float]
    duration: float
    correction_time: float
    correction_limit: float = 0.05

    def plan(self, t: float) -> tuple[float, float, float, float]:
        """Planned hand position and velocity at time t."""
        s, ds = minimum_jerk(t / self.duration)
        ds /= self.duration
        (ax, ay), (cx, cy), (bx, by) = self.start, self.control, self.end
        u = 1.0 - s
        x = u * u * ax + 2 * u * s * cx + s * s * bx
        y = u * u * ay + 2 * u * s * cy + s * s * by
        dx = (2 * u * (cx - ax) + 2 * s * (bx - cx)) * ds
        dy = (2 * u * (cy - ay) + 2 * s * (by - cy)) * ds
        return x, y, dx, dy

    def new_hand(self) -> ScriptedHand:
        """A fresh hand state for one trial."""
        return ScriptedHand(self)


class LagCorrection:
    """A therapist's slow correction of the slave's steady error, as a person pushes harder.

    Where the slave stays short of where the hand means it to be (the coupling spring against
    the child's pull), the hand is shifted by the integral of that error,
    ``e' = (p - x_s) / correction_time``, limited to ``|e| <= limit`` (at the limit the integral
    stops: anti-windup). The hand is then ``p + e`` with velocity ``v_p + e'``.
    """

    def __init__(self, correction_time: float, limit: float) -> None:
        self.time = correction_time
        self.limit = limit
        self.ex = self.ey = 0.0

    def apply(
        self, px: float, py: float, vx: float, vy: float, sx: float, sy: float, dt: float
    ) -> tuple[float, float, float, float]:
        """The corrected hand for the intended position (px, py), given the slave at (sx, sy)."""
        dex, dey = (px - sx) / self.time, (py - sy) / self.time
        self.ex += dex * dt
        self.ey += dey * dt
        n = math.hypot(self.ex, self.ey)
        if n > self.limit:
            self.ex, self.ey = self.ex * self.limit / n, self.ey * self.limit / n
            dex = dey = 0.0
        return px + self.ex, py + self.ey, vx + dex, vy + dey


class ScriptedHand:
    """Per-trial state of a scripted therapist: the integral correction."""

    def __init__(self, script: ScriptedTherapist) -> None:
        self.script = script
        self.correction = LagCorrection(script.correction_time, script.correction_limit)

    @property
    def finished_at(self) -> float:
        """Time at which the plan reaches its end [s]."""
        return self.script.duration

    def hand(self, t: float, sx: float, sy: float, dt: float) -> tuple[float, float, float, float]:
        """Hand position and velocity at time t, given the slave position."""
        return self.correction.apply(*self.script.plan(t), sx, sy, dt)


def scripted_therapist(scenario: Scenario, seed: int, index: int) -> ScriptedTherapist:
    """Scripted demonstration ``index`` of series ``seed``: natural, reproducible variability.

    Each trial draws its duration, the bend of its path and its aim at B from its own generator
    seeded with (seed, index), so trial i is the same whatever was recorded before it.
    """
    from app.sim.child import SpringChild

    rng = np.random.default_rng([seed, index])
    sc = scenario.script
    a = np.array(scenario.field.box_a.center)
    b = np.array(scenario.field.box_b.center)
    along = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-along[1], along[0]])
    eq = np.array(SpringChild(scenario.child).equilibrium())
    if normal @ (eq - (a + b) / 2) < 0:  # bend towards the child's pull
        normal = -normal
    duration = max(0.5 * sc.duration, sc.duration + sc.duration_sd * rng.standard_normal())
    offset = sc.via_offset + sc.via_offset_sd * rng.standard_normal()
    end = b + sc.end_sd * rng.standard_normal(2)
    mid = (a + end) / 2 + offset * normal
    control = 2 * mid - (a + end) / 2  # so that the curve passes through `mid` at s = 1/2
    return ScriptedTherapist(
        start=(float(a[0]), float(a[1])),
        control=(float(control[0]), float(control[1])),
        end=(float(end[0]), float(end[1])),
        duration=float(duration),
        correction_time=sc.correction_time,
    )


def drop_zone_half(field: FieldConfig) -> float:
    """Half the side of B's drop zone [m]: B's half size less the token's radius, the zone in
    which app/sim/field.py's coil discharges (the paper's "the coil is discharged when the
    slave reaches box B")."""
    return field.box_b.half_size - field.token_radius
