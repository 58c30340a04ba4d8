"""Session files of older schema versions, brought up to the current one before validation.

Each step takes the raw JSON object of version n to version n + 1 without judging it: the
schema's validation afterwards says what is wrong, field by field. A version this program does
not know (newer, or never written) is refused with a message that says what to do.

- 1 -> 2: the master's force limit moved from ``scenario.control`` to the new
  ``scenario.safety``; sessions record ``events`` (emergency stops, limit changes); files written
  before ``models_learnt`` existed get the newest model version they mention.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

SCHEMA_VERSION = 2
OLDEST_READABLE = 1


class SchemaVersionError(ValueError):
    """The file's schema version cannot be read by this program."""


def _v1_to_v2(raw: dict[str, Any]) -> dict[str, Any]:
    raw = dict(raw)
    scenario = raw.get("scenario")
    if isinstance(scenario, dict):
        scenario = dict(scenario)
        control = scenario.get("control")
        if isinstance(control, dict) and "master_force_limit" in control:
            control = dict(control)
            safety = scenario.get("safety")
            safety = dict(safety) if isinstance(safety, dict) else {}
            safety.setdefault("master_force_limit", control.pop("master_force_limit"))
            scenario["control"], scenario["safety"] = control, safety
        raw["scenario"] = scenario
    raw.setdefault("events", [])
    if "models_learnt" not in raw:
        versions = [0]
        model = raw.get("model")
        if isinstance(model, dict) and isinstance(model.get("version", 1), int):
            versions.append(model.get("version", 1))
        runs = raw.get("runs")
        for run in runs if isinstance(runs, list) else []:
            if isinstance(run, dict) and isinstance(run.get("model_version"), int):
                versions.append(run["model_version"])
        raw["models_learnt"] = max(versions)
    raw["schema_version"] = 2
    return raw


def _shown(value: Any) -> str:
    """repr(value), its middle cut out if long (a file may hold a number of 4000 digits)."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}...{text[-10:]}"


MIGRATIONS: dict[int, Callable[[dict[str, Any]], dict[str, Any]]] = {1: _v1_to_v2}


def migrate(raw: dict[str, Any]) -> tuple[dict[str, Any], int]:
    """The raw session brought to SCHEMA_VERSION, and the version it was written in."""
    version = raw.get("schema_version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise SchemaVersionError(
            "schema_version: must be a whole number written without a decimal point, got "
            f"{_shown(version)} "
            f"(this program reads versions {OLDEST_READABLE} to {SCHEMA_VERSION})"
        )
    if version > SCHEMA_VERSION:
        raise SchemaVersionError(
            f"schema_version: {_shown(version)} was written by a newer version of this "
            f"program, which reads versions {OLDEST_READABLE} to {SCHEMA_VERSION}: update it "
            "to open this file"
        )
    if version < OLDEST_READABLE:
        raise SchemaVersionError(
            f"schema_version: {_shown(version)} is not a version this program ever wrote "
            f"(it reads versions {OLDEST_READABLE} to {SCHEMA_VERSION})"
        )
    written = version
    while version < SCHEMA_VERSION:
        raw = MIGRATIONS[version](raw)
        version += 1
    return raw, written
