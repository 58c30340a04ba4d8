"""Who may open a remote session (``serve --remote``): accounts, failed-login throttle, logins.

- **Accounts** live in one local JSON file (``users add | list | remove``), written atomically
  and readable by this user only: a name, a :class:`Role` and the password's salted Argon2id
  hash (argon2-cffi's ``PasswordHasher``: RFC 9106, a random 16-byte salt per hash). No
  password is ever stored: a hash that is not an Argon2 one is refused when the file is read.
- **Failed logins** are counted per account and per address (:class:`Throttle`): after
  ``LoginConfig.max_failed`` wrong passwords in a row the account, or the address, is refused
  for ``LoginConfig.lockout_s`` without its password being checked.
- **Logins** (:class:`Logins`) are random 256-bit tokens kept as their SHA-256 only (a lookup
  reveals nothing of a token by its timing), valid ``LoginConfig.session_s`` from the login.

A name that is not in the file is checked against a dummy hash, so a reply takes as long
whether or not the name exists. Nothing here imports viser: the console's gate
(app/console/login.py) uses it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import argon2
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from app.config import LoginConfig, format_validation_error
from app.session import IsoTime, now_iso
from app.storage.files import write_atomic

LOCAL = "local"  # who acted, for what is done at a console without login (this machine)
ACCOUNT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@-]{0,39}")
FILE_FORMAT = "cp-play accounts"
TOKEN_BYTES = 32  # a login's token: secrets.token_urlsafe, 256 bits
ENV_FILE = "CP_PLAY_ACCOUNTS"  # the accounts file, when --accounts is not given


class Role(StrEnum):
    """What an account may do in the console."""

    THERAPIST = "therapist"  # every control
    OBSERVER = "observer"  # sees the view, plots and table; may press the E-stop and its own view

    @property
    def controls(self) -> bool:
        """True if this role may change anything (an observer: the E-stop and its own camera)."""
        return self is Role.THERAPIST


class AccountsError(ValueError):
    """An accounts file or a request about accounts that cannot be carried out (says why)."""


def default_path() -> Path:
    """The accounts file: ``$CP_PLAY_ACCOUNTS``, else ``~/.config/cp-play/accounts.json``."""
    given = os.environ.get(ENV_FILE)
    if given:
        return Path(given)
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "cp-play" / "accounts.json"


def check_account_name(name: str) -> str:
    """An account name: 1-40 letters, digits, '_', '.', '@', '-'; not 'local'."""
    if not isinstance(name, str) or not ACCOUNT_NAME.fullmatch(name):
        raise AccountsError(
            f"account name {name!r} is not allowed: use 1-40 letters, digits, '_', '.', '@' "
            "or '-', starting with a letter or digit"
        )
    if name.lower() == LOCAL:
        raise AccountsError(f"{LOCAL!r} is reserved: it marks what was done on this machine")
    return name


class Account(BaseModel):
    """One account: its name, role and the salted hash of its password."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    role: Role
    password_hash: str = Field(description="Argon2id hash in PHC form ($argon2id$v=19$...)")
    created: IsoTime

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        try:
            return check_account_name(v)
        except AccountsError as e:
            raise ValueError(str(e)) from None

    @field_validator("password_hash")
    @classmethod
    def _hash(cls, v: str) -> str:
        try:
            argon2.extract_parameters(v)
        except argon2.exceptions.InvalidHashError:
            raise ValueError("not an Argon2 hash (a password is never stored)") from None
        return v


class AccountsFile(BaseModel):
    """The accounts file."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    format: str = FILE_FORMAT
    accounts: tuple[Account, ...] = ()

    @field_validator("format")
    @classmethod
    def _format(cls, v: str) -> str:
        if v != FILE_FORMAT:
            raise ValueError(f"not an accounts file (format {v!r}, expected {FILE_FORMAT!r})")
        return v

    @field_validator("accounts")
    @classmethod
    def _unique(cls, v: tuple[Account, ...]) -> tuple[Account, ...]:
        names = [a.name.lower() for a in v]
        if len(set(names)) != len(names):
            raise ValueError("two accounts have the same name")
        return v

    def find(self, name: str) -> Account | None:
        """The account called ``name`` (names compare case-blind), or None."""
        return next((a for a in self.accounts if a.name.lower() == name.lower()), None)


_HASHER = argon2.PasswordHasher()  # argon2id, RFC 9106 low-memory profile (64 MiB, t=3, p=4)


@functools.cache
def _dummy_hash() -> str:
    """A hash checked for names that have no account, so that they take as long."""
    return _HASHER.hash(secrets.token_urlsafe(16))


def read_accounts(path: Path) -> AccountsFile:
    """The accounts in ``path`` (none if it does not exist); AccountsError says what is wrong."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return AccountsFile()
    except (OSError, UnicodeDecodeError) as e:
        raise AccountsError(f"{path}: cannot be read ({e})") from None
    try:
        return AccountsFile.model_validate_json(text)
    except ValidationError as e:
        why = format_validation_error(e)
        raise AccountsError(f"{path}: not a valid accounts file\n{why}") from None


