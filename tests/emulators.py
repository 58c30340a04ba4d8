"""Emulator processes for tests (``python -m app emulator``; the ``emulators`` fixture is in
conftest.py)."""

from __future__ import annotations

import re
import subprocess
import sys


class Emulators:
    """Emulator processes started by a test, killed (by their pid) at its end."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str) -> tuple[subprocess.Popen, int]:
        proc = subprocess.Popen(
            [sys.executable, "-m", "app", "emulator", "--port", "0", *args],
            stdout=subprocess.PIPE,
            text=True,
        )
        self.procs.append(proc)
        line = proc.stdout.readline()
        found = re.search(r"udp://[\d.]+:(\d+),", line)
        assert found, f"the emulator did not start: {line!r}"
        return proc, int(found.group(1))

    def stop(self) -> None:
        for proc in self.procs:
            proc.kill()
            proc.wait(5)
