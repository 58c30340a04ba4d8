"""Learning input edge cases (issue 5, item 3): what is learnt, what is refused and how it is said.

Core: ``learn_trajectory`` on arrays (one trial, identical trials, a handle that did not move, K
too large, NaN, 2-3 samples, a jump, a non-finite fit). Console: the same refusals as "Not done"
notifications, and no non-finite point ever sent to the scene.

The closed forms used below (method.md): for K = 1 the EM fit of (6)-(9) is the sample mean and
the sample covariance (ddof 0) plus the regularisation ``diag(rp^2, rp^2, rt^2)``. On a straight
path at constant velocity v, x(t) = x0 + v t, the sample covariance is ``[v v^T, v; v^T, 1] C_t``
with ``C_t`` the variance of the time grid, so GMR gives
  (12) mean ``mu(t) = mu^P + v C_t / (C_t + rt^2) (t - mu^t)``: the path, with its slope shrunk by
       ``C_t / (C_t + rt^2)`` (the regularisation's only effect on the mean), and
  (13) covariance ``rp^2 I + v v^T C_t rt^2 / (C_t + rt^2)``: exactly ``rp`` across the path.
"""

from __future__ import annotations

import dataclasses
import logging
import re

import numpy as np
import pytest
from messages import assert_notes_say, assert_says

from app.assist.reference import ReferenceTrajectory
from app.config import LearnConfig, Scenario
from app.console.shapes import finite_runs, finite_segments, ribbon
from app.console.state import SETTINGS
from app.learn import model as model_module
from app.learn.dataset import LearningInputError
from app.learn.model import check_finite, learn_trajectory
from app.learn.trajectory import regress
from app.pipeline import record_scripted_trial
from app.session import replace

CFG = LearnConfig()  # reg_position 1 mm, reg_time 10 ms, fit at 100 Hz, K = 6
RP, RT = CFG.reg_position, CFG.reg_time
# what the note on a one-trial model must say: what the tube shows, the width, what to do
ONE_TRIAL_NOTE = ("one trial", "regularisation width", "reg_position = 1.00 mm", "more trials")


def _curve(duration=5.0, bend=0.03, rate=1000.0):
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    s = t / duration
    return t, np.column_stack([-0.1 + 0.2 * s, -0.07 + bend * np.sin(np.pi * s)])


def _resampled(trial, model):
    """The trial's path at the model's tube times (linear time normalisation of (5))."""
    t, xy = trial
    tq = t[0] + model.tube.t / model.duration * (t[-1] - t[0])
    return np.column_stack([np.interp(tq, t, xy[:, 0]), np.interp(tq, t, xy[:, 1])])


def _normal_sd(model):
    left, right = ReferenceTrajectory(model, heading_speed=0.005).tube_borders(1.0)
    return 0.5 * np.hypot(*(left - right).T)  # 1 sigma along the normal, as drawn


# --- one trial, identical trials ----------------------------------------------------------------
@pytest.mark.parametrize(
    "trial, notes",
    [
        # a 1 kHz straight demonstration: 4001 samples for the 401 of the time base
        (
            (np.arange(4001) / 1000.0, np.column_stack([np.linspace(-0.1, 0.1, 4001)] * 2)),
            (ONE_TRIAL_NOTE,),
        ),
        # very short: 2 samples over 4 s, the same straight line (interpolation is exact on it)
        (
            (np.array([0.0, 4.0]), np.array([[-0.1, -0.1], [0.1, 0.1]])),
            (
                ONE_TRIAL_NOTE,
                ("trial 1", "only 2 samples", "401", "common time base", "straight-line"),
            ),
        ),
    ],
    ids=["4001 samples", "2 samples"],
)
def test_one_straight_trial_matches_the_closed_form(trial, notes):
    model = learn_trajectory([trial], LearnConfig(n_components=1))
    tube = model.tube
    tg = tube.t  # the common time grid (401 samples at 100 Hz, the tube's rate)
    c_t = np.var(tg)  # C_t, ddof 0 as in EM's M-step
    v = np.array([0.2, 0.2]) / 4.0  # [m/s]
    shrink = c_t / (c_t + RT**2)
    path = _resampled(trial, model)
    expected = path.mean(axis=0) + np.outer(tg - tg.mean(), v * shrink)  # (12)
    assert tube.mean == pytest.approx(expected, abs=1e-9)
    # the regularisation moves the mean off the path by |v| |t - mu^t| rt^2 / (C_t + rt^2)
    bound = np.hypot(*v) * (tg[-1] / 2) * RT**2 / (c_t + RT**2)
    err = np.hypot(*(tube.mean - path).T)
    assert err.max() == pytest.approx(bound, rel=1e-6) and bound < 0.02 * RP  # 10.6 um
    expected_cov = RP**2 * np.eye(2) + np.outer(v, v) * c_t * RT**2 / (c_t + RT**2)  # (13)
    assert np.allclose(tube.cov, expected_cov, rtol=0, atol=1e-15)
    assert _normal_sd(model) == pytest.approx(np.full(len(tg), RP), rel=1e-6)  # exactly rp across
    assert_notes_say(model.notes, *notes)


