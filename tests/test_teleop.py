"""Cartesian PID of the teleoperator: the law, the saturation and the anti-windup."""

from __future__ import annotations

import math

import pytest

from app.config import PIDGains
from app.sim.teleop import CartesianPID


def test_unsaturated_output_is_the_pid_law():
    pid = CartesianPID(PIDGains(kp=100.0, ki=50.0, kd=5.0), force_limit=1e6)
    dt = 1e-3
    for _ in range(10):
        fx, fy = pid.command(0.01, -0.02, 0.1, 0.0, dt)
    integral = 10 * dt
    assert fx == pytest.approx(100 * 0.01 + 50 * 0.01 * integral + 5 * 0.1)
    assert fy == pytest.approx(100 * -0.02 + 50 * -0.02 * integral)
    assert not pid.saturated


def test_output_is_clipped_to_the_limit_in_its_direction():
    pid = CartesianPID(PIDGains(kp=1000.0, ki=0.0, kd=0.0), force_limit=5.0)
    fx, fy = pid.command(0.03, 0.04, 0.0, 0.0, 1e-3)
    assert math.hypot(fx, fy) == pytest.approx(5.0)
    assert (fx, fy) == pytest.approx((3.0, 4.0))
    assert pid.saturated


def test_no_windup_during_a_long_saturation():
    gains = PIDGains(kp=100.0, ki=2000.0, kd=0.0)
    pid = CartesianPID(gains, force_limit=2.0)
    for _ in range(5000):  # 5 s with an error that asks for 100 N
        pid.command(1.0, 0.0, 0.0, 0.0, 1e-3)
    # the integral did not grow while clipped: a reversed error reverses the force at once
    fx, _ = pid.command(-0.01, 0.0, 0.0, 0.0, 1e-3)
    assert fx < 0
    assert abs(pid.ix) < 2.0 / gains.ki + 1e-3


def test_the_integral_unwinds_while_saturated():
    pid = CartesianPID(PIDGains(kp=1000.0, ki=100.0, kd=0.0), force_limit=1.0)
    pid.ix = 0.5  # a large integral pushing +X1
    pid.command(-0.01, 0.0, 0.0, 0.0, 1e-3)  # saturated (-10 + 50 N), error opposes it
    assert pid.saturated and pid.ix == pytest.approx(0.5 - 1e-5)
