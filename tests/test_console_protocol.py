"""The console driven through viser's real websocket protocol by raw clients (no browser).

The client and the protocol are described in ``tests/viser_client.py`` (viser's private API,
used in tests and benchmarks only). Several clients at once, hostile GUI values and fields,
hostile drags and malformed frames: the server carries on and its state stays valid.
"""

from __future__ import annotations

import math
import random
import socket
import struct
import time

import msgspec
import numpy as np
import pytest
import zstandard
from viser_client import RawClient, wait_until

from app.console.numbers import TYPING_PAUSE_S
from app.console.panels.gains import CUSTOM, DIRECTIONS, RANGES
from app.console.panels.learn import K_MAX
from app.console.scene import HAND_HEIGHT

NAN = float("nan")


@pytest.fixture
def connect(console):
    """Connect raw clients (counted by the server unless ``camera=False``); closed afterwards."""
    made: list[RawClient] = []

    def make(camera: bool = True) -> RawClient:
        before = len(console.server.get_clients())
        client = RawClient(console.url, camera)
        made.append(client)
        if camera:
            assert wait_until(lambda: len(console.server.get_clients()) == before + 1)
        return client

    yield make
    for client in made:
        client.ws.close()


def errors(console):
    return [m for m in console.messages if m.kind == "error"]


def gui(client: RawClient, handle, **updates) -> None:
    """A GUI change as a browser sends it (``value=...``, or any other field)."""
    uuid = handle if isinstance(handle, str) else handle._impl.uuid
    client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})


def values_seen(client: RawClient, handle, since: int = 0) -> list:
    """The values of a GUI handle a client was sent (creation and updates), in order."""
    mine = [m for m in client.received[since:] if m.get("uuid") == handle._impl.uuid]
    return [m["value"] if "value" in m else m["updates"]["value"] for m in mine
            if "value" in m or "value" in m.get("updates", {})]  # fmt: skip


def notes(client: RawClient, since: int = 0) -> list[str]:
    """The bodies of the notifications a client was shown."""
    return [m["props"]["body"] for m in client.received[since:]
            if m["type"] == "NotificationShowMessage"]  # fmt: skip


def barrier(client: RawClient, console) -> None:
    """Wait until the server has handled all ``client`` sent: messages are handled in order, and
    viser sets a slider's value first, even for a client without camera (the tremor rate has
    no callback)."""
    rate = console.demonstrate.child.tremor_hz
    value = (rate.value + 1.0) % 20.0
    gui(client, rate, value=value)
    assert wait_until(lambda: rate.value == value)


def drag(client: RawClient, console, position, wxyz=(1.0, 0.0, 0.0, 0.0)) -> None:
    name = console.scene.hand_control.name
    client.send({"type": "TransformControlsUpdateMessage", "name": name, "wxyz": wxyz,
                 "position": position})  # fmt: skip


def positions_seen(client: RawClient, console) -> list:
    name = console.scene.hand_control.name
    return [m["position"] for m in client.received
            if m["type"] == "SetPositionMessage" and m["name"] == name]  # fmt: skip


def newest_hand_sample(console) -> tuple[float, float]:
    """Where the simulated hand ends up: the newest drag sample the DraggedHand holds."""
    return console.demonstrate.hand.drag_position(1e9)[:2]


def assert_gains_valid(gains) -> None:
    values = {(d, n): getattr(getattr(gains, d), n) for d in DIRECTIONS for n in "mck"}
    for (_, n), v in values.items():
        assert math.isfinite(v) and RANGES[n][0] <= v <= RANGES[n][1], values


# --- gains -----------------------------------------------------------------------------------
def test_two_clients_are_counted_and_share_a_gain_change(console, connect):
    one, two = connect(), connect()
    assert len(console.server.get_clients()) == 2
    k = console.gains.sliders["tangential", "k"]
    assert wait_until(lambda: values_seen(two, k) == [400.0])  # as created: T<N ST=2's k_T
    gui(one, k, value=1200.0)
    assert wait_until(lambda: console.state.gains.tangential.k == 1200.0)
    assert wait_until(lambda: console.gains.preset.value == CUSTOM)
    assert console.state.gains.preset is None
    assert wait_until(lambda: values_seen(two, k)[-1:] == [1200.0])
    assert wait_until(lambda: values_seen(two, console.gains.preset)[-1:] == [CUSTOM])
    one.ws.close()
    assert wait_until(lambda: len(console.server.get_clients()) == 1)
    gui(two, console.gains.sliders["normal", "m"], value=150.0)
    assert wait_until(lambda: console.state.gains.normal.m == 150.0)
    assert one.error is None and two.error is None


