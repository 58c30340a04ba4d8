"""The project's UDP protocol between the host and a device (docs/devices.md, byte by byte).

Every packet: a 20-byte header, a payload, a CRC-32 of everything before it; all little-endian.

    header  <2sBBHHId  magic b"RP", version, type, total length, run, seq, stamp [s]
    payload            by type (below)
    crc     <I         zlib.crc32 of header + payload

One COMMAND per period host -> device, one STATE per period device -> host; the lifecycle
requests (CONFIGURE ... CLOSE) are answered by a REPLY carrying the request's seq.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from enum import IntEnum

from app.device.types import Command, FaultCode, Lifecycle, State, TokenReading
from app.sim.field import TokenState

MAGIC = b"RP"
VERSION = 1
HEADER = struct.Struct("<2sBBHHId")  # 20 bytes
CRC = struct.Struct("<I")
COMMAND = struct.Struct("<B3x2d2d4d")  # flags, f_master, f_slave, hand (x, y, vx, vy)
STATE = struct.Struct("<BBBBid25d")  # lifecycle, fault, flags, token, command_seq, t, 25 values
REPLY = struct.Struct("<BB2xI")  # request type, ok, request seq; then UTF-8 JSON
RESET = struct.Struct("<2d")  # x, y [m]
MAX_PACKET = 65507  # the largest UDP payload over IPv4

# COMMAND flags
BRAKE, HAND = 0x01, 0x02
# STATE flags
WATCHDOG, CLAMPED, TOKEN, SLAVE_JOINTS = 0x01, 0x02, 0x04, 0x08

LIFECYCLE = (Lifecycle.INACTIVE, Lifecycle.ACTIVE, Lifecycle.FAULT)
TOKEN_STATES = (TokenState.READY, TokenState.CARRIED, TokenState.PLACED)


class Kind(IntEnum):
    """The packet types."""

    CONFIGURE = 1  # host -> device: UTF-8 JSON {"scenario": {...}, "watchdog_periods": n}
    ACTIVATE = 2
    DEACTIVATE = 3
    CLEAR_FAULT = 4
    RESET = 5  # payload RESET: a new run from (x, y)
    HALT = 6  # brake now (the emergency stop between periods)
    CLOSE = 7  # the host leaves: forces zero, inactive
    COMMAND = 8
    STATE = 16
    REPLY = 17


class PacketError(ValueError):
    """A packet that is not one of this protocol's (wrong magic, version, length or CRC)."""


def pack(kind: Kind, run: int, seq: int, stamp: float, payload: bytes = b"") -> bytes:
    """One packet."""
    length = HEADER.size + len(payload) + CRC.size
    if length > MAX_PACKET:
        raise PacketError(f"a {kind.name} packet of {length} bytes is larger than UDP allows")
    head = HEADER.pack(MAGIC, VERSION, kind, length, run & 0xFFFF, seq & 0xFFFFFFFF, stamp)
    body = head + payload
    return body + CRC.pack(zlib.crc32(body))


def unpack(data: bytes) -> tuple[Kind, int, int, float, bytes]:
    """(kind, run, seq, stamp, payload) of a packet; raises :class:`PacketError`."""
    if len(data) < HEADER.size + CRC.size:
        raise PacketError(f"{len(data)} bytes: shorter than a header and a CRC")
    magic, version, kind, length, run, seq, stamp = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError(f"magic {magic!r}: not this protocol's")
    if version != VERSION:
        raise PacketError(f"protocol version {version}: this program speaks {VERSION}")
    if length != len(data):
        raise PacketError(f"length field {length}, packet {len(data)} bytes")
    (crc,) = CRC.unpack_from(data, len(data) - CRC.size)
    if crc != zlib.crc32(data[: -CRC.size]):
        raise PacketError("CRC mismatch: the packet was damaged")
    try:
        kind = Kind(kind)
    except ValueError:
        raise PacketError(f"packet type {kind}: unknown") from None
    return kind, run, seq, stamp, data[HEADER.size : -CRC.size]


def pack_command(command: Command, run: int) -> bytes:
    """A COMMAND packet."""
    flags = (BRAKE if command.brake else 0) | (HAND if command.hand is not None else 0)
    hand = command.hand if command.hand is not None else (0.0, 0.0, 0.0, 0.0)
    payload = COMMAND.pack(flags, *command.f_master, *command.f_slave, *hand)
    return pack(Kind.COMMAND, run, command.seq, command.t_host, payload)


