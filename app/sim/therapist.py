"""The therapist: a hand coupled to the slave by a spring-damper; a scripted or a dragged hand.

F_th is the force the therapist's hand applies to the slave,
``F_th = k_c (x_hand - x_s) + c_c (v_hand - v_s)``, limited in magnitude. The paper's (4) writes the
slave's external force as ``-F_th - F_e``, i.e. with F_th the slave's reaction on the therapist;
we keep the physical sign (a push in +T is +F_th,T), the one in which Fig. 9 is read.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.config import FieldConfig, Scenario, TherapistConfig, TrialConfig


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


@dataclass(frozen=True)
class RestRule:
    """When a dragged hand has come to rest: the hand (the drag) and the slave both slower than
    ``speed`` for ``window`` seconds of simulated time, with the slave inside ``zone`` (x0, x1,
    y0, y1) if one is given (B's drop zone: a trial then always ends with the slave over B)."""

    speed: float  # [m/s]
    window: float  # [s]
    zone: tuple[float, float, float, float] | None = None

    @classmethod
    def over_b(cls, field: FieldConfig, trial: TrialConfig) -> RestRule:
        """At rest over box B's drop zone (:func:`drop_zone_half`)."""
        (cx, cy), h = field.box_b.center, drop_zone_half(field)
        return cls(trial.rest_speed, trial.rest_window, (cx - h, cx + h, cy - h, cy + h))

    def inside(self, x: float, y: float) -> bool:
        """The slave at (x, y) counts as resting where it is."""
        if self.zone is None:
            return True
        x0, x1, y0, y1 = self.zone
        return x0 <= x <= x1 and y0 <= y <= y1


def drop_zone_half(field: FieldConfig) -> float:
    """Half the side of B's drop zone [m]: B's half size less the token's radius, the zone in
    which app/sim/field.py's coil discharges (the paper's "the coil is discharged when the
    slave reaches box B")."""
    return field.box_b.half_size - field.token_radius


class DraggedHand:
    """The therapist's hand from a pointer drag: sparse samples, followed smoothly at 1 kHz.

    Drag positions arrive at ~20 Hz (0.2-1.8 s apart with software WebGL) from another thread
    (``set``); the control loop asks for the hand at every step (``hand``). The hand runs
    ``delay`` seconds behind the newest sample and moves linearly between samples, so its
    velocity is defined and the coupling feels no steps; the default delay of two drag periods
    absorbs late messages. Samples are kept back to twice the delay before the newest, whatever
    their rate; one older than the newest is stale and is dropped. Positions are clamped to the
    workspace; NaN or infinite ones are refused.

    The trial starts when the hand first moves (``moved``: a drag more than ``MOVE_THRESHOLD``
    from the start); the hand ramps from the start to that first sample over one drag period.
    With a ``correction`` (:class:`LagCorrection`) the hand holds the slave where the handle
    is, as a therapist pushing harder would: the slave's steady error (the child's pull against
    the coupling spring) is integrated away.

    Rest (``finished_at``) is judged in simulated time from the motion of the hand and the slave
    at every control step (:class:`RestRule`), not from the drag messages: a slow browser's
    gaps between messages are shorter than the rule's window. Once the mouse button is released
    (``release``) no message can move the hand any more, and rest counts at once.

    When the tab that drags it vanishes, the hand *lets go* (``let_go``): ``holding`` is False
    and the loop applies no coupling force until a drag takes hold again (``set``). ``forward``,
    if set, is told of every accepted position, release and let-go (the console hands them on
    to the loop's process, which steps its own copy: a pickled hand has a fresh lock and no
    ``forward``).
    """

    MOVE_THRESHOLD = 0.001  # a drag further than this from the start starts the trial [m]
    FIRST_SAMPLE_BEFORE = 0.05  # the ramp to the first moved sample: one ~20 Hz drag period [s]

    def __init__(
        self,
        start: tuple[float, float],
        bounds: tuple[float, float, float, float],
        delay: float = 0.1,
        correction: LagCorrection | None = None,
        rest: RestRule | None = None,
    ) -> None:
        self.bounds = bounds
        self.delay = delay
        self.correction = correction
        if rest is None:
            trial = TrialConfig()
            rest = RestRule(trial.rest_speed, trial.rest_window)
        self.rest = rest
        self._lock = threading.Lock()
        x, y = self._clamp(*start)
        self.start = (x, y)
        self.moved = False  # set once, by the drag that starts the trial
        self._released = False  # the mouse button is up: no drag message can come
        self._samples: deque[tuple[float, float, float]] = deque([(0.0, x, y)], maxlen=100_000)
        # (control loop only) the slave's last position, and since when hand and slave rest
        self._slave: tuple[float, float] | None = None
        self._rest_since: float | None = None
        self.holding = True  # False once let go, until the next drag
        self.forward: Callable[[str, float, float], None] | None = None

    def __getstate__(self) -> dict:
        state = {k: v for k, v in self.__dict__.items() if k not in ("_lock", "forward")}
        with self._lock:
            state["_samples"] = deque(self._samples, maxlen=self._samples.maxlen)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()
        self.forward = None

    @classmethod
    def over_table(
        cls,
        field: FieldConfig,
        start: tuple[float, float],
        delay: float = 0.1,
        therapist: TherapistConfig | None = None,
        trial: TrialConfig | None = None,
    ) -> DraggedHand:
        """A hand limited to the play table, at rest only over B's drop zone (with ``trial``'s
        rest speed and window, default the default trial's); with ``therapist``, it corrects
        the slave's steady error with that configuration's ``drag_correction_time``, up to the
        force limit."""
        w, d = field.table_size
        correction = None
        if therapist is not None:
            # |F_th| = k_c |x_hand - x_s| reaches the hand's force limit at this correction
            limit = therapist.force_limit / therapist.coupling_stiffness
            correction = LagCorrection(therapist.drag_correction_time, limit)
        rest = RestRule.over_b(field, trial if trial is not None else TrialConfig())
        return cls(start, (-w / 2, w / 2, -d / 2, d / 2), delay, correction, rest)

    def _clamp(self, x: float, y: float) -> tuple[float, float]:
        x0, x1, y0, y1 = self.bounds
        return min(max(x, x0), x1), min(max(y, y0), y1)

    def set(self, x: float, y: float, t: float) -> tuple[float, float]:
        """A new drag position at simulation time t; returns it as clamped to the workspace.
        Before the hand has moved (``moved``), positions within ``MOVE_THRESHOLD`` of the start
        are not kept."""
        if not all(math.isfinite(v) for v in (x, y, t)):
            raise ValueError(f"hand position must be finite numbers, got ({x}, {y}) at {t}")
        x, y = self._clamp(float(x), float(y))
        with self._lock:
            samples = self._samples
            if not self.moved:
                if math.hypot(x - self.start[0], y - self.start[1]) <= self.MOVE_THRESHOLD:
                    return x, y
                # the start is held until a drag period before this first move: the hand ramps
                # to it instead of jumping, and later samples (t on) are never stale
                samples[0] = (float(t) - self.FIRST_SAMPLE_BEFORE, *self.start)
                self.moved = True
            if t < samples[-1][0]:
                return x, y  # stale: a newer position is already known
            samples.append((float(t), x, y))
            self._released = False  # a drag moves it: the button is down
            self.holding = True  # a drag takes hold again after a let-go
            while len(samples) > 2 and samples[1][0] <= t - 2.0 * self.delay:
                samples.popleft()  # keep what a query up to a delay late may still need
        if self.forward is not None:
            self.forward("set", x, y)
        return x, y

    def release(self) -> None:
        """The mouse button is up (the drag's end): no message can move the hand until the next
        drag, so its rest counts without the window (see :class:`RestRule`)."""
        with self._lock:
            self._released = True
        if self.forward is not None:
            self.forward("release", 0.0, 0.0)

    def let_go(self) -> None:
        """The dragging tab vanished: no force on the slave until a drag takes hold again; the
        button counts as up (rest counts at once)."""
        with self._lock:
            self._released = True
            self.holding = False
        if self.forward is not None:
            self.forward("let_go", 0.0, 0.0)

    @property
    def finished_at(self) -> float:
        """When the hand finished [s]: the time at which the hand and the slave had rested over
        the rule's zone for its window (at once when released), or infinity while they have
        not. A dragged trial whose token is placed ends a hold time after that, so a
        demonstration records the therapist moving on from B's edge to where they hold the
        token, and always ends with the slave over B."""
        since = self._rest_since
        if since is None:
            return math.inf
        with self._lock:
            released = self._released
        return since if released else since + self.rest.window

    def hand(self, t: float, sx: float, sy: float, dt: float) -> tuple[float, float, float, float]:
        """Hand position and velocity at time t: the drag, corrected for the slave's steady
        error if the hand has a correction. (Control loop.) Also tracks rest: the drag's speed
        and the slave's (from its last position) below the rule's speed, the slave in its zone."""
        hand = self.drag_position(t)
        last, self._slave = self._slave, (sx, sy)
        rule = self.rest
        slow = (
            last is not None
            and dt > 0.0
            and math.hypot(hand[2], hand[3]) < rule.speed
            and math.hypot(sx - last[0], sy - last[1]) < rule.speed * dt
            and rule.inside(sx, sy)
        )
        if not slow:
            self._rest_since = None
        elif self._rest_since is None:
            self._rest_since = t
        if self.correction is None:
            return hand
        return self.correction.apply(*hand, sx, sy, dt)

    def drag_position(self, t: float) -> tuple[float, float, float, float]:
        """Where the drag samples put the hand at time t, and its velocity."""
        tq = t - self.delay
        with self._lock:
            samples = list(self._samples)
        t_new, x_new, y_new = samples[-1]
        if tq >= t_new:
            return x_new, y_new, 0.0, 0.0
        for (ta, xa, ya), (tb, xb, yb) in zip(samples[-2::-1], samples[:0:-1], strict=True):
            if tq >= ta:
                span = tb - ta
                if span <= 0.0:
                    return xb, yb, 0.0, 0.0
                u = (tq - ta) / span
                vx, vy = (xb - xa) / span, (yb - ya) / span
                return xa + u * (xb - xa), ya + u * (yb - ya), vx, vy
        _, x0, y0 = samples[0]
        return x0, y0, 0.0, 0.0