def test_hostile_gui_values_are_clamped_or_refused_and_the_server_carries_on(console, connect):
    hostile, watcher = connect(), connect()
    k = console.gains.sliders["tangential", "k"]
    before = console.state.gains.tangential.k
    # a NaN is refused at once, an out-of-range number after a pause (typing may go on): the
    # value in use stays and goes back into the box
    cases = ((1e12, before, "outside"), (NAN, before, "not a number"),
             (-math.inf, before, "outside"), (1e9, before, "outside"))  # fmt: skip
    for value, used, says in cases:
        n, since = len(errors(console)), len(hostile.received)
        gui(hostile, k, value=value)
        assert wait_until(lambda n=n: len(errors(console)) > n), value
        assert says in errors(console)[-1].body
        # (the notification comes first, the value in use follows)
        assert wait_until(lambda u=used: console.state.gains.tangential.k == u == k.value), value
        # every client, the hostile one too, is sent the value in use; the sender is told why
        assert wait_until(lambda u=used, s=since: values_seen(hostile, k, s)[-1:] == [u]), value
        assert wait_until(lambda s=since, w=says: any(w in b for b in notes(hostile, s))), value
        assert_gains_valid(console.state.gains)
    # viser itself drops what it cannot cast to the slider's type (no console callback runs)
    n = len(errors(console))
    for value in ("abc", None, [1, 2], {"x": 1}):
        gui(hostile, k, value=value)
    gui(hostile, "no-such-uuid", value=3.0)
    gui(hostile, k, bogus=1)
    barrier(hostile, console)
    assert len(errors(console)) == n and console.state.gains.tangential.k == before
    gui(hostile, k, value="77")  # a numeric string is cast by viser
    assert wait_until(lambda: console.state.gains.tangential.k == 77.0)
    # an absurd K and an unknown preset
    k_before, n = console.learn.k.value, len(errors(console))
    gui(hostile, console.learn.k, value=10**9)
    assert wait_until(lambda: len(errors(console)) > n and console.learn.k.value == k_before)
    assert "outside" in errors(console)[-1].body
    assert console.state.scenario.learn.n_components <= K_MAX
    gui(hostile, console.gains.preset, value="T<N ST=99")
    assert wait_until(lambda: "unknown setting" in errors(console)[-1].body)
    assert_gains_valid(console.state.gains)
    # the server still runs: both clients are connected and a valid update works
    assert not hostile.closed.is_set() and len(console.server.get_clients()) == 2
    gui(watcher, console.gains.sliders["normal", "c"], value=700.0)
    assert wait_until(lambda: console.state.gains.normal.c == 700.0)


def test_gui_messages_the_console_never_sees_change_nothing(console, connect):
    watcher, lurker = connect(), connect(camera=False)
    k, m = console.gains.sliders["normal", "k"], console.gains.sliders["normal", "m"]
    before = console.state.gains.normal.k
    gui(lurker, k, value=1e12)  # from a client that has sent no camera yet
    wait_until(lambda: k.value != before, timeout=1.0)  # time for the server to handle it
    wait_until(lambda: max(values_seen(watcher, k), default=0) > 3600.0, timeout=0.5)
    checks = {"lurker's value not kept": k.value == before,
              "watcher not sent it": max(values_seen(watcher, k), default=0) == before}  # fmt: skip
    gui(watcher, m, value=150.0)  # a legitimate change of another slider
    assert wait_until(lambda: console.state.gains.normal.m == 150.0)
    checks["k_N unchanged"] = console.state.gains.normal.k == before
    hostile = connect()
    gui(hostile, k, update_cb=[])  # unhook the console's callback...
    gui(hostile, k, value=1e12)  # ...and set what it would have clamped
    barrier(hostile, console)
    wait_until(lambda: k.value <= 3600.0, timeout=3.0)  # the console's check, if it runs
    checks["still clamped"] = k.value <= 3600.0
    gui(hostile, m, removed=True)
    barrier(hostile, console)
    n = len(errors(console))
    console.gains.preset.value = "N<T SN=1"  # the therapist picks a preset
    checks["preset applies"] = errors(console)[n:] == []
    assert [name for name, ok in checks.items() if not ok] == []


