"""The batch's assisted step compiled with numba: the same rules as
:mod:`app.sim.batch.assisted` (and the reference World), one run at a time in a compiled loop.

A run is a few hundred floating-point operations per control period; in numpy each of them is
a call over the runs' array (~1 µs of overhead each), compiled they cost nanoseconds. The
expressions are those of the reference classes, in their order (``PlanarArm.step``,
``CartesianPID.command``, ``MasterSafety``, ``SpringChild``/``ActiveChild``, ``TNImpedance``,
``PlayField``); ``math`` here is the C library's, as numpy's is. Used when numba is installed
(:data:`AVAILABLE`); the numpy engine otherwise.

Two expressions differ from the reference's, to a rounding (measured in bench/batch_bench.py and
docs/sweeps.md; the step costs ~40 % less): a vector's length is ``sqrt(x² + y²)``
(:func:`_norm`, within an ulp of ``math.hypot``) and the elbow's sin q2, cos q2 come from the
angle-difference identity on sin/cos of q1 and q1 + q2, which the step needs anyway (two fewer
trigonometric calls). Both move a run by ~1e-16 m, far inside the tolerances of
tests/test_batch.py. ``fastmath`` is not used: it assumes no NaN, and the kernel marks events
not (yet) seen with NaN.

The kernel is compiled once and cached on disk by numba (``cache=True``): a fresh process loads
it in well under a second instead of compiling it (~7 s quiet, more on a loaded machine);
:func:`app.sim.batch.runs.warm_up` does that on purpose, e.g. in a thread when the console starts.
"""

from __future__ import annotations

import math

import numpy as np

from app.sim.therapist import minimum_jerk

try:
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is a dependency; the numpy engine remains
    AVAILABLE = False

    def njit(*args, **kwargs):  # noqa: D103
        return lambda f: f


READY, CARRIED, PLACED = 0, 1, 2
N_SAMPLE = 16  # World's assisted sample: t, m, s, k, f_ch, f_m, target, x_des, phase
START = ("q1", "q2", "mx", "my", "mvx", "mvy", "sx", "sy", "smass", "ex", "ey", "lx", "ly",
         "kx", "ky")  # fmt: skip  # a run's start state (AssistedBatch._reset), s0's rows
RESULT = ("n", "pick", "drop", "in_b", "placed", "peak", "contact", "ckx", "cky", "ckvx", "ckvy",
          "ck")  # fmt: skip  # c*: the loose token before the step of its first wall contact


@njit(cache=True)
def _norm(x, y):
    """|(x, y)| = sqrt(x² + y²): within an ulp of ``math.hypot`` (no over/underflow at the
    magnitudes of metres, newtons and seconds here), at a fraction of its cost."""
    return math.sqrt(x * x + y * y)


@njit(cache=True)
def _scaled(x, y, norm, limit):
    """app.sim.safety._scaled."""
    s = limit / norm
    while math.hypot(x * s, y * s) > limit:
        s = np.nextafter(s, 0.0)
    return x * s, y * s


# the minimum-jerk phase s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and ds/dtau (Flash and Hogan
# 1985): the reference's own function, compiled
_mj = njit(cache=True)(minimum_jerk)


@njit(cache=True)
def _pid(kp, ki, kd, limit, ix, iy, ex, ey, dex, dey, dt):
    """``CartesianPID.command`` (30): F = kp e + ki int(e) + kd e', saturated at ``limit``
    with conditional integration; (fx, fy, ix, iy) with the integral after this period."""
    nix, niy = ix + ex * dt, iy + ey * dt
    fx = kp * ex + ki * nix + kd * dex
    fy = kp * ey + ki * niy + kd * dey
    n = _norm(fx, fy)
    if not n > limit or ex * fx + ey * fy <= 0.0:
        ix, iy = nix, niy
    if n > limit:
        fx, fy = fx * limit / n, fy * limit / n
    return fx, fy, ix, iy


