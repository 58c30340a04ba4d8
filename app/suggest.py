"""Suggest gains: the current setting and the six Table 1 settings previewed for one child and
model, and the gentlest of those that bring the child to B; with ``grid``, also a map of
:data:`GRID_N` x :data:`GRID_N` settings of k_T x k_N (:func:`gain_map`).

Each setting is the whole assisted run of the preview (``pipeline.record_assisted``, Fig. 5),
stepped on the batch simulator (:mod:`app.sim.batch`, the same samples as the reference
World; a law it does not step runs on the reference engine).

**The map.** k_T and k_N on a geometric grid between the config's stiffness bounds
(``assistance.adapt.k_min`` .. ``k_max``); each direction's mass and damping from the design
rule (31)-(32) with Table 1's damping ratio and natural frequency (xi = 0.7, omega_n = 2 rad/s,
read from Table 1's rows): m = k / omega_n^2, c = 2 xi sqrt(m k). A setting outside the
impedance's bounds (``ImpedanceGains``) is left out; the safety layer's force and speed limits
act in every preview as in a real run. The pick is the gentlest of every setting previewed
(the seven and the map), by the rule below.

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
from pydantic import ValidationError

from app.assist.adapt import scaled_gains
from app.assist.presets import design, preset_words, table1, table1_presets
from app.config import AssistGains, Scenario
from app.learn.trajectory import TrajectoryModel
from app.pipeline import record_assisted
from app.sim.batch.runs import BatchRun, assisted_runs, fallback_reason
from app.sim.world import SimRun, World

CURRENT = "current setting"
LEAST = "least help"  # the searched scale of the T<N family
SCALE_GRID = tuple(float(v) for v in np.geomspace(1 / 16, 4.0, 25))  # T<N x s: 1, 2, 4 on it [-]
MARGIN_S = 1.0  # the least help reaches B at least this long before the time allowance [s]
FORCE_DECIMALS = 2  # peak forces equal to 0.01 N are a tie (the table shows 0.01 N)
GRID_N = 21  # the map's k_T and k_N values each: 441 settings
SEARCHED = "searched"  # the map's gentlest setting, by name in the table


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
    map: GainMap | None = None  # with ``grid``: every setting of the map

    def table(self) -> str:
        """A markdown table: setting, reaches B, peak force; the pick marked."""
        rows = ["| setting | reaches B | peak force |", "|---|---|---|"]
        for c in self.candidates:
            name = preset_words(c.gains.preset) if c.gains.preset else "own values"
            if c.name.startswith((LEAST, SEARCHED)):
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


def previewed(name: str, gains: AssistGains, run: BatchRun) -> Candidate:
    """The figures of one run of the batch simulator."""
    return Candidate(
        name, gains, run.token_in_b, run.drop_time if run.token_in_b else None, run.peak_force
    )


def _simulate(
    scenario: Scenario, model: TrajectoryModel, batch: list[tuple[str, AssistGains]]
) -> list[Candidate]:
    runs = assisted_runs([(scenario, model, g) for _, g in batch], record=False)
    return [previewed(n, g, r) for (n, g), r in zip(batch, runs, strict=True)]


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
    least ``margin`` before the time limit; None if none does.

    On the batch simulator every scale of the grid is previewed at once and the pick is the
    smallest that reaches B in time (so the next gentler scale does not): the bisection's pick
    when success grows with the scale, a gentler one when it does not. A law the batch does
    not step is bisected on the reference engine (module doc), ``world`` reused."""
    start = time.perf_counter()
    allowance = scenario.trial.time_limit - margin

    def in_time(c: Candidate) -> bool:
        return c.reaches_b and c.time_to_b is not None and c.time_to_b <= allowance

    if fallback_reason(scenario) is None:
        named = [(f"{LEAST}: T<N × {s:.2f}", family_gains(s)) for s in grid]
        found = _simulate(scenario, model, named)
        tried = tuple(zip(grid, found, strict=True))
        i = next((i for i, c in enumerate(found) if in_time(c)), None)
        pick, scale = (None, None) if i is None else (found[i], grid[i])
        return LeastHelp(tried, pick, scale, time.perf_counter() - start)
    world = world or World(scenario)
    tried_at: dict[int, Candidate] = {}
    order: list[tuple[float, Candidate]] = []

    def ok(i: int) -> bool:
        if i not in tried_at:
            g = family_gains(grid[i])
            c = candidate(f"{LEAST}: T<N × {grid[i]:.2f}", g,
                          record_assisted(scenario, model, g, world))  # fmt: skip
            tried_at[i] = c
            order.append((grid[i], c))
        return in_time(tried_at[i])

    lo, hi = -1, len(grid) - 1  # invariant: grid[lo] fails (or none), grid[hi] succeeds
    if not ok(hi):
        return LeastHelp(tuple(order), None, None, time.perf_counter() - start)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return LeastHelp(tuple(order), tried_at[hi], grid[hi], time.perf_counter() - start)


