"""Session schema: the one format of session files (see :mod:`app.store` for reading and writing).

A session is the scenario, the unassisted ``baseline``, the demonstration ``trials``, the learnt
``model`` with its ``tube``, and the assisted ``runs``. Arrays are stored as described in
:mod:`app.arrays`. A recording read from a session folder (:mod:`app.storage`) holds its small
fields and loads its arrays from its file when one is first read (:class:`SignalSource`).
"""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Annotated, Any, Literal, Protocol

import numpy as np
from pydantic import (
    AfterValidator,
    Field,
    PrivateAttr,
    StrictInt,
    field_validator,
    model_serializer,
    model_validator,
)

from app.arrays import MAX_COUNT, Series, SignalPlanar, Stored, stored_length
from app.config import AssistanceConfig, AssistGains, Scenario
from app.kinds import RecordingKind
from app.learn.trajectory import TrajectoryModel
from app.metrics import Metrics, drop_metrics
from app.migrate import SCHEMA_VERSION
from app.realtime.timing import LoopTiming

NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
NOTES_MAX_CHARS = 20_000  # the therapist's notes: a few pages of text


def _iso_time(v: str) -> str:
    try:
        datetime.fromisoformat(v)
    except (TypeError, ValueError):
        raise ValueError(f"not an ISO 8601 time: {v!r}") from None
    return v


IsoTime = Annotated[str, AfterValidator(_iso_time)]


_Base = Stored


class SignalSource(Protocol):
    """Where a lazily read recording's arrays come from: ``full()`` gives the whole recording
    (read from its file, checked, cached); ``file`` names that file."""

    file: str

    def full(self) -> Recording: ...

    def once(self) -> Recording:
        """The whole recording for one use: read without being kept (unless already kept)."""
        ...


