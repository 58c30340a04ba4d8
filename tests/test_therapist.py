"""The therapist's hands: the scripted plan, and the dragged hand's interpolation and limits."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from app.config import Scenario
from app.sim.dragged import DraggedHand
from app.sim.therapist import TherapistCoupling, drop_zone_half, scripted_therapist
from app.sim.world import World


def test_dragged_hand_follows_sparse_samples_smoothly():
    hand = DraggedHand((0.0, 0.0), bounds=(-1, 1, -1, 1), delay=0.05)  # one 20 Hz period
    hand.set(0.05, 0.0, 0.05)  # 20 Hz samples moving at 1 m/s along X1
    hand.set(0.10, 0.0, 0.10)
    x, y, vx, vy = hand.hand(0.125, 0.0, 0.0, 1e-3)  # 75 ms: between the samples at 50, 100 ms
    assert (x, y) == pytest.approx((0.075, 0.0)) and (vx, vy) == pytest.approx((1.0, 0.0))
    assert hand.hand(0.5, 0, 0, 1e-3) == (0.10, 0.0, 0.0, 0.0)  # past the newest: held at rest
    # a position at the control rate moves continuously between the samples
    xs = [hand.hand(0.05 + k * 1e-3, 0, 0, 1e-3)[0] for k in range(101)]
    assert np.all(np.diff(xs) >= 0) and np.max(np.diff(xs)) <= 1e-3 + 1e-12


def test_dragged_hand_clamps_and_refuses_nan():
    s = Scenario()
    hand = DraggedHand.over_table(s.field, s.field.box_a.center)
    assert hand.set(5.0, -5.0, 0.1) == (0.15, -0.15)
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="finite"):
            hand.set(bad, 0.0, 0.2)
    assert hand.hand(1.0, 0, 0, 1e-3)[:2] == (0.15, -0.15)  # the bad sample left no trace


def test_a_stale_sample_is_dropped():
    hand = DraggedHand((0.0, 0.0), bounds=(-1, 1, -1, 1), delay=0.0)
    hand.set(0.1, 0.0, 0.1)
    hand.set(0.2, 0.0, 0.2)
    hand.set(0.15, 0.0, 0.15)  # arrived after the newer one
    assert hand.hand(0.19, 0, 0, 1e-3)[0] == pytest.approx(0.19)
    assert hand.hand(0.3, 0, 0, 1e-3)[:2] == (0.2, 0.0)


def test_fast_samples_are_kept_back_to_the_delay():
    hand = DraggedHand((0.0, 0.0), bounds=(-1, 1, -1, 1), delay=0.05)
    for k in range(1, 201):  # 1 kHz samples moving at 0.1 m/s
        hand.set(1e-4 * k, 0.0, 1e-3 * k)
    x, _, vx, _ = hand.hand(0.199, 0, 0, 1e-3)
    assert x == pytest.approx(0.0149) and vx == pytest.approx(0.1)


def test_a_dragged_demonstration_places_the_token_from_another_thread():
    s = Scenario()
    world = World(s)
    hand = DraggedHand.over_table(s.field, s.field.box_a.center)
    world.reset("demonstration", hand=hand)
    plan = scripted_therapist(s, 0, 0)  # a person dragging along the scripted path at 20 Hz
    while not world.done and world.t < 10.0:
        if world.k % 50 == 0:
            x, y, _, _ = plan.plan(world.t)
            t = world.t
            th = threading.Thread(target=hand.set, args=(x, y, t))
            th.start()
            th.join()
        world.step()
    rec = world.record()
    assert rec.token_in_b and rec.stopped == "placed"


def test_coupling_force_is_limited():
    c = TherapistCoupling(Scenario().therapist)
    fx, fy = c.force(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # 1 m stretch
    assert math.hypot(fx, fy) == pytest.approx(Scenario().therapist.force_limit)


def test_the_dragged_hand_starts_on_its_first_move_and_ramps_to_it():
    hand = DraggedHand((0.0, 0.0), bounds=(-1, 1, -1, 1), delay=0.1)
    assert hand.set(0.0005, 0.0, 0.0) == (0.0005, 0.0) and not hand.moved  # a click, no move
    assert hand.drag_position(1.0)[:2] == (0.0, 0.0)
    hand.set(0.01, 0.0, 0.0)  # the first move, while the trial's clock still stands at 0
    assert hand.moved
    ramp = DraggedHand.FIRST_SAMPLE_BEFORE
    # the hand (a delay behind) ramps to the sample over one drag period, reaching it at t = delay
    assert hand.drag_position(0.1 - ramp)[:2] == (0.0, 0.0)
    x, _, vx, _ = hand.drag_position(0.1 - ramp / 2)
    assert x == pytest.approx(0.005) and vx == pytest.approx(0.01 / ramp)
    assert hand.drag_position(0.1)[:2] == (0.01, 0.0)
    hand.set(0.02, 0.0, 0.05)  # the next drag, a drag period later, is followed
    assert hand.drag_position(0.15)[:2] == pytest.approx((0.02, 0.0))


def _held_on_b(scenario: Scenario, corrected: bool, seconds: float = 2.0):
    """A hand dragged from A to B's centre in 20 Hz steps over ``seconds``, then held there."""
    world = World(scenario)
    a, b = np.array(scenario.field.box_a.center), np.array(scenario.field.box_b.center)
    therapist = scenario.therapist if corrected else None
    hand = DraggedHand.over_table(scenario.field, tuple(a), therapist=therapist)
    world.reset("demonstration", hand=hand, time_limit=scenario.trial.drag_time_limit)
    while not world.done:
        if world.k % 50 == 0:
            hand.set(*(a + min(1.0, world.t / seconds) * (b - a)), world.t)
        world.step()
    return world.record(), b


