"""The therapist's hands: the scripted plan, and the dragged hand's interpolation and limits."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from app.config import Scenario
from app.sim.therapist import DraggedHand, TherapistCoupling, scripted_therapist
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
