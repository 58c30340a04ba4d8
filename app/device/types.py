"""What crosses the device boundary: capabilities, lifecycle, one command in, one state out.

The host (``app.sim.world.World``: the controllers, the safety layer, the trial logic, the
record) talks to the robots only through a :class:`Device`. Per control period it sends one
:class:`Command` and gets one :class:`State` back, each with a sequence number and timestamps.
The lifecycle follows ros2_control's: ``inactive`` (states only: forces are not applied),
``active`` (commands accepted), ``fault`` (forces zero, the reason latched until a person
clears it). See docs/devices.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Protocol

from pydantic import BaseModel, ConfigDict, Field

from app.config import Scenario
from app.sim.field import TokenState
from app.sim.safety import _scaled  # the ulp-safe shortening of the safety layer


class Lifecycle(StrEnum):
    """Where a device is in its lifecycle (ros2_control's inactive / active / error)."""

    INACTIVE = "inactive"  # states only: commands are read but no force is applied
    ACTIVE = "active"  # commands accepted
    FAULT = "fault"  # forces zero; the reason is latched until clear_fault()


class FaultCode(IntEnum):
    """Why a device faulted (the byte in a state packet, docs/devices.md)."""

    NONE = 0
    REFUSED_COMMAND = 1  # a command with a non-finite force
    HOST_WATCHDOG = 2  # no state from the device within DeviceConfig.host_watchdog (host side)
    LINK = 3  # the link failed: a socket error, a malformed or unanswered request (host side)
    DEVICE = 4  # the device reported a fault of its own


class DeviceFaultError(RuntimeError):
    """The device is in fault: no command is applied until a person clears it."""

    def __init__(self, code: FaultCode, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


class RobotCapabilities(BaseModel):
    """What one robot of a device can do."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_force: float = Field(gt=0.0, description="largest force its actuators apply [N]")
    max_stiffness: float = Field(
        gt=0.0, description="largest stiffness it renders stably at the loop rate [N/m]"
    )
    workspace: tuple[float, float, float, float] = Field(
        description="x_min, x_max, y_min, y_max of the handle in the task frame [m]"
    )
    dof: int = Field(ge=1, le=7, description="degrees of freedom commanded [-]")


class Capabilities(BaseModel):
    """What a device reports of itself; a command beyond it is clamped (see :func:`clamp`)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(description="the backend, for people (e.g. 'simulated robots')")
    rate_hz: float = Field(gt=0.0, description="its control rate [Hz]")
    master: RobotCapabilities
    slave: RobotCapabilities
    emulated: bool = Field(
        description="a simulator: it reads the emulation-only inputs (the therapist's hand) "
        "and knows the token"
    )


@dataclass(slots=True)
class Command:
    """The host's command for one period.

    ``f_master`` and ``f_slave`` are the actuator forces. ``brake`` holds both robots where
    they are with no actuator force (the emergency stop). ``hand`` is an emulation-only input
    that a real device ignores: the therapist's hand (x, y, vx, vy) [m, m/s] a simulator couples
    to the slave (``TherapistCoupling``), or None outside demonstrations.
    """

    seq: int  # the host's sequence number, one per period
    t_host: float  # the host's monotonic clock when sent [s] (stamped by the sending device)
    f_master: tuple[float, float]  # [N]
    f_slave: tuple[float, float]  # [N]
    brake: bool = False
    hand: tuple[float, float, float, float] | None = None


@dataclass(slots=True)
class TokenReading:
    """The token, where a simulator knows it."""

    state: TokenState
    xy: tuple[float, float]  # its centre (under the coil when carried) [m]
    pick_time: float | None  # device time the coil took it [s]
    drop_time: float | None  # device time the coil let it go over B [s]


@dataclass(slots=True)
class State:
    """What the device measured at the start of one period (after the previous command)."""

    seq: int  # the device's period number since the run's reset
    t: float  # device time: seq / rate [s]
    t_device: float  # the device's monotonic clock when measured [s] (NaN: it has none)
    lifecycle: Lifecycle
    fault: FaultCode
    command_seq: int  # the last command it applied (-1: none yet)
    watchdog: bool  # no command for DeviceConfig.device_watchdog_periods: forces are zero
    clamped: bool  # the last command was beyond the capabilities and was clamped
    master_joints: tuple[float, float]  # shoulder, elbow [rad]
    master_xy: tuple[float, float]  # [m]
    master_v: tuple[float, float]  # [m/s]
    slave_joints: tuple[float, float, float] | None  # yaw, shoulder, elbow [rad]; None: from xy
    slave_xy: tuple[float, float]  # [m]
    slave_v: tuple[float, float]  # [m/s]
    f_child: tuple[float, float]  # the child's force on the master handle, sensed [N]
    f_therapist: tuple[float, float]  # the therapist's force on the slave in the last period [N]
    f_master_applied: tuple[float, float]  # what the master's actuators applied [N]
    f_slave_applied: tuple[float, float]  # what the slave's actuators applied [N]
    token: TokenReading | None  # None: the device does not know a token
    t_received: float = math.nan  # the host's monotonic clock when it arrived [s]


class Device(Protocol):
    """A plant behind the device boundary (the simulated robots, the emulator, a real robot)."""

    capabilities: Capabilities

    @property
    def lifecycle(self) -> Lifecycle: ...

    @property
    def fault_reason(self) -> str | None:
        """Why it is in fault (latched until :meth:`clear_fault`), or None."""
        ...

    def configure(self, scenario: Scenario) -> None:
        """Learn the scenario: a simulator builds its robots, child and field from it (an
        emulation-only step; a real device checks the scenario against its capabilities)."""
        ...

    def activate(self) -> None:
        """inactive -> active: commands are accepted from now on."""
        ...

    def deactivate(self) -> None:
        """active -> inactive: forces zero, states still come."""
        ...

    def clear_fault(self) -> None:
        """fault -> inactive, by a person who checked why (the reason is forgotten)."""
        ...

    def reset(self, x: float, y: float) -> State:
        """A new run from (x, y): a simulator puts both robots, the token and the child there
        (emulation-only); a real device reports where it is. Returns state 0."""
        ...

    def exchange(self, command: Command) -> State:
        """Apply ``command`` over one period; return the next period's state. Raises
        :class:`DeviceFaultError` if the device is or goes in fault. The command is lent: the
        host fills the same object in the next period, so a device copies what it keeps."""
        ...

    def halt(self) -> State:
        """Brake now (the emergency stop, between periods): the state as braked."""
        ...

    def close(self) -> None:
        """Release the link (forces zero)."""
        ...


def clamp(f: tuple[float, float], limit: float) -> tuple[tuple[float, float], bool]:
    """A commanded force limited to ``limit`` in magnitude, direction kept, and whether it was
    clamped. A non-finite force raises ValueError: it is refused (the device faults)."""
    fx, fy = f
    n = math.hypot(fx, fy)
    if n <= limit:  # the usual case first (NaN compares false)
        return f, False
    if not math.isfinite(n):
        raise ValueError(f"non-finite force ({fx}, {fy})")
    return _scaled(fx, fy, n, limit), True