def test_a_hand_held_on_b_holds_the_slave_there_and_places_the_token():
    # a stiff child (3x the default springs) pulls the slave back through the coupling spring
    s = Scenario.model_validate({
        "child": {"stiffness": (60.0, 66.0)},
        "trial": {"hold_time": 4.0, "drag_time_limit": 10.0},
    })  # fmt: skip
    tolerance = s.field.box_b.half_size - s.field.token_radius  # the coil drops within this
    k_c = s.therapist.coupling_stiffness

    # without the correction the slave stays short of B by |F_child| / k_c, out of the zone
    rec, b = _held_on_b(s, corrected=False)
    err = rec.signals["slave_xy"][-1] - b
    f_child = np.hypot(*rec.signals["f_child_xy"][-1])
    assert np.hypot(*err) == pytest.approx(f_child / k_c, rel=0.1)
    assert np.abs(err).max() > tolerance and not rec.token_in_b and rec.stopped == "time_limit"

    # the dragged hand pushes harder until the slave is where the handle is: the token drops
    rec, b = _held_on_b(s, corrected=True)
    assert rec.token_in_b and rec.stopped == "placed" and rec.drop_time < 3.0
    slave = rec.signals["slave_xy"]
    drop = int(round(rec.drop_time / rec.dt))
    assert np.abs(slave[drop] - b).max() <= tolerance  # (sample k is the state at k dt)
    assert np.hypot(*(slave[-1] - b)) < 0.1 * tolerance  # held on B's centre, 4 s after the drop
    # F_th is recorded and still reflected to the child: it balances the child's pull there
    f_th, f_ch = rec.signals["f_therapist_xy"][-1], rec.signals["f_child_xy"][-1]
    assert np.hypot(*f_th) > 5.0
    assert f_th == pytest.approx(-f_ch, abs=0.05 * np.hypot(*f_ch))
    assert rec.signals["f_master_xy"][-1] == pytest.approx(f_th, abs=1e-9)  # reflected as is


