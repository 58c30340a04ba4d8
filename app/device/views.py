"""Views of a device's last state shaped like the simulated robots (``World.master``,
``World.slave``, ``World.field``) for code that reads positions from them; for another backend
than the in-process simulation."""

from __future__ import annotations

from app.config import Scenario
from app.device.plant import token_in_b
from app.device.types import State
from app.sim.field import TokenState
from app.sim.master import PlanarArm
from app.sim.slave import SlaveRobot


class FieldView:
    """The token as the device last reported it."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.state = TokenState.READY
        self.token_position = scenario.field.box_a.center
        self.pick_time: float | None = None
        self.drop_time: float | None = None
        self.release_speed: float | None = None
        self._reading = None

    def token_in_box_b(self) -> bool:
        """True if the reported token lies within box B's walls."""
        return token_in_b(self.scenario, self._reading)


class StateViews:
    """A master arm, a slave and a field set from each state (read only by intent)."""

    def __init__(self, scenario: Scenario) -> None:
        self.master = PlanarArm(scenario.master)
        self.slave = SlaveRobot(scenario.slave)
        self.field = FieldView(scenario)

    def update(self, state: State) -> None:
        """Take the positions, velocities and token of ``state``."""
        m, s = self.master, self.slave
        m.q1, m.q2 = state.master_joints
        m.x, m.y = state.master_xy
        m.vx, m.vy = state.master_v
        s.x, s.y = state.slave_xy
        s.vx, s.vy = state.slave_v
        token, f = state.token, self.field
        f._reading = token
        if token is not None:
            f.state, f.token_position = token.state, token.xy
            f.pick_time, f.drop_time = token.pick_time, token.drop_time