# --- transform controls ----------------------------------------------------------------------
def test_drags_are_clamped_to_the_table_and_nan_is_refused(console, connect):
    dragger, watcher = connect(), connect()
    w, d = console.state.scenario.field.table_size
    hand = console.scene.hand_control
    console.demonstrate.start_trial()
    try:
        drag(dragger, console, (5.0, -7.0, HAND_HEIGHT))
        clamped = pytest.approx([w / 2, -d / 2, HAND_HEIGHT])
        assert wait_until(lambda: list(hand.position) == clamped)
        assert newest_hand_sample(console) == pytest.approx((w / 2, -d / 2))
        assert wait_until(lambda: positions_seen(watcher, console)[-1:] == [clamped])
        n = len(errors(console))
        drag(dragger, console, (NAN, 0.0, HAND_HEIGHT))
        assert wait_until(lambda: len(errors(console)) > n)
        assert "finite" in errors(console)[-1].body
        assert newest_hand_sample(console) == pytest.approx((w / 2, -d / 2))  # not followed
        drag(dragger, console, (0.02, 0.01, HAND_HEIGHT))
        assert wait_until(lambda: newest_hand_sample(console) == pytest.approx((0.02, 0.01)))
        assert console.loop.mode == "demonstration" and len(console.server.get_clients()) == 2
    finally:
        console.demonstrate.cancel_trial()
    assert console.state.session.trials == [] and not hand.visible


def test_every_client_sees_the_handle_where_the_console_has_it(console, connect):
    dragger, watcher = connect(), connect()
    w, d = console.state.scenario.field.table_size
    hand = console.scene.hand_control
    clamped = pytest.approx([w / 2, -d / 2, HAND_HEIGHT])
    console.demonstrate.start_trial()
    try:
        drag(dragger, console, (5.0, -7.0, HAND_HEIGHT))
        assert wait_until(lambda: positions_seen(watcher, console)[-1:] == [clamped])
        wait_until(lambda: clamped in positions_seen(dragger, console), timeout=1.0)
        corrected = clamped in positions_seen(dragger, console)
        n = len(errors(console))
        drag(dragger, console, (NAN, 0.0, HAND_HEIGHT))
        assert wait_until(lambda: len(errors(console)) > n)
        after_nan = hand.position.copy()
        drag(dragger, console, (0.0, 0.0, 5.0), wxyz=(0.0, 1.0, 0.0, 0.0))
        barrier(dragger, console)
        # the correction is queued on the event loop after the drag's handler: the barrier's
        # message may be handled first, so it is waited for (within a message window or two)
        wait_until(lambda: hand.position[2] == pytest.approx(HAND_HEIGHT), timeout=1.0)
        checks = {
            "dragger corrected": corrected, "finite after NaN": np.isfinite(after_nan).all(),
            "watcher sent finite": np.isfinite(positions_seen(watcher, console)).all(),
            "on the table plane": hand.position[2] == pytest.approx(HAND_HEIGHT),
            "not rotated": tuple(hand.wxyz) == pytest.approx((1.0, 0.0, 0.0, 0.0)),
        }  # fmt: skip
        assert [name for name, ok in checks.items() if not ok] == []
    finally:
        console.demonstrate.cancel_trial()


def test_a_two_element_drag_is_reported_and_trials_still_start(console, connect):
    dragger = connect()
    n = len(errors(console))
    drag(dragger, console, (0.01, 0.02))  # between trials, at the hidden handle
    barrier(dragger, console)
    reported = len(errors(console)) > n
    n = len(errors(console))
    console.demonstrate.start_button.value = True  # a click
    running = console.loop.mode == "demonstration"
    shown = console.scene.hand_control.visible
    if running:
        console.demonstrate.cancel_trial()
    refused = [m.body for m in errors(console)[n:]]
    assert (reported, running, shown, refused) == (True, True, True, [])