def design_rule() -> tuple[float, float]:
    """Table 1's damping ratio (31) and natural frequency (32), the same in all six rows."""
    g = table1("T<N", 1).tangential
    return g.damping_ratio, g.natural_frequency


def rule_gains(k_t: float, k_n: float) -> AssistGains:
    """k_T and k_N with each direction's mass and damping from (31)-(32) at Table 1's xi and
    omega_n: m = k / omega_n^2 (32), c = 2 xi sqrt(m k) (31). Raises pydantic's
    ValidationError for a setting outside the impedance's bounds."""
    xi, wn = design_rule()
    return AssistGains(tangential=design(xi, wn, k_t / wn**2), normal=design(xi, wn, k_n / wn**2))


def grid_values(scenario: Scenario, n: int = GRID_N) -> tuple[float, ...]:
    """The map's stiffnesses: ``n`` geometric steps over the config's stiffness bounds [N/m]."""
    adapt = scenario.assistance.adapt
    return tuple(float(v) for v in np.geomspace(adapt.k_min, adapt.k_max, n))


@dataclass(frozen=True)
class GainMap:
    """Every setting of the map: rows k_N, columns k_T."""

    k_t: tuple[float, ...]  # [N/m]
    k_n: tuple[float, ...]  # [N/m]
    reaches: np.ndarray  # (len(k_n), len(k_t)) the token dropped in B
    time_to_b: np.ndarray  # [s], NaN where B is not reached
    peak_force: np.ndarray  # peak |F_master| [N], NaN outside the impedance's bounds
    marks: tuple[Candidate, ...]  # the six of Table 1 and the current setting
    pick: Candidate | None  # the gentlest of the map and the marks
    seconds: float

    @property
    def size(self) -> int:
        """Settings in the map."""
        return len(self.k_t) * len(self.k_n)


def gain_map(
    scenario: Scenario,
    model: TrajectoryModel,
    current: AssistGains | None = None,
    n: int = GRID_N,
) -> GainMap:
    """The map of module doc for this child and model, with the six and ``current`` marked."""
    start = time.perf_counter()
    ks = grid_values(scenario, n)
    named: list[tuple[str, AssistGains]] = [] if current is None else [(CURRENT, current)]
    named += list(table1_presets().items())
    n_marks = len(named)
    cells: list[tuple[int, int]] = []
    for i, kn in enumerate(ks):
        for j, kt in enumerate(ks):
            try:
                named.append((f"{SEARCHED}: {gains_words(kt, kn)}", rule_gains(kt, kn)))
            except ValidationError:
                continue  # beyond the impedance's bounds: not previewed
            cells.append((i, j))
    found = _simulate(scenario, model, named)
    shape = (len(ks), len(ks))
    reaches, time_to_b = np.zeros(shape, bool), np.full(shape, np.nan)
    peak = np.full(shape, np.nan)
    for (i, j), c in zip(cells, found[n_marks:], strict=True):
        reaches[i, j], peak[i, j] = c.reaches_b, c.peak_force
        if c.time_to_b is not None:
            time_to_b[i, j] = c.time_to_b
    pick = gentlest(found)
    return GainMap(ks, ks, reaches, time_to_b, peak, tuple(found[:n_marks]), pick,
                   time.perf_counter() - start)  # fmt: skip


def gains_words(k_t: float, k_n: float) -> str:
    """'k_T 420, k_N 880 N/m'."""
    return f"k_T {k_t:.0f}, k_N {k_n:.0f} N/m"


def suggest_gains(
    scenario: Scenario,
    model: TrajectoryModel,
    current: AssistGains,
    *,
    search: bool = False,
    grid: bool = False,
) -> Suggestion:
    """Preview the current setting and Table 1 for this child and model (with ``search``,
    also :func:`least_help`'s pick; with ``grid``, the map of :func:`gain_map`, its gentlest
    setting among the candidates); pick the gentlest that reaches B. A setting equal to a
    Table 1 row is simulated once."""
    start = time.perf_counter()
    gmap = gain_map(scenario, model, current) if grid else None
    if gmap is not None:
        out = list(gmap.marks)  # the current setting and the six, previewed with the map
        if gmap.pick is not None and gmap.pick.name.startswith(SEARCHED):
            out.append(gmap.pick)
    else:
        wanted = settings(current)
        unique: list[tuple[str, AssistGains]] = []
        for name, gains in wanted:
            if not any(_same(gains, g) for _, g in unique):
                unique.append((name, gains))
        by_gains = [(c.gains, c) for c in _simulate(scenario, model, unique)]
        out = []
        for name, gains in wanted:
            found = next(c for g, c in by_gains if _same(g, gains))
            out.append(Candidate(name, gains, found.reaches_b, found.time_to_b, found.peak_force))
    if search:
        found_least = least_help(scenario, model).pick
        if found_least is not None:
            out.append(found_least)
    out_t = tuple(out)
    return Suggestion(out_t, gentlest(out_t), time.perf_counter() - start, gmap)


def _same(a: AssistGains, b: AssistGains) -> bool:
    """The same impedance (the preset's name aside)."""
    return a.tangential == b.tangential and a.normal == b.normal