@njit(cache=True)
def _near_wall(walls, r, reach, x, y, vx, vy):
    """Within reach of a wall segment and moving towards it (assisted._approaching_wall)."""
    for j in range(walls.shape[1]):
        ax, ay, bx, by = walls[r, j, 0], walls[r, j, 1], walls[r, j, 2], walls[r, j, 3]
        ex, ey = bx - ax, by - ay
        u = ((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey)
        u = min(max(u, 0.0), 1.0)
        nx, ny = ax + u * ex - x, ay + u * ey - y
        if _norm(nx, ny) < reach + 1e-9 and nx * vx + ny * vy > 0.0:
            return True
    return False


@njit(cache=True)
def _limit_force(fmx, fmy, mx, my, mvx, mvy, w_x0, w_x1, w_y0, w_y1, wall_k, wall_c, v_lim,
                 brake_c, f_lim):  # fmt: skip
    """MasterSafety.limit_force: the workspace wall, the speed limit's brake, the force
    limit."""
    depth = mx - w_x1 if mx > w_x1 else mx - w_x0 if mx < w_x0 else 0.0
    if depth != 0.0:
        f = 0.0 if fmx * depth > 0.0 else fmx
        fmx = f - (wall_k * depth + wall_c * (mvx if mvx * depth > 0.0 else 0.0))
    depth = my - w_y1 if my > w_y1 else my - w_y0 if my < w_y0 else 0.0
    if depth != 0.0:
        f = 0.0 if fmy * depth > 0.0 else fmy
        fmy = f - (wall_k * depth + wall_c * (mvy if mvy * depth > 0.0 else 0.0))
    speed = _norm(mvx, mvy)
    if speed > v_lim:
        ux, uy = mvx / speed, mvy / speed
        along = fmx * ux + fmy * uy
        if along > 0.0:
            fmx, fmy = fmx - along * ux, fmy - along * uy
        brake = brake_c * (speed - v_lim)
        fmx, fmy = fmx - brake * ux, fmy - brake * uy
    n = _norm(fmx, fmy)
    if not math.isfinite(n):
        fmx = fmy = 0.0
    elif n > f_lim:
        fmx, fmy = _scaled(fmx, fmy, n, f_lim)
    return fmx, fmy


@njit(cache=True)
def run_all(p, tables, walls, reach, damp, s0, dt, record, rec, rec_off, res):  # noqa: C901
    """Every run r of the batch from its start state ``s0[:, r]`` to its end; events into
    ``res[r]`` (:data:`RESULT`), samples into ``rec[rec_off[r]:]`` if ``record``."""
    for r in range(p.shape[1]):
        bx, by, l1, l2, ma = p[0, r], p[1, r], p[2, r], p[3, r], p[4, r]
        mb, md, b1, b2, s_mass = p[5, r], p[6, r], p[7, r], p[8, r], p[9, r]
        s_fric, tok_mass, tok_r, slide_decel = p[10, r], p[11, r], p[12, r], p[13, r]
        a_cx = p[14, r]
        a_cy, a_h, b_cx, b_cy, b_h = p[15, r], p[16, r], p[17, r], p[18, r], p[19, r]
        bb_h, m_kp, m_ki, m_kd, m_lim = p[20, r], p[21, r], p[22, r], p[23, r], p[24, r]
        s_kp, s_ki, s_kd, s_lim, w_x0 = p[25, r], p[26, r], p[27, r], p[28, r], p[29, r]
        w_x1, w_y0, w_y1, v_lim, wall_k = p[30, r], p[31, r], p[32, r], p[33, r], p[34, r]
        wall_c, brake_c, f_lim, p1x, p1y = p[35, r], p[36, r], p[37, r], p[38, r], p[39, r]
        p2x, p2y, k1, k2, r1 = p[40, r], p[41, r], p[42, r], p[43, r], p[44, r]
        r2, tr_w, tr_x, tr_y, vol_on = p[45, r], p[46, r], p[47, r], p[48, r], p[49, r]
        ca_x, ca_y, cb_x, cb_y, strength = p[50, r], p[51, r], p[52, r], p[53, r], p[54, r]
        fat_rate, prior, pace, delay, k_v = p[55, r], p[56, r], p[57, r], p[58, r], p[59, r]
        c_v, sp_on, b_sp, v_th, t11 = p[60, r], p[61, r], p[62, r], p[63, r], p[64, r]
        t12, t21, t22, tg1, tg2 = p[65, r], p[66, r], p[67, r], p[68, r], p[69, r]
        n11, n12, n21, n22, ng1 = p[70, r], p[71, r], p[72, r], p[73, r], p[74, r]
        ng2, offset, n_rows, n_max, settle = p[75, r], p[76, r], p[77, r], p[78, r], p[79, r]
        hold, mode, h_ax, h_ay, h_cx = p[80, r], p[81, r], p[82, r], p[83, r], p[84, r]
        h_cy, h_bx, h_by, h_dur, h_ct = p[85, r], p[86, r], p[87, r], p[88, r], p[89, r]
        h_cl, c_k, c_c, c_lim, reflect = p[90, r], p[91, r], p[92, r], p[93, r], p[94, r]
        q1, q2, mx, my, mvx, mvy = s0[0, r], s0[1, r], s0[2, r], s0[3, r], s0[4, r], s0[5, r]
        sx, sy, smass, ex, ey = s0[6, r], s0[7, r], s0[8, r], s0[9, r], s0[10, r]
        lx, ly, kx, ky = s0[11, r], s0[12, r], s0[13, r], s0[14, r]
        dq1 = dq2 = svx = svy = evx = evy = kvx = kvy = mix = miy = six = siy = peak = 0.0
        cex = cey = 0.0  # the scripted hand's lag correction
        mode = int(mode)
        pick = drop = placed = contact = np.nan
        ts = READY
        off, nrows, nmax, base = int(offset), int(n_rows), int(n_max), rec_off[r]
        # World.reset's first look of the coil: the token under it at A is picked at t = 0
        near = abs(sx - a_cx) <= a_h and abs(sy - a_cy) <= a_h
        if near and _norm(sx - kx, sy - ky) <= tok_r:
            ts, smass, pick = CARRIED, s_mass + tok_mass, 0.0
        s1, c1 = math.sin(q1), math.cos(q1)  # kept from the handle's update to the next step
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        k = 0
        ready = False
        while k < nmax:
            t = k * dt
            rkx, rky = (sx, sy) if ts == CARRIED else (kx, ky)
            # F_ch (3): springs, tremor, voluntary effort, spasticity
            dx1, dy1, dx2, dy2 = p1x - mx, p1y - my, p2x - mx, p2y - my
            d1, d2 = _norm(dx1, dy1), _norm(dx2, dy2)
            pull1 = k1 * (d1 - r1) / d1 if d1 > 1e-12 else 0.0
            pull2 = k2 * (d2 - r2) / d2 if d2 > 1e-12 else 0.0
            fcx = pull1 * dx1 + pull2 * dx2
            fcy = pull1 * dy1 + pull2 * dy2
            if tr_w > 0.0:
                sn = math.sin(tr_w * t)
                fcx += tr_x * sn
                fcy += tr_y * sn
            if vol_on > 0.0:  # minimum-jerk intention (Flash and Hogan 1985), Ma et al. 2009
                sj, dsj = _mj((t - delay) / pace)
                rate = dsj / pace
                px, py = ca_x + (cb_x - ca_x) * sj, ca_y + (cb_y - ca_y) * sj
                pvx, pvy = (cb_x - ca_x) * rate, (cb_y - ca_y) * rate
                ux = k_v * (px - mx) + c_v * (pvx - mvx)
                uy = k_v * (py - my) + c_v * (pvy - mvy)
                lim = strength if fat_rate <= 0.0 else strength * math.exp(-fat_rate * (prior + t))
                n = _norm(ux, uy)
                if n > lim:
                    sc = lim / n if n > 0 else 0.0
                    ux, uy = ux * sc, uy * sc
                fcx, fcy = fcx + ux, fcy + uy
            if sp_on > 0.0:  # Lance 1980
                speed = _norm(mvx, mvy)
                if speed > v_th:
                    f = -b_sp * (speed - v_th) / speed
                    fcx, fcy = fcx + f * mvx, fcy + f * mvy
            # the slave tracks the master (30)
            fsx, fsy, six, siy = _pid(s_kp, s_ki, s_kd, s_lim, six, siy, mx - sx, my - sy,
                                      mvx - svx, mvy - svy, dt)  # fmt: skip
            if mode == 0:  # assisted (Fig. 5)
                # x_des = mu_t + x~ (29), then the deviation advances (23)-(24) in R_t (19)
                i = off + (k if k < nrows else nrows)
                tmx, tmy, c, s = tables[i, 0], tables[i, 1], tables[i, 4], tables[i, 5]
                dx, dy, dvx, dvy = tmx + ex, tmy + ey, tables[i, 2] + evx, tables[i, 3] + evy
                et, en = c * ex + s * ey, -s * ex + c * ey
                vt, vn = c * evx + s * evy, -s * evx + c * evy
                ft, fn = c * fcx + s * fcy, (-s * fcx + c * fcy) * 1.0
                et, vt = t11 * et + t12 * vt + tg1 * ft, t21 * et + t22 * vt + tg2 * ft
                en, vn = n11 * en + n12 * vn + ng1 * fn, n21 * en + n22 * vn + ng2 * fn
                ex, ey = c * et - s * en, s * et + c * en
                evx, evy = c * vt - s * vn, s * vt + c * vn
                # safety: x_des in the workspace, at most the speed limit from the last
                if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dvx)
                        and math.isfinite(dvy)):  # fmt: skip
                    dx, dy, dvx, dvy = lx, ly, 0.0, 0.0
                else:
                    cx, cy = min(max(dx, w_x0), w_x1), min(max(dy, w_y0), w_y1)
                    if cx != dx:
                        dvx = 0.0
                    if cy != dy:
                        dvy = 0.0
                    qx, qy = cx - lx, cy - ly
                    step = _norm(qx, qy)
                    if step > v_lim * dt:
                        ddx, ddy = _scaled(qx, qy, step, v_lim * dt)
                        cx, cy = lx + ddx, ly + ddy
                        dvx, dvy = _scaled(qx, qy, step, v_lim)
                    speed = _norm(dvx, dvy)
                    if speed > v_lim:
                        dvx, dvy = _scaled(dvx, dvy, speed, v_lim)
                    dx, dy = cx, cy
                lx, ly = dx, dy
                # the master tracks x_des (Fig. 5)
                fmx, fmy, mix, miy = _pid(m_kp, m_ki, m_kd, m_lim, mix, miy, dx - mx, dy - my,
                                          dvx - mvx, dvy - mvy, dt)  # fmt: skip
                fmx, fmy = _limit_force(fmx, fmy, mx, my, mvx, mvy, w_x0, w_x1, w_y0, w_y1, wall_k,
                                        wall_c, v_lim, brake_c, f_lim)  # fmt: skip
            elif mode == 1:  # demonstration: the scripted hand, direct force reflection (Fig. 2)
                sj, dsj = _mj(t / h_dur)  # ScriptedTherapist.plan: minimum jerk on a Bezier
                dsj /= h_dur
                u = 1.0 - sj
                px = u * u * h_ax + 2 * u * sj * h_cx + sj * sj * h_bx
                py = u * u * h_ay + 2 * u * sj * h_cy + sj * sj * h_by
                pvx = (2 * u * (h_cx - h_ax) + 2 * sj * (h_bx - h_cx)) * dsj
                pvy = (2 * u * (h_cy - h_ay) + 2 * sj * (h_by - h_cy)) * dsj
                dex, dey = (px - sx) / h_ct, (py - sy) / h_ct  # LagCorrection.apply
                cex += dex * dt
                cey += dey * dt
                n = _norm(cex, cey)
                if n > h_cl:
                    cex, cey = cex * h_cl / n, cey * h_cl / n
                    dex = dey = 0.0
                hx, hy, hvx, hvy = px + cex, py + cey, pvx + dex, pvy + dey
                ftx = c_k * (hx - sx) + c_c * (hvx - svx)  # TherapistCoupling.force
                fty = c_k * (hy - sy) + c_c * (hvy - svy)
                n = _norm(ftx, fty)
                if n > c_lim:
                    ftx, fty = ftx * c_lim / n, fty * c_lim / n
                fmx, fmy = _limit_force(reflect * ftx, reflect * fty, mx, my, mvx, mvy, w_x0,
                                        w_x1, w_y0, w_y1, wall_k, wall_c, v_lim, brake_c,
                                        f_lim)  # fmt: skip
                fsx, fsy = fsx + ftx, fsy + fty  # F_ext,s = F_th (4)
                tmx, tmy, dx, dy = hx, hy, ftx, fty  # the sample's hand and F_th columns
            else:  # unassisted: the master's actuators off
                fmx = fmy = 0.0
                tmx = tmy = dx = dy = 0.0
            peak = max(peak, _norm(fmx, fmy))
            if record:
                row = rec[base + k]
                row[0], row[1], row[2], row[3], row[4], row[5], row[6] = t, mx, my, sx, sy, rkx, rky
                row[7], row[8], row[9], row[10], row[11], row[12] = fcx, fcy, fmx, fmy, tmx, tmy
                row[13], row[14], row[15] = dx, dy, k * dt
            # the master arm (1) under F_m + F_ch
            fx, fy = fmx + fcx, fmy + fcy  # s1, c1, s12, c12: those of the handle at q
            s2, c2 = s12 * c1 - c12 * s1, c12 * c1 + s12 * s1  # sin, cos of (q1 + q2) - q1
            tq1 = (-(l1 * s1) - l2 * s12) * fx + (l1 * c1 + l2 * c12) * fy - b1 * dq1
            tq2 = -l2 * s12 * fx + l2 * c12 * fy - b2 * dq2
            h = mb * s2
            tq1 += h * (2.0 * dq1 * dq2 + dq2 * dq2)
            tq2 -= h * dq1 * dq1
            m11, m12 = ma + 2.0 * mb * c2, md + mb * c2
            det = m11 * md - m12 * m12
            dq1 = dq1 + (md * tq1 - m12 * tq2) / det * dt
            dq2 = dq2 + (m11 * tq2 - m12 * tq1) / det * dt
            q1, q2 = q1 + dq1 * dt, q2 + dq2 * dt
            s1, c1 = math.sin(q1), math.cos(q1)
            s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
            mx, my = bx + l1 * c1 + l2 * c12, by + l1 * s1 + l2 * s12
            mvx = -(l1 * s1 + l2 * s12) * dq1 - l2 * s12 * dq2
            mvy = (l1 * c1 + l2 * c12) * dq1 + l2 * c12 * dq2
            # the slave (2)
            inv_m = dt / smass
            svx += (fsx - s_fric * svx) * inv_m
            svy += (fsy - s_fric * svy) * inv_m
            sx, sy = sx + svx * dt, sy + svy * dt
            k += 1
            t = k * dt
            # the loose token: floor friction, then pymunk's free step
            if ts != CARRIED and (kvx != 0.0 or kvy != 0.0):
                kx0, ky0, kvx0, kvy0 = kx, ky, kvx, kvy
                speed, dv = _norm(kvx, kvy), slide_decel * dt
                scale = 0.0 if speed <= dv else (speed - dv) / speed
                kvx, kvy = kvx * scale, kvy * scale
                kx, ky = kx + kvx * dt, ky + kvy * dt
                if math.isnan(contact) and _near_wall(walls, r, reach[r], kx, ky, kvx, kvy):
                    contact = t  # pymunk takes the token over from its state before this step
                    res[r, 7], res[r, 8], res[r, 9], res[r, 10] = kx0, ky0, kvx0, kvy0
                    res[r, 11] = k - 1
                kvx, kvy = kvx * damp[r], kvy * damp[r]
            # the coil: pick over A near the token, drop over B
            if ts == READY:
                near = abs(sx - a_cx) <= a_h and abs(sy - a_cy) <= a_h
                if near and _norm(sx - kx, sy - ky) <= tok_r:
                    ts, smass, pick = CARRIED, s_mass + tok_mass, t
            elif ts == CARRIED and abs(sx - b_cx) <= b_h and abs(sy - b_cy) <= b_h:
                ts, smass, drop, placed = PLACED, s_mass, t, t
                kx, ky, kvx, kvy = sx, sy, svx, svy
            if not math.isnan(placed) and t >= max(placed, settle) + hold:
                ready = True
                break
        in_b = ts == PLACED and abs(kx - b_cx) <= bb_h and abs(ky - b_cy) <= bb_h
        res[r, 0], res[r, 1], res[r, 2], res[r, 3] = k, pick, drop, 1.0 if in_b else 0.0
        res[r, 4], res[r, 5], res[r, 6] = 1.0 if ready else 0.0, peak, contact