def test_a_dragged_trial_has_its_own_time_limit():
    s = Scenario()
    world = World(s)
    hand = DraggedHand.over_table(s.field, s.field.box_a.center)
    world.reset("demonstration", hand=hand, time_limit=2.0)
    rec = world.run()
    assert rec.stopped == "time_limit" and rec.duration == pytest.approx(2.0 - s.control.dt)
    with pytest.raises(ValueError, match="time_limit"):
        world.reset("demonstration", hand=hand, time_limit=0.0)


def _drag(scenario: Scenario, path, times, release_at=None):
    """A dragged trial whose drag messages arrive at ``times`` (simulated seconds) with the
    positions ``path(t)``; the button is let go at ``release_at`` if given. Returns the record
    and the hand."""
    world = World(scenario)
    hand = DraggedHand.over_table(
        scenario.field, scenario.field.box_a.center, therapist=scenario.therapist,
        trial=scenario.trial,
    )  # fmt: skip
    world.reset("demonstration", hand=hand, time_limit=scenario.trial.drag_time_limit)
    pending = list(times)
    while not world.done:
        while pending and pending[0] <= world.t:
            hand.set(*path(pending.pop(0)), world.t)
        if release_at is not None and world.t >= release_at:
            hand.release()
            release_at = None
        world.step()
    return world.record(), hand


def _a_to(scenario: Scenario, goal, seconds: float):
    """A straight drag from A to ``goal`` over ``seconds``, then held there."""
    a, g = np.array(scenario.field.box_a.center), np.array(goal)
    return lambda t: tuple(a + min(1.0, t / seconds) * (g - a))


def test_a_dragged_trial_records_the_hand_on_to_where_it_rests_after_the_drop():
    """A mouse drag reaches B's drop zone (the coil drops the token there) and then goes on,
    slowly, to B's middle: the trial ends once the hand and the slave have rested for the rest
    window (then the hold time), so the recording (what is learnt) ends at the middle, not
    where the token dropped."""
    s = Scenario()
    (ax, ay), (bx, by) = s.field.box_a.center, s.field.box_b.center
    zone = drop_zone_half(s.field)  # the coil drops within this of B
    edge = (bx - 0.9 * zone, by)  # inside the zone, at its edge

    def path(t):  # to the zone's edge in 3 s, then on to the middle in 1 s more
        if t < 3.0:
            return ax + t / 3.0 * (edge[0] - ax), ay + t / 3.0 * (edge[1] - ay)
        u = min(1.0, (t - 3.0) / 1.0)
        return edge[0] + u * (bx - edge[0]), edge[1] + u * (by - edge[1])

    rec, hand = _drag(s, path, np.arange(0.0, 6.0, 0.05))
    assert rec.token_in_b and rec.stopped == "placed"
    assert rec.drop_time < 3.6  # dropped on the way to the middle
    rested = hand.finished_at - s.trial.rest_window  # when hand and slave came to rest
    assert 4.0 + hand.delay <= rested <= 4.0 + hand.delay + 0.5  # the slave settles after the hand
    assert rec.duration == pytest.approx(hand.finished_at + s.trial.hold_time, abs=2e-3)
    slave = rec.signals["slave_xy"]
    assert np.hypot(*(slave[-1] - (bx, by))) < 0.2 * zone  # the recording ends at B's middle


@pytest.mark.parametrize("seed", range(6))
def test_a_slow_browser_s_drag_ends_only_once_the_hand_rests_over_b(seed):
    """Drag messages 0.5-1.8 s apart (software WebGL): between them the hand waits still, but
    the trial does not end there; it ends after the last message, with the slave over B."""
    s = Scenario()
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.5, 1.8, 12))
    b = np.array(s.field.box_b.center)
    seconds = float(times[-1])  # the pointer moves until the last message, and stops there
    rec, hand = _drag(s, _a_to(s, b, seconds), [0.05, *times])
    assert rec.token_in_b and rec.stopped == "placed"
    # the hand reaches the last position a delay after it; only then may the rest begin
    assert rec.duration >= seconds + hand.delay + s.trial.rest_window + s.trial.hold_time - 2e-3
    zone = drop_zone_half(s.field)
    assert np.all(np.abs(rec.signals["slave_xy"][-1] - b) <= zone)
    assert np.hypot(*(rec.signals["slave_xy"][-1] - b)) < 0.2 * zone


