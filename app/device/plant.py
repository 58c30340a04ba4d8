"""The simulated robots as a plant: master arm (1), slave (2), the child on the handle (3), the
therapist's hand coupled to the slave (4), the token; and the guard every backend shares (the
lifecycle, the capabilities' clamp, the device-side watchdog).

Used in-process by :class:`app.device.sim.SimDevice` and in its own process by the emulator
(:mod:`app.device.emulator`): the same numbers either way.
"""

from __future__ import annotations

import math

import numpy as np

from app.config import ControlConfig, SafetyConfig, Scenario, bounds
from app.device.types import (
    Capabilities,
    Command,
    DeviceFaultError,
    FaultCode,
    Lifecycle,
    RobotCapabilities,
    State,
    TokenReading,
    clamp,
)
from app.sim.active_child import make_child
from app.sim.field import PlayField, TokenState
from app.sim.master import PlanarArm
from app.sim.slave import SlaveRobot
from app.sim.therapist import TherapistCoupling

ZERO = (0.0, 0.0)


def sim_capabilities(scenario: Scenario) -> Capabilities:
    """What the simulated robots can do: forces up to the largest limit the configuration
    allows (so no command the host may send is clamped), stiffness up to the semi-implicit
    Euler integrator's stability bound ``K < 4 m / T^2`` (omega T < 2) for the lightest mass at
    box A, the table as workspace, two commanded degrees of freedom each."""
    dt = scenario.control.dt
    w, d = scenario.field.table_size
    table = (-w / 2, w / 2, -d / 2, d / 2)
    arm = PlanarArm(scenario.master)
    arm.reset_at(*scenario.field.box_a.center)
    m_master = float(np.linalg.eigvalsh(arm.cartesian_mass()).min())
    m_slave = scenario.slave.mass
    return Capabilities(
        name="simulated robots",
        rate_hz=scenario.control.rate_hz,
        master=RobotCapabilities(
            max_force=bounds(SafetyConfig, "master_force_limit")[1],
            max_stiffness=4.0 * m_master / dt**2,
            workspace=table,
            dof=2,
        ),
        slave=RobotCapabilities(
            max_force=bounds(ControlConfig, "slave_force_limit")[1],
            max_stiffness=4.0 * m_slave / dt**2,
            workspace=table,
            dof=2,
        ),
        emulated=True,
    )


class Guard:
    """The lifecycle, the clamp and the fault latch: what every backend does to a command
    before its actuators see it (docs/devices.md, "The lifecycle")."""

    def __init__(self, capabilities: Capabilities) -> None:
        self.capabilities = capabilities
        self.lifecycle = Lifecycle.INACTIVE
        self.fault = FaultCode.NONE
        self.reason: str | None = None
        self.braked = False  # the E-stop's brakes hold, latched until the next run's reset
        self._max_m = capabilities.master.max_force
        self._max_s = capabilities.slave.max_force

    def activate(self) -> None:
        """inactive -> active; refused in fault (a person clears it first)."""
        if self.lifecycle is Lifecycle.FAULT:
            raise DeviceFaultError(self.fault, f"cannot activate in fault: {self.reason}")
        self.lifecycle = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        """active -> inactive (a fault stays a fault)."""
        if self.lifecycle is Lifecycle.ACTIVE:
            self.lifecycle = Lifecycle.INACTIVE

    def trip(self, code: FaultCode, reason: str) -> None:
        """Go in fault; the first reason is kept until cleared."""
        if self.lifecycle is not Lifecycle.FAULT:
            self.lifecycle, self.fault, self.reason = Lifecycle.FAULT, code, reason

    def clear(self) -> None:
        """fault -> inactive."""
        if self.lifecycle is Lifecycle.FAULT:
            self.lifecycle, self.fault, self.reason = Lifecycle.INACTIVE, FaultCode.NONE, None

    def admit(self, command: Command) -> tuple[tuple[float, float], tuple[float, float], bool]:
        """The actuator forces (master, slave) this command is allowed, and whether they were
        clamped: zero unless active; beyond a robot's max_force clamped in magnitude (direction
        kept); a non-finite force is refused and trips the fault. A brake command latches the
        brakes (:attr:`braked`)."""
        self.braked = self.braked or command.brake
        if self.lifecycle is not Lifecycle.ACTIVE or self.braked:
            return ZERO, ZERO, False
        fm, fs = command.f_master, command.f_slave
        if math.hypot(*fm) <= self._max_m and math.hypot(*fs) <= self._max_s:
            return fm, fs, False  # the usual case (NaN compares false: below)
        try:
            fm, cm = clamp(fm, self._max_m)
            fs, cs = clamp(fs, self._max_s)
        except ValueError as e:
            self.trip(FaultCode.REFUSED_COMMAND, f"refused command {command.seq}: {e}")
            return ZERO, ZERO, False
        return fm, fs, cm or cs


