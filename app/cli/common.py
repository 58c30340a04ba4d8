"""What the sub-commands share: the user's error, argument types, where ``--out`` saves."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from app.config import Scenario, ScenarioFileError, load_scenario
from app.session import check_name
from app.storage.exchange import write_session_file
from app.store import SessionStore

DEFAULT_OUT = Path("sessions") / "demo"


class UserError(Exception):
    """A problem with what the user asked for; printed without a traceback."""


def scenario_arg(path: str | None) -> Scenario:
    if path is None:
        return Scenario()
    try:
        return load_scenario(path)
    except ScenarioFileError as e:
        raise UserError(str(e)) from None


def out_name(out: Path) -> str:
    """The session name an output ``NAME.json`` (one file) or ``DIR/NAME`` (a session folder in
    the store DIR) gives (raises UserError if not allowed)."""
    if out.suffix not in ("", ".json"):
        raise UserError(
            f"--out {out}: a session file must end in .json (a session folder has no extension)"
        )
    name = out.name.removesuffix(".json")
    try:
        SessionStore(out.parent).path(name)
    except ValueError as e:
        raise UserError(f"--out {out}: {e}") from None
    return name


class SessionFile:
    """A session saved as one JSON file (``--out NAME.json``), as a store saves a folder."""

    def __init__(self, path: Path) -> None:
        self.file = path

    def save(self, session) -> Path:
        return write_session_file(self.file, session)

    def path(self, _name: str) -> Path:
        return self.file


def sink(out: Path) -> SessionStore | SessionFile:
    """Where ``--out`` saves: one file if it ends in .json, else a folder in the store."""
    return SessionFile(out) if out.name.endswith(".json") else SessionStore(out.parent)


def check_writable(out: Path, what: str) -> None:
    """Fail now, not after the work, if ``out`` cannot be written (its folder is created)."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{what}: cannot create folder {out.parent} ({e.strerror})") from None
    if not os.access(out.parent, os.W_OK):
        raise UserError(f"{what}: folder {out.parent} is not writable")
    if out.name.endswith(".json") and out.is_dir():
        raise UserError(f"{what}: is a folder, not a file")
    if not out.name.endswith(".json") and out.is_file():
        raise UserError(f"{what}: is a file, not a session folder (a session file ends in .json)")


def seed_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"{value} is out of range: use 0 <= seed < 2**63")
    return value


def port_arg(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0..65535, got {port}")
    return port


def workers_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= value <= 1024:
        raise argparse.ArgumentTypeError(f"{value}: use 1 to 1024 workers")
    return value


def session_name_arg(text: str) -> str:
    try:
        return check_name(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_accounts(parser) -> None:
    """The ``--accounts FILE`` option: the accounts of remote sessions."""
    from app.accounts import ENV_FILE, default_path

    parser.add_argument(
        "--accounts", default=str(default_path()),
        help=f"accounts file of remote sessions (default ${ENV_FILE}, else {default_path()})",
    )  # fmt: skip


def add_sessions(parser: argparse.ArgumentParser) -> None:
    """The ``--sessions DIR`` option: the store's folder."""
    parser.add_argument(
        "--sessions", default="sessions", help="folder of session files (default sessions/)"
    )
