"""The reference's per-step rules over arrays of runs, each in the reference's operation order
(so that both engines round alike): the child's force (3), the PIDs (30), the safety layer, the
master arm (1), and the shortening ``_scaled`` of :mod:`app.sim.safety`.

Arguments are arrays of the active runs (or scalars broadcast over them); ``P`` is a mapping of
constant name to its row (:data:`app.sim.batch.params.NAMES`).
"""

from __future__ import annotations

import numpy as np

Arr = np.ndarray


def scaled(x: Arr, y: Arr, norm: Arr, limit: Arr, mask: Arr) -> tuple[Arr, Arr]:
    """Where ``mask``: (x, y) of length ``norm`` shortened to at most ``limit`` as
    ``app.sim.safety._scaled`` does (the factor first, then one ulp less while rounding leaves
    it over); elsewhere (x, y) unchanged."""
    if not mask.any():
        return x, y
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(mask, limit / norm, 1.0)
    over = mask & (np.hypot(x * s, y * s) > limit)
    while over.any():
        s = np.where(over, np.nextafter(s, 0.0), s)
        over = over & (np.hypot(x * s, y * s) > limit)
    return np.where(mask, x * s, x), np.where(mask, y * s, y)


def minimum_jerk(tau: Arr) -> tuple[Arr, Arr]:
    """s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and ds/dtau, clamped (Flash and Hogan 1985),
    as :func:`app.sim.therapist.minimum_jerk`."""
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    s = np.where(tau <= 0.0, 0.0, np.where(tau >= 1.0, 1.0, s))
    ds = np.where((tau <= 0.0) | (tau >= 1.0), 0.0, ds)
    return s, ds


def child_force(P: dict, x: Arr, y: Arr, vx: Arr, vy: Arr, t: float) -> tuple[Arr, Arr]:
    """F_ch (3): the spring array, tremor, and (active child) voluntary effort and spasticity,
    as ``SpringChild.force`` + ``ActiveChild.voluntary`` + ``ActiveChild.spastic``."""
    dx1, dy1 = P["p1x"] - x, P["p1y"] - y
    dx2, dy2 = P["p2x"] - x, P["p2y"] - y
    d1, d2 = np.hypot(dx1, dy1), np.hypot(dx2, dy2)
    with np.errstate(divide="ignore", invalid="ignore"):
        pull1 = np.where(d1 > 1e-12, P["k1"] * (d1 - P["r1"]) / d1, 0.0)
        pull2 = np.where(d2 > 1e-12, P["k2"] * (d2 - P["r2"]) / d2, 0.0)
    fx = pull1 * dx1 + pull2 * dx2
    fy = pull1 * dy1 + pull2 * dy2
    tw = P["tr_w"]
    if P["any_tremor"]:
        s = np.sin(tw * t)
        on = tw > 0.0
        fx = np.where(on, fx + P["tr_x"] * s, fx)
        fy = np.where(on, fy + P["tr_y"] * s, fy)
    if P["any_vol"]:
        fx, fy = _voluntary(P, x, y, vx, vy, t, fx, fy)
    if P["any_sp"]:
        speed = np.hypot(vx, vy)
        on = (P["sp_on"] > 0.0) & (speed > P["v_th"])
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(on, -P["b_sp"] * (speed - P["v_th"]) / speed, 0.0)
        fx = np.where(on, fx + f * vx, fx)
        fy = np.where(on, fy + f * vy, fy)
    return fx, fy