def test_identical_trials_learn_what_one_trial_does():
    trial = _curve()
    one = learn_trajectory([trial], CFG)
    three = learn_trajectory([trial] * 3, CFG)
    # copies change no weighted mean or covariance of EM (6)-(9): the same fit, up to where EM
    # stops (tol on the mean log-likelihood; round-off in the N- and 3N-row sums drifts along
    # EM's slowest direction: 23 um at tol = 1e-4, 4e-8 m at tol = 1e-10)
    tight = LearnConfig(tol=1e-10)
    one_t, three_t = learn_trajectory([trial], tight), learn_trajectory([trial] * 3, tight)
    assert three_t.n_iter == one_t.n_iter
    assert three_t.priors == pytest.approx(one_t.priors, abs=1e-6)
    assert three_t.means == pytest.approx(one_t.means, abs=1e-6)
    assert three.means[:, :2] == pytest.approx(one.means[:, :2], abs=0.05 * RP)
    assert three.converged
    tube = three.tube
    # the mean reproduces the trial's resampled path to within rp: the fit floors every
    # position variance at rp^2 and cannot resolve a path closer than that (here the K = 6
    # blend of straight pieces leaves 0.47 mm on this bend, the same with 1 or 3 copies)
    assert np.hypot(*(tube.mean - _resampled(trial, three)).T).max() < RP
    # (13) is a Schur complement of S_i = C_i + diag(rp^2, rp^2, rt^2) with C_i >= 0, so
    # S_i_hat >= rp^2 I and the exact (16) mixture covariance >= sum w_i S_i_hat >= rp^2 I
    assert np.linalg.eigvalsh(tube.cov).min() >= RP**2 * (1 - 1e-9)
    sd = _normal_sd(three)
    assert np.all(np.isfinite(sd)) and sd.min() >= RP * (1 - 1e-9)
    assert sd.max() < 1.5 * RP  # no spread between identical trials: the tube is ~ rp wide
    assert_notes_say(
        three.notes,
        ("3 trials", "identical", "regularisation width", "reg_position = 1.00 mm", "differ"),
    )
    assert_notes_say(one.notes, ONE_TRIAL_NOTE)


def test_paper_rule_tube_keeps_its_regularisation_bound():
    # (16) as printed, sum w_i^2 S_i_hat >= (sum w_i^2) rp^2 I >= rp^2 / K I
    model = learn_trajectory([_curve()] * 2, LearnConfig(covariance_rule="paper_w2"))
    eig = np.linalg.eigvalsh(model.tube.cov)
    assert np.all(np.isfinite(eig)) and eig.min() >= RP**2 / model.n_components * (1 - 1e-9)


def test_notes_name_copies_and_trials_closer_than_the_regularisation():
    a, b = _curve(bend=0.03), _curve(bend=0.05)
    assert_notes_say(
        learn_trajectory([a, b, a, a], CFG).notes,
        (re.compile(r"^trial 3, trial 4 "), "copies of trial 1", "no variability", "discard them"),
    )
    near = (a[0], a[1] + [0.0, 4e-4])  # 0.40 mm above trial 1 everywhere
    assert_notes_say(
        learn_trajectory([a, near], CFG).notes,
        ("2 trials", "at most 0.40 mm", "regularisation width", "reg_position = 1.00 mm"),
    )
    assert tuple(learn_trajectory([a, b], CFG).notes) == ()


# --- refusals -----------------------------------------------------------------------------------
def _still(level=0.02):
    t = np.arange(0.0, 4.0, 0.001)
    return t, np.full((len(t), 2), level) + [2e-4, 0.0] * np.sin(np.pi * t / 4)[:, None]  # 0.2 mm


