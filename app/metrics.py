"""Metrics of every trial and run: task success, timing, deviation and force in T-N, work;
and movement quality (smoothness, straightness, the robot's help), from :mod:`app.movement`.

Functions over arrays: nothing here knows the simulator or the learner. The T-N signals they
are given are taken in the frame of the learnt GMR mean (the controller's frame, Fig. 11) by
:meth:`app.assist.reference.ReferenceTrajectory.to_tn`; without a model they are None.
"""

from __future__ import annotations

import functools
import math
from enum import StrEnum
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.config import FieldConfig
from app.movement import (
    as_planar,
    as_series,
    initial_direction_error,
    ldlj,
    movement_span,
    movement_time,
    n_speed_peaks,
    path_length_ratio,
    positive_work,
    share_in_tube,
    share_opposing,
    sparc,
    time_against,
    work,
    work_share,
)

__all__ = [
    "MOVEMENT_FIELDS",
    "STORED_MOVEMENT",
    "TUBE_SIGMA",
    "Metrics",
    "MovementMetrics",
    "MovementSettings",
    "Placement",
    "compute_metrics",
    "drop_metrics",
    "drop_speed",
    "flung_words",
    "handle_velocity",
    "initial_direction_error",
    "ldlj",
    "movement_metrics",
    "movement_span",
    "movement_time",
    "n_speed_peaks",
    "path_length_ratio",
    "placement",
    "share_in_tube",
    "share_opposing",
    "positive_work",
    "sparc",
    "time_against",
    "token_travel",
    "work",
    "work_share",
]


