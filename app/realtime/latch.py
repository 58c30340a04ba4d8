"""The E-stop latch shared with the loop's process: one byte of shared memory.

``World.step`` asks it at every control period, so it must be cheap: a ``multiprocessing``
event takes a semaphore for each ``is_set`` (~8 µs measured on the loaded 2-core VM, more than
a whole world step), this reads a byte (~0.8 µs, the call's own cost). Setting and clearing
write the byte; an aligned one-byte store is atomic, and a latch needs no more (set and clear
are idempotent, and whoever steps the world reads it at its next step).
"""

from __future__ import annotations

import ctypes
import multiprocessing


class SharedLatch:
    """``set`` / ``clear`` / ``is_set``, as a ``threading.Event``, across processes (pass it to
    a process at its start: it is pickled as its shared block)."""

    def __init__(self) -> None:
        self._flag = multiprocessing.get_context("spawn").RawValue(ctypes.c_bool, False)

    def set(self) -> None:
        self._flag.value = True

    def clear(self) -> None:
        self._flag.value = False

    def is_set(self) -> bool:
        return self._flag.value