def _with(trial, index, value, axis=1):
    xy = trial[1].copy()
    xy[index, axis] = value
    return trial[0], xy


def _jump():
    t, xy = _curve()
    xy = xy.copy()
    xy[2000:] += [0.3, 0.0]  # 300 mm between t = 1.999 s and 2.000 s
    return t, xy


# each refusal must name the trial(s), say what is wrong with the numbers, and say what to do;
# ``^trial 2:`` also says that no other trial is named before it
STILL = ("did not move", "within 0.20 mm", "more than 1 mm")
REFUSALS = {
    "no trial": ([], CFG, ("no demonstrations", "record at least one trial")),
    "one still": (
        [_curve(), _still(), _curve(bend=0.02)],
        CFG,
        (re.compile(r"^trial 2: "), *STILL, "discard it"),
    ),
    "two still": (
        [_still(), _curve(), _still(0.05)],
        CFG,
        (re.compile(r"^trial 1, trial 3: "), *STILL, "discard them"),
    ),
    "all still": (
        [_still(), _still()],
        CFG,
        ("any of the 2 trials", *STILL, "record a demonstration", "from A to B"),
    ),
    "only still": (
        [(np.array([0.0, 1.0, 2.0]), np.zeros((3, 2)))],
        CFG,
        (
            "in the trial",
            "did not move",
            "within 0.00 mm",
            "more than 1 mm",
            "record a demonstration",
            "from A to B",
        ),
    ),  # fmt: skip
    "NaN position": (
        [_curve(), _with(_with(_curve(), slice(100, 103), np.nan), 200, np.inf, 0)],
        CFG,
        (
            re.compile(r"^trial 2: "),
            "4 handle positions",
            "NaN or infinite",
            "t = 0.100 s",
            "recording fault",
            "discard the trial",
        ),
    ),  # fmt: skip
    "NaN time": (
        [(np.array([0.0, np.nan, 2.0]), np.zeros((3, 2)))],
        CFG,
        (
            re.compile(r"^trial 1: "),
            "1 sample time",
            "NaN or infinite",
            "sample 1",
            "recording fault",
            "discard the trial",
        ),
    ),  # fmt: skip
    "jump": (
        [_curve(), _jump()],
        CFG,
        (
            re.compile(r"^trial 2: "),
            "jumped 300.0 mm in 1.0 ms",
            "t = 1.999 s",
            "2.000 s",
            "300 m/s",
            "20 m/s",
            "recording fault",
            "discard the trial",
        ),
    ),  # fmt: skip
    "K too large": (
        [_curve(duration=5.0)],
        LearnConfig(fit_rate_hz=10.0, n_components=30),
        (
            "K = 30",
            "too large",
            "51 samples",
            "5.00 s at 10 Hz",
            "at least 2",
            "at most K = 25",
            "K <= 25",
            "record longer demonstrations",
        ),
    ),  # fmt: skip
    # 3 samples at 1 kHz (4 mm in 2 ms: fast, no jump): C^t = 6.7e-7 s^2 against rt^2 = 1e-4 s^2,
    # so (12) would shrink the mean's slope to C^t / (C^t + rt^2) = 0.7 % of the trial's
    "3 samples in 2 ms": (
        [(np.array([0.0, 0.001, 0.002]), np.array([[0.0, 0.0], [0.002, 0.0], [0.004, 0.0]]))],
        LearnConfig(n_components=1),
        (
            "2.0 ms on average",
            "too short",
            "reg_time = 10.0 ms",
            "1.0%",
            "344.7 ms or more",
            "record complete demonstrations",
            "lower learn.reg_time",
        ),
    ),  # fmt: skip
}


@pytest.mark.parametrize("case", REFUSALS)
def test_refusals_say_why_and_what_to_do(case):
    trials, config, facts = REFUSALS[case]
    with pytest.raises(LearningInputError) as e:
        learn_trajectory(trials, config)
    assert_says(str(e.value), *facts)


def test_labels_name_the_trials_as_the_console_numbers_them():
    with pytest.raises(LearningInputError, match=r"^trial 7: the handle did not move"):
        learn_trajectory([_curve(), _still()], CFG, labels=["trial 4", "trial 7"])


