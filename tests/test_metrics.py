"""Metrics against hand computations on made-up recordings."""

from __future__ import annotations

import numpy as np
import pytest

from app.config import FieldConfig
from app.metrics import compute_metrics


def _straight(n=1001):
    f = FieldConfig()
    a, b = np.array(f.box_a.center), np.array(f.box_b.center)
    s = np.linspace(0, 1, n)[:, None]
    return f, np.linspace(0, 5, n), a + s * (b - a), a, b


def test_work_path_ratio_and_forces_on_a_straight_path():
    f, t, xy, a, b = _straight()
    n = len(t)
    f_child = np.tile([2.0, 0.0], (n, 1))  # along the path (A -> B is +X1)
    f_master = np.tile([0.0, -3.0], (n, 1))  # across it: does no work
    dev = np.column_stack([np.full(n, 0.003), np.linspace(-0.004, 0.004, n)])
    m = compute_metrics(
        t=t,
        master_xy=xy,
        slave_xy=xy,
        f_child_xy=f_child,
        f_master_xy=f_master,
        success=True,
        drop_time=4.2,
        field=f,
        dev_tn=dev,
        f_child_tn=f_child,
    )
    length = np.linalg.norm(b - a)
    assert m.work_child == pytest.approx(2.0 * length)
    assert m.work_robot == pytest.approx(0.0, abs=1e-12)
    assert m.path_length_ratio == pytest.approx(1.0)
    assert m.final_distance_to_b == pytest.approx(0.0, abs=1e-12)
    assert m.success and m.time_to_b == 4.2 and m.duration == pytest.approx(5.0)
    assert m.rms_dev_t == pytest.approx(0.003)
    assert m.rms_dev_n == pytest.approx(0.004 / np.sqrt(3), rel=1e-3)  # RMS of a uniform ramp
    assert m.max_dev_n == pytest.approx(0.004)
    assert m.rms_f_child_t == pytest.approx(2.0) and m.peak_f_child_n == 0.0
    assert m.peak_f_child == pytest.approx(2.0) and m.peak_f_master == pytest.approx(3.0)
    assert m.peak_f_therapist is None


def test_a_failed_run_has_no_time_to_b_and_no_tn_without_a_model():
    f, t, xy, a, b = _straight()
    half = xy[: len(xy) // 2]
    m = compute_metrics(
        t=t[: len(half)],
        master_xy=half,
        slave_xy=half,
        f_child_xy=np.ones_like(half),
        f_master_xy=np.zeros_like(half),
        success=False,
        drop_time=None,
        field=f,
        f_therapist_xy=np.tile([3.0, 4.0], (len(half), 1)),
    )
    assert not m.success and m.time_to_b is None
    assert m.rms_dev_t is None and m.rms_f_child_n is None
    assert m.final_distance_to_b == pytest.approx(np.linalg.norm(b - half[-1]))
    assert m.path_length_ratio == pytest.approx(499 / 1000)  # 500 samples: 499 of 1000 steps
    assert m.peak_f_therapist == pytest.approx(5.0)


def test_demo_metrics_are_consistent_with_the_stored_signals(demo_session):
    run = demo_session.runs[1]
    m = run.metrics
    assert m.rms_dev_n == pytest.approx(np.sqrt(np.mean(run.dev_tn[:, 1] ** 2)))
    assert m.peak_f_child == pytest.approx(np.max(np.linalg.norm(run.f_child_xy, axis=1)))
    assert m.time_to_b == pytest.approx(run.drop_time)
    # T-N signals are rotations of the X1-X2 ones: magnitudes agree
    assert np.linalg.norm(run.f_child_tn, axis=1) == pytest.approx(
        np.linalg.norm(run.f_child_xy, axis=1), rel=1e-5, abs=1e-6
    )
