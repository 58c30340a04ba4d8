"""The default backend: the simulated robots in this process, stepped in lock step with the
host (no clock of its own, no link: the headless pipeline runs as fast as it computes). Its
states carry no wall-clock stamp (``t_device`` is NaN): it has no clock, and reading one twice a
period cost ~1 µs of a ~5 µs step on this VM."""

from __future__ import annotations

import math

from app.config import Scenario
from app.device.plant import Guard, SimPlant, sim_capabilities
from app.device.types import Capabilities, Command, DeviceFaultError, FaultCode, Lifecycle, State

NO_CLOCK = math.nan  # t_device of a device without a clock


class SimDevice:
    """:class:`~app.device.types.Device` over a :class:`SimPlant` in this process.

    ``plant`` is public: the simulated robots, the field and the child, for tests and for the
    console's views of the simulation (``World.master``, ``World.slave``, ``World.field``).
    """

    def __init__(self) -> None:
        self.plant: SimPlant | None = None
        self.guard: Guard | None = None
        self.capabilities: Capabilities | None = None
        self._command_seq = -1
        self._clamped = False

    @property
    def lifecycle(self) -> Lifecycle:
        """Where it is in its lifecycle (inactive before it is configured)."""
        return self.guard.lifecycle if self.guard is not None else Lifecycle.INACTIVE

    @property
    def fault_reason(self) -> str | None:
        """Why it is in fault, or None."""
        return self.guard.reason if self.guard is not None else None

    def configure(self, scenario: Scenario) -> None:
        """Build the robots, the child and the field of ``scenario`` (inactive)."""
        self.capabilities = sim_capabilities(scenario)
        self.plant = SimPlant(scenario)
        self.guard = Guard(self.capabilities)

    def _need(self) -> tuple[SimPlant, Guard]:
        if self.plant is None or self.guard is None:
            raise RuntimeError("the device is not configured: call configure(scenario) first")
        return self.plant, self.guard

    def activate(self) -> None:
        """inactive -> active."""
        self._need()[1].activate()

    def deactivate(self) -> None:
        """active -> inactive."""
        self._need()[1].deactivate()

    def clear_fault(self) -> None:
        """fault -> inactive."""
        self._need()[1].clear()

    def trip(self, code: FaultCode, reason: str) -> None:
        """Put the device in fault (a test's injected fault, or the host's)."""
        self._need()[1].trip(code, reason)

    def _state(self) -> State:
        plant, guard = self._need()
        return plant.state(guard, NO_CLOCK, self._command_seq, False, self._clamped)

    def reset(self, x: float, y: float) -> State:
        """Both robots, the token and the child at (x, y): state 0."""
        plant, guard = self._need()
        plant.reset(x, y)
        guard.braked = False
        self._command_seq, self._clamped = -1, False
        return self._state()

    def exchange(self, command: Command) -> State:
        """One period under ``command`` (clamped to the capabilities; zero unless active)."""
        plant, guard = self.plant, self.guard
        if plant is None or guard is None:
            self._need()
        fm, fs = command.f_master, command.f_slave
        if (  # the usual case inline (Guard.admit's first test); anything else: admit
            guard.lifecycle is Lifecycle.ACTIVE
            and not guard.braked
            and not command.brake
            and math.hypot(fm[0], fm[1]) <= guard._max_m
            and math.hypot(fs[0], fs[1]) <= guard._max_s
        ):
            self._clamped = False
        else:
            fm, fs, self._clamped = guard.admit(command)
        if guard.lifecycle is Lifecycle.FAULT:
            plant.apply(fm, fs, None, True)
            raise DeviceFaultError(guard.fault, guard.reason or "fault")
        plant.apply(fm, fs, command.hand, guard.braked)
        self._command_seq = command.seq
        return plant.state(guard, NO_CLOCK, command.seq, False, self._clamped)

    def halt(self) -> State:
        """The brakes now: both robots still, the child's force as felt by the held handle."""
        plant, guard = self._need()
        guard.braked = True
        plant.brake()
        return self._state()

    def close(self) -> None:
        """Nothing to release."""
