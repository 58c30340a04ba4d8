"""What a raw client may change: GUI values only, and only once it is a counted client.

viser 1.1.1 (pinned) applies a client's GuiUpdateMessage to any field of a handle's internal
state (``update_cb``, ``removed``, ...) and sets a value even for a client it does not count yet
(no camera message), whose events never reach our callbacks, so their clamping never runs. This
module puts a filter in front of viser's own handler: updates other than ``value`` are dropped,
and so are messages from clients that are not connected. It uses viser's private websocket
interface, checked against the pinned version.
"""

from __future__ import annotations

import logging

import viser
from viser import _messages

log = logging.getLogger(__name__)

CLIENT_FIELDS = frozenset({"value"})


def guard_gui_updates(server: viser.ViserServer) -> None:
    """Filter the GUI updates clients send to ``server`` (see the module's docstring)."""
    gui = server.gui
    interface = gui._websock_interface
    original = gui._handle_gui_updates
    interface.unregister_handler(_messages.GuiUpdateMessage, original)

    async def filtered(client_id: int, message: _messages.GuiUpdateMessage) -> None:
        if client_id not in server.get_clients():
            log.warning("GUI update from client %s before it connected: dropped", client_id)
            return
        updates = {k: v for k, v in message.updates.items() if k in CLIENT_FIELDS}
        if len(updates) != len(message.updates):
            log.warning(
                "GUI update of %s dropped from client %s", sorted(message.updates), client_id
            )
        if updates:
            await original(client_id, _messages.GuiUpdateMessage(message.uuid, updates))

    interface.register_handler(_messages.GuiUpdateMessage, filtered)