def _write(path: Path, accounts: AccountsFile) -> None:
    write_atomic(Path(path), json.dumps(accounts.model_dump(mode="json"), indent=2) + "\n")


def add_account(
    path: Path, name: str, role: Role, password: str, config: LoginConfig | None = None
) -> Account:
    """Add an account to the file (created, readable by this user only, if missing)."""
    config = config or LoginConfig()
    check_account_name(name)
    if len(password) < config.password_min_chars:
        raise AccountsError(
            f"the password has {len(password)} characters: give at least "
            f"{config.password_min_chars} (LoginConfig.password_min_chars)"
        )
    current = read_accounts(path)
    if current.find(name) is not None:
        raise AccountsError(f"there is already an account {name!r} (remove it first)")
    account = Account(
        name=name, role=Role(role), password_hash=_HASHER.hash(password), created=now_iso()
    )
    _write(path, AccountsFile(accounts=(*current.accounts, account)))
    return account


def remove_account(path: Path, name: str) -> Account:
    """Remove the account ``name``; its logins end when the console next checks them."""
    current = read_accounts(path)
    found = current.find(name)
    if found is None:
        raise AccountsError(f"no account {name!r} in {path}")
    _write(path, AccountsFile(accounts=tuple(a for a in current.accounts if a is not found)))
    return found


def check_password(accounts: AccountsFile, name: str, password: str) -> Account | None:
    """The account if ``password`` is its password, else None; as long either way (Argon2's
    verification compares in constant time; an unknown name is checked against a dummy hash)."""
    found = accounts.find(name) if isinstance(name, str) else None
    try:
        _HASHER.verify(found.password_hash if found else _dummy_hash(), password)
    except (argon2.exceptions.VerificationError, argon2.exceptions.InvalidHashError):
        return None
    return found


class Throttle:
    """Wrong passwords in a row, per key (an account's name, an address): ``max_failed`` of them
    and the key is refused for ``lockout_s``. Thread-safe."""

    def __init__(self, config: LoginConfig, clock: Callable[[], float] = time.monotonic):
        self.config, self.clock = config, clock
        self._failed: dict[str, int] = {}
        self._until: dict[str, float] = {}
        self._lock = threading.Lock()

    def locked_for(self, *keys: str) -> float:
        """Seconds until every one of ``keys`` may try again (0: now)."""
        now = self.clock()
        with self._lock:
            return max([0.0, *(self._until.get(k, now) - now for k in keys)])

    def attempt(self, *keys: str) -> float:
        """A login attempt for each of ``keys``: the seconds to wait if one of them is refused
        (nothing is counted), else 0 and the attempt counts as a wrong password until
        :meth:`succeeded` (so that attempts sent side by side are counted before they are
        checked)."""
        with self._lock:
            now = self.clock()
            wait = max([0.0, *(self._until.get(k, now) - now for k in keys)])
            if wait > 0:
                return wait
            for key in keys:
                self._until.pop(key, None)
                count = self._failed.get(key, 0) + 1
                if count >= self.config.max_failed:
                    self._until[key] = now + self.config.lockout_s
                    count = 0
                self._failed[key] = count
            return 0.0

    def succeeded(self, *keys: str) -> None:
        """The attempt was a right password: each of ``keys`` starts again from no failure."""
        with self._lock:
            for key in keys:
                self._failed.pop(key, None)
                self._until.pop(key, None)


@dataclass(frozen=True)
class Login:
    """A login given to an account: who, and until when (``clock`` seconds)."""

    name: str
    role: Role
    expires: float


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).digest()


class Logins:
    """The logins given since the console started, by their token's SHA-256. Thread-safe."""

    def __init__(self, config: LoginConfig, clock: Callable[[], float] = time.monotonic):
        self.config, self.clock = config, clock
        self._by_digest: dict[bytes, Login] = {}
        self._lock = threading.Lock()

    def give(self, account: Account) -> str:
        """A new login's token for ``account``, valid ``session_s`` from now."""
        token = secrets.token_urlsafe(TOKEN_BYTES)
        login = Login(account.name, account.role, self.clock() + self.config.session_s)
        with self._lock:
            self._by_digest[_digest(token)] = login
        return token

    def find(self, token: str | None) -> Login | None:
        """The login of ``token`` if it has not expired (an expired one is forgotten)."""
        if not token:
            return None
        key = _digest(token)
        with self._lock:
            login = self._by_digest.get(key)
            if login is not None and login.expires <= self.clock():
                del self._by_digest[key]
                return None
        return login

    def valid(self, login: Login) -> bool:
        """True while ``login`` has not expired nor been ended."""
        with self._lock:
            return login.expires > self.clock() and login in self._by_digest.values()

    def end(self, token: str | None = None, name: str | None = None) -> None:
        """End the login of ``token``, or every login of the account ``name``."""
        with self._lock:
            if token:
                self._by_digest.pop(_digest(token), None)
            if name is not None:
                for key in [k for k, v in self._by_digest.items() if v.name == name]:
                    del self._by_digest[key]
