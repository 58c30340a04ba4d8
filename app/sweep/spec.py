"""The sweep spec: a base scenario, a grid and random draws of dotted scenario keys, gains, seeds.

Every case's scenario is built here and validated as a scenario file is, before anything runs;
a problem is reported with its place in the spec (``grid.child.stifness: ...``).
"""

from __future__ import annotations

import itertools
import json
import math
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from app.assist.presets import table1_presets
from app.config import (
    AssistanceConfig,
    Scenario,
    ScenarioFileError,
    format_validation_error,
    load_scenario,
)
from app.sweep.keys import (  # noqa: F401 - SpecError and the key helpers are imported from here
    SpecError,
    check_key,
    field_errors,
    flatten,
    get_path,
    rebuild,
    set_path,
    uniform_ranges,
)

DEFAULT_BASE = "default"
MAX_CASES = 100_000
SEED_BOUND = 2**63  # the CLI's bound on a scripted therapist's seed


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class RandomSpec(_Spec):
    """``n`` cases drawn uniformly from ``uniform`` (pairs element-wise), generator seeded by
    ``seed``."""

    n: int = Field(ge=1, le=MAX_CASES, description="number of random cases")
    label: str | None = Field(
        default=None, max_length=40, description="the cases' group, in the rows' group column"
    )
    seed: int = Field(default=0, ge=0, lt=SEED_BOUND, description="seed of the draws")
    uniform: dict[str, list[Any]] = Field(
        min_length=1,
        description="dotted key -> [low, high], or one [low, high] per entry of a pair",
    )


MAX_SERIES = 50  # runs in one series at most
PAPER_LAW = "paper"


class SeriesStart(StrEnum):
    """Where a law's series starts."""

    PRESET = "preset"  # the gains setting of the sweep (a Table 1 row)
    LEAST = "least"  # app.suggest.least_help's pick for the child (the preset if none)


class LawSpec(_Spec):
    """An assistance law of the sweep: settings of ``scenario.assistance`` over the base's, and
    the number of runs in a row (a series; with ``adapt.enabled`` each run adapts the gains)."""

    start: SeriesStart = Field(
        default=SeriesStart.PRESET,
        description="'preset': the series starts from the gains setting; 'least': from the "
        "gentlest scale of the T<N family that brings this child to B (Suggest's search)",
    )

    assistance: dict[str, Any] = Field(
        default_factory=dict, description="scenario.assistance values over the base's"
    )
    runs: int = Field(default=1, ge=1, le=MAX_SERIES, description="assisted runs in a row")


class SweepSpec(_Spec):
    """A population sweep (see docs/sweeps.md)."""

    base: str = Field(
        default=DEFAULT_BASE,
        description="'default' or a scenario JSON file (relative to the spec's folder)",
    )
    grid: dict[str, list[Any]] | None = Field(
        default=None, description="dotted key -> values; the cases are their cartesian product"
    )
    random: RandomSpec | list[RandomSpec] | None = Field(
        default=None,
        description="random draws: one block, or several (e.g. groups of a population)",
    )
    gains: list[str] = Field(min_length=1, description="Table 1 settings, one assisted run each")
    laws: dict[str, LawSpec] = Field(
        default_factory=lambda: {PAPER_LAW: LawSpec()},
        min_length=1,
        description="assistance laws by name; every gains setting runs under each",
    )
    demo_seeds: list[int] = Field(
        default=[0], min_length=1, description="one series of demonstrations per seed"
    )
    seed: int = Field(
        default=0,
        ge=0,
        lt=SEED_BOUND,
        description="entropy of the per-case seeds (numpy SeedSequence, spawn key = case)",
    )

    @model_validator(mode="before")
    @classmethod
    def _random_blocks(cls, data: Any) -> Any:
        """One block or a list of blocks, each validated with its place (``random.n``,
        ``random.1.n``), not with both forms' errors."""
        if not isinstance(data, dict) or data.get("random") is None:
            return data
        given = data["random"]
        many = isinstance(given, list)
        blocks, lines = [], []
        for i, block in enumerate(given if many else [given]):
            where = f"random.{i}" if many else "random"
            try:
                blocks.append(RandomSpec.model_validate(block))
            except ValidationError as e:
                lines += [f"{where}.{line}" for line in format_validation_error(e).splitlines()]
        if lines:
            raise ValueError("\n".join(lines))
        return {**data, "random": blocks if many else blocks[0]}

    def blocks(self) -> list[tuple[str, RandomSpec]]:
        """The random blocks with their place in the spec (``random`` or ``random.2``)."""
        if self.random is None:
            return []
        if isinstance(self.random, RandomSpec):
            return [("random", self.random)]
        return [(f"random.{i}", block) for i, block in enumerate(self.random)]

    @model_validator(mode="after")
    def _check(self) -> SweepSpec:
        presets = table1_presets()
        for i, name in enumerate(self.gains):
            if name not in presets:
                raise ValueError(
                    f"gains.{i}: {name!r} is not a Table 1 setting; use one of: "
                    + ", ".join(presets)
                )
        for label, items in (("gains", self.gains), ("demo_seeds", self.demo_seeds)):
            if len(set(items)) != len(items):
                raise ValueError(f"{label}: each entry may appear once, got {items}")
        for i, s in enumerate(self.demo_seeds):
            if not 0 <= s < SEED_BOUND:
                raise ValueError(f"demo_seeds.{i}: {s} is out of range: use 0 <= seed < 2**63")
        for name, law in self.laws.items():
            if not name.strip() or len(name) > 40:
                raise ValueError(f"laws: {name!r}: a law's name is 1-40 characters")
            try:
                law_assistance(AssistanceConfig(), law)
            except ValidationError as e:
                lines = format_validation_error(e).splitlines()
                raise ValueError(
                    "\n".join(f"laws.{name}.assistance.{line}" for line in lines)
                ) from None
        for key, values in (self.grid or {}).items():
            if not values:
                raise ValueError(f"grid.{key}: give at least one value")
        if self.grid is None and self.random is None:
            raise ValueError("nothing to run: give a grid (an empty one runs the base) or random")
        return self


