"""End to end: the default scenario reproduces the paper's claims (method.md, Claims 1-5)."""

from __future__ import annotations

import numpy as np
import pytest

from app.pipeline import run_demo


def _runs(session):
    return {r.gains.preset: r for r in session.runs}


def test_claim1_unassisted_fails(demo_session):
    assert not demo_session.baseline.metrics.success


def test_claim2_all_five_demonstrations_succeed_and_are_learnt(demo_session):
    assert len(demo_session.trials) == 5
    assert all(t.metrics.success for t in demo_session.trials)
    model = demo_session.model
    assert model.trial_ids == [0, 1, 2, 3, 4]
    field = demo_session.scenario.field
    # the mean starts in box A and ends where the coil drops the token in box B
    assert field.box_a.contains(*model.tube.mean[0])
    assert field.box_b.contains(*model.tube.mean[-1], margin=field.token_radius)
    # the demonstrations lie inside the 3-sigma tube most of the time
    inside = [np.mean(np.abs(t.dev_tn[:, 1]) < 3 * 0.01 + 1e-3) for t in demo_session.trials]
    assert min(inside) > 0.9


def test_claim3_therapist_brakes_first_then_helps_and_resists_the_normal_pull(demo_session):
    for trial in demo_session.trials:
        ft = trial.f_therapist_tn[:, 0]
        significant = np.flatnonzero(np.abs(ft) > 0.5)
        assert ft[significant[0]] < 0  # first it brakes the spring's abrupt start
        late = ft[len(ft) // 2 :]
        assert np.mean(late > 0.5) > 0.5  # then it helps towards B
        fn_th, fn_child = trial.f_therapist_tn[:, 1], trial.f_child_tn[:, 1]
        pulling = np.abs(fn_child) > 0.5
        assert np.mean(np.sign(fn_th[pulling]) == -np.sign(fn_child[pulling])) > 0.9


def test_claim4_too_little_tangential_assistance_fails(demo_session):
    runs = _runs(demo_session)
    assert not runs["T<N ST=1"].metrics.success
    assert runs["T<N ST=2"].metrics.success
    assert runs["T<N ST=3"].metrics.success


def test_claim4_normal_deviation_falls_as_normal_impedance_grows(demo_session):
    runs = _runs(demo_session)
    for family, key in (("T<N", "ST"), ("N<T", "SN")):
        rms = [runs[f"{family} {key}={s}"].metrics.rms_dev_n for s in (1, 2, 3)]
        assert rms[0] > rms[1] > rms[2]
    for s in (1, 2, 3):  # at one scale, T<N has twice the normal impedance of N<T
        assert runs[f"T<N ST={s}"].metrics.rms_dev_n < runs[f"N<T SN={s}"].metrics.rms_dev_n


def test_claim5_deviation_and_child_force_are_recorded_in_tn(demo_session):
    run = _runs(demo_session)["T<N ST=2"]
    assert run.dev_tn.shape == run.f_child_tn.shape == (len(run.t), 2)
    # the deviation is the response of the impedance to the child's force: in steady state at
    # the end, x~ = F_ch / k in each direction (23)-(24)
    g = run.gains
    assert run.dev_tn[-1, 0] == pytest.approx(run.f_child_tn[-1, 0] / g.tangential.k, abs=1e-3)
    assert run.dev_tn[-1, 1] == pytest.approx(run.f_child_tn[-1, 1] / g.normal.k, abs=1e-3)


@pytest.mark.parametrize("seed", [1, 2])
def test_claims_hold_for_other_seeds(scenario, seed):
    session = run_demo(scenario, seed=seed, name=f"seed{seed}")
    runs = _runs(session)
    assert not session.baseline.metrics.success
    assert all(t.metrics.success for t in session.trials)
    assert not runs["T<N ST=1"].metrics.success
    assert runs["T<N ST=2"].metrics.success and runs["T<N ST=3"].metrics.success
