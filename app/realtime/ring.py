"""A ring of samples in shared memory: the loop's process writes, the console reads.

The block is a header of ``HEADER`` int64 words (the count of rows written so far first) and
``capacity`` rows of ``width`` float64. Row ``i`` lives at ``i % capacity``. The writer fills the
rows, then raises the count (one aligned 8-byte store: a reader that reads the count first never
sees a row half written on x86-64, whose stores are not reordered with one another). A reader
asks for rows from ``start`` up to the count; rows already written over are refused.

The console sizes a run's ring to hold the whole run (its time limit at the control rate), so
the run's record is read from it as well as the live plots; the columns are the world's signals
by their session names (``World.samples``), each one or two wide.
"""

from __future__ import annotations

from multiprocessing import shared_memory

import numpy as np

HEADER = 8  # int64 words before the rows: count, width, capacity, reserved
COUNT, WIDTH, CAPACITY = 0, 1, 2

Columns = tuple[tuple[str, int], ...]  # (signal name, its width: 1 or 2), in row order


def columns_of(signals: dict[str, np.ndarray]) -> Columns:
    """The ring's columns for signals as ``World.samples`` gives them."""
    return tuple((name, 1 if a.ndim == 1 else a.shape[1]) for name, a in signals.items())


class SampleRing:
    """One run's samples in a shared block (create it with :meth:`create`, or :meth:`attach`)."""

    def __init__(self, shm: shared_memory.SharedMemory, owner: bool) -> None:
        self.shm = shm
        self.owner = owner
        self._header = np.ndarray((HEADER,), dtype=np.int64, buffer=shm.buf)
        self.width = int(self._header[WIDTH])
        self.capacity = int(self._header[CAPACITY])
        self._rows = np.ndarray(
            (self.capacity, self.width), dtype=np.float64, buffer=shm.buf, offset=HEADER * 8
        )

    @classmethod
    def create(cls, capacity: int, width: int) -> SampleRing:
        """A new, empty ring (its creator unlinks it: :meth:`close`)."""
        if capacity < 1 or width < 1:
            raise ValueError(f"a ring needs rows and columns, got {capacity} x {width}")
        shm = shared_memory.SharedMemory(create=True, size=8 * (HEADER + capacity * width))
        header = np.ndarray((HEADER,), dtype=np.int64, buffer=shm.buf)
        header[:] = 0
        header[WIDTH], header[CAPACITY] = width, capacity
        del header
        return cls(shm, owner=True)

    @classmethod
    def attach(cls, name: str) -> SampleRing:
        """The ring another process created (a process spawned by the creator shares its
        resource tracker: the block is registered once, and removed by its creator)."""
        return cls(shared_memory.SharedMemory(name=name), owner=False)

    @property
    def name(self) -> str:
        return self.shm.name

    @property
    def count(self) -> int:
        """Rows written so far."""
        return int(self._header[COUNT])

    def write(self, columns: Columns, signals: dict[str, np.ndarray]) -> None:
        """(Writer.) Append the rows of ``signals`` (as ``World.samples`` gives them)."""
        n = len(signals["t"])
        if n == 0:
            return
        block = np.empty((n, self.width))
        at = 0
        for name, w in columns:
            block[:, at : at + w] = signals[name].reshape(n, w)
            at += w
        start = self.count
        index = (start + np.arange(n)) % self.capacity
        self._rows[index] = block
        self._header[COUNT] = start + n  # published: the rows are in place

    def read(
        self, columns: Columns, start: int = 0, end: int | None = None
    ) -> dict[str, np.ndarray]:
        """(Reader.) Rows ``start`` to ``end`` (default: all written) as signals by name."""
        count = self.count
        end = count if end is None else min(end, count)
        if start < count - self.capacity:
            raise ValueError(
                f"rows from {start} on were written over (the ring holds {self.capacity})"
            )
        start = min(start, end)
        block = self._rows[(np.arange(start, end)) % self.capacity]
        out: dict[str, np.ndarray] = {}
        at = 0
        for name, w in columns:
            part = block[:, at : at + w]
            out[name] = part[:, 0].copy() if w == 1 else part.copy()
            at += w
        return out

    def close(self) -> None:
        """Detach (and, for its creator, remove the block)."""
        del self._rows, self._header
        self.shm.close()
        if self.owner:
            self.shm.unlink()
