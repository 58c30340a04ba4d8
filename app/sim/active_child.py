"""An active simulated child (beyond the paper): the spring array and tremor of
:class:`~app.sim.child.SpringChild`, plus a voluntary effort towards B (which may tire) and
spasticity.

The child's force on the handle at time t, with the handle at x moving at v:

    F_ch = F_springs(x) + F_tremor(t) + F_vol + F_sp(v)

- **Voluntary effort** (``child.effort``): the child intends a minimum-jerk reach from A's centre
  a to B's centre b (Flash and Hogan 1985), ``p(t) = a + (b - a) s(u)``, ``s(u) = 10u^3 - 15u^4
  + 6u^5``, ``u = clip((t - delay) / pace, 0, 1)``, and pushes with a spring-damper towards it,
  reacting to the state ``delay`` ago (a sensorimotor delay), saturated at its strength:

      F_vol = sat( K_v (p(t) - x(t - delay)) + C_v (p'(t) - v(t - delay)),  (1 - w) F_max )

  where sat(f, S) shortens f to length S if it is longer, w is the weakness.
- **Fatigue** (``child.effort.fatigue``, off by default): the maximal voluntary force falls
  exponentially with the time under effort (Ma, Chablat, Bennis and Zhang 2009, "A new simple
  dynamic muscle fatigue model and its validation", Int. J. Ind. Ergon. 39: their
  ``dF_cem/dt = -k (F_cem / MVC) F_load`` for a load that is a constant share of the strength):

      F_max(t) = (1 - w) F_max exp(-lambda (E + t)),   exp(-60 s lambda) = 1 - fatigue

  where E (``effort.prior_effort``) is the time under effort of the session's earlier
  recordings (set by :func:`app.pipeline.with_effort`) and t the time into this run; the child
  is taken to work all through a recording and not to recover between them.
- **Spasticity** (``child.spasticity``; "a velocity-dependent increase in tonic stretch
  reflexes", Lance 1980): ``F_sp = -B_sp (|v| - v_th) v / |v|`` for ``|v| > v_th``, else 0.
"""

from __future__ import annotations

import math

from app.config import ChildConfig, FieldConfig
from app.sim.child import SpringChild
from app.sim.therapist import minimum_jerk


def saturate(fx: float, fy: float, limit: float) -> tuple[float, float]:
    """(fx, fy) shortened to length ``limit`` if longer."""
    n = math.hypot(fx, fy)
    if n > limit:
        s = limit / n if n > 0 else 0.0
        return fx * s, fy * s
    return fx, fy


class ActiveChild(SpringChild):
    """Springs, tremor, voluntary effort and spasticity."""

    def __init__(self, config: ChildConfig, field: FieldConfig) -> None:
        super().__init__(config)
        e, sp = config.effort, config.spasticity
        self.a, self.b = field.box_a.center, field.box_b.center
        self.strength = (1.0 - e.weakness) * e.strength
        self.fatigue_rate, self.prior_effort = e.fatigue_rate, e.prior_effort
        self.pace, self.delay = e.pace, e.delay
        self.k_v, self.c_v = e.stiffness, e.damping
        self.b_sp, self.v_th = sp.damping, sp.threshold

    def max_force(self, t: float) -> float:
        """F_max at time t of this run: (1 - w) F_max exp(-lambda (E + t)) [N] (Ma et al. 2009)."""
        if self.fatigue_rate <= 0.0:
            return self.strength
        return self.strength * math.exp(-self.fatigue_rate * (self.prior_effort + t))

    def intended(self, t: float) -> tuple[float, float, float, float]:
        """The intended point p(t) and its velocity p'(t)."""
        u = (t - self.delay) / self.pace
        s, ds = minimum_jerk(u)
        (ax, ay), (bx, by) = self.a, self.b
        rate = ds / self.pace
        return ax + (bx - ax) * s, ay + (by - ay) * s, (bx - ax) * rate, (by - ay) * rate

    def voluntary(self, t: float, x: float, y: float, vx: float, vy: float) -> tuple[float, float]:
        """F_vol with the handle at (x, y) moving at (vx, vy)."""
        if self.strength <= 0.0:
            return 0.0, 0.0
        px, py, pvx, pvy = self.intended(t)
        fx = self.k_v * (px - x) + self.c_v * (pvx - vx)
        fy = self.k_v * (py - y) + self.c_v * (pvy - vy)
        return saturate(fx, fy, self.max_force(t))

    def spastic(self, vx: float, vy: float) -> tuple[float, float]:
        """F_sp: resistance to the handle's motion above the threshold speed (Lance 1980)."""
        speed = math.hypot(vx, vy)
        if self.b_sp <= 0.0 or speed <= self.v_th:
            return 0.0, 0.0
        f = -self.b_sp * (speed - self.v_th) / speed
        return f * vx, f * vy

    def interact(self, x: float, y: float, vx: float, vy: float, t: float) -> tuple[float, float]:
        """F_ch at time t with the handle at (x, y) moving at (vx, vy)."""
        fx, fy = self.force(x, y, t)  # springs and tremor
        ux, uy = self.voluntary(t, x, y, vx, vy)
        sx, sy = self.spastic(vx, vy)
        return fx + ux + sx, fy + uy + sy


def make_child(config: ChildConfig, field: FieldConfig) -> SpringChild:
    """The paper's spring child, or an :class:`ActiveChild` when the config asks for one."""
    return ActiveChild(config, field) if config.active else SpringChild(config)