def test_a_hand_resting_off_b_does_not_end_the_trial():
    """The token dropped in B, then the hand went on past B and rests there: no stored success
    ends with the slave off B; the trial runs on to its limit (or Finish)."""
    s = Scenario.model_validate({"trial": {"drag_time_limit": 8.0}})
    b = np.array(s.field.box_b.center)
    beyond = b + (0.0, 0.06)  # 6 cm past B's centre, off the box
    a = np.array(s.field.box_a.center)

    def path(t):  # A to B in 2 s, a second over B, then on past it
        if t < 3.0:
            return tuple(a + min(1.0, t / 2.0) * (b - a))
        return tuple(b + min(1.0, t - 3.0) * (beyond - b))

    rec, hand = _drag(s, path, np.arange(0.0, 5.0, 0.05))
    assert rec.drop_time is not None and rec.stopped == "time_limit"
    assert hand.finished_at == math.inf  # it rests, but not over B


def test_letting_go_over_b_ends_the_trial_without_the_window():
    """Once the button is up no drag can come: the rest counts at once, then the hold time."""
    s = Scenario()
    b = s.field.box_b.center
    rec, hand = _drag(s, _a_to(s, b, 2.0), np.arange(0.0, 2.05, 0.05), release_at=2.2)
    assert rec.token_in_b and rec.stopped == "placed"
    assert hand.finished_at < 2.0 + hand.delay + 0.5  # when the slave settled, no window added
    assert rec.duration == pytest.approx(hand.finished_at + s.trial.hold_time, abs=2e-3)
    assert rec.duration < 2.0 + s.trial.rest_window


@pytest.mark.parametrize("gap_at", [0.75, 1.1])
def test_a_gap_in_the_drag_messages_neither_makes_the_hand_leap_nor_its_pull_spike(gap_at):
    """A drag from A to B in 2.5 s (a minimum-jerk pointer, 20 Hz messages) with no message for
    0.3 s (a slow browser, a lossy link), early in the reach or at its fastest: over every control
    step the hand stays under its speed limit, and its pull on the slave (F_th, recorded and
    learnt from) is no larger than in the same drag without the gap. The hand still ends where
    the mouse ended, and the token is placed."""
    s = Scenario()
    a, b = np.array(s.field.box_a.center), np.array(s.field.box_b.center)

    def path(t):
        u = min(1.0, t / 2.5)
        return tuple(a + (10 * u**3 - 15 * u**4 + 6 * u**5) * (b - a))

    every = np.arange(0.05, 3.0, 0.05)
    gapped = [t for t in every if not gap_at + 1e-6 < t < gap_at + 0.3 - 1e-6]
    assert max(np.diff(gapped)) == pytest.approx(0.3)
    runs = {}
    for name, times in (("smooth", every), ("gap", gapped)):
        rec, hand = _drag(s, path, times)
        sig = rec.signals
        speed = np.hypot(*np.diff(sig["handle_xy"], axis=0).T) / np.diff(rec.t)
        runs[name] = (rec, speed, np.hypot(*sig["f_therapist_xy"].T), hand)
    rec, speed, f_th, hand = runs["gap"]
    _, smooth_speed, smooth_f, _ = runs["smooth"]
    limit = s.therapist.drag_speed_limit
    print(f"gap at {gap_at} s: fastest hand {speed.max():.3f} m/s (smooth "
          f"{smooth_speed.max():.3f}), F_th at most {f_th.max():.2f} N (smooth "
          f"{smooth_f.max():.2f})")  # fmt: skip
    # (before: 28-92 m/s over one step, F_th up to the 20 N force limit)
    assert speed.max() <= limit + 1e-9
    assert speed.max() <= 1.1 * smooth_speed.max()  # the mouse's own pace, no catching up
    # 1 %: the same motion sampled 0.3 s later at other instants of the 1 kHz loop
    assert f_th.max() <= 1.01 * smooth_f.max()
    assert rec.token_in_b and rec.stopped == "placed"
    # the hand (before its correction of the child's pull) ends where the mouse ended
    plain = DraggedHand(tuple(a), bounds=hand.bounds)
    times = list(gapped)
    for k in range(4000):
        while times and times[0] <= k * 1e-3:
            plain.set(*path(times.pop(0)), k * 1e-3)
        end = plain.hand(k * 1e-3, 0.0, 0.0, 1e-3)
    assert end == pytest.approx((*path(3.0), 0.0, 0.0), abs=1e-12)


