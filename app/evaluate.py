"""From simulated runs (:class:`~app.sim.world.SimRun`) to stored recordings, evaluated against a
learnt model: their T-N signals (21)-(22) and metrics."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.assist.reference import reference_for
from app.config import AssistGains, Scenario
from app.kinds import RecordingKind
from app.learn.model import learn_trajectory
from app.learn.trajectory import TrajectoryModel
from app.metrics import (
    STORED_MOVEMENT,
    MovementMetrics,
    compute_metrics,
    handle_velocity,
    movement_metrics,
)
from app.session import Recording, now_iso, replace
from app.sim.world import SimRun

_SIGNALS = ("master_xy", "slave_xy", "token_xy", "f_child_xy", "f_master_xy", "handle_xy",
            "f_therapist_xy", "target_xy", "x_des_xy")  # fmt: skip


def _as_stored(a: np.ndarray | None) -> np.ndarray | None:
    """A sampled signal rounded to float32, as the Recording stores it: the metrics are those of
    the stored arrays, and re-evaluating a recording against the same model gives them again."""
    return None if a is None else np.asarray(a, np.float32).astype(float)


def model_time(
    kind: str, t: np.ndarray, model: TrajectoryModel, phase: np.ndarray | None = None
) -> np.ndarray:
    """Sample times on the model's time base: normalised for trials (5), the target's phase for
    a run whose target waited for the child, real time otherwise."""
    if phase is not None:
        return np.asarray(phase, float)
    if kind == RecordingKind.DEMONSTRATION:
        return (t - t[0]) * (model.duration / (t[-1] - t[0]))
    return np.asarray(t, float)


def _movement(
    scenario: Scenario,
    fields: Mapping[str, Any],
    tube: tuple[np.ndarray, np.ndarray] | None,
    velocity: np.ndarray,
) -> MovementMetrics | None:
    """The movement metrics of the master handle (the child's hand) with the master's force on
    it, F_m; ``tube`` the GMR (16) at each sample's model time, ``velocity`` the handle's
    :func:`~app.metrics.handle_velocity`. None if the handle does not move enough to measure:
    its peak speed stays within the settings' ``speed_dead_band`` (the speed at which a handle
    counts as standing still), or too few samples, or a speed profile without curvature."""
    a, b = (np.array(box.center) for box in (scenario.field.box_a, scenario.field.box_b))
    try:
        found = movement_metrics(fields["t"], fields["master_xy"], fields["f_child_xy"],
                                 fields["f_master_xy"], a, b, tube, STORED_MOVEMENT,
                                 velocity)  # fmt: skip
    except ValueError:  # the arrays are valid (a Recording's): there is no movement to measure
        return None
    # a handle at rest has a speed of rounding noise, whose smoothness means nothing
    return found if found.peak_speed > STORED_MOVEMENT.speed_dead_band else None


def _evaluate(
    scenario: Scenario, kind: str, fields: Mapping[str, Any], model: TrajectoryModel | None
) -> dict[str, Any]:
    """T-N signals against ``model`` (None without one) and the metrics of a recording.

    The GMR (16) at the samples' model times is regressed once, for the T-N frame's target and
    the tube; the handle's velocity is filtered once, for the movement metrics and the time
    against the child."""
    out: dict[str, Any] = {"dev_tn": None, "f_child_tn": None, "f_therapist_tn": None}
    tube = None
    if model is not None:
        forces = {"f_child_tn": fields["f_child_xy"]}
        if fields.get("f_therapist_xy") is not None:
            forces["f_therapist_tn"] = fields["f_therapist_xy"]
        reference = reference_for(model, scenario.control.heading_speed)
        tm = model_time(kind, fields["t"], model, fields.get("phase"))
        gmr = model.regress(tm)  # its mean is the one regress(tm, covariance=False) gives
        tube = (gmr.mean, gmr.covariance)
        out["dev_tn"], tn = reference.to_tn(tm, fields["master_xy"], forces, gmr.mean)
        out |= tn
    try:
        velocity = handle_velocity(fields["t"], fields["master_xy"], STORED_MOVEMENT.lowpass_hz)
    except ValueError:  # too few samples to filter: no movement metrics
        velocity = None
    movement = None if velocity is None else _movement(scenario, fields, tube, velocity)
    out["metrics"] = compute_metrics(
        t=fields["t"],
        master_xy=fields["master_xy"],
        slave_xy=fields["slave_xy"],
        f_child_xy=fields["f_child_xy"],
        f_master_xy=fields["f_master_xy"],
        success=fields["success"],
        drop_time=fields["drop_time"],
        field=scenario.field,
        dev_tn=out["dev_tn"],
        f_child_tn=out["f_child_tn"],
        f_therapist_xy=fields.get("f_therapist_xy"),
        movement=movement,
        token_xy=fields["token_xy"],
        placement_speed=scenario.trial.placement_speed,
        velocity=velocity,
    )
    return out


def to_recording(
    scenario: Scenario,
    record: SimRun,
    index: int,
    *,
    seed: int | None = None,
    gains: AssistGains | None = None,
    model: TrajectoryModel | None = None,
    model_version: int | None = None,
) -> Recording:
    """A session recording of a simulated run, with its T-N signals and metrics.

    An assisted run gives the model it followed and that model's version in the session, and
    is stored with the law it ran under (``scenario.assistance``).
    """
    if record.stopped == "estop":
        raise ValueError(
            "a run halted by the emergency stop is not stored as a trial or run (its stop is "
            "recorded in the session's events)"
        )
    if record.stopped == "fault":
        raise ValueError(
            f"a run ended by a device fault ({record.fault}) is not stored as a trial or run "
            "(the fault is recorded in the session's events: app.device.events)"
        )
    phase = record.signals.get("phase")
    if phase is not None and np.array_equal(phase, record.signals["t"]):
        phase = None  # the target ran with time: nothing to store
    fields = {name: _as_stored(record.signals.get(name)) for name in _SIGNALS} | {
        "t": record.signals["t"],
        "phase": phase,
        "success": record.token_in_b,
        "drop_time": record.drop_time if record.token_in_b else None,
    }
    derived = _evaluate(scenario, record.mode, fields, model)
    fields.pop("success")
    return Recording(
        id=index,
        kind=record.mode,
        created=now_iso(),
        seed=seed,
        pick_time=record.pick_time,
        gains=gains,
        assistance=scenario.assistance if record.mode is RecordingKind.ASSISTED else None,
        model_version=model_version,
        **fields,
        **derived,
    )


def with_model(scenario: Scenario, rec: Recording, model: TrajectoryModel | None) -> Recording:
    """The recording with its T-N signals and metrics taken against ``model`` (or cleared)."""
    fields = dict(rec) | {"success": rec.metrics.success}
    return replace(rec, **_evaluate(scenario, rec.kind, fields, model))


def learn(scenario: Scenario, trials: Sequence[Recording], version: int = 1) -> TrajectoryModel:
    """GMM/GMR from the trials' master positions, as model ``version``; messages and notes name
    the trials by their ids, as the console and the files do."""
    model = learn_trajectory(
        [(r.t, r.master_xy) for r in trials],
        scenario.learn,
        labels=[trial_label(r.id) for r in trials],
        trial_ids=sorted(r.id for r in trials),
        version=version,
    )
    note = end_note(scenario, model)
    return model if note is None else model.model_copy(update={"notes": [*model.notes, note]})


def end_note(scenario: Scenario, model: TrajectoryModel) -> str | None:
    """A note when the learnt path ends off B's middle by more than half the coil's drop zone
    (B's half size less the token's radius): the moving target then stops there, and a child
    held a little short of it by the impedance (F_ch / k) misses the zone."""
    end = model.regress(np.array([model.duration]), covariance=False).mean[0]
    box = scenario.field.box_b
    zone = box.half_size - scenario.field.token_radius
    off = float(np.hypot(end[0] - box.center[0], end[1] - box.center[1]))
    if off <= zone / 2:
        return None
    return (
        f"the learnt path ends {off * 1e3:.0f} mm from the middle of box B (the token drops "
        f"within {zone * 1e3:.0f} mm of it): in an assisted run the child may stop short of B. "
        "Demonstrations that end with the handle held still over the middle of B work better"
    )


def trial_label(trial_id: int) -> str:
    """How a trial is named in messages and notes (``trial 3`` is the trial of id 3)."""
    return f"{RecordingKind.DEMONSTRATION.label} {trial_id}"
