"""A run that ended halted (the E-stop) or in a device fault: not stored as a trial or run; the
session's event is, and for a fault every tab is told what to check."""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.accounts import LOCAL
from app.sim.world import SimRun

if TYPE_CHECKING:
    from app.console.app import Console


def store_estop(console: Console, record: SimRun) -> None:
    """(Owner.) A run halted by the E-stop: the stop's event, with where both robots were held."""
    halted, fields = 0.0, {}
    if len(record.t):  # where both robots were held
        halted = float(record.t[-1])
        fields = {name: tuple(map(float, record.signals[name][-1]))
                  for name in ("master_xy", "slave_xy")}  # fmt: skip
    console.state.record_stop(
        during=record.mode, sim_time=halted,
        detail=f"the {record.mode.noun} was halted at {halted:.2f} s and not stored", **fields,
    )  # fmt: skip


def store_fault(console: Console, record: SimRun) -> None:
    """(Owner.) A run ended by a device fault (the link went silent, the device refused): a
    ``device_fault`` event with why, and a notice of what to check."""
    halted = float(record.t[-1]) if len(record.t) else 0.0
    why = record.fault or "the device reported a fault"
    detail = f"the {record.mode.noun} was ended by a device fault and not stored: {why}"
    console.state.record_event(
        "device_fault", by=LOCAL, during=record.mode, sim_time=halted, detail=detail[:500]
    )
    console.notify(
        "Device fault: both robots held",
        f"{why}. Check the device's cable, power and link, then release the emergency stop "
        "to run again.", "error",
    )  # fmt: skip