class Recording(_Base):
    """One baseline, demonstration trial or assisted run, sampled at the control rate."""

    id: int = Field(
        ge=0, le=MAX_COUNT, description="unique within its list; kept when others are discarded"
    )
    kind: RecordingKind
    created: IsoTime = Field(description="ISO 8601 time the recording finished")
    seed: int | None = Field(
        default=None, ge=0, le=MAX_COUNT, description="seed of a scripted demonstration"
    )
    t: Series = Field(description="sample times [s] (float64: exact at any length)")
    master_xy: SignalPlanar = Field(description="master handle position [m]")
    slave_xy: SignalPlanar = Field(description="slave end-effector position [m]")
    token_xy: SignalPlanar = Field(description="token centre (under the coil while carried) [m]")
    f_child_xy: SignalPlanar = Field(description="child's force on the master, F_ch [N]")
    f_master_xy: SignalPlanar = Field(description="master actuator command F_m [N]")
    handle_xy: SignalPlanar | None = Field(
        default=None, description="therapist's hand position [m]"
    )
    f_therapist_xy: SignalPlanar | None = Field(
        default=None, description="therapist's force F_th [N]"
    )
    target_xy: SignalPlanar | None = Field(default=None, description="moving target mu_t [m]")
    x_des_xy: SignalPlanar | None = Field(default=None, description="desired master position [m]")
    phase: Series | None = Field(
        default=None,
        description="model time at which an assisted run's target was taken, where it is not "
        "the sample time (the progress target) [s]",
    )
    dev_tn: SignalPlanar | None = Field(default=None, description="master minus mu_t in T-N [m]")
    f_child_tn: SignalPlanar | None = Field(default=None, description="F_ch in T-N [N]")
    f_therapist_tn: SignalPlanar | None = Field(default=None, description="F_th in T-N [N]")
    pick_time: float | None = Field(default=None, description="token picked in A [s]")
    drop_time: float | None = Field(default=None, description="token dropped in B [s]")
    gains: AssistGains | None = Field(default=None, description="T-N impedance of a run")
    assistance: AssistanceConfig | None = Field(
        default=None,
        description="the assistance law an assisted run ran under (none in files before "
        "version 4: the paper's)",
    )
    model_version: int | None = Field(
        default=None,
        ge=1,
        le=MAX_COUNT,
        description="version of the model an assisted run followed",
    )
    metrics: Metrics
    timing: LoopTiming | None = Field(
        default=None,
        description="how well the real-time loop kept its deadlines while it stepped this "
        "recording (none for a scripted or headless one, and in older files)",
    )
    _source: SignalSource | None = PrivateAttr(default=None)

    # A lazy recording has no arrays in its __dict__: reading one asks its source (the file,
    # through a bounded cache), so a session of hundreds of runs holds only their small fields.
    def __getattr__(self, name: str) -> Any:
        if name in _ARRAYS:
            private = object.__getattribute__(self, "__pydantic_private__")
            source = private.get("_source") if private else None
            if source is not None:
                return getattr(source.full(), name)
        return super().__getattr__(name)

    def _whole(self, once: bool = False) -> Recording:
        """Itself, or for a lazy one its file's recording with the fields set on this copy
        (``model_copy(update=...)``) laid over it."""
        source = self._source
        if source is None:
            return self
        full = source.once() if once else source.full()
        if all(full.__dict__.get(k) is v for k, v in self.__dict__.items()):
            return full
        return Recording.model_construct(**{**full.__dict__, **self.__dict__})

    def __iter__(self):  # dict(rec), as replace() uses, gives every field
        yield from super().__iter__() if self._source is None else self._whole().__iter__()

    @model_serializer(mode="wrap")
    def _serialize(self, handler: Any) -> Any:
        return handler(self._whole())

    def read_once(self) -> Recording:
        """Itself with its arrays in memory, for one pass over many recordings (an export): a
        lazy one is read from its file without entering the cache, so the pass holds one
        recording at a time, not the cache's worth."""
        return self._whole(once=True)

    @property
    def source(self) -> SignalSource | None:
        """The file its arrays are read from, or None if they are held in memory."""
        return self._source

    def signals_loaded(self) -> bool:
        """Whether its arrays are in memory (not read from a file when first needed)."""
        return self._source is None

    @model_validator(mode="before")
    @classmethod
    def _stored_lengths(cls, data: Any) -> Any:
        """Encoded signals of another length than t are refused before any is inflated: a small
        file must not make the reader inflate huge arrays only to refuse them."""
        if isinstance(data, dict):
            names = ("t", "phase", *_SIGNALS)
            lengths = {name: stored_length(data.get(name)) for name in names}
            known = [(name, n) for name, n in lengths.items() if n is not None]
            for name, m in known[1:]:
                first, n = known[0]
                if m != n:
                    raise ValueError(f"{name}: has {m} samples, {first} has {n}")
        return data

    @model_validator(mode="after")
    def _consistent(self) -> Recording:
        # pydantic runs this on every Recording a validated Session holds, each time: a lazy
        # one's file is checked when it is read (app.storage.folder), not read to check it here
        if self._source is not None:
            return self
        n = len(self.t)
        if n < 2:
            raise ValueError(f"t: a recording needs at least 2 samples, has {n}")
        if np.any(np.diff(self.t) <= 0):
            raise ValueError("t: sample times must increase")
        for name in Recording.model_fields:
            value = getattr(self, name)
            if isinstance(value, np.ndarray) and len(value) != n:
                raise ValueError(f"{name}: has {len(value)} samples, t has {n}")
        needs = {
            RecordingKind.DEMONSTRATION: ("handle_xy", "f_therapist_xy"),
            RecordingKind.ASSISTED: ("target_xy", "x_des_xy", "gains"),
            RecordingKind.UNASSISTED: (),
        }[self.kind]
        for name in needs:
            if getattr(self, name) is None:
                raise ValueError(f"{name}: required for a recording of kind '{self.kind}'")
        t0, t1 = float(self.t[0]), float(self.t[-1])
        for name in ("pick_time", "drop_time"):
            v = getattr(self, name)
            if v is not None and not t0 <= v <= t1 + 1.0:
                raise ValueError(f"{name}: {v} s lies outside the recording ({t0}..{t1} s)")
        check_small_fields(self)
        return self