def test_three_samples_over_seconds_are_learnt_with_a_note():
    # a corner: two straight halves of 2 s; with K = 2 each component regresses one half (12)
    t = np.array([0.0, 2.0, 4.0])
    xy = np.array([[-0.1, -0.07], [0.0, -0.03], [0.1, -0.07]])
    model = learn_trajectory([(t, xy)], LearnConfig(n_components=2))
    tube = model.tube
    assert np.all(np.isfinite(tube.mean)) and np.all(np.isfinite(tube.cov))
    for tq in (0.5, 3.5):  # away from the corner, where one component has all the weight (14)
        u = tq / 2.0 if tq < 2 else (tq - 2.0) / 2.0
        seg = (xy[0], xy[1]) if tq < 2 else (xy[1], xy[2])
        on_path = seg[0] + u * (seg[1] - seg[0])
        assert np.hypot(*(model.regress(np.array([tq])).mean[0] - on_path)) < RP
    assert np.linalg.eigvalsh(tube.cov).min() >= RP**2 * (1 - 1e-9)  # (13) >= rp^2 I
    assert_notes_say(
        model.notes,
        ONE_TRIAL_NOTE,
        ("trial 1", "only 3 samples", "401", "common time base", "straight-line"),
    )


def test_a_fit_that_is_not_finite_is_refused(monkeypatch):
    fit = model_module.TrajectoryGMM.fit

    def poisoned(self, data):
        g = fit(self, data)
        g.means_ = g.means_.copy()
        g.means_[2, 0] = np.nan
        return g

    monkeypatch.setattr(model_module.TrajectoryGMM, "fit", poisoned)
    with pytest.raises(LearningInputError) as e:
        learn_trajectory([_curve()], CFG)
    assert_says(
        str(e.value), "means of component(s) 3 not finite", "nothing was learnt", "another K",
        "outlying trial",
    )  # fmt: skip


def test_a_covariance_that_is_not_positive_definite_is_refused():
    model = learn_trajectory([_curve()], CFG)
    covs = model.covariances.copy()
    covs[0] = np.diag([1e-6, -1e-6, 1.0])
    with pytest.raises(LearningInputError, match=r"component\(s\) 1 not positive definite"):
        check_finite(model.model_copy(update=dict(covariances=covs)))


# --- never a NaN drawn --------------------------------------------------------------------------
def test_shapes_drop_what_is_not_finite():
    p = np.array([[0, 0], [1, 0], [np.nan, 0], [2, 0], [3, 0], [np.inf, 1], [4, 0]], float)
    runs = finite_runs(p)
    assert [r.tolist() for r in runs] == [[[0, 0], [1, 0]], [[2, 0], [3, 0]], [[4, 0]]]
    seg = np.zeros((3, 2, 3))
    seg[1, 0, 2] = np.nan
    kept, dropped = finite_segments(seg)
    assert kept.shape == (2, 2, 3) and dropped == 1
    left = np.array([[0, 1], [1, 1], [2, np.nan], [3, 1], [4, 1]], float)
    vertices, faces = ribbon(left, left - [0, 2], 0.0)
    assert np.all(np.isfinite(vertices)) and len(vertices) == 8  # 4 kept cross-sections
    assert faces.tolist() == [[0, 4, 1], [2, 6, 3], [1, 4, 5], [3, 6, 7]]  # none across the gap
    assert ribbon(np.full((3, 2), np.nan), np.zeros((3, 2)), 0.0)[1].shape == (0, 3)


def _scene_arrays(layers):
    out = {name: node.points for name, node in layers.nodes.items() if name != "tube"}
    out["tube"] = layers.nodes["tube"].vertices
    out["tube_border"] = layers.tube_border.points
    return out