class SimPlant:
    """Everything that moves, advanced one period per :meth:`apply`."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.dt = scenario.control.dt
        self.master = PlanarArm(scenario.master)
        self.slave = SlaveRobot(scenario.slave)
        self.field = PlayField(scenario.field, self.slave)
        self.child = make_child(scenario.child, scenario.field)
        self.coupling = TherapistCoupling(scenario.therapist)
        self.k = 0
        self.t = 0.0
        self.f_child = self.f_therapist = self.f_master = self.f_slave = ZERO

    def reset(self, x: float, y: float) -> None:
        """Both robots at rest at (x, y), the token in A, the child released at t = 0."""
        self.master.reset_at(x, y)
        self.slave.reset_at(x, y)
        self.field.reset()
        self.child.reset()
        self.k = 0
        self.t = 0.0
        self.f_therapist = self.f_master = self.f_slave = ZERO
        self.field.update_coil(x, y, 0.0)
        self._sense()

    def _sense(self) -> None:
        m = self.master
        self.f_child = self.child.interact(m.x, m.y, m.vx, m.vy, self.t)  # F_ch, (3)

    def brake(self) -> None:
        """Both robots held where they are (the E-stop's brakes); the sensed force again."""
        m, s = self.master, self.slave
        m.dq1 = m.dq2 = 0.0
        m.vx = m.vy = 0.0
        s.vx = s.vy = 0.0
        self.f_therapist = self.f_master = self.f_slave = ZERO
        self._sense()

    def apply(
        self,
        fm: tuple[float, float],
        fs: tuple[float, float],
        hand: tuple[float, float, float, float] | None,
        braked: bool,
    ) -> None:
        """One period under actuator forces ``fm`` (master) and ``fs`` (slave) with the
        therapist's hand (or none); ``braked``: held still, time runs on."""
        dt = self.dt
        m, s = self.master, self.slave
        if braked:
            self.brake()
        else:
            if hand is not None:
                hx, hy, hvx, hvy = hand
                ft = self.coupling.force(hx, hy, hvx, hvy, s.x, s.y, s.vx, s.vy)  # (4)
            else:
                ft = ZERO
            fc = self.f_child
            m.step(fm[0] + fc[0], fm[1] + fc[1], dt)  # (1) with F_ext,m = F_ch
            s.step(fs[0] + ft[0], fs[1] + ft[1], dt)  # (2) with F_ext,s = F_th
            self.field.step(dt)  # the token, when it lies loose on the table
            self.f_therapist, self.f_master, self.f_slave = ft, fm, fs
        self.k += 1
        self.t = t = self.k * dt
        if not braked:
            self.field.update_coil(s.x, s.y, t)
        self.f_child = self.child.interact(m.x, m.y, m.vx, m.vy, t)  # F_ch, (3) (as _sense)

    def token(self) -> TokenReading:
        """The token as the field knows it."""
        f = self.field
        return TokenReading(f.state, f.token_position, f.pick_time, f.drop_time)

    def state(
        self, guard: Guard, t_device: float, command_seq: int, watchdog: bool, clamped: bool
    ) -> State:
        """The measurement of this period."""
        m, s, f = self.master, self.slave, self.field
        if f._carried:  # (PlayField.token_position, without the property's call)
            xy = (s.x, s.y)
        else:
            p = f.token.position
            xy = (p.x, p.y)
        return State(  # positional: this runs every period
            self.k, self.t, t_device, guard.lifecycle, guard.fault, command_seq, watchdog,
            clamped, (m.q1, m.q2), (m.x, m.y), (m.vx, m.vy),
            None,  # the display arm's slave joints: from slave_xy on demand
            (s.x, s.y), (s.vx, s.vy), self.f_child, self.f_therapist, self.f_master,
            self.f_slave, TokenReading(f.state, xy, f.pick_time, f.drop_time),
        )  # fmt: skip


def token_in_b(scenario: Scenario, token: TokenReading | None) -> bool:
    """The token placed and within box B's walls (``PlayField.token_in_box_b``)."""
    if token is None or token.state is not TokenState.PLACED:
        return False
    return scenario.field.box_b.contains(*token.xy, margin=0.0)


def finite(values: tuple[float, ...]) -> bool:
    """All finite."""
    return all(map(math.isfinite, values))
