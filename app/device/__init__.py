"""The device boundary: the robots behind one interface (docs/devices.md).

``make_device(spec)`` builds a backend from a spec string: ``"sim"`` (the simulated robots in
this process, the default) or ``"emulator:HOST:PORT"`` (the emulator process over UDP).
"""

from __future__ import annotations

from app.config import DeviceConfig
from app.device.types import (  # noqa: F401 - the interface, imported from here
    Capabilities,
    Command,
    Device,
    DeviceFaultError,
    FaultCode,
    Lifecycle,
    RobotCapabilities,
    State,
    TokenReading,
)


class DeviceSpecError(ValueError):
    """A device spec that names no backend."""


def device_words(spec: str) -> str:
    """What ``spec`` drives, in a therapist's words (checked: raises :class:`DeviceSpecError`)."""
    kind, host, port = _parse(spec)
    return "the simulated robots" if kind == "sim" else f"the emulator at {host}:{port}"


def _parse(spec: str) -> tuple[str, str, str]:
    kind, _, rest = spec.strip().partition(":")
    if kind == "sim" and not rest:
        return kind, "", ""
    if kind == "emulator":
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise DeviceSpecError(
                f"device {spec!r}: an emulator is named emulator:HOST:PORT, e.g. "
                "emulator:127.0.0.1:47000 (PORT 1-65535)"
            )
        return kind, host, port
    raise DeviceSpecError(
        f"device {spec!r}: unknown; use 'sim' (the simulated robots) or emulator:HOST:PORT"
    )


def make_device(spec: str = "sim", config: DeviceConfig | None = None) -> Device:
    """The device ``spec`` names: ``sim`` or ``emulator:HOST:PORT``; raises
    :class:`DeviceSpecError` saying what is wrong."""
    kind, host, port = _parse(spec)
    if kind == "sim":
        from app.device.sim import SimDevice

        return SimDevice()
    from app.device.udp import UdpDevice

    return UdpDevice(host, int(port), config or DeviceConfig())
