"""A TCP proxy that behaves like a slow, lossy network path, for tests of remote sessions.

Each direction of each connection is delayed ``one_way_s`` (half the round trip). Loss over TCP
is not missing data but late data: the receiver's kernel holds back everything after a lost
segment until its retransmission arrives (head-of-line blocking). So each chunk read is cut in
segments of ``mss`` bytes, each lost with probability ``loss`` (and its retransmission too,
with the same probability, the timer doubling each time, as RFC 6298 says); a chunk with a lost
segment is delivered later by its retransmission delay, and no chunk of that direction is
delivered before the ones sent before it. A lost segment with three more behind it is resent
after a round trip (fast retransmit, RFC 5681: bulk data such as the page itself); one without
(a drag's small messages) after ``rto_s`` = 0.3 s, Linux's retransmission timeout for a 100 ms
round trip (smoothed RTT + its 200 ms minimum variance term).
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import threading
from dataclasses import dataclass, field


@dataclass
class Stats:
    """What the proxy did: bytes carried, segments and the ones lost, the longest hold [s]."""

    bytes: int = 0
    segments: int = 0
    lost: int = 0
    longest_s: float = 0.0
    connections: int = 0
    held: list[float] = field(default_factory=list)


class LossyProxy:
    """Listens on ``listen`` (host, port) and forwards to ``target`` (host, port) in a thread."""

    def __init__(
        self,
        listen: tuple[str, int],
        target: tuple[str, int],
        one_way_s: float = 0.05,
        loss: float = 0.05,
        rto_s: float = 0.3,
        mss: int = 1448,
        seed: int = 0,
    ) -> None:
        self.listen, self.target = listen, target
        self.one_way_s, self.loss, self.rto_s, self.mss = one_way_s, loss, rto_s, mss
        self.random = random.Random(seed)
        self.stats = Stats()
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._server: asyncio.Server | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> LossyProxy:
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            raise self._error
        return self

    def __exit__(self, *_exc) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(10)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(
                asyncio.start_server(self._connected, *self.listen)
            )
        except BaseException as e:
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        self._loop.run_forever()
        self._server.close()
        for task in asyncio.all_tasks(self._loop):
            task.cancel()
        with contextlib.suppress(Exception):
            self._loop.run_until_complete(asyncio.sleep(0))
        self._loop.close()

    def _extra_delay(self, size: int) -> float:
        """The retransmission delay of a chunk of ``size`` bytes [s] (0: none of it lost). A
        segment followed by three more is resent after one round trip (fast retransmit: their
        duplicate acknowledgements tell the sender), else after the timeout; a resent segment
        lost again waits for the timeout, doubled each time."""
        n = max(1, -(-size // self.mss))
        extra = 0.0
        for i in range(n):
            self.stats.segments += 1
            timer = 2 * self.one_way_s if n - 1 - i >= 3 else self.rto_s
            lost = 0.0
            while self.random.random() < self.loss:
                self.stats.lost += 1
                lost += timer
                timer = self.rto_s if lost == timer else 2 * timer
            extra = max(extra, lost)
        return extra

    async def _connected(self, reader, writer) -> None:
        self.stats.connections += 1
        try:
            up_reader, up_writer = await asyncio.open_connection(*self.target)
        except OSError:
            writer.close()
            return
        await asyncio.gather(
            self._pump(reader, up_writer), self._pump(up_reader, writer), return_exceptions=True
        )

    async def _pump(self, reader, writer) -> None:
        """One direction: read chunks, deliver each at its time, in order."""
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue = asyncio.Queue()

        async def deliver() -> None:
            while True:
                due, data = await queue.get()
                if data is None:
                    break
                await asyncio.sleep(max(0.0, due - loop.time()))
                writer.write(data)
                await writer.drain()
            with contextlib.suppress(Exception):
                writer.close()

        sender = loop.create_task(deliver())
        last_due = 0.0
        try:
            while True:
                data = await reader.read(65536)
                if not data:
                    break
                now = loop.time()
                extra = self._extra_delay(len(data))
                due = max(now + self.one_way_s + extra, last_due)  # in order: held behind
                self.stats.bytes += len(data)
                self.stats.held.append(due - now)
                self.stats.longest_s = max(self.stats.longest_s, due - now)
                last_due = due
                queue.put_nowait((due, data))
        except (ConnectionError, OSError):
            pass
        finally:
            queue.put_nowait((0.0, None))
            with contextlib.suppress(Exception):
                await sender