class Case(_Spec):
    """One scenario of the sweep, all a worker needs to run it."""

    index: int = Field(ge=0)
    params: dict[str, Any] = Field(description="the swept keys' values, flattened")
    group: str | None = Field(default=None, description="the label of its random block")
    scenario: Scenario
    gains: list[str]
    laws: dict[str, LawSpec] = Field(default_factory=lambda: {PAPER_LAW: LawSpec()})
    demo_seeds: list[int]
    entropy: int = Field(ge=0, description="the spec's seed")

    @property
    def n_rows(self) -> int:
        """Rows of a finished case: per demo seed a baseline, the demonstrations, the runs."""
        runs = len(self.gains) * sum(law.runs for law in self.laws.values())
        return len(self.demo_seeds) * (1 + self.scenario.n_demonstrations + runs)

    def law_scenario(self, name: str) -> Scenario:
        """The case's scenario under law ``name``."""
        assistance = law_assistance(self.scenario.assistance, self.laws[name])
        return self.scenario.model_copy(update={"assistance": assistance})


def _merged(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def law_assistance(base: AssistanceConfig, law: LawSpec) -> AssistanceConfig:
    """``base`` with the law's settings laid over it, validated."""
    return AssistanceConfig.model_validate(_merged(base.model_dump(), law.assistance))


# --- loading and cases ---------------------------------------------------------------------


def load_spec(path: str | Path) -> tuple[SweepSpec, Scenario]:
    """The spec in file ``path`` and its base scenario (raises SpecError with the place)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise SpecError(f"{path}: cannot be read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not a UTF-8 text file (a sweep spec is JSON)") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise SpecError(
            f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})"
        ) from None
    return parse_spec(data, path.parent)


def parse_spec(data: Any, folder: Path = Path(".")) -> tuple[SweepSpec, Scenario]:
    """Validate a spec given as parsed JSON; ``folder`` resolves a relative ``base``."""
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as e:
        raise SpecError(format_validation_error(e)) from None
    return spec, load_base(spec, folder)


def load_base(spec: SweepSpec, folder: Path) -> Scenario:
    """The spec's base scenario."""
    if spec.base == DEFAULT_BASE:
        return Scenario()
    try:
        return load_scenario(folder / spec.base)
    except ScenarioFileError as e:
        raise SpecError("base: " + str(e).replace("\n", "\n  ")) from None


def make_cases(spec: SweepSpec, base: Scenario) -> list[Case]:
    """Every case of the sweep, validated (raises SpecError listing the problems)."""
    base_dict = base.model_dump(mode="json")
    grid = spec.grid or {}
    blocks = spec.blocks()
    paths = {("grid", k): check_key(k, "grid") for k in grid}
    for where, block in blocks:
        paths |= {(f"{where}.uniform", k): check_key(k, f"{where}.uniform") for k in block.uniform}
    n_cases = (math.prod(map(len, grid.values())) if spec.grid is not None else 0) + sum(
        block.n for _, block in blocks
    )
    if n_cases > MAX_CASES:
        raise SpecError(f"the spec makes {n_cases} cases; at most {MAX_CASES} are allowed")
    errors: list[str] = []
    for key, values in grid.items():  # each value on its own, against the base
        for v in values:
            errors += [f"grid.{key}: {json.dumps(v)}: {e}" for e in
                       field_errors(base_dict, paths["grid", key], v)]  # fmt: skip
    shapes = {}
    block_ranges = []
    for where, block in blocks:
        ranges = {}
        for key, rng_spec in block.uniform.items():
            parts = paths[f"{where}.uniform", key]
            shapes[key] = get_path(base_dict, parts)
            ranges[key] = uniform_ranges(key, rng_spec, shapes[key], where)
            for end in (0, 1):  # the bounds of each field hold over an interval: test its ends
                v = rebuild(shapes[key], iter([r[end] for r in ranges[key]]))
                errors += [f"{where}.uniform.{key}: {json.dumps(rng_spec)}: {e}" for e in
                           field_errors(base_dict, parts, v)]  # fmt: skip
        block_ranges.append(ranges)
    if errors:
        raise SpecError("\n".join(dict.fromkeys(errors)))

    values: list[dict[str, Any]] = []
    groups: list[str | None] = []
    if spec.grid is not None:
        combos = itertools.product(*grid.values())  # the first key varies slowest
        values += [dict(zip(grid, combo, strict=True)) for combo in combos]
        groups += [None] * (len(values))
    for (_, block), ranges in zip(blocks, block_ranges, strict=True):
        rng = np.random.default_rng(block.seed)
        for _ in range(block.n):  # draws in the spec's key order, entry by entry
            draw = {k: [float(rng.uniform(lo, hi)) for lo, hi in r] for k, r in ranges.items()}
            values.append({k: rebuild(shapes[k], iter(v)) for k, v in draw.items()})
            groups.append(block.label)
    swept = {k: p for (_, k), p in paths.items()}
    cases = []
    for i, case_values in enumerate(values):
        data = base_dict
        for k, v in case_values.items():
            data = set_path(data, swept[k], v)
        try:
            scenario = Scenario.model_validate(data)
        except ValidationError as e:
            shown = ", ".join(f"{k}={json.dumps(v)}" for k, v in case_values.items())
            lines = format_validation_error(e).replace("\n", "\n  ")
            errors.append(f"case {i} ({shown}): invalid scenario\n  {lines}")
            continue
        params: dict[str, Any] = {}
        for k, p in swept.items():
            params |= flatten(k, get_path(scenario, p))
        cases.append(
            Case(
                index=i,
                params=params,
                group=groups[i],
                scenario=scenario,
                gains=spec.gains,
                laws=spec.laws,
                demo_seeds=spec.demo_seeds,
                entropy=spec.seed,
            )
        )
    if errors:
        shown = errors[:10] + ([f"... and {len(errors) - 10} more"] if len(errors) > 10 else [])
        raise SpecError("\n".join(shown))
    return cases


def param_columns(spec: SweepSpec, base: Scenario) -> list[str]:
    """The flattened names of the swept keys, in the spec's order (grid, then random)."""
    keys = list(spec.grid or {}) + [k for _, block in spec.blocks() for k in block.uniform]
    out: list[str] = []
    for k in dict.fromkeys(keys):
        out += [c for c in flatten(k, get_path(base, tuple(k.split(".")))) if c not in out]
    return out


def inert_warnings(cases: list[Case]) -> list[str]:
    """Swept tremor settings that do nothing: the child's tremor needs both a frequency and an
    amplitude (``SpringChild.force`` adds it only when ``tremor_hz > 0``)."""
    swept = set().union(*(c.params for c in cases)) if cases else set()
    out = []
    child = [c.scenario.child for c in cases]
    silent = [c for c in child if c.tremor_amplitude > 0 and c.tremor_hz == 0]
    if silent:
        out.append(
            f"child.tremor_amplitude > 0 with child.tremor_hz = 0 in {len(silent)} of "
            f"{len(cases)} cases: no tremor without a frequency; sweep or set child.tremor_hz"
        )
    if "child.tremor_hz" in swept:
        still = [c for c in child if c.tremor_amplitude == 0]
        if still:
            out.append(
                f"child.tremor_hz is swept but child.tremor_amplitude is 0 in {len(still)} of "
                f"{len(cases)} cases: no tremor without an amplitude"
            )
    return out
