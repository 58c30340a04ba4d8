"""What a raw client may change: GUI values only, once it is a counted client; uploads only up to
the import limit.

viser 1.1.1 (pinned) applies a client's GuiUpdateMessage to any field of a handle's internal
state (``update_cb``, ``removed``, ...) and sets a value even for a client it does not count yet
(no camera message), whose events never reach our callbacks, so their clamping never runs. This
module puts a filter in front of viser's own handler: updates other than ``value`` are dropped,
and so are messages from clients that are not connected and texts over ``MAX_TEXT_CHARS``
(viser would keep them and send them to every new tab). It uses viser's private websocket
interface, checked against the pinned version.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

import viser
from viser import _messages

log = logging.getLogger(__name__)

CLIENT_FIELDS = frozenset({"value"})
MAX_TEXT_CHARS = 1000  # any text a GUI field takes (a pseudonym has 40 at most): longer, refused
_UNSET = object()
RESYNC_S = 0.1  # after a conflicting update, when every client is sent the server's value


def _same(a: object, b: object) -> bool:
    try:
        return bool(a == b)
    except (TypeError, ValueError):  # arrays and the like: treat as changed
        return False


def guard_gui_updates(server: viser.ViserServer) -> None:
    """Filter the GUI updates clients send to ``server`` (see the module's docstring)."""
    gui = server.gui
    interface = gui._websock_interface
    original = gui._handle_gui_updates
    interface.unregister_handler(_messages.GuiUpdateMessage, original)

    written: dict[tuple[int, str], object] = {}  # (client, handle) -> value it last set
    last_writer: dict[str, tuple[int, float]] = {}  # handle -> (client, time) of its last set

    @server.on_client_disconnect
    async def _forget(client: viser.ClientHandle) -> None:  # on the loop that fills ``written``
        for key in [key for key in written if key[0] == client.client_id]:
            written.pop(key, None)

    async def filtered(client_id: int, message: _messages.GuiUpdateMessage) -> None:
        if client_id not in server.get_clients():
            log.warning("GUI update from client %s before it connected: dropped", client_id)
            return
        updates = {k: v for k, v in message.updates.items() if k in CLIENT_FIELDS}
        if len(updates) != len(message.updates):
            log.warning(
                "GUI update of %s dropped from client %s", sorted(message.updates), client_id
            )
        if not updates:
            return
        value = updates.get("value")
        if isinstance(value, str) and len(value) > MAX_TEXT_CHARS:
            # kept neither by the server nor sent on to the other tabs; the sender's page is
            # given the server's value back
            log.warning("a text of %d characters from client %s dropped", len(value), client_id)
            if message.uuid not in pending:
                pending.add(message.uuid)
                asyncio.get_running_loop().call_later(RESYNC_S, resync, message.uuid)
            return
        handle = gui._gui_input_handle_from_uuid.get(message.uuid)
        before = handle._impl.value if handle is not None else None
        mine = written.get((client_id, message.uuid), _UNSET)
        await original(client_id, _messages.GuiUpdateMessage(message.uuid, updates))
        if handle is None or handle._impl.is_button:
            return
        written[client_id, message.uuid] = handle._impl.value
        other, at = last_writer.get(message.uuid, (client_id, 0.0))
        last_writer[message.uuid] = (client_id, time.monotonic())
        changed = not _same(before, mine) if mine is not _UNSET else (
            other != client_id and time.monotonic() - at < 1.0)  # fmt: skip
        if changed and message.uuid not in pending:
            # Someone else (a tab, the server) set this value since the sender last did: their
            # update may reach the sender after it sent this one, so its page would show
            # theirs while the server holds this (viser echoes to the other clients only).
            # Once the callbacks (clamping) are done, every client is sent the value the
            # server holds, through the one ordered broadcast buffer.
            pending.add(message.uuid)
            asyncio.get_running_loop().call_later(RESYNC_S, resync, message.uuid)

    pending: set[str] = set()

    def resync(uuid: str) -> None:
        pending.discard(uuid)
        handle = gui._gui_input_handle_from_uuid.get(uuid)
        if handle is not None and not handle._impl.removed:
            interface.queue_message(_messages.GuiUpdateMessage(uuid, {"value": handle.value}))

    interface.register_handler(_messages.GuiUpdateMessage, filtered)


def limit_uploads(
    server: viser.ViserServer,
    limit_bytes: int,
    on_refused: Callable[[int, str], None] | None = None,
) -> None:
    """Refuse uploads over ``limit_bytes`` before viser buffers them.

    viser 1.1.1 keeps every part of an upload in memory until the last one arrives and has no
    size limit. A declared size over the limit is refused at the start; a client that declares
    less and sends more is cut off once its parts pass the declared size (or the limit).
    ``on_refused(client_id, reason)`` is told either way.
    """
    gui = server.gui
    interface = gui._websock_interface
    states = gui._current_file_upload_states
    start, part = gui._handle_file_transfer_start, gui._handle_file_transfer_part
    interface.unregister_handler(_messages.FileTransferStartUpload, start)
    interface.unregister_handler(_messages.FileTransferPart, part)

    def refuse(client_id: int, reason: str) -> None:
        log.warning("upload from client %s refused: %s", client_id, reason)
        if on_refused is not None:
            on_refused(client_id, reason)

    def checked_start(client_id: int, message: _messages.FileTransferStartUpload) -> None:
        if not 0 <= message.part_count <= max(1, message.size_bytes):  # each part holds a byte
            refuse(client_id, f"{message.filename}: {message.part_count} parts for "
                   f"{message.size_bytes} bytes")  # fmt: skip
            return
        if not 0 <= message.size_bytes <= limit_bytes:
            refuse(client_id, f"{message.filename}: {message.size_bytes / 2**20:.1f} MB is over "
                   f"the import limit of {limit_bytes // 2**20} MB")  # fmt: skip
            return
        pending = sum(int(st["total_bytes"]) for st in list(states.values())
                      if st.get("client_id") == client_id)  # fmt: skip
        if pending + message.size_bytes > limit_bytes:  # uploads side by side count together
            refuse(
                client_id,
                f"{message.filename}: another upload of this tab is still under way; together "
                f"they pass the import limit of {limit_bytes // 2**20} MB",
            )
            return
        start(client_id, message)

    def checked_part(client_id: int, message: _messages.FileTransferPart) -> None:
        state = states.get(message.transfer_uuid)
        if state is not None:
            if state.get("client_id") != client_id:
                return  # another client's transfer: not this one's to add to
            allowed = min(int(state["total_bytes"]), limit_bytes)
            if not message.content or state["transferred_bytes"] + len(message.content) > allowed:
                states.pop(message.transfer_uuid, None)
                refuse(client_id, f"{state['filename']}: more data than it declared, or an "
                       "empty part: dropped")  # fmt: skip
                return
        part(client_id, message)

    interface.register_handler(_messages.FileTransferStartUpload, checked_start)
    interface.register_handler(_messages.FileTransferPart, checked_part)