def _steps(hand: DraggedHand, arrivals, until: float) -> np.ndarray:
    """The hand's x at every 1 ms step to ``until``, positions (t, x) set as they come."""
    t, xs, pending = 0.0, [], list(arrivals)
    while t < until:
        while pending and pending[0][0] <= t:
            hand.set(pending.pop(0)[1], 0.0, t)
        xs.append(hand.hand(t, 0.0, 0.0, 1e-3)[0])
        t = round(t + 1e-3, 9)
    return np.asarray(xs)


def test_a_burst_of_late_positions_is_followed_at_the_drag_s_pace_and_never_faster_than_a_hand():
    """Positions held back by a retransmission arrive together, 1 ms apart: the hand follows
    them at the pace the drag had before (0.2 m/s), not in one step, and ends at the newest; a
    position too far for that pace (0.5 m at once) is followed at the speed limit."""
    limit = 0.5  # [m/s]
    hand = DraggedHand((0.0, 0.0), bounds=(-1, 1, -1, 1), delay=0.1, speed_limit=limit)
    before = [(0.05 * i, 0.01 * i) for i in range(1, 4)]  # 0.2 m/s, then nothing until 0.5 s
    burst = [(0.5 + 1e-3 * k, 0.04 + 0.01 * k) for k in range(5)]  # 0.04 .. 0.08 m
    xs = _steps(hand, before + burst, 1.5)
    speed = np.abs(np.diff(xs)) / 1e-3
    assert speed.max() == pytest.approx(0.2, rel=0.02)  # the drag's pace (before: 10 m/s)
    assert xs[-1] == pytest.approx(0.08)
    far = DraggedHand((0.0, 0.0), bounds=(-1, 1, -1, 1), delay=0.1, speed_limit=limit)
    xs = _steps(far, [*before, (0.5, 0.04), (0.501, 0.54)], 2.5)
    speed = np.abs(np.diff(xs)) / 1e-3
    assert speed.max() <= limit + 1e-9 and speed.max() == pytest.approx(limit)
    assert xs[-1] == pytest.approx(0.54)
    with pytest.raises(ValueError, match="speed limit"):
        DraggedHand((0.0, 0.0), bounds=(-1, 1, -1, 1), speed_limit=0.0)


def test_the_loop_s_copy_of_a_paced_hand_plays_on_where_the_console_s_left_off():
    """The hand pickled into the loop's process mid-drag (its playback clock and the held
    positions with it) gives the same hand at the next steps as the original."""
    import pickle

    hand = DraggedHand((0.0, 0.0), bounds=(-1, 1, -1, 1), delay=0.1)
    for i in range(1, 4):
        hand.set(0.01 * i, 0.0, 0.05 * i)
    for k in range(300):
        hand.hand(k * 1e-3, 0.0, 0.0, 1e-3)
    hand.set(0.1, 0.0, 0.45)  # after a 0.3 s gap
    copy = pickle.loads(pickle.dumps(hand))
    assert copy.forward is None
    for k in range(300, 900):
        assert copy.hand(k * 1e-3, 0.0, 0.0, 1e-3) == hand.hand(k * 1e-3, 0.0, 0.0, 1e-3)
