"""The master's safety layer and the E-stop: bounded force, speed and workspace; halts at once."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.assist.adapt import next_gains
from app.assist.controller import TNAssistController
from app.assist.reference import reference_for
from app.assist.waiting import make_controller
from app.config import (
    AdaptConfig,
    AssistanceConfig,
    AssistGains,
    ChildConfig,
    EffortConfig,
    FieldConfig,
    ImpedanceGains,
    NormalStiffness,
    SafetyConfig,
    Scenario,
    SpasticityConfig,
    TargetLaw,
    bounds,
)
from app.config_assist import WaitingLaw
from app.console.panels.gains import RANGES
from app.evaluate import learn
from app.pipeline import record_scripted_trial
from app.sim.safety import MasterSafety
from app.sim.therapist import scripted_therapist
from app.sim.world import World

LIMITS = SafetyConfig()


def test_force_is_saturated_and_never_pushes_out_of_the_workspace():
    s = MasterSafety(LIMITS, FieldConfig())
    assert s.limit_force(300.0, -400.0, 0, 0, 0, 0) == pytest.approx((15.0, -20.0))
    x1 = s.bounds[1]
    # 1 cm past the right border, at rest: the outward 10 N is dropped, the wall pulls back in
    fx, fy = s.limit_force(10.0, 2.0, x1 + 0.01, 0.0, 0.0, 0.0)
    assert fx == pytest.approx(-LIMITS.wall_stiffness * 0.01) and fy == 2.0
    # moving outwards: the wall also damps that motion
    fx, _ = s.limit_force(0.0, 0.0, x1 + 0.001, 0.0, 0.1, 0.0)
    assert fx == pytest.approx(-LIMITS.wall_stiffness * 0.001 - LIMITS.wall_damping * 0.1)
    assert s.limit_force(float("nan"), 1.0, 0, 0, 0, 0) == (0.0, 0.0)


def test_above_the_speed_limit_the_command_only_brakes():
    s = MasterSafety(LIMITS, FieldConfig())
    v = LIMITS.master_speed_limit + 0.1
    fx, fy = s.limit_force(5.0, 3.0, 0.0, 0.0, v, 0.0)  # pushing along the motion and sideways
    assert fx == pytest.approx(-LIMITS.brake_damping * 0.1) and fy == pytest.approx(3.0)
    assert s.limit_force(-5.0, 0.0, 0.0, 0.0, v, 0.0)[0] == pytest.approx(-5.0 - 6.0)
    below = s.limit_force(5.0, 3.0, 0.0, 0.0, 0.1, 0.0)
    assert below == (5.0, 3.0)


def test_commanded_position_stays_in_the_workspace_and_under_the_speed_limit():
    s = MasterSafety(LIMITS, FieldConfig())
    s.reset(0.0, 0.0)
    dt = 1e-3
    path = [s.limit_target(1.0, 0.5, 3.0, 0.0, dt) for _ in range(3000)]
    xy = np.array([p[:2] for p in path])
    step = np.linalg.norm(np.diff(np.vstack([[0.0, 0.0], xy]), axis=0), axis=1)
    assert step.max() <= LIMITS.master_speed_limit * dt * (1 + 1e-12)
    assert xy[-1] == pytest.approx((s.bounds[1], s.bounds[3]))
    assert max(math.hypot(p[2], p[3]) for p in path) <= LIMITS.master_speed_limit + 1e-12


def test_the_velocity_feed_forward_is_kept_while_the_rate_limit_acts():
    s = MasterSafety(LIMITS, FieldConfig())
    s.reset(0.0, 0.0)
    x, y, vx, vy = s.limit_target(0.01, 0.0, 0.1, 0.0, 1e-3)  # 1 cm ahead, moving at 0.1 m/s
    assert x == pytest.approx(LIMITS.master_speed_limit * 1e-3)
    assert (vx, vy) == pytest.approx((LIMITS.master_speed_limit, 0.0))
    x1 = s.bounds[1]
    s.reset(x1, 0.0)
    assert s.limit_target(x1 + 0.01, 0.0, 0.1, 0.05, 1e-3)[2:] == (0.0, 0.05)  # at the border


def test_a_target_that_is_not_a_number_holds_the_last_command():
    s = MasterSafety(LIMITS, FieldConfig())
    s.reset(0.01, 0.02)
    assert s.limit_target(float("nan"), 0.1, 0.0, 0.0, 1e-3) == (0.01, 0.02, 0.0, 0.0)
    x, y, _, _ = s.limit_target(0.18, 0.1, 0.0, 0.0, 1e-3)  # no jump once it is a number again
    assert math.hypot(x - 0.01, y - 0.02) <= LIMITS.master_speed_limit * 1e-3 * (1 + 1e-12)


@pytest.fixture(scope="module")
def model(demo_session):
    return learn(demo_session.scenario, demo_session.trials)


impedance = st.builds(
    ImpedanceGains,
    m=st.floats(*RANGES["m"][:2]),
    c=st.floats(*RANGES["c"][:2]),
    k=st.floats(*RANGES["k"][:2]),
)
child = st.builds(
    lambda k1, k2, amp, hz, direction: ChildConfig(
        stiffness=(k1, k2 if k1 + k2 > 0 else 1.0),
        tremor_amplitude=amp,
        tremor_hz=hz,
        tremor_direction=direction,
    ),
    st.floats(0.0, 2000.0),
    st.floats(0.0, 2000.0),
    st.floats(0.0, 10.0),
    st.floats(0.0, 20.0),
    st.floats(-math.pi, math.pi),
)


big = st.floats(-1e6, 1e6)


@settings(max_examples=500, deadline=None)
@given(fx=big, fy=big, x=st.floats(-1.0, 1.0), y=st.floats(-1.0, 1.0),
       vx=st.floats(-10.0, 10.0), vy=st.floats(-10.0, 10.0),
       limit=st.floats(0.5, 100.0))  # fmt: skip
def test_the_filtered_force_is_bounded_and_never_pushes_out_or_faster(fx, fy, x, y, vx, vy, limit):
    s = MasterSafety(SafetyConfig(master_force_limit=limit), FieldConfig())
    gx, gy = s.limit_force(fx, fy, x, y, vx, vy)
    assert math.isfinite(gx) and math.isfinite(gy)
    assert math.hypot(gx, gy) <= limit
    x0, x1, y0, y1 = s.bounds
    if x > x1 and vx >= 0:
        assert gx <= 0.0
    if x < x0 and vx <= 0:
        assert gx >= 0.0
    if y > y1 and vy >= 0:
        assert gy <= 0.0
    if y < y0 and vy <= 0:
        assert gy >= 0.0
    speed = math.hypot(vx, vy)
    if speed > LIMITS.master_speed_limit and s.inside(x, y):
        assert gx * vx + gy * vy < 0.0  # above the speed limit: only braking


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(tangential=impedance, normal=impedance, child=child, limit=st.floats(0.5, 100.0))
def test_commanded_force_never_exceeds_its_limit_for_any_gains_and_child(
    model, tangential, normal, child, limit
):
    scenario = Scenario(child=child, safety=SafetyConfig(master_force_limit=limit))
    world = World(scenario)
    table = reference_for(model, scenario.control.heading_speed).table(world.dt)
    gains = AssistGains(tangential=tangential, normal=normal)
    world.reset("assisted", controller=TNAssistController(table, gains))
    while not world.done:  # the whole run, up to the time limit
        world.step()
    s = world.samples()
    assert np.isfinite(s["f_master_xy"]).all()
    # numpy and math may round the same norm an ulp apart
    assert np.linalg.norm(s["f_master_xy"], axis=1).max() <= limit * (1 + 2**-52)
    x0, x1, y0, y1 = world.safety.bounds
    des = s["x_des_xy"]
    assert (des[:, 0] >= x0).all() and (des[:, 0] <= x1).all()
    assert (des[:, 1] >= y0).all() and (des[:, 1] <= y1).all()
    speed = np.linalg.norm(np.diff(des, axis=0), axis=1) / world.dt
    assert speed.max() <= scenario.safety.master_speed_limit * (1 + 1e-9)


active_child = st.builds(
    lambda base, strength, weakness, pace, delay, spasticity, threshold: base.model_copy(
        update={
            "effort": EffortConfig(strength=strength, weakness=weakness, pace=pace, delay=delay),
            "spasticity": SpasticityConfig(damping=spasticity, threshold=threshold),
        }
    ),
    child,
    st.floats(0.0, 50.0),
    st.floats(0.0, 1.0),
    st.floats(0.6, 60.0),
    st.floats(0.0, 1.0),
    st.floats(*bounds(SpasticityConfig, "damping")),
    st.floats(0.0, 1.0),
)
law = st.builds(
    lambda target, waiting, stiffness, lag_free, lead, k_lo, k_span: AssistanceConfig(
        target=target,
        waiting=waiting,
        normal_stiffness=stiffness,
        lag_free=lag_free,
        max_lead=lag_free + lead,
        k_normal_min=k_lo,
        k_normal_max=k_lo + k_span,
    ),
    st.sampled_from(list(TargetLaw)),
    st.sampled_from(list(WaitingLaw)),
    st.sampled_from(list(NormalStiffness)),
    st.floats(0.0, 0.1),
    st.floats(1e-3, 0.2),
    st.floats(1.0, 5e4),
    st.floats(0.0, 5e4),
)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(tangential=impedance, normal=impedance, child=active_child, law=law,
       limit=st.floats(0.5, 100.0))  # fmt: skip
def test_every_law_and_child_stays_within_the_limits(model, tangential, normal, child, law, limit):
    """Whatever law (time or progress target, fixed or variance stiffness), gains and child
    (springs, tremor, effort, weakness, spasticity): the safety layer caps the command."""
    scenario = Scenario(child=child, safety=SafetyConfig(master_force_limit=limit), assistance=law)
    world = World(scenario)
    reference = reference_for(model, scenario.control.heading_speed)
    gains = AssistGains(tangential=tangential, normal=normal)
    world.reset("assisted", controller=make_controller(reference, gains, law, world.dt))
    while not world.done:
        world.step()
    s = world.samples()
    assert np.isfinite(s["f_master_xy"]).all() and np.isfinite(s["f_child_xy"]).all()
    assert np.linalg.norm(s["f_master_xy"], axis=1).max() <= limit * (1 + 2**-52)
    x0, x1, y0, y1 = world.safety.bounds
    des = s["x_des_xy"]
    assert (des[:, 0] >= x0).all() and (des[:, 0] <= x1).all()
    assert (des[:, 1] >= y0).all() and (des[:, 1] <= y1).all()
    speed = np.linalg.norm(np.diff(des, axis=0), axis=1) / world.dt
    assert speed.max() <= scenario.safety.master_speed_limit * (1 + 1e-9)
    assert np.all(np.diff(s["phase"]) >= 0)  # every target moves forwards only


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    tangential=impedance,
    normal=impedance,
    success=st.booleans(),
    errors=st.tuples(*[st.floats(0.0, 10.0)] * 3),
    k_lo=st.floats(1.0, 1e4),
    k_span=st.floats(0.0, 9e4),
)
def test_adapted_gains_stay_within_their_range_and_keep_xi(
    demo_session, tangential, normal, success, errors, k_lo, k_span
):
    run = demo_session.runs[0]
    metrics = run.metrics.model_copy(update={
        "success": success, "time_to_b": 5.0 if success else None, "rms_dev_t": errors[0],
        "rms_dev_n": errors[1], "final_distance_to_b": errors[2]})  # fmt: skip
    gains = AssistGains(tangential=tangential, normal=normal)
    for config, lo, hi in (  # the error rule's range and the progressive rule's
        (AdaptConfig(enabled=True, rule="error", k_min=k_lo, k_max=k_lo + k_span), k_lo,
         k_lo + k_span),
        (AdaptConfig(enabled=True, floor=k_lo, ceiling=k_lo + k_span), k_lo, k_lo + k_span),
    ):  # fmt: skip
        new = next_gains(gains, metrics, demo_session.model, config, heading_speed=0.005)
        for old, got in ((tangential, new.tangential), (normal, new.normal)):
            at_bound = any(getattr(got, n) >= bounds(ImpedanceGains, n)[1] * (1 - 1e-12)
                           for n in ("m", "c", "k"))  # fmt: skip
            assert got.k <= hi * (1 + 1e-12)
            assert got.k >= lo * (1 - 1e-12) or at_bound
            assert got.damping_ratio == pytest.approx(old.damping_ratio, rel=1e-9)
            assert got.natural_frequency == pytest.approx(old.natural_frequency, rel=1e-9)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(child=child, reflection=st.floats(0.0, 5.0), limit=st.floats(0.5, 100.0))
def test_reflected_force_never_exceeds_its_limit_for_any_child(child, reflection, limit):
    scenario = Scenario.model_validate(
        {"child": child, "control": {"force_reflection": reflection},
         "safety": {"master_force_limit": limit}}
    )  # fmt: skip
    rec = record_scripted_trial(scenario, seed=1, index=0)
    assert np.linalg.norm(rec.signals["f_master_xy"], axis=1).max() <= limit * (1 + 2**-52)


@pytest.mark.parametrize("mode", ["demonstration", "assisted"])
def test_the_estop_halts_both_robots_within_one_control_step(model, mode):
    scenario = Scenario()
    world = World(scenario)
    if mode == "demonstration":
        world.reset(mode, hand=scripted_therapist(scenario, 0, 0).new_hand())
    else:
        table = reference_for(model, scenario.control.heading_speed).table(world.dt)
        gains = AssistGains(
            tangential=ImpedanceGains(m=10, c=100, k=100), normal=ImpedanceGains(m=10, c=10, k=10)
        )
        world.reset(mode, controller=TNAssistController(table, gains))
    for _ in range(2500):  # mid-way: both robots moving
        world.step()
    assert math.hypot(world.master.vx, world.master.vy) > 1e-3
    assert math.hypot(world.slave.vx, world.slave.vy) > 1e-3
    world.emergency_stop()
    k_stop = world.k
    held = (world.master.x, world.master.y, world.slave.x, world.slave.y)
    for _ in range(200):  # the child's springs keep pulling: the brakes hold
        world.step()
    assert world.done
    assert (world.master.x, world.master.y, world.slave.x, world.slave.y) == held
    s = world.samples()
    assert np.array_equal(s["f_master_xy"][k_stop:], np.zeros((200, 2)))
    assert np.ptp(s["master_xy"][k_stop:], axis=0).max() == 0.0
    assert np.ptp(s["slave_xy"][k_stop:], axis=0).max() == 0.0
    assert world.record().stopped == "estop"
    assert world.halted_at == pytest.approx(2.5)


def test_a_halted_world_runs_no_further():
    world = World(Scenario())
    world.reset("unassisted")
    world.emergency_stop()
    assert world.run().stopped == "estop" and world.k == 0
    world.reset("unassisted")  # the next run starts released
    assert not world.halted and world.run().stopped != "estop"