_SIGNALS = [name for name in Recording.model_fields if name.endswith(("_xy", "_tn"))]
_ARRAYS = frozenset(("t", "phase", *_SIGNALS))  # what a lazy recording reads from its file
SMALL_FIELDS = tuple(name for name in Recording.model_fields if name not in _ARRAYS)


def check_small_fields(rec: Any) -> None:
    """The checks of a recording that need none of its arrays (shared with a session folder's
    index, which holds only these fields)."""
    if rec.kind is RecordingKind.ASSISTED and rec.gains is None:
        raise ValueError(f"gains: required for a recording of kind '{rec.kind}'")
    if rec.kind is not RecordingKind.ASSISTED and rec.assistance is not None:
        raise ValueError(f"assistance: only an assisted run has one, not a '{rec.kind}'")
    m = rec.metrics
    if m.success and (rec.drop_time is None or abs(m.time_to_b - rec.drop_time) > 1e-9):
        raise ValueError("metrics.time_to_b: a success needs time_to_b equal to drop_time")


def check_sample_times(label: str, rec: Recording, dt: float) -> None:
    """Samples one control period ``dt`` apart (scenario.control.rate_hz)."""
    step = np.diff(rec.t)
    if np.any(np.abs(step - dt) > 1e-6 * dt):
        raise ValueError(
            f"{label}.t: samples must be {dt * 1e3:g} ms apart (scenario.control.rate_hz)"
        )


class SessionEvent(_Base):
    """Something the session must remember that is not a recording: an emergency stop, its
    release, a change of the safety limits or of the assistance law, a console that stopped
    during a run, a device fault that ended one (``device_fault``), the robots the runs drive
    changed in the console (``device_changed``): additions within schema version 4, files
    without them load as they are."""

    time: IsoTime = Field(description="ISO 8601 time of the event")
    kind: Literal[
        "estop",
        "estop_released",
        "limits_changed",
        "assistance_changed",
        "interrupted",
        "migrated",
        "device_fault",
        "device_changed",
    ]
    during: RecordingKind | None = Field(
        default=None, description="the kind of run in progress, if any"
    )
    sim_time: float | None = Field(default=None, ge=0.0, description="time into that run [s]")
    master_xy: tuple[float, float] | None = Field(
        default=None, description="master handle where it was halted [m]"
    )
    slave_xy: tuple[float, float] | None = Field(
        default=None, description="slave end-effector where it was halted [m]"
    )
    detail: str = Field(default="", max_length=500, description="what happened, for people")
    by: str | None = Field(
        default=None, max_length=40,
        description="who caused it: the account of a remote session, or 'local' (the console "
        "on this machine, a script); none in files from before accounts (unknown)",
    )  # fmt: skip


def _fill_drop_metrics(rec: Recording, placement_speed: float) -> None:
    """Give a recording evaluated before the drop metrics existed (``controlled`` unknown) its
    speed at the drop, the token's travel and ``controlled``, from its stored arrays."""
    m = rec.metrics
    if m.controlled is not None or m.drop_speed is not None:
        return
    try:
        found = drop_metrics(rec.t, rec.slave_xy, rec.token_xy, rec.drop_time, m.success,
                             placement_speed)  # fmt: skip
    except ValueError:  # a single sample has no speed: the fields stay unknown
        return
    rec.metrics = m.model_copy(update=found)


