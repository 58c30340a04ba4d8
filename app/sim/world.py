"""The 1 kHz world: master arm, slave, the play field (token in pymunk), spring child, therapist.

One :class:`World` runs one trial or run at a time in one of three modes:

- ``unassisted``: the child alone moves the master, whose actuators are off; the slave follows the
  master (unilateral, (30)). This is the baseline of Fig. 7.
- ``demonstration``: direct force reflection (Fig. 2). The slave PID-tracks the master; the
  therapist's hand pulls the slave through the coupling, and F_th is reflected to the master.
- ``assisted``: unilateral teleoperation (Fig. 5). An assistance controller turns the child's
  force into x_des (the T-N impedance); the master PID-tracks x_des, the slave tracks the master.

``step()`` advances one control period; ``run()`` steps until the trial ends and returns its
:class:`SimRun`. The world is deterministic: the same inputs give the same samples.

The world is the host side: the controllers, the safety layer, the trial logic and the record.
The robots, the child and the token are the plant behind a :class:`~app.device.types.Device`
(default: the simulated robots in this process, :class:`~app.device.sim.SimDevice`): one
command in, one state out per period (docs/devices.md).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np

from app.config import Scenario
from app.device.plant import token_in_b
from app.device.sim import SimDevice
from app.device.types import Command, Device, DeviceFaultError, FaultCode, State
from app.device.views import StateViews
from app.kinds import RecordingKind
from app.sim.field import TokenState
from app.sim.interfaces import (  # noqa: F401 - re-exported: import them from app.sim.world
    AssistController,
    HandSource,
    Latch,
    Pose,
    SimRun,
)
from app.sim.safety import MasterSafety
from app.sim.slave import phantom_joint_angles
from app.sim.teleop import CartesianPID
from app.sim.therapist import TherapistCoupling

Mode = RecordingKind  # the world runs in the mode of the recording it makes
U, D, A = RecordingKind.UNASSISTED, RecordingKind.DEMONSTRATION, RecordingKind.ASSISTED

COMMON = ("t", "mx", "my", "sx", "sy", "kx", "ky", "fcx", "fcy", "fmx", "fmy")
EXTRA: dict[RecordingKind, tuple[str, ...]] = {
    U: (),
    D: ("hx", "hy", "ftx", "fty"),
    A: ("tx", "ty", "dx", "dy", "ph"),
}


_PAIRS = {
    "master_xy": ("mx", "my"),
    "slave_xy": ("sx", "sy"),
    "token_xy": ("kx", "ky"),
    "f_child_xy": ("fcx", "fcy"),
    "f_master_xy": ("fmx", "fmy"),
    "handle_xy": ("hx", "hy"),
    "f_therapist_xy": ("ftx", "fty"),
    "target_xy": ("tx", "ty"),
    "x_des_xy": ("dx", "dy"),
}


class World:
    """The host side of the robots, advanced at the control rate: controllers, safety, trial
    logic, record. The plant is ``device`` (default: the simulated robots)."""

    def __init__(
        self, scenario: Scenario, latch: Latch | None = None, device: Device | None = None
    ) -> None:
        """``latch`` is the emergency stop shared with whoever may press it (any thread): once
        set, the world halts from its next step on (see :meth:`emergency_stop`); a device fault
        sets it (if it can be set). ``device`` is the plant (None: the simulated robots); the
        world configures and activates it."""
        self.scenario = scenario
        self.latch = latch
        self.dt = scenario.control.dt
        self.device: Device = SimDevice() if device is None else device
        self._views: StateViews | None = None
        ctl = scenario.control
        self.coupling = TherapistCoupling(scenario.therapist)  # F_th of an emulated hand, (4)
        self.safety = MasterSafety(scenario.safety, scenario.field)
        self.master_pid = CartesianPID(ctl.master_pid, scenario.safety.master_force_limit)
        self.slave_pid = CartesianPID(ctl.slave_pid, ctl.slave_force_limit)
        self.reflection = ctl.force_reflection
        self.mode: Mode = U
        self.hand_source: HandSource | None = None
        self.controller: AssistController | None = None
        self.fault: str | None = None
        # the command of every period, filled in place (a device copies what it keeps; the
        # device that sends it stamps t_host): no allocation, no clock read per period here
        self._command = Command(0, math.nan, (0.0, 0.0), (0.0, 0.0), False, None)
        self.device.configure(scenario)
        self.device.activate()
        self.reset()

    # --- the plant, seen from the host ------------------------------------------------------
    def _plant(self):
        plant = getattr(self.device, "plant", None)
        if plant is not None:
            return plant
        if self._views is None:
            self._views = StateViews(self.scenario)
        self._views.update(self.state)
        return self._views

    @property
    def master(self):
        """The master arm (the simulated one; for another device, a view of its last state)."""
        return self._plant().master

    @property
    def slave(self):
        """The slave robot (simulated, or a view of the device's last state)."""
        return self._plant().slave

    @property
    def field(self):
        """The play field and token (simulated, or a view of the device's last state)."""
        return self._plant().field

    # --- set-up -----------------------------------------------------------------------------
    def reset(
        self,
        mode: Mode = U,
        hand: HandSource | None = None,
        controller: AssistController | None = None,
        time_limit: float | None = None,
    ) -> None:
        """Child pulled to box A and released at t = 0, token in A, loops cleared. The run ends
        at ``time_limit`` (default: the scenario's ``trial.time_limit``)."""
        mode = RecordingKind(mode)
        if mode is D and hand is None:
            raise ValueError("a demonstration needs the therapist's hand")
        if mode is A and controller is None:
            raise ValueError("an assisted run needs an assistance controller")
        limit = self.scenario.trial.time_limit if time_limit is None else time_limit
        if not limit > 0.0:
            raise ValueError(f"time_limit must be a positive number of seconds, got {limit!r}")
        self.mode, self.hand_source, self.controller = mode, hand, controller
        ax, ay = self.scenario.field.box_a.center
        self.halted_at: float | None = None
        self.fault = None
        self._fault_code: FaultCode | None = None
        self._device_lost = False
        self.k = 0
        self.t = 0.0
        try:
            self.state: State = self.device.reset(ax, ay)
        except DeviceFaultError as e:
            if not hasattr(self, "state"):
                raise  # no state ever came: there is no world to show
            self._fault(e)  # the run is over before it starts, stopped == "fault"
        self.master_pid.reset()
        self.slave_pid.reset()
        if controller is not None:
            controller.reset(ax, ay)
        self.safety.reset(ax, ay)
        self.hand = (ax, ay, 0.0, 0.0)
        self.f_child = self.f_master = self.f_therapist = (0.0, 0.0)
        self.target = self.x_des = (ax, ay)
        self.placed_at: float | None = None
        self.time_limit = limit
        self._n_max = int(round(limit / self.dt))
        self._rows: list[float] = []
        self._columns = COMMON + EXTRA[mode]

    # --- the control period -----------------------------------------------------------------
    def step(self) -> None:
        """Advance one control period and record its sample."""
        if self.halted_at is None and self.latch is not None and self.latch.is_set():
            self.emergency_stop()  # the E-stop, pressed anywhere: effective from this step
        if self.halted_at is not None:
            self._step_halted()
            return
        dt, t, st = self.dt, self.t, self.state
        mx, my = st.master_xy
        mvx, mvy = st.master_v
        sx, sy = st.slave_xy
        svx, svy = st.slave_v
        kx, ky = _token_xy(st)
        fcx, fcy = st.f_child  # F_ch on the master, (3), as the device senses it
        # Slave tracks the master in every mode: x_des,s = x_m (30)
        fsx, fsy = self.slave_pid.command(mx - sx, my - sy, mvx - svx, mvy - svy, dt)
        mode, touch = self.mode, None  # touch: the hand the device couples to the slave
        if mode is D:
            source = self.hand_source
            hx, hy, hvx, hvy = hand = source.hand(t, sx, sy, dt)
            if getattr(source, "holding", True):
                touch = hand
                # the emulated hand's force on the slave, (4): the device couples the same hand
                ftx, fty = self.coupling.force(hx, hy, hvx, hvy, sx, sy, svx, svy)
            else:  # a dragged hand that let go (its tab vanished): it touches nothing, F_th = 0
                ftx = fty = 0.0
            fmx, fmy = self.reflection * ftx, self.reflection * fty  # DFR, Fig. 2
            fmx, fmy = self.safety.limit_force(fmx, fmy, mx, my, mvx, mvy)
            self._rows.extend((t, mx, my, sx, sy, kx, ky, fcx, fcy, fmx, fmy, hx, hy, ftx, fty))
            self.hand, self.f_therapist = hand, (ftx, fty)
        elif mode is A:
            ctl = self.controller
            dx, dy, dvx, dvy, tx, ty = ctl.step(self.k, fcx, fcy, mx, my)
            dx, dy, dvx, dvy = self.safety.limit_target(dx, dy, dvx, dvy, dt)
            fmx, fmy = self.master_pid.command(dx - mx, dy - my, dvx - mvx, dvy - mvy, dt)
            fmx, fmy = self.safety.limit_force(fmx, fmy, mx, my, mvx, mvy)
            self._rows.extend(
                (t, mx, my, sx, sy, kx, ky, fcx, fcy, fmx, fmy, tx, ty, dx, dy, ctl.phase)
            )
            self.target, self.x_des = (tx, ty), (dx, dy)
        else:
            fmx = fmy = 0.0
            self._rows.extend((t, mx, my, sx, sy, kx, ky, fcx, fcy, fmx, fmy))
        self.f_child, self.f_master = (fcx, fcy), (fmx, fmy)
        command = self._command
        command.seq, command.f_master, command.f_slave = self.k, (fmx, fmy), (fsx, fsy)
        command.brake, command.hand = False, touch
        self.k += 1
        self.t = self.k * dt
        try:  # (1), (2) and the token over this period, in the device
            self.state = self.device.exchange(command)
        except DeviceFaultError as e:
            self._fault(e)
            return
        token = self.state.token
        if self.placed_at is None and token is not None and token.state is TokenState.PLACED:
            self.placed_at = self.t

    # --- emergency stop and faults ----------------------------------------------------------
    def emergency_stop(self) -> None:
        """Halt both robots: from the next control step on (at the latest) the actuators
        command nothing and the brakes hold both robots where they are, whatever the child or
        the therapist does. The run then ends (``stopped == "estop"``). Called by the thread that
        steps the world; other threads set the world's ``latch`` instead."""
        if self.halted_at is None:
            self.halted_at = self.t
        with contextlib.suppress(DeviceFaultError):  # a dead link: the device's watchdog acts
            self.state = self.device.halt()

    def _fault(self, error: DeviceFaultError) -> None:
        """The device faulted (or the host's watchdog found it silent): the E-stop latch is
        set, the robots halted, and the run ends as ``stopped == "fault"``."""
        if self.halted_at is None:
            self.fault, self._fault_code = error.reason, error.code
        set_latch = getattr(self.latch, "set", None)
        if callable(set_latch):
            set_latch()
        self.emergency_stop()

    @property
    def fault_code(self) -> FaultCode | None:
        """Why the run ended in fault (None: it did not)."""
        return self._fault_code if self.fault is not None else None

    def _step_halted(self) -> None:
        """One control period with the robots braked: no command, no motion, sample recorded."""
        st = self.state
        mx, my = st.master_xy
        sx, sy = st.slave_xy
        kx, ky = _token_xy(st)
        fcx, fcy = st.f_child  # felt by the braked handle
        row = [self.t, mx, my, sx, sy, kx, ky, fcx, fcy, 0.0, 0.0]
        if self.mode is D:
            row += [*self.hand[:2], 0.0, 0.0]
            self.f_therapist = (0.0, 0.0)
        elif self.mode is A:
            row += [*self.target, mx, my, self.controller.phase]
            self.x_des = (mx, my)
        self._rows.extend(row)
        self.f_child, self.f_master = (fcx, fcy), (0.0, 0.0)
        command = self._command
        command.seq, command.f_master, command.f_slave = self.k, (0.0, 0.0), (0.0, 0.0)
        command.brake, command.hand = True, None
        self.k += 1
        self.t = self.k * self.dt
        if self.fault is None and not self._device_lost:  # braked periods go on
            try:
                self.state = self.device.exchange(command)
            except DeviceFaultError:  # after the E-stop: it stays the cause; the link is let be
                self._device_lost = True

    @property
    def halted(self) -> bool:
        """The emergency stop was pressed (or the device faulted) in this run."""
        return self.halted_at is not None

    def pose(self) -> Pose:
        """The current state for drawing both robots, the token and the forces."""
        st = self.state
        q1, q2 = st.master_joints
        l1 = self.scenario.master.link_lengths[0]
        bx, by = self.scenario.master.base
        token = st.token
        slave_joints = st.slave_joints or phantom_joint_angles(self.scenario.slave, *st.slave_xy)
        return Pose(
            t=self.t,
            mode=self.mode,
            master_joints=(q1, q2),
            master_elbow=(bx + l1 * math.cos(q1), by + l1 * math.sin(q1)),  # PlanarArm's
            handle=st.master_xy,
            slave_joints=slave_joints,
            slave=st.slave_xy,
            token=_token_xy(st),
            token_state=token.state if token is not None else TokenState.READY,
            hand=self.hand[:2],
            target=self.target,
            heading=self.controller.heading if self.controller is not None else 0.0,
            x_des=self.x_des,
            f_child=self.f_child,
            f_therapist=self.f_therapist,
            f_master=self.f_master,
        )

    # --- trial logic ------------------------------------------------------------------------
    def _ready_to_stop(self) -> bool:
        if self.placed_at is None:
            return False
        trial = self.scenario.trial
        if self.mode is D:
            settle_from = max(self.placed_at, self.hand_source.finished_at)
        elif self.mode is A:
            settle_from = max(self.placed_at, self.controller.duration)
        else:
            settle_from = self.placed_at
        return self.t >= settle_from + trial.hold_time

    @property
    def done(self) -> bool:
        """True once the token is placed and settled, at the time limit, or after an E-stop or
        a device fault."""
        return self.halted_at is not None or self.k >= self._n_max or self._ready_to_stop()

    def run(self) -> SimRun:
        """Step until done, then return the record."""
        step, n_max = self.step, self._n_max
        while self.k < n_max and self.halted_at is None:
            step()
            if self.placed_at is not None and self._ready_to_stop():
                break
        return self.record()

    @property
    def n_samples(self) -> int:
        """Samples recorded so far in this trial or run."""
        return self.k

    def samples(self, start: int = 0) -> dict[str, np.ndarray]:
        """Signals from sample ``start`` on (e.g. for live traces), by their session names.

        Safe to call from another thread while the world steps: whole samples only.
        """
        cols = self._columns
        width = len(cols)
        end = len(self._rows) // width * width
        data = np.array(self._rows[start * width : end], dtype=float).reshape(-1, width)
        col = {name: data[:, i] for i, name in enumerate(cols)}
        signals = {"t": col["t"]}
        for name, (a, b) in _PAIRS.items():
            if a in col:
                signals[name] = np.column_stack([col[a], col[b]])
        if "ph" in col:  # assisted runs: the model time of the target (the phase)
            signals["phase"] = col["ph"]
        return signals

    def record(self) -> SimRun:
        """The samples so far as a :class:`SimRun`."""
        signals = self.samples()
        token = self.state.token
        if self.fault is not None:
            stopped = "fault"
        else:
            stopped = "placed" if self._ready_to_stop() else "time_limit"
            stopped = "estop" if self.halted else stopped
        return SimRun(
            mode=self.mode,
            dt=self.dt,
            signals=signals,
            pick_time=token.pick_time if token is not None else None,
            drop_time=token.drop_time if token is not None else None,
            token_in_b=token_in_b(self.scenario, token),
            stopped=stopped,
            fault=self.fault,
        )


def _token_xy(state: State) -> tuple[float, float]:
    """The token's centre, or NaN where the device knows no token."""
    return state.token.xy if state.token is not None else (math.nan, math.nan)
