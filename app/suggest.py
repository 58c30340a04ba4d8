"""Suggest gains: the current setting and the six Table 1 settings previewed for one child and
model, and the gentlest of those that bring the child to B.

Each setting is the whole assisted run of the preview (``pipeline.record_assisted``, Fig. 5).

:func:`least_help` (and ``suggest_gains(..., search=True)``) also searches, beyond the six, the
gentlest scale of the T<N family that brings the child to B with a margin: the family's gains
times s on the geometric grid :data:`SCALE_GRID` (m, c and k scaled together, so (31) and (32)
keep their values), by bisection on the grid (success assumed to grow with s: about log2 of the
grid's size previews). The pick reaches B at least ``margin`` seconds before the time
allowance; the grid's next gentler scale does not.
"Gentlest" is the lowest peak force the master pushes the child's hand with (the peak of
|F_master|, ``Metrics.peak_f_master``); settings equal to the shown precision (0.01 N) go to the
lower stiffness k_T + k_N, then to the order of the list (the current setting first, then Table
1's order).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.assist.adapt import scaled_gains
from app.assist.presets import preset_words, table1, table1_presets
from app.config import AssistGains, Scenario
from app.learn.trajectory import TrajectoryModel
from app.pipeline import record_assisted
from app.sim.world import SimRun, World

CURRENT = "current setting"
LEAST = "least help"  # the searched scale of the T<N family
SCALE_GRID = tuple(float(v) for v in np.geomspace(1 / 16, 4.0, 25))  # T<N x s: 1, 2, 4 on it [-]
MARGIN_S = 1.0  # the least help reaches B at least this long before the time allowance [s]
FORCE_DECIMALS = 2  # peak forces equal to 0.01 N are a tie (the table shows 0.01 N)


@dataclass(frozen=True)
class Candidate:
    """One previewed setting."""

    name: str  # CURRENT or a Table 1 preset's name
    gains: AssistGains
    reaches_b: bool  # the token was dropped in B
    time_to_b: float | None  # [s]
    peak_force: float  # peak |F_master| on the child's hand [N]

    @property
    def stiffness(self) -> float:
        """k_T + k_N [N/m], the tie-break."""
        return self.gains.tangential.k + self.gains.normal.k


@dataclass(frozen=True)
class Suggestion:
    """Every setting previewed, the pick (None if none reaches B) and the time it took."""

    candidates: tuple[Candidate, ...]
    pick: Candidate | None
    seconds: float

    def table(self) -> str:
        """A markdown table: setting, reaches B, peak force; the pick marked."""
        rows = ["| setting | reaches B | peak force |", "|---|---|---|"]
        for c in self.candidates:
            name = preset_words(c.gains.preset) if c.gains.preset else "own values"
            if c.name.startswith(LEAST):
                name = c.name
            elif c.name == CURRENT:
                name = f"current setting: {name}"
            mark = " ✔ pick" if c is self.pick else ""
            where = f"yes, {c.time_to_b:.1f}\u00a0s" if c.reaches_b else "no"
            rows.append(f"| {name}{mark} | {where} | {c.peak_force:.2f}\u00a0N |")
        return "\n".join(rows)


def settings(current: AssistGains) -> list[tuple[str, AssistGains]]:
    """The current setting, then the six Table 1 settings."""
    return [(CURRENT, current), *table1_presets().items()]


def candidate(name: str, gains: AssistGains, record: SimRun) -> Candidate:
    """The figures of one previewed run."""
    peak = float(np.max(np.linalg.norm(record.signals["f_master_xy"], axis=1)))
    return Candidate(
        name, gains, record.token_in_b, record.drop_time if record.token_in_b else None, peak
    )


def gentlest(candidates: Sequence[Candidate]) -> Candidate | None:
    """Of the candidates that reach B, the lowest peak force, then the lowest stiffness."""
    reaching = [c for c in candidates if c.reaches_b]
    if not reaching:
        return None
    return min(reaching, key=lambda c: (round(c.peak_force, FORCE_DECIMALS), c.stiffness))


def _simulate(
    scenario: Scenario, model: TrajectoryModel, batch: list[tuple[str, AssistGains]]
) -> list[Candidate]:
    world = World(scenario)  # one world for the batch, reset for each run
    return [candidate(n, g, record_assisted(scenario, model, g, world)) for n, g in batch]


def family_gains(scale: float) -> AssistGains:
    """Table 1's T<N family at scale s (s = 1, 2, 3: its rows), m, c and k times s."""
    base = table1("T<N", 1)
    return AssistGains(
        tangential=scaled_gains(base.tangential, scale), normal=scaled_gains(base.normal, scale)
    )


@dataclass(frozen=True)
class LeastHelp:
    """The search's previews (scale, candidate) in the order run, its pick and its time."""

    tried: tuple[tuple[float, Candidate], ...]
    pick: Candidate | None
    scale: float | None
    seconds: float


def least_help(
    scenario: Scenario,
    model: TrajectoryModel,
    *,
    grid: Sequence[float] = SCALE_GRID,
    margin: float = MARGIN_S,
    world: World | None = None,
) -> LeastHelp:
    """The gentlest scale of the T<N family on ``grid`` (ascending) whose preview reaches B at
    least ``margin`` before the time limit, by bisection (module doc); None if the largest does
    not."""
    start = time.perf_counter()
    world = world or World(scenario)
    allowance = scenario.trial.time_limit - margin
    tried: dict[int, Candidate] = {}
    order: list[tuple[float, Candidate]] = []

    def ok(i: int) -> bool:
        if i not in tried:
            g = family_gains(grid[i])
            c = candidate(f"{LEAST}: T<N × {grid[i]:.2f}", g,
                          record_assisted(scenario, model, g, world))  # fmt: skip
            tried[i] = c
            order.append((grid[i], c))
        c = tried[i]
        return c.reaches_b and c.time_to_b is not None and c.time_to_b <= allowance

    lo, hi = -1, len(grid) - 1  # invariant: grid[lo] fails (or none), grid[hi] succeeds
    if not ok(hi):
        return LeastHelp(tuple(order), None, None, time.perf_counter() - start)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return LeastHelp(tuple(order), tried[hi], grid[hi], time.perf_counter() - start)


def suggest_gains(
    scenario: Scenario,
    model: TrajectoryModel,
    current: AssistGains,
    *,
    search: bool = False,
) -> Suggestion:
    """Preview the current setting and Table 1 for this child and model (with ``search``,
    also :func:`least_help`'s pick); pick the gentlest that reaches B. A setting equal to a
    Table 1 row is simulated once (about 0.1 s a run of 7 s, 0.2 s one that runs to the 12 s
    limit)."""
    start = time.perf_counter()
    wanted = settings(current)
    unique: list[tuple[str, AssistGains]] = []
    for name, gains in wanted:
        if not any(_same(gains, g) for _, g in unique):
            unique.append((name, gains))
    done = _simulate(scenario, model, unique)
    by_gains = [(c.gains, c) for c in done]
    out = []
    for name, gains in wanted:
        found = next(c for g, c in by_gains if _same(g, gains))
        out.append(Candidate(name, gains, found.reaches_b, found.time_to_b, found.peak_force))
    if search:
        found = least_help(scenario, model).pick
        if found is not None:
            out.append(found)
    out_t = tuple(out)
    return Suggestion(out_t, gentlest(out_t), time.perf_counter() - start)


def _same(a: AssistGains, b: AssistGains) -> bool:
    """The same impedance (the preset's name aside)."""
    return a.tangential == b.tangential and a.normal == b.normal
