"""What the loop's process steps: one factory, so that another plant can be plugged in.

:func:`make_world` is the only place the process builds its plant; a device layer (a real
robot, an emulator) replaces it by a function with the same signature that returns an object
with the :class:`~app.sim.world.World` API (step, pose, samples, record, emergency_stop, reset,
done, t, k, dt).
"""

from __future__ import annotations

from collections.abc import Callable

from app.config import Scenario
from app.sim.world import Latch, World

WorldFactory = Callable[[Scenario, Latch], World]


def make_world(scenario: Scenario, latch: Latch) -> World:
    """The simulated robots (the default plant) for ``scenario``, halted by ``latch``."""
    return World(scenario, latch)


class LetGoCoupling:
    """The therapist's coupling, with no force while the dragged hand has let go (its tab
    vanished): the slave is then free of the hand, ``F_th = 0`` in (4), until the next drag."""

    def __init__(self, coupling, hand) -> None:
        self.coupling, self.hand = coupling, hand

    def force(self, *args: float) -> tuple[float, float]:
        """F_th on the slave [N] (zero while let go)."""
        if not self.hand.holding:
            return 0.0, 0.0
        return self.coupling.force(*args)
