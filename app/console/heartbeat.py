"""A heartbeat of its own on the tab that drags the therapist's hand.

While a demonstration's hand is held by a drag, an asyncio task on viser's event loop pings the
dragging tab's websocket every ``BEAT_S`` and waits ``PONG_WITHIN_S`` for its pong; a tab that
does not answer (its network lost, its machine frozen) or whose connection is gone is reported
to ``on_lost`` — at most ``BEAT_S + PONG_WITHIN_S`` (0.8 s) after it went silent. The tab is not
disconnected: a late pong (a large download queued ahead of the ping, on a loaded machine) only
lets the hand go, on the safe side, and the tab's next drag takes hold again. The browser's
network stack answers pings, not the page's script, so a page frozen for seconds by software
WebGL keeps its hold. The server-wide websocket keepalive keeps websockets' defaults (20 s +
20 s): lowering it for every tab dropped a tab that was receiving a 20 MB download on the loaded
VM (docs/architecture.md). A closed tab is noticed at once by viser's disconnect callback.

viser 1.1.1 keeps each client's websocket in ``server._websock_server._live_connections`` (its
private API, as ``access.disable_share_tunnel`` uses): read only here.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

import viser

log = logging.getLogger(__name__)

BEAT_S = 0.2  # a ping this long after the last pong [s]
PONG_WITHIN_S = 0.6  # a pong later than this: the tab is gone for the hand [s]


class DragHeartbeat:
    """Pings the dragging tab while ``active()``; ``on_lost(client_id)`` when it stops answering."""

    def __init__(
        self,
        server: viser.ViserServer,
        active: Callable[[], bool],
        on_lost: Callable[[int], None],
    ) -> None:
        self.server, self.active, self.on_lost = server, active, on_lost
        self.client_id: int | None = None
        self._task: asyncio.Task | None = None

    def watch(self, client_id: int) -> None:
        """(viser's event loop.) ``client_id`` drags now: its heartbeat runs while ``active()``."""
        self.client_id = client_id
        if self._task is None or self._task.done():
            self._task = asyncio.get_running_loop().create_task(self._beat())

    def _connection(self, client_id: int):
        server = getattr(self.server, "_websock_server", None)
        return getattr(server, "_live_connections", {}).get(client_id)

    async def _beat(self) -> None:
        while self.client_id is not None and self.active():
            client_id = self.client_id
            connection = self._connection(client_id)
            try:
                if connection is None:
                    raise ConnectionError("the tab's connection is gone")
                await asyncio.wait_for(_pong(connection), PONG_WITHIN_S)
            except (TimeoutError, ConnectionError, Exception) as e:  # no answer in time
                if self.client_id == client_id and self.active():
                    log.warning("the dragging tab %s did not answer: %s", client_id, e)
                    self.client_id = None
                    self.on_lost(client_id)
                return
            await asyncio.sleep(BEAT_S)


async def _pong(connection) -> None:
    waiter = await connection.ping()
    await waiter