def _voluntary(
    P: dict, x: Arr, y: Arr, vx: Arr, vy: Arr, t: float, fx: Arr, fy: Arr
) -> tuple[Arr, Arr]:
    """fx + F_vol: the spring-damper towards the intended minimum-jerk reach, saturated at the
    (tiring) strength (Ma et al. 2009), as ``ActiveChild.voluntary``."""
    on = P["vol_on"] > 0.0
    pace = P["pace"]
    s, ds = minimum_jerk((t - P["delay"]) / pace)
    rate = ds / pace
    ax, ay, bx, by = P["ca_x"], P["ca_y"], P["cb_x"], P["cb_y"]
    px, py = ax + (bx - ax) * s, ay + (by - ay) * s
    pvx, pvy = (bx - ax) * rate, (by - ay) * rate
    ux = P["k_v"] * (px - x) + P["c_v"] * (pvx - vx)
    uy = P["k_v"] * (py - y) + P["c_v"] * (pvy - vy)
    fr = P["fat_rate"]
    limit = np.where(fr <= 0.0, P["strength"], P["strength"] * np.exp(-fr * (P["prior"] + t)))
    n = np.hypot(ux, uy)
    over = n > limit
    with np.errstate(divide="ignore", invalid="ignore"):
        sc = np.where(over & (n > 0), limit / n, 0.0)
    ux, uy = np.where(over, ux * sc, ux), np.where(over, uy * sc, uy)
    return np.where(on, fx + ux, fx), np.where(on, fy + uy, fy)


def pid(
    kp: Arr, ki: Arr, kd: Arr, limit: Arr, ix: Arr, iy: Arr,
    ex: Arr, ey: Arr, dex: Arr, dey: Arr, dt: float,
) -> tuple[Arr, Arr, Arr, Arr]:  # fmt: skip
    """``CartesianPID.command``: (fx, fy, new ix, new iy) with conditional integration."""
    nix, niy = ix + ex * dt, iy + ey * dt
    fx = kp * ex + ki * nix + kd * dex
    fy = kp * ey + ki * niy + kd * dey
    n = np.hypot(fx, fy)
    sat = n > limit
    keep = ~sat | (ex * fx + ey * fy <= 0.0)
    ix, iy = np.where(keep, nix, ix), np.where(keep, niy, iy)
    with np.errstate(divide="ignore", invalid="ignore"):
        fx = np.where(sat, fx * limit / n, fx)
        fy = np.where(sat, fy * limit / n, fy)
    return fx, fy, ix, iy


def limit_target(
    P: dict, lx: Arr, ly: Arr, x: Arr, y: Arr, vx: Arr, vy: Arr, dt: float
) -> tuple[Arr, Arr, Arr, Arr]:
    """``MasterSafety.limit_target`` from the last commanded (lx, ly): x_des kept in the
    workspace, moving at most the speed limit; a non-finite target holds (lx, ly)."""
    finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(vx) & np.isfinite(vy)
    cx = np.minimum(np.maximum(x, P["w_x0"]), P["w_x1"])
    cy = np.minimum(np.maximum(y, P["w_y0"]), P["w_y1"])
    vx = np.where(cx != x, 0.0, vx)
    vy = np.where(cy != y, 0.0, vy)
    sx, sy = cx - lx, cy - ly
    step = np.hypot(sx, sy)
    vlim = P["v_lim"]
    far = step > vlim * dt
    if far.any():
        dx, dy = scaled(sx, sy, step, vlim * dt, far)
        cx, cy = np.where(far, lx + dx, cx), np.where(far, ly + dy, cy)
        wx, wy = scaled(sx, sy, step, vlim, far)
        vx, vy = np.where(far, wx, vx), np.where(far, wy, vy)
    speed = np.hypot(vx, vy)
    vx, vy = scaled(vx, vy, speed, vlim, speed > vlim)
    if not finite.all():
        cx, cy = np.where(finite, cx, lx), np.where(finite, cy, ly)
        vx, vy = np.where(finite, vx, 0.0), np.where(finite, vy, 0.0)
    return cx, cy, vx, vy


