"""A batch of runs stepped together: the :meth:`app.sim.world.World.step` over arrays of runs.
The numpy engine here steps assisted runs of the paper's law (Fig. 5); the compiled one
(:mod:`app.sim.batch.compiled`) also baselines and scripted demonstrations.

Per control period, for every active run, in the reference's order: the child's force (3), the
slave's PID on the master (30), x_des = mu_t + x~ (29) from the target table and the T-N
impedance (23)-(24), the safety layer on x_des, the master's PID, the safety layer on the
force, the master arm (1), the slave (2), the loose token (floor friction, then pymunk's free
motion), and the coil (pick over A, drop over B). A run ends as the reference's does (placed and
settled, or the time limit) and leaves the active set.

The token's contacts with the walls are pymunk's: the batch does not solve them. A loose token
that touches a wall while moving towards it (the only case in which pymunk's contact changes its
motion: a separating or resting contact gets no impulse, and the penetration stays far below
pymunk's collision slop) marks its run ``contact_at``; :mod:`app.sim.batch.runs` runs such runs
again on the reference engine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.assist.reference import TargetTable
from app.config import AssistGains, Scenario
from app.kinds import RecordingKind
from app.sim.batch import compiled as kc
from app.sim.batch import kernels as kn
from app.sim.batch.params import INDEX, RunSpec, build
from app.sim.field import _WALL_THICKNESS
from app.sim.master import PlanarArm

READY, CARRIED, PLACED = 0, 1, 2
COLUMNS = ("t", "mx", "my", "sx", "sy", "kx", "ky", "fcx", "fcy", "fmx", "fmy",
           "tx", "ty", "dx", "dy", "ph")  # fmt: skip  # World's assisted sample, in its order
STATE = ("q1", "q2", "dq1", "dq2", "mx", "my", "mvx", "mvy", "sx", "sy", "svx", "svy", "smass",
         "mix", "miy", "six", "siy", "ex", "ey", "evx", "evy", "lx", "ly", "ts", "kx", "ky",
         "kvx", "kvy", "pick", "drop", "placed", "peak", "contact", "ckx", "cky", "ckvx", "ckvy",
         "ck", "ids")  # fmt: skip


@dataclass
class RunResult:
    """One run of the batch: its events and, if recorded, its samples (World's columns)."""

    n_samples: int
    pick_time: float | None
    drop_time: float | None
    token_in_b: bool
    placed: bool  # ended placed and settled (World's ``stopped == "placed"``)
    peak_force: float  # peak |F_master| [N]
    contact_at: float | None  # the loose token touched a wall moving towards it [s]
    contact_state: tuple[float, float, float, float, int] | None = None  # token x, y, vx, vy
    # before the step of that contact, and the step's index: where pymunk takes over
    samples: np.ndarray | None = field(default=None, repr=False)  # (n_samples, len(COLUMNS))


def _optional(v: float) -> float | None:
    """A time, or None where it is NaN (no such event)."""
    return None if math.isnan(v) else float(v)


def _walls(scenario: Scenario) -> list[tuple[float, float, float, float]]:
    """The field's wall segments (table edges, boxes A and B), as :class:`PlayField` adds them."""
    fc = scenario.field
    w, d = fc.table_size
    corners = [[(-w / 2, -d / 2), (w / 2, -d / 2), (w / 2, d / 2), (-w / 2, d / 2)]]
    for box in (fc.box_a, fc.box_b):
        (cx, cy), h = box.center, box.half_size
        corners.append([(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)])
    segs = []
    for c in corners:
        for a, b in zip(c, c[1:] + c[:1], strict=True):
            segs.append((a[0], a[1], b[0], b[1]))
    return segs


def _once(items: list, f) -> dict:
    """f(item) for each distinct item (by identity), keyed by id."""
    out: dict = {}
    for item in items:
        if id(item) not in out:
            out[id(item)] = f(item)
    return out


def _approaching_wall(walls: np.ndarray, reach: np.ndarray, x, y, vx, vy) -> np.ndarray:
    """Per run: within ``reach`` (token radius + wall radius) of a wall segment and moving
    towards it. ``walls`` is (R, n_segments, 4)."""
    ax, ay, bx, by = walls[..., 0], walls[..., 1], walls[..., 2], walls[..., 3]
    ex, ey = bx - ax, by - ay
    u = ((x[:, None] - ax) * ex + (y[:, None] - ay) * ey) / (ex * ex + ey * ey)
    u = np.clip(u, 0.0, 1.0)
    nx, ny = ax + u * ex - x[:, None], ay + u * ey - y[:, None]  # token centre -> wall
    near = np.hypot(nx, ny) < reach[:, None] + 1e-9
    towards = nx * vx[:, None] + ny * vy[:, None] > 0.0
    return np.any(near & towards, axis=1)


class AssistedBatch:
    """R assisted runs of the paper's law, each with its scenario, target table and gains.

    All runs share the control period (they step together); every other number may differ.
    """

    def __init__(self, runs: list[RunSpec | tuple[Scenario, TargetTable, AssistGains]]) -> None:
        if not runs:
            raise ValueError("an assisted batch needs at least one run")
        specs = [RunSpec.of(r) for r in runs]
        dts = {r.scenario.control.dt for r in specs}
        if len(dts) != 1:
            raise ValueError(f"the runs of a batch must share the control period, got {dts}")
        self.dt = dts.pop()
        self.params, self.tables = build(specs)
        self.n = len(specs)
        self.assisted_only = all(r.mode is RecordingKind.ASSISTED for r in specs)
        scenarios = [r.scenario for r in specs]
        walls = _once(scenarios, _walls)  # runs of one scenario share its walls and start
        self.walls = np.array([walls[id(s)] for s in scenarios], dtype=float)
        self.reach = np.array([s.field.token_radius + _WALL_THICKNESS for s in scenarios])
        self.damp = np.array(  # pymunk's space damping over one step, damping ** dt
            [math.exp(-s.field.token_friction / s.field.token_mass) ** self.dt for s in scenarios]
        )
        starts: dict[tuple[int, int], dict[str, float]] = {}
        for r in specs:
            key = (id(r.scenario), id(r.table))
            if key not in starts:
                starts[key] = self._reset(r.scenario, r.table)
        self._start = [starts[id(r.scenario), id(r.table)] for r in specs]

    def _reset(self, scenario: Scenario, table: TargetTable | None) -> dict[str, float]:
        """World.reset for an assisted run: everything at A at rest, then the coil's first
        look (the token under the coil at A is picked at t = 0)."""
        ax, ay = scenario.field.box_a.center
        arm = PlanarArm(scenario.master)
        arm.reset_at(ax, ay)
        mx0, my0 = table.rows[0][:2] if table is not None else (ax, ay)
        sf = scenario.safety
        w, d = scenario.field.table_size
        m = sf.workspace_margin
        lx = min(max(ax, -w / 2 - m), w / 2 + m)  # MasterSafety.reset: clamp_position
        ly = min(max(ay, -d / 2 - m), d / 2 + m)
        s = dict.fromkeys(STATE, 0.0)
        s |= {"q1": arm.q1, "q2": arm.q2, "dq1": 0.0, "dq2": 0.0, "mx": arm.x, "my": arm.y,
              "mvx": arm.vx, "mvy": arm.vy, "sx": ax, "sy": ay, "smass": scenario.slave.mass,
              "ex": ax - mx0, "ey": ay - my0, "lx": lx, "ly": ly, "ts": READY, "kx": ax,
              "ky": ay, "pick": math.nan, "drop": math.nan, "placed": math.nan,
              "contact": math.nan}  # fmt: skip
        return s

    def run(self, record: bool = False, compiled: bool | None = None) -> list[RunResult]:
        """Step every run to its end; with ``record`` keep every sample. ``compiled``: the
        numba kernel (default: when numba is installed) or the numpy arrays."""
        if compiled is None:
            compiled = kc.AVAILABLE
        if compiled:
            return self._run_compiled(record)
        if not self.assisted_only:
            raise ValueError("the numpy engine steps assisted runs only: install numba")
        dt, tables = self.dt, self.tables.rows
        S = {name: np.array([s[name] for s in self._start], dtype=float) for name in STATE}
        S["ids"] = np.arange(self.n)
        params, walls, reach, damp = self.params, self.walls, self.reach, self.damp
        P = self._rows(params)
        self._coil(P, S, 0.0)
        out: list[RunResult | None] = [None] * self.n
        epochs: list[tuple[np.ndarray, np.ndarray]] = []
        slabs: list[np.ndarray] = []
        k = 0
        while len(S["ids"]):
            t = k * dt
            slab = self._step(P, S, k, t, tables, walls, reach, damp)
            if record:
                slabs.append(slab)
            k += 1
            t1 = k * dt
            self._coil(P, S, t1)
            placed = S["placed"]
            new = (S["ts"] == PLACED) & np.isnan(placed)
            if new.any():
                S["placed"] = placed = np.where(new, t1, placed)
            ready = ~np.isnan(placed) & (t1 >= np.maximum(placed, P["settle"]) + P["hold"])
            done = ready | (k >= P["n_max"])
            if done.any():
                if record:
                    epochs.append((S["ids"].copy(), np.stack(slabs)))
                    slabs = []
                self._finish(P, S, done, ready, k, out)
                keep = ~done
                S = {name: a[keep] for name, a in S.items()}
                params, walls, reach, damp = params[:, keep], walls[keep], reach[keep], damp[keep]
                P = self._rows(params)
        if record:
            self._samples(out, epochs)
        return out  # type: ignore[return-value]

    def _run_compiled(self, record: bool) -> list[RunResult]:
        """The whole batch in :func:`app.sim.batch.compiled.run_all`."""
        s0 = np.array([[s[name] for s in self._start] for name in kc.START], dtype=float)
        n_max = self.params[INDEX["n_max"]].astype(np.int64)
        rec_off = np.concatenate([[0], np.cumsum(n_max)[:-1]]).astype(np.int64)
        rec = np.empty((int(n_max.sum()) if record else 0, kc.N_SAMPLE))
        res = np.full((self.n, len(kc.RESULT)), np.nan)
        kc.run_all(self.params, self.tables.rows, self.walls, self.reach, self.damp, s0,
                   self.dt, record, rec, rec_off, res)  # fmt: skip
        out = []
        for r in range(self.n):
            n = int(res[r, 0])
            out.append(RunResult(
                n_samples=n, pick_time=_optional(res[r, 1]), drop_time=_optional(res[r, 2]),
                token_in_b=bool(res[r, 3]), placed=bool(res[r, 4]), peak_force=float(res[r, 5]),
                contact_at=_optional(res[r, 6]),
                contact_state=None if math.isnan(res[r, 6]) else (*res[r, 7:11].tolist(),
                                                                   int(res[r, 11])),
                samples=rec[rec_off[r] : rec_off[r] + n].copy() if record else None,
            ))  # fmt: skip
        return out

    @staticmethod
    def _rows(params: np.ndarray) -> dict:
        P: dict = {name: params[i] for name, i in INDEX.items()}
        P["offset"] = P["offset"].astype(np.int64)
        P["n_rows"] = P["n_rows"].astype(np.int64)
        P["any_tremor"] = bool(np.any(P["tr_w"] > 0.0))
        P["any_vol"] = bool(np.any(P["vol_on"] > 0.0))
        P["any_sp"] = bool(np.any(P["sp_on"] > 0.0))
        return P

    def _step(self, P, S, k, t, tables, walls, reach, damp) -> np.ndarray:
        dt = self.dt
        mx, my, mvx, mvy = S["mx"], S["my"], S["mvx"], S["mvy"]
        sx, sy, svx, svy = S["sx"], S["sy"], S["svx"], S["svy"]
        carried = S["ts"] == CARRIED
        kx, ky = np.where(carried, sx, S["kx"]), np.where(carried, sy, S["ky"])
        fcx, fcy = kn.child_force(P, mx, my, mvx, mvy, t)  # F_ch on the master, (3)
        # the slave tracks the master: x_des,s = x_m (30)
        fsx, fsy, S["six"], S["siy"] = kn.pid(
            P["s_kp"], P["s_ki"], P["s_kd"], P["s_lim"], S["six"], S["siy"],
            mx - sx, my - sy, mvx - svx, mvy - svy, dt,
        )  # fmt: skip
        row = tables[P["offset"] + np.minimum(k, P["n_rows"])]  # mu_t, mu_t', cos, sin
        tmx, tmy, c, s = row[:, 0], row[:, 1], row[:, 4], row[:, 5]
        ex, ey, evx, evy = S["ex"], S["ey"], S["evx"], S["evy"]
        dx, dy, dvx, dvy = tmx + ex, tmy + ey, row[:, 2] + evx, row[:, 3] + evy  # (29)
        self._impedance(P, S, c, s, fcx, fcy)
        dx, dy, dvx, dvy = kn.limit_target(P, S["lx"], S["ly"], dx, dy, dvx, dvy, dt)
        S["lx"], S["ly"] = dx, dy
        fmx, fmy, S["mix"], S["miy"] = kn.pid(
            P["m_kp"], P["m_ki"], P["m_kd"], P["m_lim"], S["mix"], S["miy"],
            dx - mx, dy - my, dvx - mvx, dvy - mvy, dt,
        )  # fmt: skip
        fmx, fmy = kn.limit_force(P, fmx, fmy, mx, my, mvx, mvy)
        S["peak"] = np.maximum(S["peak"], np.hypot(fmx, fmy))
        slab = np.stack(
            [np.full_like(mx, t), mx, my, sx, sy, kx, ky, fcx, fcy, fmx, fmy, tmx, tmy, dx, dy,
             np.full_like(mx, k * dt)], axis=1,
        )  # fmt: skip
        (S["q1"], S["q2"], S["dq1"], S["dq2"], S["mx"], S["my"], S["mvx"], S["mvy"]) = (
            kn.master_step(P, S["q1"], S["q2"], S["dq1"], S["dq2"], fmx + fcx, fmy + fcy, dt)
        )  # (1) with F_ext,m = F_ch
        inv_m = dt / S["smass"]  # (2), as SlaveRobot.step
        svx = svx + (fsx - P["s_fric"] * svx) * inv_m
        svy = svy + (fsy - P["s_fric"] * svy) * inv_m
        S["svx"], S["svy"] = svx, svy
        S["sx"], S["sy"] = sx + svx * dt, sy + svy * dt
        self._token(P, S, carried, walls, reach, damp, t + dt, k)
        return slab

    @staticmethod
    def _impedance(P, S, c, s, fx, fy) -> None:
        """TNImpedance.step: into T-N with R_t (19), the exact ZOH step of (23) and (24),
        back with R_t^T (29)."""
        ex, ey, vx, vy = S["ex"], S["ey"], S["evx"], S["evy"]
        et = c * ex + s * ey
        en = -s * ex + c * ey
        vt = c * vx + s * vy
        vn = -s * vx + c * vy
        ft = c * fx + s * fy
        fn = (-s * fx + c * fy) * 1.0
        et, vt = (P["t11"] * et + P["t12"] * vt + P["tg1"] * ft,
                  P["t21"] * et + P["t22"] * vt + P["tg2"] * ft)  # fmt: skip
        en, vn = (P["n11"] * en + P["n12"] * vn + P["ng1"] * fn,
                  P["n21"] * en + P["n22"] * vn + P["ng2"] * fn)  # fmt: skip
        S["ex"], S["ey"] = c * et - s * en, s * et + c * en
        S["evx"], S["evy"] = c * vt - s * vn, s * vt + c * vn

    def _token(self, P, S, carried, walls, reach, damp, t1, k) -> None:
        """PlayField.step for a loose token: the floor's Coulomb friction, then pymunk's step
        without contacts (position with the velocity, then the space's damping)."""
        dt = self.dt
        vx, vy = S["kvx"], S["kvy"]
        moving = ~carried & ((vx != 0.0) | (vy != 0.0))
        if not moving.any():
            return
        speed, dv = np.hypot(vx, vy), P["slide_decel"] * dt  # |v| falls by mu g dt
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(speed <= dv, 0.0, (speed - dv) / speed)
        vx, vy = np.where(moving, vx * scale, vx), np.where(moving, vy * scale, vy)
        kx = np.where(moving, S["kx"] + vx * dt, S["kx"])
        ky = np.where(moving, S["ky"] + vy * dt, S["ky"])
        hit = moving & np.isnan(S["contact"]) & _approaching_wall(walls, reach, kx, ky, vx, vy)
        if hit.any():
            S["contact"] = np.where(hit, t1, S["contact"])
            for a, b in (("ckx", "kx"), ("cky", "ky"), ("ckvx", "kvx"), ("ckvy", "kvy")):
                S[a] = np.where(hit, S[b], S[a])
            S["ck"] = np.where(hit, k, S["ck"])
        S["kx"], S["ky"] = kx, ky
        S["kvx"], S["kvy"] = np.where(moving, vx * damp, vx), np.where(moving, vy * damp, vy)

    @staticmethod
    def _coil(P, S, t) -> None:
        """PlayField.update_coil at the slave's new position: pick over A near the token,
        drop over B (the token takes the slave's position and velocity)."""
        sx, sy, ts = S["sx"], S["sy"], S["ts"]
        pick = (
            (ts == READY)
            & (np.abs(sx - P["a_cx"]) <= P["a_h"])
            & (np.abs(sy - P["a_cy"]) <= P["a_h"])
            & (np.hypot(sx - S["kx"], sy - S["ky"]) <= P["tok_r"])
        )
        drop = (
            (ts == CARRIED)
            & (np.abs(sx - P["b_cx"]) <= P["b_h"])
            & (np.abs(sy - P["b_cy"]) <= P["b_h"])
        )
        if pick.any():
            S["ts"] = ts = np.where(pick, CARRIED, ts)
            S["smass"] = np.where(pick, P["s_mass"] + P["tok_mass"], S["smass"])
            S["pick"] = np.where(pick, t, S["pick"])
        if drop.any():
            S["ts"] = np.where(drop, PLACED, ts)
            S["smass"] = np.where(drop, P["s_mass"], S["smass"])
            for a, b in (("kx", "sx"), ("ky", "sy"), ("kvx", "svx"), ("kvy", "svy")):
                S[a] = np.where(drop, S[b], S[a])
            S["drop"] = np.where(drop, t, S["drop"])

    @staticmethod
    def _finish(P, S, done, ready, k, out) -> None:
        in_b = (
            (S["ts"] == PLACED)
            & (np.abs(S["kx"] - P["b_cx"]) <= P["bb_h"])
            & (np.abs(S["ky"] - P["b_cy"]) <= P["bb_h"])
        )
        for j in np.flatnonzero(done):
            opt = {name: _optional(S[name][j]) for name in ("pick", "drop", "contact")}
            state = None
            if opt["contact"] is not None:
                state = (*(float(S[n][j]) for n in ("ckx", "cky", "ckvx", "ckvy")), int(S["ck"][j]))
            out[int(S["ids"][j])] = RunResult(
                n_samples=k, pick_time=opt["pick"], drop_time=opt["drop"],
                token_in_b=bool(in_b[j]), placed=bool(ready[j]),
                peak_force=float(S["peak"][j]), contact_at=opt["contact"], contact_state=state,
            )  # fmt: skip

    @staticmethod
    def _samples(out: list, epochs: list[tuple[np.ndarray, np.ndarray]]) -> None:
        parts: dict[int, list[np.ndarray]] = {}
        for ids, block in epochs:  # block: (steps, runs, columns)
            for pos, i in enumerate(ids.tolist()):
                parts.setdefault(i, []).append(block[:, pos, :])
        for i, res in enumerate(out):
            res.samples = np.concatenate(parts[i])[: res.n_samples]
