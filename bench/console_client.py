"""The measuring websocket client of bench/console_figures.py, in a process of its own (as a
browser would be), so that it does not compete with the console for the interpreter.

    python bench/console_client.py URL watch NODE SECONDS [--until-download]
        prints the arrival times (perf_counter) of the messages that update scene node NODE
        (with --until-download: from now until a whole file download has arrived, at most
        SECONDS)
    python bench/console_client.py URL latency SLIDER_UUID NODE N
        N times: sends a new value for the slider, prints the ms until NODE is updated
    python bench/console_client.py URL drag HANDLE X0 Y0 X1 Y1 Z SECONDS NODE
        drags the transform control HANDLE from (X0, Y0) to (X1, Y1) at 20 Hz, as a browser
        does, and prints the arrival times of the updates of NODE meanwhile

It prints ``ready`` once the server counts it, then one JSON list. Timeouts are bounded.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from viser_client import RawClient, wait_until  # noqa: E402


def updates_of(client: RawClient, since: int, node: str) -> list[float]:
    return [t for t, msgs in client.frames[since:] if any(m.get("name") == node for m in msgs)]


def downloaded(client: RawClient) -> bool:
    """A file download has started and all its parts have arrived."""
    starts = [m for m in client.received if m.get("type") == "FileTransferStartDownload"]
    parts = sum(m.get("type") == "FileTransferPart" for m in client.received)
    return bool(starts) and parts >= starts[0]["part_count"]


def main() -> None:
    url, mode = sys.argv[1], sys.argv[2]  # the console's URL, with its secret
    client = RawClient(url)
    time.sleep(0.5)  # the initial scene has arrived
    print("ready", flush=True)
    try:
        if mode == "watch":
            node, seconds = sys.argv[3], float(sys.argv[4])
            since = len(client.frames)
            if sys.argv[5:] == ["--until-download"]:
                if not wait_until(lambda: downloaded(client), seconds, 0.05):
                    raise SystemExit(f"no whole download arrived within {seconds:g} s")
            else:
                time.sleep(seconds)
            print(json.dumps(updates_of(client, since, node)), flush=True)
        elif mode == "latency":
            uuid, node, n = sys.argv[3], sys.argv[4], int(sys.argv[5])
            out = []
            for i in range(n):
                since = len(client.frames)
                sent = time.perf_counter()
                message = {"value": 400.0 + 20.0 * (i + 1)}
                client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": message})
                if not wait_until(lambda s=since: updates_of(client, s, node), 5.0, 0.001):
                    raise SystemExit("no preview arrived within 5 s of a slider change")
                out.append(1e3 * (updates_of(client, since, node)[0] - sent))
                time.sleep(0.3)  # the preview worker is idle again
            print(json.dumps(out), flush=True)
        elif mode == "drag":
            handle = sys.argv[3]
            x0, y0, x1, y1, z, seconds = map(float, sys.argv[4:10])
            node = sys.argv[10]
            since = len(client.frames)
            n = int(seconds * 20)
            for i in range(1, n + 1):
                u = i / n
                position = (x0 + u * (x1 - x0), y0 + u * (y1 - y0), z)
                client.send({"type": "TransformControlsUpdateMessage", "name": handle,
                             "wxyz": (1.0, 0.0, 0.0, 0.0), "owner": "",
                             "position": position})  # fmt: skip
                time.sleep(0.05)
            print(json.dumps(updates_of(client, since, node)), flush=True)
        else:
            raise SystemExit(f"unknown mode {mode!r}")
    finally:
        client.close()


if __name__ == "__main__":
    main()
