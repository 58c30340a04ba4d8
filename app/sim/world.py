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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from app.config import Scenario
from app.kinds import RecordingKind
from app.sim.active_child import make_child
from app.sim.field import PlayField, TokenState
from app.sim.master import PlanarArm
from app.sim.safety import MasterSafety
from app.sim.slave import SlaveRobot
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


class Latch(Protocol):
    """The emergency stop's latch (a :class:`threading.Event` is one)."""

    def is_set(self) -> bool: ...


class HandSource(Protocol):
    """Where the therapist's hand is: a script, or the browser drag."""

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
    stopped: Literal["placed", "time_limit", "estop"]

    @property
    def t(self) -> np.ndarray:
        """Sample times [s]."""
        return self.signals["t"]

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.signals["t"][-1])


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
    """Everything that moves, advanced at the control rate."""

    def __init__(self, scenario: Scenario, latch: Latch | None = None) -> None:
        """``latch`` is the emergency stop shared with whoever may press it (any thread): once
        set, the world halts from its next step on (see :meth:`emergency_stop`)."""
        self.scenario = scenario
        self.latch = latch
        self.dt = scenario.control.dt
        self.master = PlanarArm(scenario.master)
        self.slave = SlaveRobot(scenario.slave)
        self.field = PlayField(scenario.field, self.slave)
        self.child = make_child(scenario.child, scenario.field)
        self.coupling = TherapistCoupling(scenario.therapist)
        ctl = scenario.control
        self.safety = MasterSafety(scenario.safety, scenario.field)
        self.master_pid = CartesianPID(ctl.master_pid, scenario.safety.master_force_limit)
        self.slave_pid = CartesianPID(ctl.slave_pid, ctl.slave_force_limit)
        self.reflection = ctl.force_reflection
        self.mode: Mode = U
        self.hand_source: HandSource | None = None
        self.controller: AssistController | None = None
        self.reset()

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
        self.mode, self.hand_source, self.controller = mode, hand, controller
        ax, ay = self.scenario.field.box_a.center
        self.master.reset_at(ax, ay)
        self.slave.reset_at(ax, ay)
        self.field.reset()
        self.child.reset()
        self.master_pid.reset()
        self.slave_pid.reset()
        if controller is not None:
            controller.reset(ax, ay)
        self.safety.reset(ax, ay)
        self.halted_at: float | None = None
        self.k = 0
        self.t = 0.0
        self.hand = (ax, ay, 0.0, 0.0)
        self.f_child = self.f_master = self.f_therapist = (0.0, 0.0)
        self.target = self.x_des = (ax, ay)
        self.placed_at: float | None = None
        limit = self.scenario.trial.time_limit if time_limit is None else time_limit
        if not limit > 0.0:
            raise ValueError(f"time_limit must be a positive number of seconds, got {limit!r}")
        self.time_limit = limit
        self._n_max = int(round(limit / self.dt))
        self._rows: list[float] = []
        self._columns = COMMON + EXTRA[mode]
        self.field.update_coil(ax, ay, 0.0)

    # --- the control period -----------------------------------------------------------------
    def step(self) -> None:
        """Advance one control period and record its sample."""
        if self.halted_at is None and self.latch is not None and self.latch.is_set():
            self.emergency_stop()  # the E-stop, pressed anywhere: effective from this step
        if self.halted_at is not None:
            self._step_halted()
            return
        dt, t = self.dt, self.t
        m, s = self.master, self.slave
        mx, my, mvx, mvy = m.x, m.y, m.vx, m.vy
        sx, sy, svx, svy = s.x, s.y, s.vx, s.vy
        kx, ky = self.field.token_position
        fcx, fcy = self.child.interact(mx, my, mvx, mvy, t)  # F_ch on the master, (3)
        # Slave tracks the master in every mode: x_des,s = x_m (30)
        fsx, fsy = self.slave_pid.command(mx - sx, my - sy, mvx - svx, mvy - svy, dt)
        mode = self.mode
        if mode is D:
            hx, hy, hvx, hvy = self.hand_source.hand(t, sx, sy, dt)
            ftx, fty = self.coupling.force(hx, hy, hvx, hvy, sx, sy, svx, svy)
            fmx, fmy = self.reflection * ftx, self.reflection * fty  # DFR, Fig. 2
            fmx, fmy = self.safety.limit_force(fmx, fmy, mx, my, mvx, mvy)
            fsx, fsy = fsx + ftx, fsy + fty  # F_ext,s = F_th (physical sign), (4)
            self._rows.extend((t, mx, my, sx, sy, kx, ky, fcx, fcy, fmx, fmy, hx, hy, ftx, fty))
            self.hand, self.f_therapist = (hx, hy, hvx, hvy), (ftx, fty)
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
        m.step(fmx + fcx, fmy + fcy, dt)  # (1) with F_ext,m = F_ch
        s.step(fsx, fsy, dt)  # (2)
        self.field.step(dt)  # the token, when it lies loose on the table
        self.k += 1
        self.t = self.k * dt
        self.field.update_coil(s.x, s.y, self.t)
        if self.placed_at is None and self.field.state is TokenState.PLACED:
            self.placed_at = self.t

    # --- emergency stop ---------------------------------------------------------------------
    def emergency_stop(self) -> None:
        """Halt both robots: from the next control step on (at the latest) the actuators
        command nothing and the brakes hold both robots where they are, whatever the child or
        the therapist does. The run then ends (``stopped == "estop"``). Called by the thread that
        steps the world; other threads set the world's ``latch`` instead."""
        if self.halted_at is None:
            self.halted_at = self.t
        self._brake()

    def _brake(self) -> None:
        m, s = self.master, self.slave
        m.dq1 = m.dq2 = 0.0
        m.vx = m.vy = 0.0
        s.vx = s.vy = 0.0

    def _step_halted(self) -> None:
        """One control period with the robots braked: no command, no motion, sample recorded."""
        self._brake()
        m, s = self.master, self.slave
        mx, my, sx, sy = m.x, m.y, s.x, s.y
        kx, ky = self.field.token_position
        fcx, fcy = self.child.interact(mx, my, 0.0, 0.0, self.t)  # felt by the braked handle
        row = [self.t, mx, my, sx, sy, kx, ky, fcx, fcy, 0.0, 0.0]
        if self.mode is D:
            row += [*self.hand[:2], 0.0, 0.0]
            self.f_therapist = (0.0, 0.0)
        elif self.mode is A:
            row += [*self.target, mx, my, self.controller.phase]
            self.x_des = (mx, my)
        self._rows.extend(row)
        self.f_child, self.f_master = (fcx, fcy), (0.0, 0.0)
        self.k += 1
        self.t = self.k * self.dt

    @property
    def halted(self) -> bool:
        """The emergency stop was pressed in this run."""
        return self.halted_at is not None

    def pose(self) -> Pose:
        """The current state for drawing both robots, the token and the forces."""
        sx, sy = self.slave.position
        return Pose(
            t=self.t,
            mode=self.mode,
            master_joints=(self.master.q1, self.master.q2),
            master_elbow=self.master.elbow_position(),
            handle=(self.master.x, self.master.y),
            slave_joints=self.slave.joint_angles(),
            slave=(sx, sy),
            token=self.field.token_position,
            token_state=self.field.state,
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
        """True once the token is placed and settled, at the time limit, or after an E-stop."""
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
        placed = self.field.state is TokenState.PLACED and self.field.token_in_box_b()
        return SimRun(
            mode=self.mode,
            dt=self.dt,
            signals=signals,
            pick_time=self.field.pick_time,
            drop_time=self.field.drop_time,
            token_in_b=placed,
            stopped="estop" if self.halted else "placed" if self._ready_to_stop() else "time_limit",
        )
