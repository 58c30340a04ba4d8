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
import contextlib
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
NOTICE_AGAIN_S = 0.5  # after an upload, when the tab's own notice is taken away a second time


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
    """Refuse uploads over ``limit_bytes`` before viser buffers them; acknowledge parts to the
    uploading tab only.

    viser 1.1.1 keeps every part of an upload in memory until the last one arrives and has no
    size limit. A declared size over the limit (or an empty file) is refused at the start; a
    client that declares less and sends more is cut off once its parts pass the declared size
    (or the limit). ``on_refused(client_id, reason)`` is told either way, and the tab's own
    upload notice is taken away, so that the refusal is the one message it shows.

    viser broadcasts each part's acknowledgement to every tab and keeps it for tabs that open
    later, which then show an "Uploading undefined (5.1M)" notice of an upload that is not
    theirs: here the parts are buffered in viser's upload state as viser does, but the
    acknowledgement goes to the uploading tab alone, and its notice ("File uploaded
    successfully") is taken away once the file is in, so that what the import says (opened, or
    why not) is the one message.
    """
    gui = server.gui
    interface = gui._websock_interface
    states = gui._current_file_upload_states
    start = gui._handle_file_transfer_start
    interface.unregister_handler(_messages.FileTransferStartUpload, start)
    interface.unregister_handler(_messages.FileTransferPart, gui._handle_file_transfer_part)

    def to_tab(client_id: int, message: _messages.Message) -> None:
        client = server.get_clients().get(client_id)
        if client is not None:
            client._websock_connection.queue_message(message)

    def hide_notice(client_id: int, transfer_uuid: str) -> None:
        """The client's own upload notice (its id is the transfer's, in viser's client): now,
        and again a moment later, because the client shows the notice of a one-part file only
        after it has drawn the part's acknowledgement."""
        remove = _messages.RemoveNotificationMessage(f"upload-{transfer_uuid}")
        to_tab(client_id, remove)
        with contextlib.suppress(RuntimeError):  # not on the event loop (a test): once
            asyncio.get_running_loop().call_later(NOTICE_AGAIN_S, to_tab, client_id, remove)

    def refuse(client_id: int, message: _messages.Message, reason: str) -> None:
        log.warning("upload from client %s refused: %s", client_id, reason)
        hide_notice(client_id, message.transfer_uuid)
        if on_refused is not None:
            on_refused(client_id, reason)

    def checked_start(client_id: int, message: _messages.FileTransferStartUpload) -> None:
        if message.size_bytes == 0 or message.part_count == 0:
            refuse(client_id, message, f"{message.filename}: the file is empty")
            return
        if not 0 < message.part_count <= message.size_bytes:  # each part holds a byte
            refuse(client_id, message, f"{message.filename}: {message.part_count} parts for "
                   f"{message.size_bytes} bytes")  # fmt: skip
            return
        if not 0 <= message.size_bytes <= limit_bytes:
            refuse(client_id, message, f"{message.filename}: {message.size_bytes / 2**20:.1f} "
                   f"MB is over the import limit of {limit_bytes // 2**20} MB")  # fmt: skip
            return
        pending = sum(int(st["total_bytes"]) for st in list(states.values())
                      if st.get("client_id") == client_id)  # fmt: skip
        if pending + message.size_bytes > limit_bytes:  # uploads side by side count together
            refuse(
                client_id, message,
                f"{message.filename}: another upload of this tab is still under way; together "
                f"they pass the import limit of {limit_bytes // 2**20} MB",
            )  # fmt: skip
            return
        start(client_id, message)  # viser's upload state (no message is sent for a file > 0 B)

    def checked_part(client_id: int, message: _messages.FileTransferPart) -> None:
        state = states.get(message.transfer_uuid)
        if state is None or state.get("client_id") != client_id:
            return  # unknown, or another client's transfer: not this one's to add to
        allowed = min(int(state["total_bytes"]), limit_bytes)
        with state["lock"]:
            parts = state["parts"]
            if message.part_index in parts or not 0 <= message.part_index < state["part_count"]:
                return  # a repeated or impossible part: dropped, the transfer stays whole
            if not message.content or state["transferred_bytes"] + len(message.content) > allowed:
                states.pop(message.transfer_uuid, None)
                refuse(client_id, message, f"{state['filename']}: more data than it declared, "
                       "or an empty part: dropped")  # fmt: skip
                return
            parts[message.part_index] = message.content
            state["transferred_bytes"] += len(message.content)
            done = len(parts) == state["part_count"]
            ack = _messages.FileTransferPartAck(
                source_component_uuid=message.source_component_uuid,
                transfer_uuid=message.transfer_uuid,
                transferred_bytes=state["transferred_bytes"],
                total_bytes=state["total_bytes"],
            )
        to_tab(client_id, ack)  # the upload button's progress, in this tab only
        if done:
            hide_notice(client_id, message.transfer_uuid)  # the import's result says the rest
            gui._finish_file_upload(client_id, message.transfer_uuid,
                                    message.source_component_uuid)  # fmt: skip

    interface.register_handler(_messages.FileTransferStartUpload, checked_start)
    interface.register_handler(_messages.FileTransferPart, checked_part)


def restrict_roles(
    server: viser.ViserServer,
    may_control: Callable[[int], bool],
    stop_uuids: Callable[[], set[str]],
    own_view_uuids: Callable[[], set[str]] = frozenset,
) -> None:
    """Drop every message of a client that may not control (an observer, or a client whose
    login is unknown) except a press of an emergency stop (a button in ``stop_uuids()``) or of
    a button that moves the pressing tab's own camera (``own_view_uuids()``: the view buttons,
    whose callback acts on ``event.client.camera`` only and changes nothing for anyone else).

    viser dispatches each client message to the server's handlers (GUI values, button
    presses, drags of the transform controls, uploads, scene clicks) and to the client's own
    (its camera, which an observer keeps). The filter is put in front of the first: nothing an
    observer sends reaches a console callback but the stop and its own view's buttons. A
    dropped value is sent back to that client alone, so that its page shows the server's value
    again.
    """
    interface = server._websock_server  # viser 1.1.1's WebsockServer
    original = interface._handle_incoming_message
    gui = server.gui

    async def by_role(client_id: int, message: _messages.Message) -> None:
        if may_control(client_id) or isinstance(message, _messages.ViewerCameraMessage):
            await original(client_id, message)  # (an observer's own view is its own)
            return
        if (
            isinstance(message, _messages.GuiUpdateMessage)
            and (message.uuid in stop_uuids() or message.uuid in own_view_uuids())
            and set(message.updates) == {"value"}
        ):
            await original(client_id, message)  # the E-stop, its own view: on through the guard
            return
        log.warning("%s from client %s (an observer) dropped", type(message).__name__, client_id)
        if isinstance(message, _messages.GuiUpdateMessage):
            handle = gui._gui_input_handle_from_uuid.get(message.uuid)
            client = server.get_clients().get(client_id)
            if handle is not None and client is not None and not handle._impl.is_button:
                client._websock_connection.queue_message(
                    _messages.GuiUpdateMessage(message.uuid, {"value": handle.value})
                )

    interface._handle_incoming_message = by_role  # looked up at each message (ws_handler)
