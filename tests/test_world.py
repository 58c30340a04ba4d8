"""The 1 kHz world: determinism, the coil and token, DFR transparency, command limits."""

from __future__ import annotations

import numpy as np
import pytest

from app.assist.presets import table1
from app.config import ControlConfig, SafetyConfig, Scenario
from app.evaluate import learn
from app.pipeline import record_assisted, record_baseline, record_scripted_trial
from app.sim.child import SpringChild
from app.sim.field import TokenState
from app.sim.therapist import minimum_jerk, scripted_therapist
from app.sim.world import World


def test_same_inputs_give_the_same_samples(scenario):
    a = record_scripted_trial(scenario, seed=3, index=1)
    b = record_scripted_trial(scenario, seed=3, index=1)
    for name in a.signals:
        assert np.array_equal(a.signals[name], b.signals[name])
    c = record_scripted_trial(scenario, seed=4, index=1)
    assert not np.array_equal(a.signals["master_xy"][-1], c.signals["master_xy"][-1])


def test_unassisted_child_drifts_to_its_equilibrium_and_misses_b(scenario):
    rec = record_baseline(scenario)
    assert rec.stopped == "time_limit" and not rec.token_in_b
    assert np.all(rec.signals["f_master_xy"] == 0)  # no robot help at all
    eq = SpringChild(scenario.child).equilibrium()
    assert rec.signals["master_xy"][-1] == pytest.approx(eq, abs=3e-3)
    b = np.array(scenario.field.box_b.center)
    assert np.min(np.linalg.norm(rec.signals["slave_xy"] - b, axis=1)) > 0.05
    # the path curves: it leaves the straight line from A to the equilibrium
    a = np.array(scenario.field.box_a.center)
    u = (np.array(eq) - a) / np.linalg.norm(np.array(eq) - a)
    rel = rec.signals["master_xy"] - a
    off_line = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
    assert off_line.max() > 0.005


def test_demonstration_is_direct_force_reflection(scenario):
    rec = record_scripted_trial(scenario, seed=0, index=0)
    s = rec.signals
    assert rec.token_in_b and rec.stopped == "placed"
    # F_th is reflected to the master unchanged (scale 1, Fig. 2)
    assert np.array_equal(s["f_master_xy"], s["f_therapist_xy"])
    # the slave tracks the master closely (transparency)
    lag = np.linalg.norm(s["master_xy"] - s["slave_xy"], axis=1)
    assert lag.max() < 0.005
    # the hand's spring-damper force is what the slave feels
    k = scenario.therapist.coupling_stiffness
    stretch = s["handle_xy"] - s["slave_xy"]
    assert np.median(np.linalg.norm(s["f_therapist_xy"] - k * stretch, axis=1)) < 0.5


def test_coil_picks_in_a_and_drops_in_b_where_the_token_stays(scenario):
    world = World(scenario)
    world.reset("demonstration", hand=scripted_therapist(scenario, 0, 0).new_hand())
    assert world.field.state is TokenState.CARRIED and world.field.pick_time == 0.0
    box_b = scenario.field.box_b
    while world.field.state is TokenState.CARRIED:
        assert not box_b.contains(*world.slave.position, margin=scenario.field.token_radius)
        world.step()
    assert world.field.state is TokenState.PLACED
    for _ in range(1500):
        world.step()
    assert world.field.token_in_box_b()
    tx, ty = world.field.token_position
    assert box_b.contains(tx, ty, margin=scenario.field.token_radius * 0.5)


def test_assisted_run_starts_without_a_jump_and_respects_the_force_limit(scenario, demo_session):
    model = learn(scenario, demo_session.trials)
    rec = record_assisted(scenario, model, table1("T<N", 2))
    s = rec.signals
    assert s["x_des_xy"][0] == pytest.approx(scenario.field.box_a.center, abs=1e-4)
    limit = scenario.safety.master_force_limit
    assert np.linalg.norm(s["f_master_xy"], axis=1).max() <= limit + 1e-9
    tight = scenario.model_copy(update={"safety": SafetyConfig(master_force_limit=1.0)})
    rec = record_assisted(tight, model, table1("T<N", 3))
    assert np.linalg.norm(rec.signals["f_master_xy"], axis=1).max() <= 1.0 + 1e-9


def test_another_control_rate_works():
    s = Scenario(control=ControlConfig(rate_hz=500))
    rec = record_scripted_trial(s, seed=0, index=0)
    assert rec.dt == pytest.approx(2e-3) and rec.token_in_b
    assert np.allclose(np.diff(rec.signals["t"]), 2e-3)


