"""Metrics of every trial and run: task success, timing, deviation and force in T-N, work.

Functions over arrays: nothing here knows the simulator or the learner. The T-N signals they
are given are taken in the frame of the learnt GMR mean (the controller's frame, Fig. 11) by
:meth:`app.assist.reference.ReferenceTrajectory.to_tn`; without a model they are None.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.config import FieldConfig


class Metrics(BaseModel):
    """What a therapist or researcher reads off one trial or run."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    success: bool = Field(description="token placed in box B")
    time_to_b: float | None = Field(
        ge=0.0, description="time at which the token was dropped in B [s]"
    )
    duration: float = Field(ge=0.0, description="length of the recording [s]")
    final_distance_to_b: float = Field(
        ge=0.0, description="slave end-effector to B's centre at the end [m]"
    )
    rms_dev_t: float | None = Field(
        ge=0.0, default=None, description="RMS deviation from mu_t along T [m]"
    )
    rms_dev_n: float | None = Field(
        ge=0.0, default=None, description="RMS deviation from mu_t along N [m]"
    )
    max_dev_t: float | None = Field(
        ge=0.0, default=None, description="largest |deviation| along T [m]"
    )
    max_dev_n: float | None = Field(
        ge=0.0, default=None, description="largest |deviation| along N [m]"
    )
    rms_f_child_t: float | None = Field(
        ge=0.0, default=None, description="RMS child force along T [N]"
    )
    rms_f_child_n: float | None = Field(
        ge=0.0, default=None, description="RMS child force along N [N]"
    )
    peak_f_child_t: float | None = Field(
        ge=0.0, default=None, description="peak |child force| along T [N]"
    )
    peak_f_child_n: float | None = Field(
        ge=0.0, default=None, description="peak |child force| along N [N]"
    )
    peak_f_child: float = Field(ge=0.0, description="peak magnitude of the child's force [N]")
    peak_f_therapist: float | None = Field(
        ge=0.0,
        default=None,
        description="peak magnitude of the therapist's force (demonstrations) [N]",
    )
    peak_f_master: float = Field(ge=0.0, description="peak magnitude of the master's command [N]")
    work_child: float = Field(description="work done by the child on the master handle [J]")
    work_robot: float = Field(description="work done by the master's actuators on the handle [J]")
    path_length_ratio: float = Field(
        ge=0.0,
        description="slave path length over the straight distance from A's to B's centre [-]",
    )

    @model_validator(mode="after")
    def _timing(self) -> Metrics:
        if self.success != (self.time_to_b is not None):
            raise ValueError("time_to_b: must be given exactly when success is true")
        return self


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


def compute_metrics(
    *,
    t: np.ndarray,
    master_xy: np.ndarray,
    slave_xy: np.ndarray,
    f_child_xy: np.ndarray,
    f_master_xy: np.ndarray,
    success: bool,
    drop_time: float | None,
    field: FieldConfig,
    dev_tn: np.ndarray | None = None,
    f_child_tn: np.ndarray | None = None,
    f_therapist_xy: np.ndarray | None = None,
) -> Metrics:
    """All metrics of one recording."""
    a, b = np.array(field.box_a.center), np.array(field.box_b.center)
    step = np.diff(master_xy, axis=0)
    out = dict(
        success=bool(success),
        time_to_b=drop_time if success else None,
        duration=float(t[-1] - t[0]) if len(t) else 0.0,
        final_distance_to_b=float(np.linalg.norm(slave_xy[-1] - b)),
        peak_f_child=float(np.max(np.linalg.norm(f_child_xy, axis=1))),
        peak_f_master=float(np.max(np.linalg.norm(f_master_xy, axis=1))),
        work_child=float(np.sum(f_child_xy[:-1] * step)),  # sum F . dx over each period
        work_robot=float(np.sum(f_master_xy[:-1] * step)),
        path_length_ratio=float(
            np.sum(np.linalg.norm(np.diff(slave_xy, axis=0), axis=1)) / np.linalg.norm(b - a)
        ),
    )
    if f_therapist_xy is not None:
        out["peak_f_therapist"] = float(np.max(np.linalg.norm(f_therapist_xy, axis=1)))
    if dev_tn is not None:
        out |= dict(
            rms_dev_t=_rms(dev_tn[:, 0]),
            rms_dev_n=_rms(dev_tn[:, 1]),
            max_dev_t=float(np.max(np.abs(dev_tn[:, 0]))),
            max_dev_n=float(np.max(np.abs(dev_tn[:, 1]))),
        )
    if f_child_tn is not None:
        out |= dict(
            rms_f_child_t=_rms(f_child_tn[:, 0]),
            rms_f_child_n=_rms(f_child_tn[:, 1]),
            peak_f_child_t=float(np.max(np.abs(f_child_tn[:, 0]))),
            peak_f_child_n=float(np.max(np.abs(f_child_tn[:, 1]))),
        )
    return Metrics(**out)
