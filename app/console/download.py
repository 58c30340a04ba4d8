"""Downloads streamed from a file on disk to one browser tab, in bounded memory.

viser's ``ClientHandle.send_file_download`` takes the whole file as ``bytes`` and queues every
part at once, so a 500 MB CSV is held two or three times over until the socket has sent it. Here
the file is read one part at a time and the next part is queued only when the client's message
buffer has handed the earlier ones to the websocket: at most ``window`` parts are in the
server's memory, whatever the file's size.

The parts are viser's own download messages (``FileTransferStartDownload`` / ``FileTransferPart``,
as ``send_file_download`` sends them), so the browser saves the file exactly as it saves any viser
download. This module is the one place that uses viser's private message buffer (the per-client
``AsyncMessageBuffer``: its message counter and the consumption cursor of the client's window
generator); ``tests/test_console_protocol.py`` fails if that changes.
"""

from __future__ import annotations

import mimetypes
import time
import uuid
from collections import deque
from pathlib import Path

import viser
from viser import _messages

CHUNK_BYTES = 1 << 18  # 256 KiB: 1 MiB parts cut the scene updates during a download to ~30/s
WINDOW = 4  # parts queued but not yet handed to the socket


class DownloadInterruptedError(RuntimeError):
    """The tab closed (or stopped reading) before the whole file was sent."""


def send_file(
    client: viser.ClientHandle,
    filename: str,
    path: Path,
    *,
    chunk_bytes: int = CHUNK_BYTES,
    window: int = WINDOW,
    stall_s: float = 60.0,
) -> int:
    """Send the file at ``path`` to ``client`` as a download named ``filename``; returns the
    number of parts. Blocks the calling thread (never viser's event loop) until the last part
    is queued. Raises :class:`DownloadInterruptedError` if the tab disconnects or takes no part for
    ``stall_s``."""
    connection = client._websock_connection  # viser's private API, see the module docstring
    buffer = connection.get_message_buffer()
    size = path.stat().st_size
    count = max(1, -(-size // chunk_bytes))
    transfer = str(uuid.uuid4())
    mime = mimetypes.guess_type(filename, strict=False)[0] or "application/octet-stream"
    connection.queue_message(
        _messages.FileTransferStartDownload(
            save_immediately=True,
            transfer_uuid=transfer,
            filename=filename,
            mime_type=mime,
            part_count=count,
            size_bytes=size,
        )  # fmt: skip
    )
    in_flight: deque[int] = deque()
    with path.open("rb") as f:
        for index in range(count):
            part = f.read(chunk_bytes)
            connection.queue_message(
                _messages.FileTransferPart(
                    None, transfer_uuid=transfer, part_index=index, content=part
                )  # fmt: skip
            )
            in_flight.append(buffer.message_counter - 1)  # this part's id, or a later one
            client.flush()
            while len(in_flight) >= window:
                _wait_sent(buffer, client.client_id, in_flight.popleft(), stall_s)
    return count


def _wait_sent(buffer, client_id: int, message_id: int, stall_s: float) -> None:
    """Wait until the client's window generator has taken message ``message_id``."""
    end = time.monotonic() + stall_s
    while buffer.generator_cursors.get(client_id, -1) < message_id:
        if buffer.done:
            raise DownloadInterruptedError("the tab closed during the download")
        if time.monotonic() > end:
            raise DownloadInterruptedError(f"the tab took nothing for {stall_s:g} s: stopped")
        time.sleep(0.005)