def limit_force(P: dict, fx: Arr, fy: Arr, x: Arr, y: Arr, vx: Arr, vy: Arr) -> tuple[Arr, Arr]:
    """``MasterSafety.limit_force``: workspace wall, speed limit's brake, force limit."""
    for axis, (pos, lo, hi, vel) in enumerate(
        ((x, P["w_x0"], P["w_x1"], vx), (y, P["w_y0"], P["w_y1"], vy))
    ):
        depth = np.where(pos > hi, pos - hi, np.where(pos < lo, pos - lo, 0.0))
        out = depth != 0.0
        if not out.any():
            continue
        f = fx if axis == 0 else fy
        f2 = np.where(f * depth > 0.0, 0.0, f)
        outward = np.where(vel * depth > 0.0, vel, 0.0)
        f2 = f2 - (P["wall_k"] * depth + P["wall_c"] * outward)
        if axis == 0:
            fx = np.where(out, f2, fx)
        else:
            fy = np.where(out, f2, fy)
    speed = np.hypot(vx, vy)
    vlim = P["v_lim"]
    fast = speed > vlim
    if fast.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            ux, uy = vx / speed, vy / speed
        along = fx * ux + fy * uy
        pos = fast & (along > 0.0)
        gx, gy = np.where(pos, fx - along * ux, fx), np.where(pos, fy - along * uy, fy)
        brake = P["brake_c"] * (speed - vlim)
        fx = np.where(fast, gx - brake * ux, fx)
        fy = np.where(fast, gy - brake * uy, fy)
    n = np.hypot(fx, fy)
    bad = ~np.isfinite(n)
    fx, fy = scaled(fx, fy, n, P["f_lim"], ~bad & (n > P["f_lim"]))
    if bad.any():
        fx, fy = np.where(bad, 0.0, fx), np.where(bad, 0.0, fy)
    return fx, fy


def master_step(
    P: dict, q1: Arr, q2: Arr, dq1: Arr, dq2: Arr, fx: Arr, fy: Arr, dt: float
) -> tuple[Arr, ...]:
    """``PlanarArm.step`` (1): (q1, q2, dq1, dq2, x, y, vx, vy) after one period."""
    l1, l2, mb = P["l1"], P["l2"], P["mb"]
    s1, c1 = np.sin(q1), np.cos(q1)
    q12 = q1 + q2
    s12, c12 = np.sin(q12), np.cos(q12)
    s2, c2 = np.sin(q2), np.cos(q2)
    t1 = (-(l1 * s1) - l2 * s12) * fx + (l1 * c1 + l2 * c12) * fy - P["b1"] * dq1
    t2 = -l2 * s12 * fx + l2 * c12 * fy - P["b2"] * dq2
    h = mb * s2
    t1 = t1 + h * (2.0 * dq1 * dq2 + dq2 * dq2)
    t2 = t2 - h * dq1 * dq1
    m11 = P["ma"] + 2.0 * mb * c2
    m12 = P["md"] + mb * c2
    m22 = P["md"]
    det = m11 * m22 - m12 * m12
    ddq1 = (m22 * t1 - m12 * t2) / det  # q'' = M(q)^-1 (tau - C q' - B q'), (1)
    ddq2 = (m11 * t2 - m12 * t1) / det
    dq1 = dq1 + ddq1 * dt
    dq2 = dq2 + ddq2 * dt
    q1 = q1 + dq1 * dt
    q2 = q2 + dq2 * dt
    return (q1, q2, dq1, dq2, *handle(P, q1, q2, dq1, dq2))


def handle(P: dict, q1: Arr, q2: Arr, dq1: Arr, dq2: Arr) -> tuple[Arr, Arr, Arr, Arr]:
    """``PlanarArm._update_handle``: handle position and velocity."""
    l1, l2 = P["l1"], P["l2"]
    s1, c1 = np.sin(q1), np.cos(q1)
    q12 = q1 + q2
    s12, c12 = np.sin(q12), np.cos(q12)
    x = P["bx"] + l1 * c1 + l2 * c12
    y = P["by"] + l1 * s1 + l2 * s12
    vx = -(l1 * s1 + l2 * s12) * dq1 - l2 * s12 * dq2
    vy = (l1 * c1 + l2 * c12) * dq1 + l2 * c12 * dq2
    return x, y, vx, vy
