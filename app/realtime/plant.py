"""What the loop's process steps: one factory, so that another plant can be plugged in.

:func:`make_world` is the only place the process builds its world: the host side of the robots
(:class:`~app.sim.world.World`) over the simulated robots in this process. A device
(:func:`app.device.make_device`: the emulator, an adapter of a real robot) is given to the world
as ``World(scenario, latch, device)`` by a factory with the same signature.
"""

from __future__ import annotations

from collections.abc import Callable

from app.config import Scenario
from app.sim.world import Latch, World

WorldFactory = Callable[[Scenario, Latch], World]


def make_world(scenario: Scenario, latch: Latch) -> World:
    """The simulated robots (the default plant) for ``scenario``, halted by ``latch``."""
    return World(scenario, latch)
