"""What the world exchanges with its callers: the E-stop latch, the therapist's hand, the
assistance controller (protocols), what the 3-D view draws (:class:`Pose`) and the record of a
run (:class:`SimRun`). Imported from :mod:`app.sim.world` too."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from app.kinds import RecordingKind
from app.sim.field import TokenState

Mode = RecordingKind  # the world runs in the mode of the recording it makes


class Latch(Protocol):
    """The emergency stop's latch (a :class:`threading.Event` is one)."""

    def is_set(self) -> bool: ...


class HandSource(Protocol):
    """Where the therapist's hand is: a script, or the browser drag.

    A source may also have ``holding``: while it is False the hand touches nothing (no force on
    the slave, none reflected; a dragged hand whose tab vanished). Without it the hand holds.
    """

    finished_at: float

    def hand(self, t: float, sx: float, sy: float, dt: float) -> tuple[float, float, float, float]:
        """Hand position and velocity at time t given the slave position."""
        ...


class AssistController(Protocol):
    """Turns the child's force into the master's desired position (the T-N impedance)."""

    duration: float  # when the target reaches the end of the path [s]
    heading: float  # the T-N frame angle used in the last step [rad]
    phase: float  # the model time at which the target was taken in the last step [s]

    def reset(self, x: float, y: float) -> None:
        """Start of a run with the handle at (x, y): no jump of x_des (bumpless start)."""
        ...

    def step(
        self, k: int, fx: float, fy: float, x: float, y: float
    ) -> tuple[float, float, float, float, float, float]:
        """Step k with child force (fx, fy) and the handle at (x, y): returns x_des (x, y), its
        velocity (x, y) and the target mu_t (x, y)."""
        ...


@dataclass(frozen=True)
class Pose:
    """What the 3-D view draws at one instant: joint angles, points and forces.

    Positions are those at time ``t``; forces, target, x_des and frame are those of the last
    control period (they are computed at the start of a period and act over it).
    """

    t: float
    mode: Mode
    master_joints: tuple[float, float]  # shoulder, elbow [rad]
    master_elbow: tuple[float, float]  # elbow joint position [m]
    handle: tuple[float, float]  # master handle [m]
    slave_joints: tuple[float, float, float]  # yaw, shoulder, elbow of the Phantom-like arm [rad]
    slave: tuple[float, float]  # slave end-effector (coil) [m]
    token: tuple[float, float]  # token centre [m]
    token_state: TokenState
    hand: tuple[float, float]  # therapist's hand (demonstrations) [m]
    target: tuple[float, float]  # moving target mu_t (assisted runs) [m]
    heading: float  # T-N frame angle theta_t at the target (assisted runs) [rad]
    x_des: tuple[float, float]  # desired master position (assisted runs) [m]
    f_child: tuple[float, float]  # [N]
    f_therapist: tuple[float, float]  # [N]
    f_master: tuple[float, float]  # [N]


@dataclass
class SimRun:
    """Samples and events of one trial or run, all at the control rate."""

    mode: Mode
    dt: float
    signals: dict[str, np.ndarray]
    pick_time: float | None
    drop_time: float | None
    token_in_b: bool
    stopped: Literal["placed", "time_limit", "estop", "fault"]
    fault: str | None = None  # stopped == "fault": why the device faulted, for people

    @property
    def t(self) -> np.ndarray:
        """Sample times [s]."""
        return self.signals["t"]

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.signals["t"][-1])
