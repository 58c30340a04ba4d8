"""The batch simulator (app/sim/batch) against the reference World, run for run.

Tolerances (docs/sweeps.md): positions within 1e-9 m and forces within 1e-6 N over every sample
of the whole run, the same success, pick and drop times within one control period. The two
engines do the same operations in the same order, so they differ only where numpy's sin, cos or
hypot round differently from the C library's, and where the compiled step takes a length as
sqrt(x² + y²) and the elbow's sin/cos from an identity (an ulp each, ~1e-16 m on a run): the
bounds leave 6 orders of magnitude for that, while any change to a rule moves a run by
micrometres at least.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.assist.presets import design, table1_presets
from app.config import AssistanceConfig, AssistGains, Scenario
from app.config_assist import TargetLaw
from app.pipeline import record_assisted
from app.sim.batch.runs import LAW_REASON, Engine, assisted_runs

POS_TOL = 1e-9  # [m]
FORCE_TOL = 1e-6  # [N]
POSITIONS = ("master_xy", "slave_xy", "token_xy", "target_xy", "x_des_xy")
FORCES = ("f_child_xy", "f_master_xy")


def _scenario(base: Scenario, rng: np.random.Generator, active: bool) -> Scenario:
    """A random child (spring or active, with tremor, effort, fatigue, spasticity) and random
    safety limits around the default scenario."""
    d = base.model_dump()
    child = d["child"]
    child["stiffness"] = [float(rng.uniform(5.0, 40.0)), float(rng.uniform(5.0, 40.0))]
    if rng.random() < 0.5:
        child |= {"tremor_hz": float(rng.uniform(2.0, 8.0)),
                  "tremor_amplitude": float(rng.uniform(0.0, 1.5)),
                  "tremor_direction": float(rng.uniform(-3.0, 3.0))}  # fmt: skip
    if active:
        child["effort"] |= {
            "strength": float(rng.uniform(1.0, 8.0)),
            "weakness": float(rng.uniform(0.0, 0.5)),
            "pace": float(rng.uniform(2.0, 6.0)),
            "fatigue": float(rng.choice([0.0, rng.uniform(0.0, 0.6)])),
        }
        child["spasticity"] |= {"damping": float(rng.choice([0.0, rng.uniform(5.0, 40.0)]))}
    d["safety"] |= {"master_force_limit": float(rng.uniform(8.0, 30.0)),
                    "master_speed_limit": float(rng.uniform(0.1, 0.4))}  # fmt: skip
    return Scenario.model_validate(d)


def _gains(rng: np.random.Generator, i: int) -> AssistGains:
    """Each Table 1 row in turn, every seventh a random k_T, k_N on the xi/omega_n rule."""
    presets = list(table1_presets().values())
    if i % 7 < 6:
        return presets[i % 7]
    kt, kn = rng.uniform(50.0, 3000.0, 2)
    return AssistGains(tangential=design(0.7, 2.0, kt / 4.0), normal=design(0.7, 2.0, kn / 4.0))


def _compare(batch, ref, dt: float) -> None:
    assert batch.token_in_b == ref.token_in_b
    assert batch.stopped == ref.stopped
    assert len(batch.t) == len(ref.t)
    for a, b in ((batch.pick_time, ref.pick_time), (batch.drop_time, ref.drop_time)):
        assert (a is None) == (b is None)
        if a is not None:
            assert abs(a - b) <= dt
    for name in POSITIONS:
        np.testing.assert_allclose(batch.signals[name], ref.signals[name], rtol=0, atol=POS_TOL)
    for name in FORCES:
        np.testing.assert_allclose(batch.signals[name], ref.signals[name], rtol=0, atol=FORCE_TOL)
    np.testing.assert_allclose(batch.signals["phase"], ref.signals["phase"], rtol=0, atol=1e-12)


def _bouncing(base: Scenario, model) -> list:
    """Settings whose token, dropped in B, slides into B's far wall (found on a k_T x k_N
    grid): pymunk's contact takes the token over."""
    ks = np.geomspace(50.0, 3000.0, 32)
    tangential = design(0.7, 2.0, ks[12] / 4)
    return [(base, model, AssistGains(tangential=tangential, normal=design(0.7, 2.0, kn / 4)))
            for kn in ks[:3]]  # fmt: skip


def test_batch_matches_the_reference_on_random_scenarios(demo_session) -> None:
    """56 runs, half spring children, half active, each Table 1 row and random gains, and three
    runs whose token bounces off B's wall, stepped together in one batch: every sample as the
    reference's."""
    model, base = demo_session.model, demo_session.scenario
    rng = np.random.default_rng(23)
    runs = [(_scenario(base, rng, active=i % 2 == 1), model, _gains(rng, i)) for i in range(56)]
    runs += _bouncing(base, model)
    out = assisted_runs(runs)
    assert all(o.engine is Engine.BATCH and o.reason is None for o in out)
    assert any(o.pymunk_from is not None for o in out[-3:])  # the wall contact was found
    outcomes = set()
    for (scenario, _, gains), got in zip(runs, out, strict=True):
        ref = record_assisted(scenario, model, gains)
        _compare(got.record, ref, scenario.control.dt)
        peak = float(np.max(np.hypot(*ref.signals["f_master_xy"].T)))
        assert abs(got.peak_force - peak) <= FORCE_TOL
        outcomes.add(ref.token_in_b)
    assert outcomes == {True, False}  # the scenarios are varied enough to fail some runs


