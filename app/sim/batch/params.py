"""Per-run constants of a batch of assisted runs, as rows of one array (names × runs).

Every number is taken from the same config fields, through the same expressions, as the
reference classes take it (``PlanarArm``, ``SlaveRobot``, ``PlayField``, ``SpringChild`` /
``ActiveChild``, ``CartesianPID``, ``MasterSafety``, ``TNImpedance``), so both engines step with
bit-identical constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.assist.impedance import zoh_transition
from app.assist.reference import TargetTable
from app.config import AssistGains, ImpedanceGains, Scenario
from app.kinds import RecordingKind
from app.sim.field import GRAVITY
from app.sim.therapist import ScriptedTherapist

NAMES = (
    # master arm (1): base, links, constant parts of M(q), joint friction
    "bx", "by", "l1", "l2", "ma", "mb", "md", "b1", "b2",
    # slave (2) and token
    "s_mass", "s_fric", "tok_mass", "tok_r", "slide_decel",
    "a_cx", "a_cy", "a_h", "b_cx", "b_cy", "b_h", "bb_h",
    # PIDs (30): master tracks x_des, slave tracks the master
    "m_kp", "m_ki", "m_kd", "m_lim", "s_kp", "s_ki", "s_kd", "s_lim",
    # safety layer
    "w_x0", "w_x1", "w_y0", "w_y1", "v_lim", "wall_k", "wall_c", "brake_c", "f_lim",
    # spring child (3) and tremor
    "p1x", "p1y", "p2x", "p2y", "k1", "k2", "r1", "r2", "tr_w", "tr_x", "tr_y",
    # active child: voluntary effort, fatigue, spasticity
    "vol_on", "ca_x", "ca_y", "cb_x", "cb_y", "strength", "fat_rate", "prior", "pace",
    "delay", "k_v", "c_v", "sp_on", "b_sp", "v_th",
    # T-N impedance (23)-(24): exact zero-order-hold transitions of T and N
    "t11", "t12", "t21", "t22", "tg1", "tg2", "n11", "n12", "n21", "n22", "ng1", "ng2",
    # target table and trial
    "offset", "n_rows", "n_max", "settle", "hold",
    # the mode (0 assisted, 1 demonstration, 2 unassisted); the scripted hand's Bezier path,
    # duration and lag correction; the hand-slave coupling; the force reflection (Fig. 2)
    "mode", "h_ax", "h_ay", "h_cx", "h_cy", "h_bx", "h_by", "h_dur", "h_ct", "h_cl",
    "c_k", "c_c", "c_lim", "reflect",
)  # fmt: skip
MODES = {RecordingKind.ASSISTED: 0, RecordingKind.DEMONSTRATION: 1, RecordingKind.UNASSISTED: 2}


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch: an assisted run (a target table and gains), a scripted
    demonstration (the therapist's script) or an unassisted run."""

    scenario: Scenario
    mode: RecordingKind = RecordingKind.ASSISTED
    table: TargetTable | None = None
    gains: AssistGains | None = None
    script: ScriptedTherapist | None = None

    @classmethod
    def of(cls, run: RunSpec | tuple) -> RunSpec:
        """A RunSpec, or one from an assisted (scenario, table, gains)."""
        return run if isinstance(run, RunSpec) else cls(run[0], table=run[1], gains=run[2])


INDEX = {name: i for i, name in enumerate(NAMES)}
_ZOH = slice(INDEX["t11"], INDEX["ng2"] + 1)  # the gains' rows: T's and N's transitions


@dataclass(frozen=True)
class Tables:
    """Every run's target rows (mu, mu', cos, sin) one after the other, each table followed by
    its held end row; a run's row k is ``rows[offset + min(k, n_rows)]``."""

    rows: np.ndarray  # (total, 6)


def _zoh(gains: ImpedanceGains, dt: float, cache: dict) -> tuple[float, ...]:
    key = (gains.m, gains.c, gains.k, dt)
    if key not in cache:
        cache[key] = zoh_transition(gains, dt)
    return cache[key]