# --- malformed frames ------------------------------------------------------------------------
def test_malformed_frames_drop_only_their_sender(console, connect):
    good = connect()
    c = console.gains.sliders["normal", "c"]
    valid = msgspec.msgpack.encode(
        {"type": "GuiUpdateMessage", "uuid": c._impl.uuid, "updates": {"value": 900.0}}
    )
    zstd = zstandard.ZstdCompressor().compress(valid)
    mask = b"\x01\x02\x03\x04"
    bad_frames = {
        "random bytes": random.Random(0).randbytes(64),
        "empty": b"",
        "truncated msgpack": valid[:-7],
        "server framing": struct.pack("<QQ", len(valid), len(zstd)) + zstd,
        "invalid msgpack": b"\xc1\xc1\xc1",
        "not a dict": msgspec.msgpack.encode([1, 2, 3]),
        "no type": msgspec.msgpack.encode({"uuid": c._impl.uuid}),
        "unknown type": msgspec.msgpack.encode({"type": "NoSuchMessage", "x": 1}),
        "missing field": msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": "x"}),
        "text frame": "hello",
        # below the websocket layer: a frame cut off mid-way, and one announcing 1 TiB
        "cut websocket frame": b"\x82\x85" + mask + b"ab",
        "huge websocket frame": b"\x82\xff" + struct.pack(">Q", 2**40) + mask,
    }
    for i, (name, frame) in enumerate(bad_frames.items()):
        bad = connect()
        if name.endswith("websocket frame"):
            bad.ws.socket.sendall(frame)
            if name.startswith("cut"):
                bad.ws.socket.shutdown(socket.SHUT_WR)  # no more bytes: the frame never completes
        else:
            bad.send(frame)
        assert wait_until(bad.closed.is_set), name
        assert wait_until(lambda: len(console.server.get_clients()) == 1), name
        value = 100.0 + 5 * i
        gui(good, c, value=value)  # the other client keeps working
        assert wait_until(lambda v=value: console.state.gains.normal.c == v), name
    assert console.state.gains.normal.c != 900.0  # no bad frame was applied
    assert not good.closed.is_set() and good.error is None
    late = connect()  # and a new client still connects and gets the current state
    assert len(console.server.get_clients()) == 2
    assert wait_until(lambda: values_seen(late, c)[-1:] == [console.state.gains.normal.c])


# --- three clients ---------------------------------------------------------------------------
def test_three_clients_changing_sliders_at_once_see_one_state(console, connect):
    clients = [connect(), connect(), connect()]
    assert len(console.server.get_clients()) == 3
    rng = random.Random(3)
    handles = [console.gains.sliders[d, n] for d in DIRECTIONS for n in "mck"]
    sent: dict[tuple[int, str], tuple[int, float]] = {}  # what each page last set itself

    def shown(i: int, handle) -> float:
        """What client i's page shows: the last value it set, unless one arrived after."""
        client, uuid = clients[i], handle._impl.uuid
        at, value = sent.get((i, uuid), (0, None))
        later = values_seen(client, handle, since=at)
        return (
            later[-1] if later else value if value is not None else values_seen(client, handle)[-1]
        )

    def change(i: int, handle, value: float) -> None:
        sent[i, handle._impl.uuid] = (len(clients[i].received), value)
        gui(clients[i], handle, value=value)

    for _ in range(90):  # interleaved changes from all three, some out of range
        handle = rng.choice(handles)
        lo, hi = RANGES[handle_name(console, handle)][:2]
        change(rng.randrange(3), handle, round(rng.uniform(lo - 100, hi + 100), 3))
    k = console.gains.sliders["normal", "k"]
    for r in range(40):  # two tabs set one slider at the same instant: the classic race
        change(r % 3, k, 100.0 + r)
        time.sleep(rng.uniform(0.0, 0.004))
        change((r + 1) % 3, k, 200.0 + r)
        time.sleep(0.02)
    for client in clients:
        barrier(client, console)
    time.sleep(TYPING_PAUSE_S + 0.5)  # out-of-range numbers go back to the values in use

    def consistent() -> bool:
        return all(shown(i, h) == h.value for i in range(3) for h in handles)

    assert wait_until(consistent, timeout=10), [
        (handle_name(console, h), h.value, [shown(i, h) for i in range(3)]) for h in handles
    ]
    gains = console.state.gains
    for (d, n), handle in console.gains.sliders.items():
        assert getattr(getattr(gains, d), n) == handle.value
    assert_gains_valid(gains)
    assert all(c.error is None and not c.closed.is_set() for c in clients)