def test_batch_without_record_gives_the_same_events(demo_session) -> None:
    """Without samples (what Suggest gains uses): the same success, drop and peak force."""
    model, scenario = demo_session.model, demo_session.scenario
    runs = [(scenario, model, g) for g in table1_presets().values()]
    full = assisted_runs(runs)
    lean = assisted_runs(runs, record=False)
    for a, b in zip(full, lean, strict=True):
        assert b.record is None
        assert (a.token_in_b, a.drop_time, a.peak_force) == (b.token_in_b, b.drop_time,
                                                             b.peak_force)  # fmt: skip


def test_laws_the_batch_does_not_step_run_on_the_reference(demo_session) -> None:
    """A waiting target falls back to the reference engine, with the reason."""
    model, scenario = demo_session.model, demo_session.scenario
    law = AssistanceConfig(target=TargetLaw.PROGRESS)
    waiting = scenario.model_copy(update={"assistance": law})
    gains = table1_presets()["T<N ST=2"]
    out = assisted_runs([(waiting, model, gains), (scenario, model, gains)])
    assert out[0].engine is Engine.REFERENCE and out[0].reason == LAW_REASON
    assert out[1].engine is Engine.BATCH and out[1].reason is None
    ref = record_assisted(waiting, model, gains)
    np.testing.assert_array_equal(out[0].record.signals["master_xy"], ref.signals["master_xy"])


def test_the_numpy_and_the_compiled_engines_agree(demo_session) -> None:
    """The numpy arrays and the numba kernel do the same operations: the same samples, to
    rounding (LLVM may fuse a multiply and an add where numpy rounds twice; a few ulps carried
    over thousands of steps: 1.3e-12 N on a 4.6 N force was seen on a clean machine, so 1e-10
    relative, far inside the reference's 1e-9 m and 1e-6 N)."""
    from app.sim.batch.assisted import AssistedBatch
    from app.sim.batch.runs import target_table

    model = demo_session.model
    rng = np.random.default_rng(5)
    scenarios = [_scenario(demo_session.scenario, rng, active=i % 2 == 1) for i in range(6)]
    runs = [(s, target_table(s, model), _gains(rng, i)) for i, s in enumerate(scenarios)]
    batch = AssistedBatch(runs)
    fast, slow = batch.run(record=True, compiled=True), batch.run(record=True, compiled=False)
    for a, b in zip(fast, slow, strict=True):
        assert (a.n_samples, a.token_in_b, a.drop_time) == (b.n_samples, b.token_in_b, b.drop_time)
        np.testing.assert_allclose(a.samples, b.samples, rtol=1e-10, atol=1e-12)


def test_a_batch_needs_one_control_period() -> None:
    from app.sim.batch.assisted import AssistedBatch

    with pytest.raises(ValueError, match="at least one run"):
        AssistedBatch([])


def test_baselines_and_scripted_demonstrations_match_the_reference(demo_session) -> None:
    """Unassisted runs and scripted demonstrations (the therapist's hand, the coupling, direct
    force reflection) of random children in one batch with an assisted run: every sample as
    record_baseline's and record_scripted_trial's."""
    from app.kinds import RecordingKind
    from app.pipeline import record_baseline, record_scripted_trial
    from app.sim.batch.params import RunSpec
    from app.sim.batch.runs import recorded_runs, target_table
    from app.sim.therapist import scripted_therapist

    rng = np.random.default_rng(11)
    base, model = demo_session.scenario, demo_session.model
    specs, refs = [], []
    for i in range(8):
        scenario = _scenario(base, rng, active=i % 2 == 1)
        specs.append(RunSpec(scenario, RecordingKind.UNASSISTED))
        refs.append(record_baseline(scenario))
        specs.append(RunSpec(scenario, RecordingKind.DEMONSTRATION,
                             script=scripted_therapist(scenario, i, i % 5)))  # fmt: skip
        refs.append(record_scripted_trial(scenario, i, i % 5))
    gains = table1_presets()["T<N ST=2"]
    specs.append(RunSpec(base, table=target_table(base, model), gains=gains))
    refs.append(record_assisted(base, model, gains))
    for got, ref in zip(recorded_runs(specs), refs, strict=True):
        assert got.mode is ref.mode and sorted(got.signals) == sorted(ref.signals)
        assert (got.token_in_b, got.stopped, len(got.t)) == (ref.token_in_b, ref.stopped,
                                                             len(ref.t))  # fmt: skip
        for a, b in ((got.pick_time, ref.pick_time), (got.drop_time, ref.drop_time)):
            assert (a is None) == (b is None) and (a is None or abs(a - b) <= ref.dt)
        for name, want in ref.signals.items():
            tol = FORCE_TOL if name.startswith("f_") else POS_TOL
            np.testing.assert_allclose(got.signals[name], want, rtol=0, atol=tol, err_msg=name)
    assert any(r.mode is RecordingKind.DEMONSTRATION and r.token_in_b for r in refs)


def test_the_warm_up_loads_the_kernel_the_runs_use(demo_session, monkeypatch) -> None:
    """After the console's warm-up (once per process), assisted runs, recorded or not, find
    the compiled kernel of their argument types already there: they compile nothing."""
    from app.sim.batch import compiled, runs

    monkeypatch.setattr(runs, "_warmed", False)
    assert runs.warm_up() is True
    assert runs.warm_up() is False and runs.start_warm_up() is None  # once per process
    kernels = len(compiled.run_all.overloads)
    assert kernels >= 1
    gains = table1_presets()["T<N ST=2"]
    for record in (False, True):
        out = assisted_runs([(demo_session.scenario, demo_session.model, gains)], record=record)
        assert out[0].engine is Engine.BATCH
    assert len(compiled.run_all.overloads) == kernels
