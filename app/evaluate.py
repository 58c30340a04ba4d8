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
from app.metrics import compute_metrics
from app.session import Recording, now_iso, replace
from app.sim.world import SimRun

_SIGNALS = ("master_xy", "slave_xy", "token_xy", "f_child_xy", "f_master_xy", "handle_xy",
            "f_therapist_xy", "target_xy", "x_des_xy")  # fmt: skip


def model_time(kind: str, t: np.ndarray, model: TrajectoryModel) -> np.ndarray:
    """Sample times on the model's time base: normalised for trials (5), real time otherwise."""
    if kind == RecordingKind.DEMONSTRATION:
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
    record: SimRun,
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


def learn(scenario: Scenario, trials: Sequence[Recording], version: int = 1) -> TrajectoryModel:
    """GMM/GMR from the trials' master positions, as model ``version``; messages and notes name
    the trials by their ids, as the console and the files do."""
    return learn_trajectory(
        [(r.t, r.master_xy) for r in trials],
        scenario.learn,
        labels=[trial_label(r.id) for r in trials],
        trial_ids=sorted(r.id for r in trials),
        version=version,
    )


def trial_label(trial_id: int) -> str:
    """How a trial is named in messages and notes (``trial 3`` is the trial of id 3)."""
    return f"{RecordingKind.DEMONSTRATION.label} {trial_id}"