def test_reset_requires_its_inputs(scenario):
    world = World(scenario)
    with pytest.raises(ValueError, match="hand"):
        world.reset("demonstration")
    with pytest.raises(ValueError, match="controller"):
        world.reset("assisted")


def test_minimum_jerk_phase():
    assert minimum_jerk(0.0) == (0.0, 0.0) and minimum_jerk(1.0) == (1.0, 0.0)
    s, ds = minimum_jerk(0.5)
    assert s == pytest.approx(0.5) and ds == pytest.approx(1.875)


def test_pose_exposes_both_robots_joint_angles(scenario):
    from app.sim.slave import phantom_points

    world = World(scenario)
    world.reset("demonstration", hand=scripted_therapist(scenario, 0, 0).new_hand())
    for _ in range(2000):
        world.step()
    pose = world.pose()
    assert pose.t == pytest.approx(2.0)
    # master: forward kinematics of its joint angles is the handle
    assert world.master.forward_kinematics(*pose.master_joints) == pytest.approx(pose.handle)
    # slave: the Phantom-like arm's tip is the coil, at the coil height
    tip = phantom_points(scenario.slave, *pose.slave_joints)[-1]
    assert tip == pytest.approx((*pose.slave, scenario.slave.coil_height), abs=1e-9)
    assert pose.token == pytest.approx(pose.slave) and pose.token_state is TokenState.CARRIED
    assert pose.f_master == pose.f_therapist  # DFR


def test_phantom_arm_reaches_every_table_point(scenario):
    from app.sim.slave import phantom_joint_angles, phantom_points

    w, d = scenario.field.table_size
    for x in np.linspace(-w / 2, w / 2, 5):
        for y in np.linspace(-d / 2, d / 2, 5):
            q = phantom_joint_angles(scenario.slave, x, y)
            tip = phantom_points(scenario.slave, *q)[-1]
            assert tip == pytest.approx((x, y, scenario.slave.coil_height), abs=1e-9)


def test_master_follows_the_moving_target_when_the_child_pulls_nothing(demo_session):
    from app.config import ChildConfig

    weak = demo_session.scenario.model_copy(update={"child": ChildConfig(stiffness=(1e-9, 0.0))})
    model = learn(weak, demo_session.trials)
    rec = record_assisted(weak, model, table1("T<N", 2))
    s = rec.signals
    # x_des -> mu_t (the start offset decays), and the PID with velocity feed-forward tracks it
    assert np.linalg.norm(s["master_xy"] - s["x_des_xy"], axis=1).max() < 5e-4
    late = s["t"] > 3.0
    assert np.linalg.norm(s["x_des_xy"][late] - s["target_xy"][late], axis=1).max() < 2e-3


def test_box_walls_hold_a_token_thrown_against_them(scenario):
    world = World(scenario)  # the coil holds the token from t = 0
    field = world.field
    assert field.state is TokenState.CARRIED
    bx, by = scenario.field.box_b.center
    world.slave.x, world.slave.y = bx, by
    world.slave.vx = 2.0  # a fast flick towards B's right wall
    field.update_coil(bx, by, 0.0)
    assert field.state is TokenState.PLACED
    for _ in range(3000):
        field.step(1e-3)
    x, y = field.token_position
    h = scenario.field.box_b.half_size
    assert abs(x - bx) < h and abs(y - by) < h  # stopped by the wall, at rest inside
    assert np.hypot(*field.token.velocity) < 1e-3


def test_the_carried_token_adds_its_mass_and_leaves_with_it():
    s = Scenario.model_validate({"slave": {"mass": 0.05}, "field": {"token_mass": 0.2}})
    world = World(s)
    assert world.field.state is TokenState.CARRIED
    assert world.slave.mass == pytest.approx(0.25)
    rec = record_scripted_trial(s, seed=0, index=0, world=world)
    assert rec.token_in_b and world.slave.mass == pytest.approx(0.05)
    assert np.all(np.abs(rec.signals["slave_xy"]) < 0.5)  # no blow-up after the drop
    world.reset("unassisted")
    assert world.slave.mass == pytest.approx(0.25)


def test_a_reused_world_gives_the_same_trial_as_a_fresh_one(scenario):
    world = World(scenario)
    record_scripted_trial(scenario, seed=0, index=0, world=world)
    again = record_scripted_trial(scenario, seed=0, index=1, world=world)
    fresh = record_scripted_trial(scenario, seed=0, index=1)
    for name in fresh.signals:
        assert np.array_equal(again.signals[name], fresh.signals[name])


