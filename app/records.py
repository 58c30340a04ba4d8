"""From simulated runs and learnt models to session records, with their T-N signals and metrics."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.assist.reference import ReferenceTrajectory, reference_for
from app.config import AssistGains, Scenario
from app.learn.model import TrajectoryModel, learn_trajectory
from app.metrics import compute_metrics
from app.session import ModelRecord, Recording, Tube, now_iso, replace
from app.sim.field import TokenState
from app.sim.master import PlanarArm
from app.sim.slave import phantom_joint_angles
from app.sim.world import Pose, RunRecord

_SIGNALS = ("master_xy", "slave_xy", "token_xy", "f_child_xy", "f_master_xy", "handle_xy",
            "f_therapist_xy", "target_xy", "x_des_xy")  # fmt: skip
_SHARED_MODEL_FIELDS = ("priors", "means", "covariances", "duration", "log_likelihood",
                        "converged", "n_iter", "covariance_rule")  # fmt: skip


def model_time(kind: str, t: np.ndarray, model: TrajectoryModel) -> np.ndarray:
    """Sample times on the model's time base: normalised for trials (5), real time otherwise."""
    if kind == "demonstration":
        return (t - t[0]) * (model.duration / (t[-1] - t[0]))
    return np.asarray(t, float)


def _evaluate(
    scenario: Scenario, kind: str, fields: Mapping[str, Any], model: TrajectoryModel | None
) -> dict[str, Any]:
    """T-N signals against ``model`` (None without one) and the metrics of a recording."""
    out: dict[str, Any] = {"dev_tn": None, "f_child_tn": None, "f_therapist_tn": None}
    if model is not None:
        forces = {"f_child_tn": fields["f_child_xy"]}
        if fields.get("f_therapist_xy") is not None:
            forces["f_therapist_tn"] = fields["f_therapist_xy"]
        reference = reference_for(model, scenario.control.heading_speed)
        tm = model_time(kind, fields["t"], model)
        out["dev_tn"], tn = reference.to_tn(tm, fields["master_xy"], forces)
        out |= tn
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
    )
    return out


def to_recording(
    scenario: Scenario,
    record: RunRecord,
    index: int,
    *,
    seed: int | None = None,
    gains: AssistGains | None = None,
    model: TrajectoryModel | None = None,
    model_version: int | None = None,
) -> Recording:
    """A session recording of a simulated run, with its T-N signals and metrics.

    An assisted run gives the model it followed and that model's version in the session.
    """
    if record.stopped == "estop":
        raise ValueError(
            "a run halted by the emergency stop is not stored as a trial or run (its stop is "
            "recorded in the session's events)"
        )
    fields = {name: record.signals.get(name) for name in _SIGNALS} | {
        "t": record.signals["t"],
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
        model_version=model_version,
        **fields,
        **derived,
    )


def with_model(scenario: Scenario, rec: Recording, model: TrajectoryModel | None) -> Recording:
    """The recording with its T-N signals and metrics taken against ``model`` (or cleared)."""
    fields = dict(rec) | {"success": rec.metrics.success}
    return replace(rec, **_evaluate(scenario, rec.kind, fields, model))


def learn(scenario: Scenario, trials: Sequence[Recording]) -> TrajectoryModel:
    """GMM/GMR from the trials' master positions; messages and notes name the trials as the
    console numbers them (``trial 3`` is the trial of id 2)."""
    return learn_trajectory(
        [(r.t, r.master_xy) for r in trials],
        scenario.learn,
        labels=[f"trial {r.id + 1}" for r in trials],
    )


def model_record(model: TrajectoryModel, trial_ids: Sequence[int], version: int = 1) -> ModelRecord:
    """The session form of a learnt model, with its tube."""
    tube = model.tube()
    return ModelRecord(
        **{name: getattr(model, name) for name in _SHARED_MODEL_FIELDS},
        n_components=model.n_components,
        version=version,
        trial_ids=list(trial_ids),
        tube=Tube(t=tube.t, mean=tube.mean, cov=tube.covariance),
    )


def model_from_record(rec: ModelRecord) -> TrajectoryModel:
    """The core model of a stored one (its tube grid gives the tube rate)."""
    return TrajectoryModel(
        **{name: getattr(rec, name) for name in _SHARED_MODEL_FIELDS},
        tube_rate_hz=(len(rec.tube.t) - 1) / rec.duration,
    )


def pose_at(
    scenario: Scenario, rec: Recording, i: int, reference: ReferenceTrajectory | None = None
) -> Pose:
    """The :class:`Pose` of sample i of a stored recording, for replays.

    Joint angles come from the recorded positions by inverse kinematics, the token's state from
    the pick and drop times, the T-N frame from ``reference`` (the model's) if given.
    """
    t = float(rec.t[i])
    handle = tuple(map(float, rec.master_xy[i]))
    arm = PlanarArm(scenario.master)
    q = arm.inverse_kinematics(*handle)
    arm.q1, arm.q2 = q
    slave = tuple(map(float, rec.slave_xy[i]))
    if rec.drop_time is not None and t >= rec.drop_time:
        state = TokenState.PLACED
    elif rec.pick_time is not None and t >= rec.pick_time:
        state = TokenState.CARRIED
    else:
        state = TokenState.READY

    def pair(signal: np.ndarray | None, default: tuple[float, float]) -> tuple[float, float]:
        return default if signal is None else (float(signal[i, 0]), float(signal[i, 1]))

    heading = 0.0
    if reference is not None:
        tm = model_time(rec.kind, rec.t, reference.model)[i]
        heading = float(reference.heading_at(np.array([tm]))[0])
    return Pose(
        t=t,
        mode=rec.kind,
        master_joints=q,
        master_elbow=arm.elbow_position(),
        handle=handle,
        slave_joints=phantom_joint_angles(scenario.slave, *slave),
        slave=slave,
        token=pair(rec.token_xy, slave),
        token_state=state,
        hand=pair(rec.handle_xy, slave),
        target=pair(rec.target_xy, handle),
        heading=heading,
        x_des=pair(rec.x_des_xy, handle),
        f_child=pair(rec.f_child_xy, (0.0, 0.0)),
        f_therapist=pair(rec.f_therapist_xy, (0.0, 0.0)),
        f_master=pair(rec.f_master_xy, (0.0, 0.0)),
    )