class MovementSettings(BaseModel):
    """How :func:`movement_metrics` derives the speed and applies the thresholds."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    lowpass_hz: float | None = Field(
        default=20.0,
        gt=0.0,
        description="cut-off of the zero-phase 2nd-order Butterworth low-pass (applied "
        "forward and backward) on the positions before differentiation; None: no filter [Hz]",
    )
    onset_share: float = Field(
        default=0.05, gt=0.0, lt=1.0, description="onset/offset at this share of peak speed [-]"
    )
    peak_height: float = Field(
        default=0.1, gt=0.0, lt=1.0, description="a speed peak reaches this share of the peak [-]"
    )
    peak_prominence: float = Field(
        default=0.05, gt=0.0, lt=1.0, description="least prominence of a peak, share of peak [-]"
    )
    peak_interval: float = Field(
        default=0.1, ge=0.0, le=10.0, description="least time between speed peaks [s]"
    )
    direction_distance: float = Field(
        default=0.01, gt=0.0, le=1.0, description="initial direction taken after this path [m]"
    )
    tube_sigma: float = Field(default=1.0, gt=0.0, le=10.0, description="tube half-width [sigma]")
    speed_dead_band: float = Field(
        default=0.005, ge=0.0, le=1.0, description="below this speed no force opposes [m/s]"
    )


class MovementMetrics(BaseModel):
    """Movement quality of one recording (the handle's path, the child's and robot's forces)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    sparc: float = Field(le=0.0, description="spectral arc length of the speed, onset-offset [-]")
    ldlj: float = Field(description="log dimensionless jerk of the speed, onset-offset [-]")
    peak_speed: float = Field(gt=0.0, description="largest handle speed [m/s]")
    movement_time: float = Field(ge=0.0, description="onset to offset [s]")
    n_speed_peaks: int = Field(ge=1, description="number of speed peaks (sub-movements) [-]")
    path_length_ratio: float = Field(ge=0.0, description="path length over |B - A| [-]")
    initial_direction_error: float | None = Field(
        ge=-math.pi, le=math.pi, description="initial direction minus the line A->B [rad]"
    )
    share_in_tube: float | None = Field(
        default=None, ge=0.0, le=1.0, description="share of samples within the GMR tube [-]"
    )
    work_child: float = Field(description="work of the child's force on the handle [J]")
    work_robot: float = Field(description="work of the robot's force on the handle [J]")
    share_opposing: float = Field(
        ge=0.0, le=1.0, description="share of samples the robot resists the motion [-]"
    )


AGAINST_DEAD_BAND = 0.5  # N: smaller force components along or against the motion do not count
TUBE_SIGMA = 2.0  # the stored share in the tube: within 2 sigma, the tube the report draws
STORED_MOVEMENT = MovementSettings(tube_sigma=TUBE_SIGMA)
"""The settings of the movement metrics stored with every recording (defaults but the tube)."""


def _like(name: str, description: str) -> Any:
    """An optional field with the bounds of :class:`MovementMetrics`' field ``name``."""
    limits = {
        key: getattr(item, key)
        for item in MovementMetrics.model_fields[name].metadata
        for key in ("ge", "gt", "le", "lt")
        if hasattr(item, key)
    }
    return Field(default=None, description=description, **limits)


class Metrics(BaseModel):
    """What a therapist or researcher reads off one trial or run.

    The movement metrics (``sparc`` to ``share_opposing``) are those of :func:`movement_metrics`
    on the master handle, the child's hand, with :data:`STORED_MOVEMENT`: None when the handle
    does not move enough to measure, in files older than schema version 3 until re-evaluated,
    and ``share_in_tube`` without a model.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    success: bool = Field(description="token placed in box B")
    time_to_b: float | None = Field(
        ge=0.0, description="time at which the token was dropped in B [s]"
    )
    controlled: bool | None = Field(
        default=None,
        description="the token was placed (success) with the slave slower than the scenario's "
        "trial.placement_speed at the drop; false when it was flung or not placed; None when "
        "the speed at the drop is not known",
    )
    drop_speed: float | None = Field(
        default=None,
        ge=0.0,
        description="speed of the slave end-effector when the coil released the token in B "
        "(central differences of the slave's position) [m/s]",
    )
    token_travel: float | None = Field(
        default=None,
        ge=0.0,
        description="path of the token from its release in B to rest, or to the end of the "
        "recording [m]",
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

    sparc: float | None = _like(
        "sparc", "spectral arc length of the master handle's speed, onset to offset [-]"
    )
    ldlj: float | None = _like(
        "ldlj", "log dimensionless jerk of the master handle's speed, onset to offset [-]"
    )
    peak_speed: float | None = _like("peak_speed", "largest speed of the master handle [m/s]")
    movement_time: float | None = _like(
        "movement_time",
        f"master handle onset to offset, at {STORED_MOVEMENT.onset_share:.0%} of its peak "
        "speed [s]",
    )
    n_speed_peaks: int | None = _like(
        "n_speed_peaks", "number of peaks of the master handle's speed (sub-movements) [-]"
    )
    initial_direction_error: float | None = _like(
        "initial_direction_error",
        f"direction of the master handle's first {STORED_MOVEMENT.direction_distance * 100:g} cm "
        "minus the line from A's to B's centre, counter-clockwise positive [rad]",
    )
    share_in_tube: float | None = _like(
        "share_in_tube",
        f"share of samples with the master handle within {TUBE_SIGMA:g} sigma (Mahalanobis) of "
        "the GMR mean (16) at the sample's model time [-]",
    )
    share_opposing: float | None = _like(
        "share_opposing",
        "share of samples in which the master's force F_m opposes the handle's motion [-]",
    )
    robot_work_share: float | None = Field(
        default=None,
        ge=0.0,
        le=1.0,
        description="the master's share of the positive work on the handle, W+_m / (W+_m + "
        "W+_ch) [-]",
    )
    time_against_child: float | None = Field(
        default=None,
        ge=0.0,
        description=f"time in which the handle moves, F_m drives it (over {AGAINST_DEAD_BAND:g} "
        "N along the motion) and the child's force resists (over the same against it) [s]",
    )

    @model_validator(mode="after")
    def _timing(self) -> Metrics:
        if self.success != (self.time_to_b is not None):
            raise ValueError("time_to_b: must be given exactly when success is true")
        if not self.success and (self.controlled or self.drop_speed is not None
                                 or self.token_travel is not None):  # fmt: skip
            raise ValueError(
                "controlled, drop_speed, token_travel: a token not placed in B has no drop"
            )
        return self


class Placement(StrEnum):
    """How a recording ended for the token, in words: :func:`placement`."""

    CONTROLLED = "placed"  # dropped in B with the slave slower than trial.placement_speed
    FLUNG = "flung"  # dropped in B (the coil's rule: success) while the slave moved fast
    UNKNOWN = "placed, speed unknown"  # success, in a file without the speed at the drop
    MISSED = "not placed"


def placement(m: Metrics) -> Placement:
    """The recording's :class:`Placement` from its ``success`` and ``controlled``."""
    if not m.success:
        return Placement.MISSED
    if m.controlled is None:
        return Placement.UNKNOWN
    return Placement.CONTROLLED if m.controlled else Placement.FLUNG


def flung_words(m: Metrics) -> str | None:
    """'flung, 1.0 m/s' for a token flung into B (its speed at the drop), else None."""
    if placement(m) is not Placement.FLUNG:
        return None
    return f"{Placement.FLUNG}, {m.drop_speed:.1f} m/s"


MOVEMENT_FIELDS = tuple(
    name for name in Metrics.model_fields if name in MovementMetrics.model_fields
    and name not in ("work_child", "work_robot", "path_length_ratio")
)  # fmt: skip
"""The Metrics fields taken from :class:`MovementMetrics` (work and path ratio are computed
here, the path ratio on the slave's path)."""


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


def _drop_index(t: np.ndarray, drop_time: float) -> int:
    """The first sample at or after ``drop_time`` (the last if the recording ends first)."""
    return min(int(np.searchsorted(t, drop_time - 1e-9)), len(t) - 1)


def drop_speed(t: np.ndarray, xy: np.ndarray, drop_time: float) -> float:
    """The speed [m/s] of ``xy`` at the sample of ``drop_time``: central differences of the
    position, one-sided at the recording's ends (``np.gradient``). The simulated slave is noise
    free; against its integrator's velocity (semi-implicit Euler: the backward difference) the
    central difference is off by its acceleration times dt/2 (1.7 mm/s at 1 kHz when a flung
    slave crosses B at 1 m/s and 3.4 m/s^2)."""
    i = _drop_index(t, drop_time)
    lo, hi = max(i - 1, 0), min(i + 2, len(t))
    if hi - lo < 2:
        raise ValueError("t: one sample has no speed")
    v = np.gradient(xy[lo:hi], t[lo:hi], axis=0)[i - lo]
    return float(np.hypot(v[0], v[1]))


def token_travel(t: np.ndarray, token_xy: np.ndarray, drop_time: float) -> float:
    """The token's path [m] from the sample of ``drop_time`` (where the coil let go of it) to
    the end of the recording: the sum of its steps, none once it rests."""
    i = _drop_index(t, drop_time)
    return float(np.sum(np.linalg.norm(np.diff(token_xy[i:], axis=0), axis=1)))


def drop_metrics(
    t: np.ndarray,
    slave_xy: np.ndarray,
    token_xy: np.ndarray | None,
    drop_time: float | None,
    success: bool,
    placement_speed: float | None,
) -> dict[str, Any]:
    """``drop_speed``, ``token_travel`` and ``controlled`` of one recording: a placement is
    controlled when the slave was slower than ``placement_speed`` (the scenario's
    ``trial.placement_speed``) as the coil let go; None where not known (no threshold given,
    no token signal)."""
    if not success or drop_time is None:
        return {"controlled": False, "drop_speed": None, "token_travel": None}
    speed = drop_speed(t, slave_xy, drop_time)
    return {
        "drop_speed": speed,
        "token_travel": None if token_xy is None else token_travel(t, token_xy, drop_time),
        "controlled": None if placement_speed is None else speed < placement_speed,
    }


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
    movement: MovementMetrics | None = None,
    token_xy: np.ndarray | None = None,
    placement_speed: float | None = None,
    velocity: np.ndarray | None = None,
) -> Metrics:
    """All metrics of one recording; the movement metrics are copied from ``movement`` (from
    :func:`movement_metrics` on ``master_xy``), left None without it; the drop's from
    :func:`drop_metrics` (``placement_speed``: the scenario's ``trial.placement_speed``).
    ``velocity``: the handle's :func:`handle_velocity` with :data:`STORED_MOVEMENT`'s low-pass
    if already computed (it is then not filtered again)."""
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
        robot_work_share=work_share(f_master_xy, f_child_xy, master_xy),
    )
    out |= drop_metrics(t, slave_xy, token_xy, drop_time, success, placement_speed)
    if movement is not None:  # the handle moved enough to have a speed (as for the others)
        if velocity is None:
            velocity = handle_velocity(t, master_xy, STORED_MOVEMENT.lowpass_hz)
        out["time_against_child"] = time_against(
            f_master_xy, f_child_xy, velocity, float(t[1] - t[0]),
            STORED_MOVEMENT.speed_dead_band, AGAINST_DEAD_BAND,
        )  # fmt: skip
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
    if movement is not None:
        out |= {name: getattr(movement, name) for name in MOVEMENT_FIELDS}
    return Metrics(**out)