def test_no_nan_reaches_the_scene(console, caplog):
    layers = console.layers
    model = learn_trajectory([_curve(), _curve(bend=0.05)], CFG)
    means, covs = model.means.copy(), model.covariances.copy()
    means[1, 0], covs[2, 0, 0] = np.nan, np.inf  # components 2 and 3 broken: GMR is NaN everywhere
    gmr = regress(model.priors, means, covs, model.duration, "exact", model.tube.t)
    tube = model.tube.model_copy(update=dict(mean=gmr.mean, cov=gmr.covariance))  # all NaN
    broken = model.model_copy(update=dict(means=means, covariances=covs, tube=tube))
    bad = ReferenceTrajectory(broken, 0.005)
    trial = console.state.session.trials  # none yet: a recording-like trial with NaN samples
    assert trial == []
    t, xy = _curve()
    xy = xy.copy()
    xy[1000:1010] = np.nan
    rec = type("Rec", (), {"master_xy": xy})()
    with caplog.at_level(logging.WARNING, logger="app.console.layers"):
        layers.draw_trials([rec])
        layers.draw_model(bad)
        layers.draw_preview(np.where(t[:, None] > 4.0, np.inf, xy))
    for name, arr in _scene_arrays(layers).items():
        assert np.all(np.isfinite(arr)), name
    assert layers.visible("trials") and layers.visible("preview")  # the finite parts are drawn
    assert layers.visible("ellipses_1")  # K - 2 ellipses
    assert len(layers.nodes["ellipses_1"].points) == (model.n_components - 2) * 48
    assert not layers.visible("mean") and not layers.visible("tube")  # nothing finite: hidden
    assert not layers.nodes["tube"].visible and not layers.tube_border.visible
    assert_says(caplog.text, re.compile(r"trials: 1 path\(s\) .*non-finite"))
    assert_says(caplog.text, re.compile(r"tube: no finite .*hidden"))
    # a good model afterwards is drawn in full again
    layers.draw_model(ReferenceTrajectory(model, 0.005))
    assert layers.visible("mean") and layers.visible("tube")
    for name, arr in _scene_arrays(layers).items():
        assert np.all(np.isfinite(arr)), name


# --- the console's messages ---------------------------------------------------------------------
def _errors(console):
    return [m.body for m in console.messages if m.kind == "error"]


@pytest.fixture(scope="module")
def scripted():
    return record_scripted_trial(Scenario(), 0, 0)


def test_console_refuses_a_trial_where_nothing_moved(console, scripted):
    still = dataclasses.replace(
        scripted,
        signals={**scripted.signals, "master_xy": np.tile([0.01, -0.02], (len(scripted.t), 1))},
    )
    console.state.add_trial(scripted)
    console.state.add_trial(still)  # "placed in B" (its token signals are the scripted ones)
    assert console.state.session.trials[1].metrics.success
    console.learn.learn_button.value = True  # a click
    assert_says(
        _errors(console)[-1], re.compile(r"^trial 2: "), "did not move", "within 0.00 mm",
        "more than 1 mm", "discard it",
    )  # fmt: skip
    assert console.state.session.model is None
    assert console.state.store.load("therapy").model is None  # nothing saved


def test_console_learns_one_trial_and_refuses_a_k_the_data_cannot_support(console, scripted):
    console.state.add_trial(scripted)
    console.state.learn(6)
    model = console.state.model
    assert model is not None and _normal_sd(model).min() >= RP * (1 - 1e-9)
    for name, arr in _scene_arrays(console.layers).items():
        assert np.all(np.isfinite(arr)), name
    scenario = console.state.scenario
    slow = Scenario.model_validate(
        {**scenario.model_dump(), "learn": {**scenario.learn.model_dump(), "fit_rate_hz": 10.0}}
    )
    console.state.apply(lambda s: replace(s, scenario=slow), SETTINGS)
    signals = {name: value[::4] for name, value in scripted.signals.items()}
    signals["t"] = np.arange(len(signals["t"])) * scripted.dt  # still 1 kHz
    fast = dataclasses.replace(  # the same demonstration 4 times as fast: 1.64 s
        scripted, signals=signals, pick_time=scripted.pick_time / 4,
        drop_time=scripted.drop_time / 4,
    )  # fmt: skip
    console.state.add_trial(fast)
    console.state.discard_trial(1)  # re-learns from no trial: the model goes
    duration = fast.t[-1] - fast.t[0]
    n = int(round(duration * 10.0)) + 1  # the time base of (5) at 10 Hz
    with pytest.raises(LearningInputError) as e:
        console.state.learn(30)
    assert_says(
        str(e.value), "K = 30", "too large", f"{n} samples", f"{duration:.2f} s at 10 Hz",
        f"at most K = {n // 2}", f"K <= {n // 2}", "record longer demonstrations",
    )  # fmt: skip
    assert console.state.session.model is None and console.state.store.load("therapy").model is None
    console.learn.k.value = 30  # the same through the panel (K slider, learning automatic)
    assert _errors(console)[-1] == str(e.value)


def test_the_console_shows_what_a_one_trial_model_does_not(console):
    console.state.add_scripted_trials(1, learn=True)
    assert console.state.session.model is not None
    assert_says(
        console.learn.diagnostics.content, "Note: one trial", "regularisation width", "more trials"
    )
    console.state.add_scripted_trials(2, learn=True)
    assert "Note: one trial" not in console.learn.diagnostics.content
