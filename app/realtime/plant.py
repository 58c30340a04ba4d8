"""What the loop's process steps: one factory, so that another plant can be plugged in.

:func:`make_world` is the only place the process builds its world: the host side of the robots
(:class:`~app.sim.world.World`) over the simulated robots in this process. A device
(:func:`app.device.make_device`: the emulator, an adapter of a real robot) is given to the world
as ``World(scenario, latch, device)`` by a factory with the same signature.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from app.config import Scenario
from app.sim.world import Latch, World

WorldFactory = Callable[[Scenario, Latch], World]


def make_world(scenario: Scenario, latch: Latch) -> World:
    """The simulated robots (the default plant) for ``scenario``, halted by ``latch``."""
    return World(scenario, latch)


def world_on(spec: str, scenario: Scenario, latch: Latch) -> World:
    """The host side over the device ``spec`` names (:func:`app.device.make_device`)."""
    from app.device import make_device

    device = make_device(spec)
    try:
        return World(scenario, latch, device=device)
    except BaseException:  # not connected (nothing answers there): its socket is let go
        device.close()
        raise


def world_factory(spec: str = "sim") -> WorldFactory:
    """The factory of the process's world for the device ``spec`` (picklable: the process is
    spawned); ``sim`` is :func:`make_world`. A bad spec raises ``DeviceSpecError`` here."""
    from app.device import device_words

    device_words(spec)  # checked before any process starts
    return make_world if spec.strip() == "sim" else functools.partial(world_on, spec.strip())