def handle_name(console, handle) -> str:
    """m, c or k of a gain slider."""
    return next(n for (_, n), h in console.gains.sliders.items() if h is handle)


# --- uploads ---------------------------------------------------------------------------------
def upload(client: RawClient, console, name: str, content: bytes, declared: int | None = None,
           parts: int = 1) -> None:  # fmt: skip
    uuid = console.sessions.upload._impl.uuid
    transfer = f"t-{random.random()}"
    size = len(content) if declared is None else declared
    client.send({"type": "FileTransferStartUpload", "source_component_uuid": uuid,
                 "transfer_uuid": transfer, "filename": name, "mime_type": "application/json",
                 "part_count": parts, "size_bytes": size})  # fmt: skip
    chunk = max(1, -(-len(content) // parts))
    for i in range(parts):
        client.send({"type": "FileTransferPart", "source_component_uuid": uuid,
                     "transfer_uuid": transfer, "part_index": i,
                     "content": content[i * chunk : (i + 1) * chunk]})  # fmt: skip


def test_an_upload_through_the_protocol_is_imported(console, connect, demo_session):
    client = connect()
    upload(client, console, "demo.json", demo_session.model_dump_json().encode(), parts=3)
    assert wait_until(lambda: console.state.session.name == "demo", timeout=10)
    assert len(console.state.session.trials) == 5


def test_an_upload_is_acknowledged_to_its_tab_only_and_its_notice_taken_away(
    console, connect, demo_session
):
    """Other tabs (and tabs opened later) see no "Uploading undefined" notice; the uploading
    tab's "File uploaded successfully" goes, so the import's own message is the one it shows."""
    uploader, other = connect(), connect()
    upload(uploader, console, "demo.json", demo_session.model_dump_json().encode(), parts=3)
    assert wait_until(lambda: console.state.session.name == "demo", timeout=10)
    console.owner.call(lambda: None)  # the panels have drawn the opened session (K1 too)
    barrier(uploader, console)
    acks = [m for m in uploader.received if m["type"] == "FileTransferPartAck"]
    assert [a["transferred_bytes"] == a["total_bytes"] for a in acks] == [False, False, True]
    removed = [m["uuid"] for m in uploader.received if m["type"] == "RemoveNotificationMessage"]
    assert f"upload-{acks[0]['transfer_uuid']}" in removed
    late = connect()
    barrier(late, console)
    for tab in (other, late):
        assert not any(m["type"] == "FileTransferPartAck" for m in tab.received)


def test_a_damaged_import_says_one_clear_thing(console, connect):
    client = connect()
    name = console.state.session.name
    upload(client, console, "broken.json", b'{"schema_version": 3, "name": ')
    assert wait_until(lambda: any("broken.json" in n for n in notes(client)), timeout=10)
    barrier(client, console)
    said = [n for n in notes(client) if "broken.json" in n]
    assert len(said) == 1 and "stays open" in said[0]
    assert console.messages[-1].title == "Import refused"
    assert any(m["type"] == "RemoveNotificationMessage" for m in client.received)
    assert console.state.session.name == name


def test_uploads_over_the_limit_are_refused_before_they_are_buffered(console, connect):
    from app.console.state import IMPORT_LIMIT_BYTES

    client = connect()
    name = console.state.session.name
    upload(client, console, "huge.json", b"{}", declared=IMPORT_LIMIT_BYTES + 1)
    limit = f"over the import limit of {IMPORT_LIMIT_BYTES // 2**20} MB"  # what export allows
    assert wait_until(lambda: any(limit in n for n in notes(client)))
    # a client that declares 10 bytes and sends a megabyte is cut off at its first part
    upload(client, console, "liar.json", b"x" * 2**20, declared=10, parts=2)
    assert wait_until(lambda: any("more data than it declared" in n for n in notes(client)))
    barrier(client, console)
    assert console.server.gui._current_file_upload_states == {}
    assert console.state.session.name == name and not client.closed.is_set()


def test_uploads_of_empty_or_countless_parts_are_refused(console, connect):
    client = connect()
    upload(client, console, "many.json", b"{}", parts=1000)  # 1000 parts for 2 bytes
    assert wait_until(lambda: any("1000 parts for 2 bytes" in n for n in notes(client)))
    uuid = console.sessions.upload._impl.uuid
    client.send({"type": "FileTransferStartUpload", "source_component_uuid": uuid,
                 "transfer_uuid": "e", "filename": "empty-parts.json",
                 "mime_type": "application/json", "part_count": 2, "size_bytes": 2})  # fmt: skip
    client.send({"type": "FileTransferPart", "source_component_uuid": uuid,
                 "transfer_uuid": "e", "part_index": 0, "content": b""})  # fmt: skip
    assert wait_until(lambda: any("more data than it declared" in n for n in notes(client)))
    barrier(client, console)
    assert console.server.gui._current_file_upload_states == {}


def test_a_huge_text_is_neither_kept_nor_sent_to_other_tabs(console, connect):
    """40 MB typed into the pseudonym field: the server keeps its own value, no other tab
    receives the text, and the sender is given the server's value back."""
    from app.console.guard import MAX_TEXT_CHARS

    sender, watcher = connect(), connect()
    field = console.demonstrate.child.pseudonym
    before = field.value
    since_w, since_s = len(watcher.received), len(sender.received)
    gui(sender, field, value="x" * (40 * 2**20))
    barrier(sender, console)
    assert field.value == before
    assert wait_until(lambda: values_seen(sender, field, since_s)[-1:] == [before])
    assert all(len(v) <= MAX_TEXT_CHARS for v in values_seen(watcher, field, since_w))
    gui(sender, field, value="lion")  # a short text is taken as usual
    assert wait_until(lambda: field.value == "lion")


# --- downloads ---------------------------------------------------------------------------------
def test_a_download_streams_from_disk_with_few_parts_in_memory(console, connect, tmp_path):
    """`send_file` (the samples CSV's download) gives the tab viser's own download messages
    with every byte of the file, while at most `window` parts wait in the server's buffer."""
    from app.console.download import send_file

    raw = connect()
    client = next(iter(console.server.get_clients().values()))
    data = np.random.default_rng(0).bytes(5 * 2**20 + 123)
    path = tmp_path / "big.zip"
    path.write_bytes(data)
    buffer = client._websock_connection.get_message_buffer()
    waiting, parts_pushed, push = [], [], buffer.push

    def counting_push(message):  # parts queued but not yet taken by the client's socket
        push(message)
        if type(message).__name__ == "FileTransferPart":
            parts_pushed.append(buffer.message_counter - 1)
            cursor = buffer.generator_cursors[client.client_id]
            waiting.append(sum(i > cursor for i in parts_pushed))

    buffer.push = counting_push
    assert send_file(client, "big.zip", path, chunk_bytes=2**20, window=2) == 6
    parts = lambda: [m for m in raw.received if m["type"] == "FileTransferPart"]  # noqa: E731
    assert wait_until(lambda: len(parts()) == 6)
    (start,) = [m for m in raw.received if m["type"] == "FileTransferStartDownload"]
    assert (start["filename"], start["size_bytes"], start["part_count"]) == (
        "big.zip",
        len(data),
        6,
    )
    assert start["mime_type"] == "application/zip" and start["save_immediately"]
    got = b"".join(m["content"] for m in sorted(parts(), key=lambda m: m["part_index"]))
    assert got == data
    assert max(waiting) <= 2  # the window: never more parts waiting in the server's buffer
