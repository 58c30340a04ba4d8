"""A raw websocket client of a viser server, for tests and benchmarks (viser's private API).

Server -> client: one binary message per 1/60 s window, ``[u64 msgpack length][u64 zstd length]
[zstd(msgpack {"messages": [...]})][binary buffers]``. Client -> server: one bare msgpack dict
per websocket message, ``{"type": <class name in viser._messages>, ...}`` (no header, no zstd).
A client counts (and its GUI events reach the console's callbacks) only after its first
``ViewerCameraMessage``.
"""

from __future__ import annotations

import struct
import threading
import time

import msgspec
import viser
import zstandard
from viser import _messages as vm
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect as ws_connect
from websockets.typing import Subprotocol

CAMERA = vm.ViewerCameraMessage(
    wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -0.6, 0.8), fov=1.0, near=0.01, far=100.0,
    image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0),
).as_serializable_dict()  # fmt: skip


class RawClient:
    """Decodes every message the server sends into ``received``; ``frames`` keeps, per websocket
    message, its arrival time and its messages."""

    def __init__(self, url: str, camera: bool = True, open_timeout: float = 5.0, **options) -> None:
        self.ws = ws_connect(  # the console's URL, with its secret (console.url)
            url.replace("http://", "ws://", 1).replace("https://", "wss://", 1),
            subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
            max_size=None, open_timeout=open_timeout, close_timeout=1, **options,
        )  # fmt: skip
        self.received: list[dict] = []
        self.frames: list[tuple[float, list[dict]]] = []
        self.error: Exception | None = None
        self.closed = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        if camera:
            self.send(CAMERA)

    def _read(self) -> None:
        try:
            for frame in self.ws:
                raw_len, z_len = struct.unpack_from("<QQ", frame)
                inner = zstandard.ZstdDecompressor().decompress(
                    frame[16 : 16 + z_len], max_output_size=raw_len
                )
                messages = msgspec.msgpack.decode(inner)["messages"]
                self.frames.append((time.perf_counter(), messages))
                self.received.extend(messages)
        except ConnectionClosed:
            pass
        except Exception as e:  # a frame this client cannot decode: the caller fails on it
            self.error = e
        finally:
            self.closed.set()

    def send(self, message: dict | bytes | str) -> None:
        self.ws.send(
            message if isinstance(message, bytes | str) else msgspec.msgpack.encode(message)
        )

    def close(self) -> None:
        self.ws.close()


def wait_until(predicate, timeout: float = 5.0, step: float = 0.01) -> bool:
    """Poll ``predicate`` until it holds or ``timeout`` seconds pass; returns whether it held."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())