def test_reflected_force_is_clipped_at_the_master_limit():
    s = Scenario.model_validate(
        {"control": {"force_reflection": 5.0}, "safety": {"master_force_limit": 3.0}}
    )
    rec = record_scripted_trial(s, seed=0, index=0)
    f_m = np.linalg.norm(rec.signals["f_master_xy"], axis=1)
    f_th = np.linalg.norm(rec.signals["f_therapist_xy"], axis=1)
    assert f_m.max() <= 3.0 + 1e-12 and (5 * f_th).max() > 3.0
    small = 5 * f_th < 3.0
    assert f_m[small] == pytest.approx(5 * f_th[small])


def _assisted_world(scenario, demo_session):
    """A world ready for an assisted T<N ST=2 run on the demo's model."""
    from app.assist.controller import TNAssistController
    from app.assist.reference import ReferenceTrajectory

    model = learn(scenario, demo_session.trials)
    reference = ReferenceTrajectory(model, scenario.control.heading_speed)
    world = World(scenario)
    table = reference.table(world.dt)
    world.reset("assisted", controller=TNAssistController(table, table1("T<N", 2)))
    return world, model, reference


def test_live_samples_and_the_frame_for_the_view(scenario, demo_session):
    world, model, reference = _assisted_world(scenario, demo_session)
    for _ in range(1500):
        world.step()
    first = world.samples()
    for _ in range(500):
        world.step()
    tail = world.samples(start=world.n_samples - 500)
    assert world.n_samples == 2000 and len(first["t"]) == 1500 and len(tail["t"]) == 500
    assert tail["t"][0] == pytest.approx(1.5)
    assert set(tail) >= {"master_xy", "slave_xy", "token_xy", "target_xy", "x_des_xy"}
    pose = world.pose()
    assert pose.heading == pytest.approx(reference.heading_at(np.array([1.999]))[0])


def test_a_stored_recording_replays_the_live_pose(scenario, demo_session):
    from app.console.poses import pose_at
    from app.evaluate import to_recording

    world, model, reference = _assisted_world(scenario, demo_session)
    while not world.done:
        if world.k == 3000:
            live = world.pose()
        world.step()
    rec = to_recording(scenario, world.record(), 0, gains=table1("T<N", 2), model=model)
    # sample i holds the positions the live pose shows before step i, and the target and frame
    # of step i; a live pose shows the target and frame of the last step taken (i - 1)
    replay = pose_at(scenario, rec, 3000, reference)
    assert replay.master_joints == pytest.approx(live.master_joints, abs=1e-5)
    assert replay.slave_joints == pytest.approx(live.slave_joints, abs=1e-5)
    before = pose_at(scenario, rec, 2999, reference)
    assert before.target == pytest.approx(live.target, abs=1e-6)
    assert before.heading == pytest.approx(live.heading, abs=1e-6)
    assert replay.token_state is TokenState.CARRIED
    assert pose_at(scenario, rec, len(rec.t) - 1).token_state is TokenState.PLACED


class _FixedHand:
    """A hand held still at (x, y); ``holding`` False: let go (its tab vanished)."""

    finished_at = 0.0

    def __init__(self, x: float, y: float, holding: bool) -> None:
        self.x, self.y, self.holding = x, y, holding

    def hand(self, t, sx, sy, dt):
        return self.x, self.y, 0.0, 0.0


def _slave_after(scenario, hand, steps=300):
    world = World(scenario)
    world.reset("demonstration", hand=hand)
    for _ in range(steps):
        world.step()
    return world.samples()


def test_a_hand_that_let_go_pulls_the_slave_nowhere(scenario):
    """A hand that let go touches nothing: wherever it is, the slave moves as with no hand at all
    (the master still drives it), and nothing is reflected; a holding hand 5 cm away pulls."""
    ax, ay = scenario.field.box_a.center
    far = _slave_after(scenario, _FixedHand(ax + 0.05, ay, holding=False))
    other = _slave_after(scenario, _FixedHand(ax - 0.05, ay + 0.05, holding=False))
    held = _slave_after(scenario, _FixedHand(ax + 0.05, ay, holding=True))
    assert np.array_equal(far["slave_xy"], other["slave_xy"])  # the same arithmetic
    assert np.all(far["f_therapist_xy"] == 0)  # nothing felt, so nothing reflected:
    assert np.array_equal(far["f_master_xy"], other["f_master_xy"])  # (the safety layer's own)
    moved = np.linalg.norm(held["slave_xy"] - far["slave_xy"], axis=1).max()
    assert moved > 0.01  # a hand that holds pulls the slave (and, reflected, the master)
