"""The therapist's hand from a pointer drag (the console's demonstrations): :class:`DraggedHand`
follows sparse drag messages smoothly at the control rate; :class:`RestRule` says when it has come
to rest. The coupling to the slave and the scripted hand are in :mod:`app.sim.therapist`.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from app.config import FieldConfig, TherapistConfig, TrialConfig
from app.sim.therapist import LagCorrection, drop_zone_half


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


class DraggedHand:
    """The therapist's hand from a pointer drag: sparse samples, followed smoothly at 1 kHz.

    Drag positions arrive at ~20 Hz (0.2-1.8 s apart with software WebGL) from another thread
    (``set``); the control loop asks for the hand at every step (``hand``). The hand plays the
    samples back ``delay`` seconds behind the newest one and moves linearly between them, so its
    velocity is defined and the coupling feels no steps; the default delay of two drag periods
    absorbs late messages. Samples are kept back to twice the delay before the newest (and back
    to where the playback is), whatever their rate; one older than the newest is stale and is
    dropped. Positions are clamped to the workspace; NaN or infinite ones are refused.

    A gap longer than the delay (a slow browser, a lossy link) does not make the hand leap. The
    playback has its own clock (``_play``, the drag time the hand is at): it holds at the newest
    sample while none newer has come, then goes on from there at the drag's pace. The sample
    that ends the gap is given the pace of the drag before it: the hand holds, then moves to it
    in the time the mouse took at that pace (one drag period after a still mouse, as for the
    first move; the whole gap at most), so it neither leaps nor crawls. The lag so gained is
    made up only where the drag is still or nearly so (played up to ``CATCH_UP_RATE`` times
    faster while the hand stays under half the rest speed): where it moves, the hand moves at
    the mouse's pace and pulls the slave as the same drag without the gap would. A sample that
    comes too soon after the one before for any hand (a burst after a retransmission) is given
    the time the mouse took at the drag's pace (``_paced``). Whatever arrives, the hand never
    moves faster than ``speed_limit`` (``TherapistConfig.drag_speed_limit``, a human hand's
    fastest reach) over a control step: it goes on at that speed until it is back on the drag.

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
    # making up the lag a gap left, where the drag is still: 20 times faster (a gap's 0.2 s of
    # lag beyond the delay is made up in about 10 ms of a still mouse)
    CATCH_UP_RATE = 20.0  # the fastest playback, in units of the drag's own pace [-]

    def __init__(
        self,
        start: tuple[float, float],
        bounds: tuple[float, float, float, float],
        delay: float = 0.1,
        correction: LagCorrection | None = None,
        rest: RestRule | None = None,
        speed_limit: float | None = None,
    ) -> None:
        """``speed_limit`` [m/s]: default the default ``TherapistConfig.drag_speed_limit``."""
        self.bounds = bounds
        self.delay = delay
        self.correction = correction
        if speed_limit is None:
            speed_limit = TherapistConfig().drag_speed_limit
        if not speed_limit > 0.0:
            raise ValueError(f"the hand's speed limit must be positive, got {speed_limit} m/s")
        self.speed_limit = float(speed_limit)
        if rest is None:
            trial = TrialConfig()
            rest = RestRule(trial.rest_speed, trial.rest_window)
        self.rest = rest
        self._lock = threading.Lock()
        x, y = self._clamp(*start)
        self.start = (x, y)
        self.moved = False  # set once, by the drag that starts the trial
        self._released = False  # the mouse button is up: no drag message can come
        self._arrived = -math.inf  # when the newest accepted sample came [s]
        self._samples: deque[tuple[float, float, float]] = deque([(0.0, x, y)], maxlen=100_000)
        # (control loop only) the slave's last position, and since when hand and slave rest
        self._slave: tuple[float, float] | None = None
        self._rest_since: float | None = None
        self.holding = True  # False once let go, until the next drag
        self.forward: Callable[[str, float, float], None] | None = None
        # (control loop only) the playback: the drag time the hand is at, when it was last
        # asked for, and where the hand then was (after the correction)
        self._play: float | None = None
        self._asked: float | None = None
        self._was: tuple[float, float] | None = None
        self._limit_asked: float | None = None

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
        speed = (therapist or TherapistConfig()).drag_speed_limit
        return cls(start, (-w / 2, w / 2, -d / 2, d / 2), delay, correction, rest, speed)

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
            if t < self._arrived:
                return x, y  # stale: a newer position is already known
            self._arrived = t = float(t)
            self._pace_gap(samples, t, x, y)
            samples.append((self._paced(samples, t, x, y), x, y))
            self._released = False  # a drag moves it: the button is down
            self.holding = True  # a drag takes hold again after a let-go
            keep = t - 2.0 * self.delay  # what a query up to a delay late may still need
            play = self._play  # (the loop's playback clock: a float, read once)
            if play is not None:
                keep = min(keep, play)  # and what the playback has not yet passed
            while len(samples) > 2 and samples[1][0] <= keep:
                samples.popleft()
        if self.forward is not None:
            self.forward("set", x, y)
        return x, y

    def _pace_gap(self, samples: deque, t: float, x: float, y: float) -> None:
        """(Under the lock.) A sample (t, x, y) more than the delay (and two drag periods) after
        the one before: the hand holds there until the time the mouse took to come at the pace
        of the drag before the gap (at least a drag period, at most the gap), so it moves at
        that pace."""
        tp, xp, yp = samples[-1]
        gap = t - tp
        if gap <= max(self.delay, 2.0 * self.FIRST_SAMPLE_BEFORE):
            return  # within the delay (or two drag periods): played back as it came
        pace = 0.0
        if len(samples) > 1 and tp > samples[-2][0]:
            tb, xb, yb = samples[-2]
            pace = math.hypot(xp - xb, yp - yb) / (tp - tb)
        dist = math.hypot(x - xp, y - yp)
        move = dist / pace if pace > 0.0 else 0.0
        move = min(max(move, self.FIRST_SAMPLE_BEFORE), gap)
        if move < gap:
            samples.append((t - move, xp, yp))  # held until then

    def _paced(self, samples: deque, t: float, x: float, y: float) -> float:
        """(Under the lock.) The drag time of a sample (x, y) that came at t: t, unless it came
        too soon after the one before for any hand (faster than ``speed_limit``: held back and
        delivered with others, a burst). Then it is given the time the mouse took at the pace of
        the drag before it (one drag period after a still mouse, two delays at most), so the
        hand follows the burst at that pace, not at its speed limit."""
        tp, xp, yp = samples[-1]
        dist = math.hypot(x - xp, y - yp)
        if t > tp and dist <= self.speed_limit * (t - tp):
            return t
        if dist == 0.0:
            return max(t, tp)
        pace = 0.0
        if len(samples) > 1 and tp > samples[-2][0]:
            tb, xb, yb = samples[-2]
            pace = math.hypot(xp - xb, yp - yb) / (tp - tb)
        move = dist / pace if pace > 0.0 else self.FIRST_SAMPLE_BEFORE
        move = min(max(move, dist / self.speed_limit), 2.0 * self.delay)
        return max(t, tp + move)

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
        and the slave's (from its last position) below the rule's speed, the slave in its zone.
        The hand is the drag's playback (see the class's docstring), limited to ``speed_limit``."""
        hand = self._playback(t)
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
        if self.correction is not None:
            hand = self.correction.apply(*hand, sx, sy, dt)
        return self._limited(t, hand)

    def _playback(self, t: float) -> tuple[float, float, float, float]:
        """The drag played back at time t on the hand's own clock, and its velocity. (Control
        loop.) Asked for earlier than before (a new timeline), the playback starts again."""
        with self._lock:
            samples = list(self._samples)
        target, t_new, t_old = t - self.delay, samples[-1][0], samples[0][0]
        play, asked = self._play, self._asked
        if play is None or asked is None or t < asked:
            play = min(target, t_new)
        else:
            until = min(target, t_new)
            play = self._advance(samples, play, until, t - asked)
            if until - play < 1e-9:  # on time (the sum of the steps' rounding aside)
                play = until
        # no lag is owed before the oldest sample (the first move's ramp starts there)
        play = max(play, min(t_old, target))
        self._play, self._asked = play, t
        x, y, vx, vy = _between(samples, play)  # (at rest once held at the newest sample)
        rate = self._rate(vx, vy) if play < target else 1.0  # on time: the drag's own pace
        return x, y, rate * vx, rate * vy

    def _rate(self, vx: float, vy: float) -> float:
        """How fast a lagging playback goes on a segment of the drag moving at (vx, vy): at the
        drag's pace, or faster (up to ``CATCH_UP_RATE``) where that keeps the hand under half
        the rest speed (a still or nearly still drag: no one feels the lag made up there)."""
        speed = math.hypot(vx, vy)
        slowest = 0.5 * self.rest.speed
        if speed * self.CATCH_UP_RATE <= slowest:
            return self.CATCH_UP_RATE
        return max(1.0, slowest / speed)

    def _advance(
        self, samples: list[tuple[float, float, float]], play: float, until: float, wall: float
    ) -> float:
        """The playback clock ``play`` after ``wall`` seconds, segment by segment at each one's
        rate (:meth:`_rate`), not past ``until``."""
        while wall > 0.0 and play < until:
            _, _, vx, vy = _between(samples, play)
            rate = self._rate(vx, vy)
            end = next((ts for ts, _, _ in samples if ts > play), until)
            end = min(end, until)
            need = (end - play) / rate
            if need >= wall:
                return min(play + rate * wall, until)
            play, wall = end, wall - need
        return play

    def _limited(
        self, t: float, hand: tuple[float, float, float, float]
    ) -> tuple[float, float, float, float]:
        """``hand`` moved from where it was by no more than ``speed_limit`` since it was last
        asked for (its velocity then the step's)."""
        was, asked = self._was, self._limit_asked
        self._limit_asked = t
        x, y = hand[0], hand[1]
        if was is not None and asked is not None and t > asked:
            step, most = math.hypot(x - was[0], y - was[1]), self.speed_limit * (t - asked)
            if step > most:
                u = most / step
                x, y = was[0] + u * (x - was[0]), was[1] + u * (y - was[1])
                hand = (x, y, (x - was[0]) / (t - asked), (y - was[1]) / (t - asked))
        self._was = (x, y)
        return hand

    def drag_position(self, t: float) -> tuple[float, float, float, float]:
        """Where the drag samples put the hand at time t (a delay behind, the samples as they
        came: no playback clock, no speed limit), and its velocity."""
        with self._lock:
            samples = list(self._samples)
        return _between(samples, t - self.delay)


def _between(
    samples: list[tuple[float, float, float]], tq: float
) -> tuple[float, float, float, float]:
    """The point of the drag samples (t, x, y) at drag time tq, linearly between them, and the
    segment's velocity; before the oldest or after the newest, that sample at rest."""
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