def run_constants(run: RunSpec, offset: int, n_rows: int, zoh: dict) -> list[float]:
    """One run's column of :data:`NAMES`."""
    scenario, gains, script = run.scenario, run.gains, run.script
    mode = RecordingKind(run.mode)
    if mode is RecordingKind.ASSISTED:
        settle = run.table.duration  # World: the controller's duration
    elif mode is RecordingKind.DEMONSTRATION:
        settle = script.duration  # World: the hand's finished_at
    else:
        settle = 0.0  # World: the placing alone
    th = scenario.therapist
    hand = [0.0] * 9 if script is None else [
        *script.start, *script.control, *script.end, script.duration, script.correction_time,
        script.correction_limit,
    ]  # fmt: skip
    dt = scenario.control.dt
    zohs = [0.0] * 12
    if gains is not None:
        zohs = [*_zoh(gains.tangential, dt, zoh), *_zoh(gains.normal, dt, zoh)]
    mc, sc, fc, ch, ctl, sf = (
        scenario.master, scenario.slave, scenario.field, scenario.child, scenario.control,
        scenario.safety,
    )  # fmt: skip
    dt = ctl.dt
    l1, l2 = mc.link_lengths
    m1, m2 = mc.link_masses
    lc1, lc2 = l1 / 2, l2 / 2
    i1, i2 = m1 * l1**2 / 12, m2 * l2**2 / 12
    ma = i1 + i2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2)  # as PlanarArm
    mb = m2 * l1 * lc2
    md = i2 + m2 * lc2**2
    r = fc.token_radius
    w, d = fc.table_size
    mg = sf.workspace_margin
    (p1x, p1y), (p2x, p2y) = ch.anchors
    k1, k2 = ch.stiffness
    r1, r2 = ch.rest_lengths
    e, sp = ch.effort, ch.spasticity
    active = ch.active
    strength = (1.0 - e.weakness) * e.strength
    n_max = int(round(scenario.trial.time_limit / dt))
    return [
        *mc.base, l1, l2, ma, mb, md, *mc.joint_friction,
        sc.mass, sc.friction, fc.token_mass, r, fc.token_floor_friction * GRAVITY,
        *fc.box_a.center, fc.box_a.half_size - r, *fc.box_b.center, fc.box_b.half_size - r,
        fc.box_b.half_size,
        ctl.master_pid.kp, ctl.master_pid.ki, ctl.master_pid.kd, sf.master_force_limit,
        ctl.slave_pid.kp, ctl.slave_pid.ki, ctl.slave_pid.kd, ctl.slave_force_limit,
        -w / 2 - mg, w / 2 + mg, -d / 2 - mg, d / 2 + mg, sf.master_speed_limit,
        sf.wall_stiffness, sf.wall_damping, sf.brake_damping, sf.master_force_limit,
        p1x, p1y, p2x, p2y, k1, k2, r1, r2, 2.0 * math.pi * ch.tremor_hz,
        ch.tremor_amplitude * math.cos(ch.tremor_direction),
        ch.tremor_amplitude * math.sin(ch.tremor_direction),
        float(active and strength > 0.0), *fc.box_a.center, *fc.box_b.center, strength,
        e.fatigue_rate, e.prior_effort, e.pace, e.delay, e.stiffness, e.damping,
        float(active and sp.damping > 0.0), sp.damping, sp.threshold,
        *zohs, offset, n_rows, n_max, settle, scenario.trial.hold_time,
        MODES[mode], *hand, th.coupling_stiffness, th.coupling_damping, th.force_limit,
        ctl.force_reflection,
    ]  # fmt: skip


def build(runs: list[RunSpec]) -> tuple[np.ndarray, Tables]:
    """The (len(NAMES), R) constants and the stacked target tables of ``runs``; a table shared
    by several runs (the same object) is stored once, after one row of zeros (the row of runs
    without a table)."""
    offsets: dict[int, int] = {}
    blocks: list[np.ndarray] = [np.zeros((1, 6))]
    total = 1
    cols, zoh = [], {}
    done: dict[tuple, list[float]] = {}  # runs that differ by their gains only share the rest
    for run in runs:
        table = run.table
        offset = n_rows = 0
        if table is not None:
            key = id(table)
            if key not in offsets:
                rows = np.asarray(table.rows + [table.hold], dtype=float)
                offsets[key] = total
                blocks.append(rows)
                total += len(rows)
            offset, n_rows = offsets[key], len(table.rows)
        same = (id(run.scenario), run.mode, id(table), id(run.script), run.gains is None)
        if same not in done:
            done[same] = col = run_constants(run, offset, n_rows, zoh)
        else:
            col = list(done[same])
            if run.gains is not None:
                dt = run.scenario.control.dt
                col[_ZOH] = [*_zoh(run.gains.tangential, dt, zoh), *_zoh(run.gains.normal, dt, zoh)]
        cols.append(col)
    return np.array(cols, dtype=float).T.copy(), Tables(np.concatenate(blocks))