# --- everything for one recording ---------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _butter(order: int, wn: float) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.butter(order, wn)`` (b, a) designed once per order and normalised cut-off
    (a sweep's recordings share one rate and cut-off); read-only, as they are shared."""
    from scipy.signal import butter

    bb, aa = butter(order, wn)
    bb.setflags(write=False)
    aa.setflags(write=False)
    return bb, aa


def handle_velocity(t: np.ndarray, xy: np.ndarray, lowpass_hz: float | None) -> np.ndarray:
    """Velocity [m/s] of ``xy`` sampled uniformly at ``t``: central differences
    (``np.gradient``) of the positions, low-pass filtered first if ``lowpass_hz`` is given."""
    t = as_series("t", t, 3)
    xy = as_planar("xy", xy, n=len(t), min_len=3)
    step = np.diff(t)
    dt = float(np.mean(step))
    if np.any(step <= 0) or np.any(np.abs(step - dt) > 1e-6 * dt):
        raise ValueError("t: samples must be uniformly spaced and increasing")
    if lowpass_hz is not None:
        nyquist = 0.5 / dt
        if not 0 < lowpass_hz < nyquist:
            raise ValueError(f"lowpass_hz: must lie in (0, {nyquist:g}) Hz, got {lowpass_hz}")
        from scipy.signal import filtfilt  # 0.7 s to import: loaded when used

        bb, aa = _butter(2, lowpass_hz / nyquist)
        if len(xy) <= 3 * max(len(aa), len(bb)):  # filtfilt's default padding
            raise ValueError(f"xy: {len(xy)} samples are too few to low-pass filter")
        xy = filtfilt(bb, aa, xy, axis=0)
    return np.gradient(xy, dt, axis=0)


def movement_metrics(
    t: np.ndarray,
    xy: np.ndarray,
    f_child_xy: np.ndarray,
    f_robot_xy: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    tube: tuple[np.ndarray, np.ndarray] | None = None,
    settings: MovementSettings | None = None,
    velocity: np.ndarray | None = None,
) -> MovementMetrics:
    """All movement metrics of one recording (arrays as a Recording holds them).

    ``xy`` is the master handle's position (the child's hand) at the uniformly spaced times
    ``t``, ``f_child_xy`` the child's force on it and ``f_robot_xy`` the master's actuator force
    (F_m); ``a``, ``b`` are the centres of boxes A and B; ``tube`` the GMR (mean, cov) on the
    recording's times, if a model exists. The speed is the norm of :func:`handle_velocity`
    (low-pass per ``settings``). SPARC and LDLJ are computed on the movement from onset to
    offset (:func:`movement_span`), the other metrics on the whole recording. SPARC hardly
    depends on that segmentation; LDLJ does, through T: a minimum-jerk reach gives -5.32 over
    its whole duration, -4.41 between the 5 % crossings and -4.03 between the 10 % crossings.
    ``velocity``: :func:`handle_velocity` of ``t``, ``xy`` with the settings' low-pass if
    already computed (it is then not filtered again).
    """
    s = settings or MovementSettings()
    t = as_series("t", t, 3)
    xy = as_planar("xy", xy, n=len(t), min_len=3)
    f_child_xy = as_planar("f_child_xy", f_child_xy, n=len(t))
    f_robot_xy = as_planar("f_robot_xy", f_robot_xy, n=len(t))
    if velocity is None:
        velocity = handle_velocity(t, xy, s.lowpass_hz)
    else:
        velocity = as_planar("velocity", velocity, n=len(t), min_len=3)
    speed = np.linalg.norm(velocity, axis=1)
    fs = 1.0 / float(np.mean(np.diff(t)))
    i, j = movement_span(speed, s.onset_share)
    if j - i < 2:
        raise ValueError("xy: the movement lasts fewer than 3 samples: nothing to measure")
    segment = speed[i : j + 1]
    return MovementMetrics(
        sparc=sparc(segment, fs),
        ldlj=ldlj(segment, fs),
        peak_speed=float(np.max(speed)),
        movement_time=movement_time(t, speed, s.onset_share),
        n_speed_peaks=n_speed_peaks(speed, fs, s.peak_height, s.peak_prominence, s.peak_interval),
        path_length_ratio=path_length_ratio(xy, a, b),
        initial_direction_error=initial_direction_error(xy, a, b, s.direction_distance),
        share_in_tube=None if tube is None else share_in_tube(xy, *tube, n_sigma=s.tube_sigma),
        work_child=work(f_child_xy, xy),
        work_robot=work(f_robot_xy, xy),
        share_opposing=share_opposing(f_robot_xy, velocity, s.speed_dead_band),
    )