class Session(_Base):
    """Everything recorded in one session with one child."""

    schema_version: StrictInt = Field(
        description=f"file format version; this program writes {SCHEMA_VERSION}"
    )
    name: str = Field(description="file name stem in the session store")
    created: IsoTime = Field(description="ISO 8601 creation time")
    scenario: Scenario
    baseline: Recording | None = None
    trials: list[Recording] = Field(default_factory=list)
    model: TrajectoryModel | None = None
    models_learnt: int = Field(
        default=0,
        ge=0,
        le=MAX_COUNT,
        description="how many models were learnt in this session (the last one's version)",
    )
    runs: list[Recording] = Field(default_factory=list)
    events: list[SessionEvent] = Field(
        default_factory=list, description="emergency stops and safety-limit changes, in order"
    )
    notes: str = Field(
        default="",
        max_length=NOTES_MAX_CHARS,
        description="the therapist's notes and goals for this session, as typed (none in "
        "older files)",
    )

    @field_validator("schema_version")
    @classmethod
    def _version(cls, v: int) -> int:
        if v != SCHEMA_VERSION:
            raise ValueError(
                f"schema version {v} is not supported here (this model validates version "
                f"{SCHEMA_VERSION}; app.store migrates older files)"
            )
        return v

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        return check_name(v)

    @model_validator(mode="after")
    def _consistent(self) -> Session:
        if self.baseline is not None and self.baseline.kind is not RecordingKind.UNASSISTED:
            raise ValueError("baseline: must be a recording of kind 'unassisted'")
        for label, items, kind in (
            ("trials", self.trials, RecordingKind.DEMONSTRATION),
            ("runs", self.runs, RecordingKind.ASSISTED),
        ):
            for i, r in enumerate(items):
                if r.kind != kind:
                    raise ValueError(f"{label}.{i}: must be of kind '{kind}', is '{r.kind}'")
            ids = [r.id for r in items]
            if len(set(ids)) != len(ids):
                raise ValueError(f"{label}: ids must be unique, got {ids}")
        if self.model is not None:
            missing = sorted(set(self.model.trial_ids) - {t.id for t in self.trials})
            if missing:
                raise ValueError(f"model.trial_ids: trials {missing} are not in the session")
        if self.model is not None and self.model.version > self.models_learnt:
            raise ValueError("model.version: larger than models_learnt")
        for i, r in enumerate(self.runs):
            if r.model_version is not None and r.model_version > self.models_learnt:
                raise ValueError(f"runs.{i}.model_version: newer than any model of the session")
        for label, rec in self.recordings():
            if rec.signals_loaded():  # a lazy one is checked when its file is read
                check_sample_times(label, rec, self.scenario.control.dt)
                _fill_drop_metrics(rec, self.scenario.trial.placement_speed)
        return self

    def recordings(self) -> list[tuple[str, Recording]]:
        """Every recording with its place in the file: baseline, trials.i, runs.i."""
        out = [("baseline", self.baseline)] if self.baseline is not None else []
        out += [(f"trials.{i}", r) for i, r in enumerate(self.trials)]
        return out + [(f"runs.{i}", r) for i, r in enumerate(self.runs)]

    @classmethod
    def new(cls, name: str, scenario: Scenario) -> Session:
        """An empty session; its child starts rested (``child.effort.prior_effort`` 0)."""
        if scenario.child.effort.prior_effort:
            data = scenario.model_dump()
            data["child"]["effort"]["prior_effort"] = 0.0
            scenario = Scenario.model_validate(data)
        return cls(schema_version=SCHEMA_VERSION, name=name, created=now_iso(), scenario=scenario)


def replace(record: _Base, /, **changes) -> _Base:
    """A validated copy of a session model with some fields changed.

    Unlike ``model_copy(update=...)`` this runs the validators, so new arrays are checked and
    rounded to their stored precision (the file then round-trips exactly).
    """
    return type(record).model_validate({**dict(record), **changes})


def with_timing(session: Session, where: str, timing: LoopTiming | None) -> Session:
    """``session`` with the loop's deadline figures ``timing`` on its newest recording of
    ``where`` ("baseline", "trials" or "runs"); itself when ``timing`` is None."""
    if timing is None:
        return session
    if where == "baseline":
        return session.model_copy(
            update={"baseline": session.baseline.model_copy(update={"timing": timing})}
        )
    items = getattr(session, where)
    newest = items[-1].model_copy(update={"timing": timing})
    return session.model_copy(update={where: [*items[:-1], newest]})


def now_iso() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.now(UTC).replace(microsecond=0).isoformat()


def check_name(name: str) -> str:
    """A session name is a plain file stem: letters, digits, '_', '-', '.'; no paths."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ValueError(
            f"session name {name!r} is not allowed: use 1-64 letters, digits, '_', '-' or '.', "
            "starting with a letter or digit"
        )
    return name
