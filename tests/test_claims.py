"""End to end: the default scenario reproduces the paper's claims (method.md, Claims 1-5).

Every claim is checked on the default demo (seed 0) and on two other seeds of the scripted
therapist, so the reproduction does not hang on one lucky draw.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.assist.frame import heading
from app.evaluate import model_time
from app.pipeline import run_demo


def _runs(session):
    return {r.gains.preset: r for r in session.runs}


def claim1_unassisted_fails(session):
    assert not session.baseline.metrics.success


def claim2_demonstrations_succeed_and_lie_in_the_tube(session):
    assert len(session.trials) == 5
    assert all(t.metrics.success for t in session.trials)
    model, field = session.model, session.scenario.field
    assert model.trial_ids == [1, 2, 3, 4, 5]
    # the mean starts in box A and ends where the coil drops the token in box B
    assert field.box_a.contains(*model.tube.mean[0])
    assert field.box_b.contains(*model.tube.mean[-1], margin=field.token_radius)
    # each demonstration stays within 3 sigma of the tube along the normal most of the time
    tube = model.tube
    theta = heading(np.gradient(tube.mean, tube.t, axis=0), 0.005)
    normal = np.column_stack([-np.sin(theta), np.cos(theta)])
    sigma_n = np.sqrt(np.einsum("na,nab,nb->n", normal, tube.cov, normal))
    for trial in session.trials:
        tm = model_time("demonstration", trial.t, model)
        inside = np.abs(trial.dev_tn[:, 1]) <= 3 * np.interp(tm, tube.t, sigma_n)
        assert inside.mean() > 0.9


def claim3_therapist_brakes_then_helps_and_resists_the_normal_pull(session):
    for trial in session.trials:
        ft = trial.f_therapist_tn[:, 0]
        significant = np.flatnonzero(np.abs(ft) > 0.5)
        assert ft[significant[0]] < 0  # first it brakes the spring's abrupt start
        late = ft[len(ft) // 2 :]
        assert np.mean(late > 0.5) > 0.5  # then it helps towards B
        fn_th, fn_child = trial.f_therapist_tn[:, 1], trial.f_child_tn[:, 1]
        pulling = np.abs(fn_child) > 0.5
        assert np.mean(np.sign(fn_th[pulling]) == -np.sign(fn_child[pulling])) > 0.9


def claim4_too_little_tangential_assistance_fails(session):
    runs = _runs(session)
    assert not runs["T<N ST=1"].metrics.success
    assert runs["T<N ST=2"].metrics.success
    assert runs["T<N ST=3"].metrics.success


def claim4_normal_deviation_falls_as_normal_impedance_grows(session):
    runs = _runs(session)
    for family, key in (("T<N", "ST"), ("N<T", "SN")):
        rms = [runs[f"{family} {key}={s}"].metrics.rms_dev_n for s in (1, 2, 3)]
        assert rms[0] > rms[1] > rms[2]
    for s in (1, 2, 3):  # at one scale, T<N has twice the normal impedance of N<T
        assert runs[f"T<N ST={s}"].metrics.rms_dev_n < runs[f"N<T SN={s}"].metrics.rms_dev_n


def claim5_deviation_answers_the_child_force_in_tn(session):
    run = _runs(session)["T<N ST=2"]
    assert run.dev_tn.shape == run.f_child_tn.shape == (len(run.t), 2)
    # at rest at the end the impedance springs balance the child: x~ = F_ch / k, (23)-(24)
    g = run.gains
    assert run.dev_tn[-1, 0] == pytest.approx(run.f_child_tn[-1, 0] / g.tangential.k, abs=1e-3)
    assert run.dev_tn[-1, 1] == pytest.approx(run.f_child_tn[-1, 1] / g.normal.k, abs=1e-3)


CLAIMS = [
    claim1_unassisted_fails,
    claim2_demonstrations_succeed_and_lie_in_the_tube,
    claim3_therapist_brakes_then_helps_and_resists_the_normal_pull,
    claim4_too_little_tangential_assistance_fails,
    claim4_normal_deviation_falls_as_normal_impedance_grows,
    claim5_deviation_answers_the_child_force_in_tn,
]


@pytest.fixture(scope="module", params=[0, 1, 2], ids=lambda s: f"seed{s}")
def session(request, scenario, demo_session):
    if request.param == 0:
        return demo_session
    return run_demo(scenario, seed=request.param, name=f"seed{request.param}")


@pytest.mark.parametrize("claim", CLAIMS, ids=lambda c: c.__name__)
def test_claim(session, claim):
    claim(session)
