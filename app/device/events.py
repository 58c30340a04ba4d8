"""A device fault as the session remembers it (a ``device_fault`` event)."""

from __future__ import annotations

from app.session import SessionEvent, now_iso
from app.sim.world import World


def fault_event(world: World) -> SessionEvent:
    """The event of the run ``world`` ended by a device fault: when, in which run, where the
    robots were last seen, and why (what to check), for the session's events."""
    if world.fault is None:
        raise ValueError("the world's run did not end in a device fault")
    st = world.state
    return SessionEvent(
        time=now_iso(),
        kind="device_fault",
        during=world.mode,
        sim_time=world.halted_at,
        master_xy=st.master_xy,
        slave_xy=st.slave_xy,
        detail=f"the {world.mode} was ended by a device fault and not stored: {world.fault}"[:500],
    )