def unpack_command(seq: int, stamp: float, payload: bytes) -> Command:
    """The command of a COMMAND packet's payload."""
    if len(payload) != COMMAND.size:
        raise PacketError(f"COMMAND payload of {len(payload)} bytes, expected {COMMAND.size}")
    flags, fmx, fmy, fsx, fsy, hx, hy, hvx, hvy = COMMAND.unpack(payload)
    hand = (hx, hy, hvx, hvy) if flags & HAND else None
    return Command(seq, stamp, (fmx, fmy), (fsx, fsy), bool(flags & BRAKE), hand)


def _opt(v: float | None) -> float:
    return math.nan if v is None else v


def pack_state(state: State, run: int) -> bytes:
    """A STATE packet."""
    token = state.token
    joints = state.slave_joints
    flags = (
        (WATCHDOG if state.watchdog else 0)
        | (CLAMPED if state.clamped else 0)
        | (TOKEN if token is not None else 0)
        | (SLAVE_JOINTS if joints is not None else 0)
    )
    values = (
        *state.master_joints, *state.master_xy, *state.master_v,
        *(joints if joints is not None else (math.nan,) * 3),
        *state.slave_xy, *state.slave_v, *state.f_child, *state.f_therapist,
        *state.f_master_applied, *state.f_slave_applied,
        *(token.xy if token is not None else (math.nan, math.nan)),
        _opt(token.pick_time if token else None), _opt(token.drop_time if token else None),
    )  # fmt: skip
    payload = STATE.pack(
        LIFECYCLE.index(state.lifecycle),
        int(state.fault),
        flags,
        TOKEN_STATES.index(token.state) if token is not None else 0,
        state.command_seq,
        state.t,
        *values,
    )
    return pack(Kind.STATE, run, state.seq, state.t_device, payload)


def unpack_state(seq: int, stamp: float, payload: bytes, received: float) -> State:
    """The state of a STATE packet's payload, received at host time ``received``."""
    if len(payload) != STATE.size:
        raise PacketError(f"STATE payload of {len(payload)} bytes, expected {STATE.size}")
    life, fault, flags, tok, command_seq, t, *v = STATE.unpack(payload)
    if life >= len(LIFECYCLE) or tok >= len(TOKEN_STATES):
        raise PacketError(f"STATE lifecycle {life} or token state {tok}: unknown")
    try:
        fault = FaultCode(fault)
    except ValueError:
        fault = FaultCode.DEVICE
    token = None
    if flags & TOKEN:
        pick, drop = v[23], v[24]
        token = TokenReading(
            TOKEN_STATES[tok],
            (v[21], v[22]),
            None if math.isnan(pick) else pick,
            None if math.isnan(drop) else drop,
        )
    return State(
        seq=seq,
        t=t,
        t_device=stamp,
        lifecycle=LIFECYCLE[life],
        fault=fault,
        command_seq=command_seq,
        watchdog=bool(flags & WATCHDOG),
        clamped=bool(flags & CLAMPED),
        master_joints=(v[0], v[1]),
        master_xy=(v[2], v[3]),
        master_v=(v[4], v[5]),
        slave_joints=(v[6], v[7], v[8]) if flags & SLAVE_JOINTS else None,
        slave_xy=(v[9], v[10]),
        slave_v=(v[11], v[12]),
        f_child=(v[13], v[14]),
        f_therapist=(v[15], v[16]),
        f_master_applied=(v[17], v[18]),
        f_slave_applied=(v[19], v[20]),
        token=token,
        t_received=received,
    )


def pack_reply(request: Kind, seq: int, run: int, ok: bool, body: dict, stamp: float) -> bytes:
    """A REPLY to request ``seq``: ok or not, with a JSON body (capabilities, an error)."""
    payload = REPLY.pack(request, int(ok), seq) + json.dumps(body).encode()
    return pack(Kind.REPLY, run, seq, stamp, payload)


def unpack_reply(payload: bytes) -> tuple[Kind, int, bool, dict]:
    """(request type, request seq, ok, body) of a REPLY payload."""
    if len(payload) < REPLY.size:
        raise PacketError(f"REPLY payload of {len(payload)} bytes, shorter than {REPLY.size}")
    request, ok, seq = REPLY.unpack_from(payload)
    try:
        body = json.loads(payload[REPLY.size :].decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PacketError(f"REPLY body is not JSON: {e}") from None
    return Kind(request), seq, bool(ok), body
