"""Session files of older schema versions, brought up to the current one before validation.

Each step takes the raw JSON object of version n to version n + 1 without judging it: the
schema's validation afterwards says what is wrong, field by field. A version this program does
not know (newer, or never written) is refused with a message that says what to do.

- 1 -> 2: the master's force limit moved from ``scenario.control`` to the new
  ``scenario.safety`` (a limit over version 2's 100 N is lowered to it); sessions record
  ``events`` (emergency stops, limit changes); a pseudonym that breaks version 2's rules (it may
  be a real name) is replaced by a random code; both changes are noted in ``events``;
  files written before ``models_learnt`` existed get the newest model version they mention.
- 2 -> 3: ids count from 1, as the console shows them (every recording's id and the model's
  ``trial_ids`` are raised by one); the model may carry its learning ``notes`` (none in older
  files).
- 3 -> 4: an assisted run may store the ``phase`` of a target that waits for the child and the
  ``assistance`` law it ran under, and the scenario may hold ``assistance`` and the child's
  ``effort`` and ``spasticity``; older files have none of them, which means the paper's law and
  child: nothing to change.
- within 4 (no step): the metrics gained ``controlled``, ``drop_speed`` and ``token_travel``
  (optional; a file read whole without them gets them from its arrays, :mod:`app.session`), the
  scenario the token's ``field.token_floor_friction`` and ``token_restitution`` and
  ``trial.placement_speed`` (absent: the defaults; a stored ``token_friction`` keeps its meaning,
  a viscous drag). A new version would make every version-4 session folder unreadable (folders
  are written in the current version only), and no stored value changes meaning.
- within 4 (no step): the fading help gained a second rule (``adapt.rule``, default
  ``progressive``) and the waiting target a second pace (``waiting``, default ``follow``). A
  stored law that does not name them ran the only ones version 4 had: read from a file (the
  validation context :data:`app.config_assist.STORED`), it gets ``rule = "error"`` and
  ``waiting = "lead"``; a law given as input (a scenario file, the console) gets the defaults.
  Every file written since names both, so the presence of the field tells them apart in single
  files and in session folders alike (whose recordings are files of their own).
- within 4 (no step): a session may hold the therapist's ``notes`` and goals, and the child's
  effort may tire (``effort.fatigue``, ``effort.prior_effort``); older files have none, which
  means no notes and a child who does not tire.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from app.config import MAX_FORCE_LIMIT, PSEUDONYM

SCHEMA_VERSION = 4
OLDEST_READABLE = 1


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class SchemaVersionError(ValueError):
    """The file's schema version cannot be read by this program."""


def _v1_to_v2(raw: dict[str, Any]) -> dict[str, Any]:
    raw = dict(raw)
    notes: list[str] = []
    scenario = raw.get("scenario")
    if isinstance(scenario, dict):
        scenario = dict(scenario)
        control = scenario.get("control")
        if isinstance(control, dict) and "master_force_limit" in control:
            control = dict(control)
            safety = scenario.get("safety")
            safety = dict(safety) if isinstance(safety, dict) else {}
            limit = control.pop("master_force_limit")
            if _number(limit) and limit > MAX_FORCE_LIMIT:  # version 1 allowed up to 500 N
                notes.append(f"the master's force limit of {limit:g} N was lowered to "
                             f"{MAX_FORCE_LIMIT:g} N, the largest version 2 allows")  # fmt: skip
                limit = MAX_FORCE_LIMIT
            safety.setdefault("master_force_limit", limit)
            scenario["control"], scenario["safety"] = control, safety
        child = scenario.get("child")
        pseudonym = child.get("pseudonym") if isinstance(child, dict) else None
        if isinstance(pseudonym, str) and not PSEUDONYM.fullmatch(pseudonym):
            # version 1 took any text: one that breaks the rules may be a real name, so it is
            # replaced by a random code (one derived from it could be reversed by guessing)
            code = "child-" + secrets.token_hex(3)
            scenario["child"] = {**child, "pseudonym": code}
            notes.append(f"the pseudonym did not follow the rules of version 2 and was replaced "
                         f"by {code}")  # fmt: skip
        raw["scenario"] = scenario
    events = raw.get("events")
    if not isinstance(events, list):
        events = [] if events is None else events
    if notes and isinstance(events, list):
        when = datetime.now(UTC).replace(microsecond=0).isoformat()
        detail = "read from schema version 1: " + "; ".join(notes)
        events = [*events, {"time": when, "kind": "migrated", "detail": detail}]
    raw["events"] = events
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


def _v2_to_v3(raw: dict[str, Any]) -> dict[str, Any]:
    raw = dict(raw)

    def bumped(rec: Any) -> Any:
        if isinstance(rec, dict) and _number(rec.get("id")) and rec["id"] >= 0:
            return {**rec, "id": rec["id"] + 1}
        return rec  # validation says what is wrong with it

    if "baseline" in raw:
        raw["baseline"] = bumped(raw["baseline"])
    for name in ("trials", "runs"):
        if isinstance(raw.get(name), list):
            raw[name] = [bumped(r) for r in raw[name]]
    model = raw.get("model")
    if isinstance(model, dict) and isinstance(model.get("trial_ids"), list):
        ids = model["trial_ids"]
        raw["model"] = {**model, "trial_ids": [i + 1 if _number(i) else i for i in ids]}
    raw["schema_version"] = 3
    return raw


def _v3_to_v4(raw: dict[str, Any]) -> dict[str, Any]:
    return {**raw, "schema_version": 4}  # new fields only, whose absence is the paper's law


def _shown(value: Any) -> str:
    """repr(value), its middle cut out if long (a file may hold a number of 4000 digits)."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}...{text[-10:]}"


MIGRATIONS: dict[int, Callable[[dict[str, Any]], dict[str, Any]]] = {
    1: _v1_to_v2,
    2: _v2_to_v3,
    3: _v3_to_v4,
}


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
