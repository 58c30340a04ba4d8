"""Movement metrics against published values, closed forms, invariances and constructed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from app.metrics import (
    MovementMetrics,
    MovementSettings,
    initial_direction_error,
    ldlj,
    movement_metrics,
    movement_time,
    n_speed_peaks,
    path_length_ratio,
    share_in_tube,
    share_opposing,
    sparc,
    work,
)

# the reference signal of Balasubramanian et al. (2015) and of their published implementation
T_REF = np.arange(-1, 1, 0.01)
V_REF = np.exp(-5 * T_REF**2)
A, B = np.array([-0.10, -0.07]), np.array([0.10, -0.07])


def min_jerk_speed(duration: float, fs: float, distance: float = 1.0) -> np.ndarray:
    """Speed of x = D (10 tau^3 - 15 tau^4 + 6 tau^5), tau = t / T, sampled on [0, T]."""
    tau = np.arange(round(duration * fs) + 1) / round(duration * fs)
    return distance / duration * 30 * tau**2 * (1 - tau) ** 2


# Closed form of the minimum-jerk LDLJ, derived by hand:
#   v = D/T 30 tau^2 (1 - tau)^2, peak at tau = 1/2: v_peak = 15 D / (8 T);
#   d^2v/dt^2 = D/T^3 (60 - 360 tau + 360 tau^2) = 60 D/T^3 (1 - 6 tau + 6 tau^2);
#   int_0^T (d^2v/dt^2)^2 dt = 3600 D^2/T^5 int_0^1 (1 - 6 tau + 6 tau^2)^2 dtau
#                            = 3600 D^2/T^5 (1 - 6 + 16 - 18 + 36/5) = 720 D^2 / T^5;
#   (T^3 / v_peak^2) * 720 D^2 / T^5 = 720 * 64 / 225 = 204.8, for every D and T.
LDLJ_MIN_JERK = -math.log(204.8)


def test_reference_values():
    # their implementation gives these to 5 decimals: within half the last one
    assert sparc(V_REF, 100.0) == pytest.approx(-1.41403, abs=5e-6)
    assert ldlj(V_REF, 100.0) == pytest.approx(-5.81636, abs=5e-6)


def test_ldlj_of_minimum_jerk_matches_closed_form():
    assert ldlj(min_jerk_speed(1.0, 1000.0), 1000.0) == pytest.approx(LDLJ_MIN_JERK, abs=3e-3)
    # the discretisation error shrinks with the sampling rate
    coarse = abs(ldlj(min_jerk_speed(1.0, 100.0), 100.0) - LDLJ_MIN_JERK)
    fine = abs(ldlj(min_jerk_speed(1.0, 1000.0), 1000.0) - LDLJ_MIN_JERK)
    assert fine < coarse / 5


def test_sparc_is_unchanged_by_scaling_the_speed():
    assert sparc(7.5 * V_REF, 100.0) == pytest.approx(sparc(V_REF, 100.0), abs=1e-12)
    assert sparc(1e-3 * V_REF, 100.0) == pytest.approx(sparc(V_REF, 100.0), abs=1e-12)


def test_sparc_orders_smooth_before_jerky():
    two_bumps = np.exp(-50 * (T_REF + 0.4) ** 2) + np.exp(-50 * (T_REF - 0.4) ** 2)
    assert sparc(two_bumps, 100.0) < sparc(V_REF, 100.0) < 0


def test_ldlj_is_unchanged_by_amplitude_and_duration():
    v = min_jerk_speed(1.0, 1000.0)
    assert ldlj(3.0 * v, 1000.0) == pytest.approx(ldlj(v, 1000.0), abs=1e-12)
    slow = ldlj(min_jerk_speed(2.5, 1000.0, distance=0.2), 1000.0)  # same profile, 2.5x longer
    assert slow == pytest.approx(ldlj(v, 1000.0), abs=2e-3)
    gauss_long = np.exp(-5 * (np.arange(-2, 2, 0.01) / 2) ** 2)  # V_REF stretched to 4 s
    assert ldlj(gauss_long, 100.0) == pytest.approx(ldlj(V_REF, 100.0), abs=2e-3)


def test_path_length_ratio_of_line_and_semicircle():
    s = np.linspace(0, 1, 101)[:, None]
    assert path_length_ratio(A + s * (B - A), A, B) == pytest.approx(1.0, abs=1e-12)
    theta = np.linspace(math.pi, 0, 20001)
    centre, r = (A + B) / 2, np.linalg.norm(B - A) / 2
    arc = centre + r * np.column_stack([np.cos(theta), np.sin(theta)])
    assert path_length_ratio(arc, A, B) == pytest.approx(math.pi / 2, rel=1e-8)


def test_movement_time_of_a_gaussian_and_minimum_jerk():
    sigma, fs = 0.3, 1000.0
    t = np.arange(-2, 2, 1 / fs)
    v = np.exp(-(t**2) / (2 * sigma**2))
    # v >= 0.1 v_peak where |t| <= sigma sqrt(2 ln 10)
    expected = 2 * sigma * math.sqrt(2 * math.log(10))
    assert movement_time(t, v, 0.1) == pytest.approx(expected, abs=2 / fs)
    # minimum jerk: v / v_peak = 16 tau^2 (1 - tau)^2 >= 0.1 over a span T sqrt(1 - sqrt(0.1))
    v = min_jerk_speed(2.0, fs)
    t = np.arange(len(v)) / fs
    assert movement_time(t, v, 0.1) == pytest.approx(2.0 * math.sqrt(1 - math.sqrt(0.1)), abs=2e-3)


def test_speed_peaks():
    one = np.exp(-50 * T_REF**2)
    two = np.exp(-50 * (T_REF + 0.4) ** 2) + 0.6 * np.exp(-50 * (T_REF - 0.4) ** 2)
    assert n_speed_peaks(one, 100.0) == 1
    assert n_speed_peaks(two, 100.0) == 2
    # on a flat top, a ripple of 2 % of the peak is below the 5 % prominence: one sub-movement
    rippled = 1 / (1 + (T_REF / 0.6) ** 8) + 0.01 * (1 + np.sin(2 * math.pi * 8 * T_REF))
    assert n_speed_peaks(rippled, 100.0) == 1
    assert n_speed_peaks(rippled, 100.0, prominence=0.001, min_interval=0.0) > 5
    # a second bump under 10 % of the peak does not count; a peak at the last sample does
    assert n_speed_peaks(one + 0.05 * np.exp(-50 * (T_REF - 0.8) ** 2), 100.0) == 1
    assert n_speed_peaks(np.linspace(0.0, 1.0, 50), 100.0) == 1


@pytest.mark.parametrize("angle", [0.0, math.pi / 6, -math.pi / 4, 2.5, -3.0])
@pytest.mark.parametrize("line_angle", [0.0, 1.0])
def test_initial_direction_error_of_a_line_at_a_known_angle(angle, line_angle):
    a = np.array([0.02, -0.03])
    b = a + 0.2 * np.array([math.cos(line_angle), math.sin(line_angle)])
    heading = line_angle + angle
    s = np.linspace(0, 0.05, 200)[:, None]
    xy = a + s * np.array([math.cos(heading), math.sin(heading)])
    assert initial_direction_error(xy, a, b) == pytest.approx(angle, abs=1e-9)


def test_initial_direction_error_uses_the_first_centimetre():
    # 1 cm straight up (90 degrees to A->B along x), then straight to B
    up = np.column_stack([np.zeros(50), np.linspace(0, 0.02, 50)])
    xy = np.vstack([up, np.column_stack([np.linspace(0, 0.2, 50), np.full(50, 0.02)])])
    a, b = np.zeros(2), np.array([0.2, 0.0])
    assert initial_direction_error(xy, a, b) == pytest.approx(math.pi / 2, abs=1e-9)
    assert initial_direction_error(xy[:10], a, b) is None  # never 1 cm from its start


@pytest.mark.parametrize("n_sigma", [1.0, 2.0])
def test_share_in_tube_against_monte_carlo(n_sigma):
    rng = np.random.default_rng(3)
    n = 200_000
    t = np.linspace(0, 1, n)
    mean = np.column_stack([0.1 * t, 0.05 * np.sin(3 * t)])
    # a covariance that turns and stretches along the path
    angle = 2 * t
    rot = np.stack([np.cos(angle), -np.sin(angle), np.sin(angle), np.cos(angle)], 1)
    rot = rot.reshape(n, 2, 2)
    sd = np.stack([0.004 + 0.003 * t, 0.001 + 0.0 * t], 1)
    cov = rot @ (sd[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(rot, 1, 2)
    xy = mean + np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.standard_normal((n, 2)))
    p = 1 - math.exp(-(n_sigma**2) / 2)  # chi-square with 2 degrees of freedom
    share = share_in_tube(xy, mean, cov, n_sigma)
    assert share == pytest.approx(p, abs=5 * math.sqrt(p * (1 - p) / n))


def test_work_of_a_constant_force():
    s = np.linspace(0, 1, 51)[:, None]
    xy = A + s * (B - A) + np.column_stack([np.zeros(51), 0.01 * np.sin(7 * s[:, 0])])
    force = np.tile([2.0, -1.0], (51, 1))
    assert work(force, xy) == pytest.approx(force[0] @ (xy[-1] - xy[0]), abs=1e-12)


def test_share_opposing_on_constructed_cases():
    n = 100
    v = np.tile([0.1, 0.0], (n, 1))  # moving along +x at 10 cm/s
    f = np.tile([1.0, 0.0], (n, 1))
    f[:30] = [-1.0, 0.5]  # 30 samples resist (negative component along the motion)
    f[30:40] = [0.0, 3.0]  # 10 samples push across the motion: not opposing
    assert share_opposing(f, v) == pytest.approx(0.30)
    v[:10] = [0.001, 0.0]  # 10 of the resisting samples are below the 5 mm/s dead band
    assert share_opposing(f, v) == pytest.approx(0.20)
    assert share_opposing(f, v, speed_dead_band=0.0) == pytest.approx(0.30)
    assert share_opposing(-f, np.zeros((n, 2))) == 0.0  # standing still never counts
    assert share_opposing(f, v, force_dead_band=2.0) == 0.0  # |F . v| / |v| = 1 N only


def reach(duration: float = 2.0, fs: float = 1000.0):
    """A minimum-jerk reach from A to B along the straight line."""
    n = round(duration * fs) + 1
    t = np.arange(n) / fs
    tau = t / duration
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return t, A + s[:, None] * (B - A)


def test_movement_metrics_of_a_minimum_jerk_reach():
    t, xy = reach()
    n = len(t)
    direction = (B - A) / np.linalg.norm(B - A)
    f_child = np.tile(1.5 * direction, (n, 1))
    f_robot = np.tile(-0.5 * direction, (n, 1))  # resists all the way
    cov = np.tile(1e-6 * np.eye(2), (n, 1, 1))
    m = movement_metrics(t, xy, f_child, f_robot, A, B, tube=(xy, cov))
    assert m.path_length_ratio == pytest.approx(1.0, abs=1e-9)
    assert m.n_speed_peaks == 1
    assert m.initial_direction_error == pytest.approx(0.0, abs=1e-6)
    assert m.share_in_tube == 1.0
    assert m.peak_speed == pytest.approx(15 / 8 * 0.2 / 2.0, rel=1e-3)
    # v / v_peak = 16 tau^2 (1 - tau)^2 >= share over a span T sqrt(1 - sqrt(share))
    assert m.movement_time == pytest.approx(2.0 * math.sqrt(1 - math.sqrt(0.05)), abs=5e-3)
    assert m.work_child == pytest.approx(1.5 * 0.2, rel=1e-9)
    assert m.work_robot == pytest.approx(-0.5 * 0.2, rel=1e-9)
    moving = np.linalg.norm(np.gradient(xy, t, axis=0), axis=1) > 0.005
    assert m.share_opposing == pytest.approx(np.mean(moving), abs=2 / n)
    # the smoothness of the derived speed equals that of the analytical speed, onset-offset
    v = np.linalg.norm(np.gradient(xy, t, axis=0), axis=1)
    on = np.flatnonzero(v >= 0.05 * v.max())
    assert m.sparc == pytest.approx(sparc(v[on[0] : on[-1] + 1], 1000.0), abs=1e-3)
    assert m.ldlj == pytest.approx(ldlj(v[on[0] : on[-1] + 1], 1000.0), abs=1e-2)
    unfiltered = movement_metrics(
        t, xy, f_child, f_robot, A, B, settings=MovementSettings(lowpass_hz=None)
    )
    assert unfiltered.share_in_tube is None
    with pytest.raises(ValidationError):
        m.sparc = 0.0  # frozen


def test_tremor_makes_the_reach_less_smooth():
    t, xy = reach()
    # 1 mm at 3 Hz along the path (a tremor across it barely changes the speed)
    shaky = xy + 0.001 * np.sin(2 * math.pi * 3 * t)[:, None] * (B - A) / np.linalg.norm(B - A)
    f = np.zeros_like(xy)
    smooth, tremor = (movement_metrics(t, p, f, f, A, B) for p in (xy, shaky))
    assert tremor.sparc < smooth.sparc
    assert tremor.ldlj < smooth.ldlj
    assert tremor.n_speed_peaks > 1
    assert tremor.path_length_ratio > smooth.path_length_ratio


def test_movement_metrics_model_bounds():
    good = dict(
        sparc=-1.5,
        ldlj=-6.0,
        peak_speed=0.1,
        movement_time=2.0,
        n_speed_peaks=1,
        path_length_ratio=1.1,
        initial_direction_error=0.1,
        work_child=0.1,
        work_robot=0.0,
        share_opposing=0.2,
    )
    MovementMetrics(**good)
    for field, value in [("sparc", 0.5), ("share_opposing", 1.5), ("n_speed_peaks", 0)]:
        with pytest.raises(ValidationError, match=field):
            MovementMetrics(**(good | {field: value}))
    with pytest.raises(ValidationError, match="lowpass_hz"):
        MovementSettings(lowpass_hz=-1.0)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: sparc(np.where(T_REF > 0.5, np.nan, V_REF), 100.0), "speed: holds NaN"),
        (lambda: sparc(V_REF[:2], 100.0), "speed: needs at least 3 samples"),
        (lambda: sparc(np.zeros(50), 100.0), "speed: is zero everywhere"),
        (lambda: sparc(-V_REF, 100.0), "speed: must be >= 0"),
        (lambda: sparc(V_REF, 100.0, fc=80.0), "fc: must be > 0 and at most fs/2"),
        (lambda: sparc(V_REF, 0.0), "fs: must be a finite number > 0"),
        (lambda: ldlj(V_REF.reshape(20, 10), 100.0), r"speed: must be a 1-D array"),
        (lambda: ldlj(np.linspace(0.1, 1, 10), 100.0), "second derivative is zero"),
        (lambda: path_length_ratio(np.zeros((5, 3)), A, B), r"xy: must have shape \(N, 2\)"),
        (lambda: path_length_ratio(np.zeros((5, 2)), A, A), "a, b: are the same point"),
        (lambda: path_length_ratio(np.zeros((1, 2)), A, B), "xy: needs at least 2 samples"),
        (lambda: movement_time(T_REF[:-1], V_REF, 0.1), "speed: has 200 samples, t has 199"),
        (lambda: movement_time(T_REF, V_REF, 1.5), "threshold: must satisfy 0 < threshold < 1"),
        (lambda: share_in_tube(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2))), "cov"),
        (
            lambda: share_in_tube(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2, 2))),
            "symmetric positive definite",
        ),
        (lambda: work(np.zeros((4, 2)), np.zeros((5, 2))), "force_xy: has 4 samples"),
        (lambda: share_opposing(np.zeros((4, 2)), np.full((4, 2), np.nan)), "velocity_xy"),
        (
            lambda: movement_metrics(
                T_REF, np.zeros((200, 2)), np.zeros((200, 2)), np.zeros((200, 2)), A, B
            ),
            "speed: is zero everywhere",
        ),
        (
            lambda: movement_metrics(
                np.r_[0, 1, 3.0], np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)), A, B
            ),
            "t: samples must be uniformly spaced",
        ),
    ],
)
def test_bad_input_says_what_is_wrong(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_positive_work_and_the_robots_share_closed_form():
    from app.movement import positive_work, work_share

    xy = np.column_stack([np.arange(5) * 0.01, np.zeros(5)])  # 4 steps of 1 cm along x
    robot = np.array([[2.0, 0.0], [2.0, 5.0], [-1.0, 0.0], [3.0, 0.0], [9.0, 9.0]])
    child = np.array([[1.0, 0.0], [-4.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    assert positive_work(robot, xy) == pytest.approx(0.01 * (2 + 2 + 3))  # braking not counted
    assert positive_work(child, xy) == pytest.approx(0.01 * (1 + 1 + 1))
    assert work_share(robot, child, xy) == pytest.approx(7 / 10)
    assert work_share(np.zeros((5, 2)), np.zeros((5, 2)), xy) is None


def test_time_against_counts_the_robot_driving_the_hand_against_the_child():
    from app.movement import time_against

    v = np.array([[0.1, 0.0], [0.1, 0.0], [0.0, 0.2], [0.001, 0.0], [0.1, 0.0], [0.1, 0.0]])
    robot = np.array([[2.0, 0.0], [0.4, 0.0], [0.0, 3.0], [5.0, 0.0], [2.0, 9.0], [-2.0, 0.0]])
    child = np.array([[-2.0, 0.0], [-2.0, 0.0], [5.0, -0.6], [-5.0, 0.0], [-0.4, 0.0], [2.0, 0.0]])
    # 0: drives, resisted: yes; 1: robot 0.4 N along, under the band; 2: yes (0.6 N against);
    # 3: the handle hardly moves; 4: the child resists with 0.4 N only; 5: the child leads
    assert time_against(robot, child, v, 0.001, 0.005, 0.5) == pytest.approx(0.002)
    assert time_against(robot, child, v, 0.001, 0.005, 0.0) == pytest.approx(0.004)
    with pytest.raises(ValueError, match="dt"):
        time_against(robot, child, v, 0.0)
