"""Metrics against hand computations on made-up recordings."""

from __future__ import annotations

import numpy as np
import pytest

from app.config import FieldConfig
from app.evaluate import with_model
from app.kinds import RecordingKind
from app.metrics import (
    MOVEMENT_FIELDS,
    STORED_MOVEMENT,
    TUBE_SIGMA,
    compute_metrics,
    movement_metrics,
)
from app.session import replace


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


# --- the movement metrics stored with every recording ----------------------------------------


def _tube_at(rec, model):
    """The GMR mean and covariance at each sample's time on the model's time base, computed
    here: demonstrations are time-normalised to the model's duration (5), the others not."""
    t = rec.t
    if rec.kind is RecordingKind.DEMONSTRATION:
        t = (t - t[0]) / (t[-1] - t[0]) * model.duration
    res = model.regress(t)
    return res.mean, res.covariance


def test_stored_movement_metrics_are_those_of_the_stored_arrays(demo_session):
    f, model = demo_session.scenario.field, demo_session.model
    a, b = np.array(f.box_a.center), np.array(f.box_b.center)
    recordings = [demo_session.baseline, *demo_session.trials, *demo_session.runs]
    for rec in recordings:
        expected = movement_metrics(
            rec.t, rec.master_xy, rec.f_child_xy, rec.f_master_xy, a, b,
            tube=_tube_at(rec, model), settings=STORED_MOVEMENT,
        )  # fmt: skip
        stored = rec.metrics.model_dump(include=set(MOVEMENT_FIELDS))
        assert stored == expected.model_dump(include=set(MOVEMENT_FIELDS)), (rec.kind, rec.id)
        # the work and the path ratio kept their own definitions (master's work, slave's path)
        assert rec.metrics.work_child == pytest.approx(expected.work_child, rel=1e-12)
        assert rec.metrics.work_robot == pytest.approx(expected.work_robot, rel=1e-12)
        assert rec.metrics.path_length_ratio == pytest.approx(
            np.sum(np.linalg.norm(np.diff(rec.slave_xy, axis=0), axis=1)) / np.linalg.norm(b - a)
        )
    assert all(r.metrics.sparc is not None for r in recordings)


def test_the_stored_tube_share_counts_the_samples_within_two_sigma(demo_session):
    assert TUBE_SIGMA == STORED_MOVEMENT.tube_sigma == 2.0
    for rec in (demo_session.trials[0], demo_session.runs[1]):
        mean, cov = _tube_at(rec, demo_session.model)
        d = rec.master_xy - mean
        d2 = np.einsum("ni,nij,nj->n", d, np.linalg.inv(cov), d)  # squared Mahalanobis
        assert rec.metrics.share_in_tube == np.mean(d2 <= 2.0**2)
    # a demonstration lies in the tube learnt from it; the unassisted baseline does not
    assert min(t.metrics.share_in_tube for t in demo_session.trials) > 0.9
    assert demo_session.baseline.metrics.share_in_tube < 0.1


def test_to_recording_and_with_model_agree(demo_session):
    scenario, model = demo_session.scenario, demo_session.model
    for rec in (demo_session.trials[0], demo_session.runs[0]):
        assert with_model(scenario, rec, model).metrics == rec.metrics


def test_without_a_model_or_a_movement_the_movement_metrics_are_none(demo_session):
    scenario, rec = demo_session.scenario, demo_session.runs[2]
    bare = with_model(scenario, rec, None).metrics
    against_model = {"share_in_tube"} | {
        f"{q}_{s}" for q in ("rms_dev", "max_dev", "rms_f_child", "peak_f_child") for s in "tn"
    }
    assert [getattr(bare, name) for name in against_model] == [None] * len(against_model)
    assert bare.model_dump(exclude=against_model) == rec.metrics.model_dump(exclude=against_model)
    still = replace(rec, master_xy=np.tile(rec.master_xy[0], (len(rec.t), 1)))
    m = with_model(scenario, still, demo_session.model).metrics  # the handle never moved
    assert [getattr(m, name) for name in MOVEMENT_FIELDS] == [None] * len(MOVEMENT_FIELDS)
    assert m.work_child == 0.0 and m.rms_dev_n is not None
    base = demo_session.baseline  # did not place the token: no drop time to keep in range
    short = replace(base, **{n: v[:4] for n, v in dict(base).items() if isinstance(v, np.ndarray)})
    assert with_model(scenario, short, None).metrics.sparc is None  # too short to filter
