"""Movement-quality metrics of one recording: smoothness, timing, straightness, assistance.

Functions over numpy arrays only (SI units), so a researcher can apply them to any planar
movement; :func:`app.metrics.movement_metrics` computes them all for one recording. Bad input
(NaN, a wrong shape, too few samples) raises ValueError naming the argument and what is wrong.

Smoothness follows Balasubramanian S, Melendez-Calderon A, Roby-Brami A, Burdet E (2015) "On
the analysis of movement smoothness", J NeuroEng Rehabil 12:112, and Melendez-Calderon A,
Shirota C, Balasubramanian S (2021) "Estimating movement smoothness from inertial measurement
units", Front Bioeng Biotechnol 8:558771.
"""

from __future__ import annotations

import math

import numpy as np

# --- input checks -------------------------------------------------------------------------------


def as_series(name: str, x: np.ndarray, min_len: int = 2) -> np.ndarray:
    """``x`` as a finite 1-D float array of at least ``min_len`` samples."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name}: must be a 1-D array of samples, has shape {a.shape}")
    if len(a) < min_len:
        raise ValueError(f"{name}: needs at least {min_len} samples, has {len(a)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: holds NaN or infinite values at samples {_bad(a)}")
    return a


def as_planar(name: str, x: np.ndarray, n: int | None = None, min_len: int = 2) -> np.ndarray:
    """``x`` as a finite (N, 2) float array; N equal to ``n`` if given."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name}: must have shape (N, 2), one x, y pair per sample, has {a.shape}")
    if n is not None and len(a) != n:
        raise ValueError(f"{name}: has {len(a)} samples, expected {n} (one per sample time)")
    if len(a) < min_len:
        raise ValueError(f"{name}: needs at least {min_len} samples, has {len(a)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: holds NaN or infinite values at samples {_bad(a)}")
    return a


def _point(name: str, p: np.ndarray) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be a finite point (x, y) in m, got {p!r}")
    return a


def _bad(a: np.ndarray) -> list[int]:
    rows = ~np.isfinite(a) if a.ndim == 1 else ~np.all(np.isfinite(a), axis=1)
    return np.flatnonzero(rows)[:5].tolist()


def _positive(name: str, v: float) -> float:
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
    return float(v)


def _share(name: str, v: float, *, closed: bool = False) -> float:
    ok = 0 <= v <= 1 if closed else 0 < v < 1
    if not (math.isfinite(v) and ok):
        bounds = "0 <= {0} <= 1" if closed else "0 < {0} < 1"
        raise ValueError(f"{name}: must satisfy {bounds.format(name)}, got {v!r}")
    return float(v)


def _speed(speed: np.ndarray, min_len: int = 2) -> np.ndarray:
    v = as_series("speed", speed, min_len)
    if np.any(v < 0):
        raise ValueError("speed: must be >= 0 (a speed is the magnitude of the velocity)")
    if not np.any(v > 0):
        raise ValueError("speed: is zero everywhere: there is no movement to measure")
    return v


# --- smoothness ---------------------------------------------------------------------------------


def sparc(
    speed: np.ndarray, fs: float, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05
) -> float:
    """Spectral arc length (SPARC) of a speed profile [-]; closer to 0 is smoother.

    Definition (Balasubramanian et al. 2015, J NeuroEng Rehabil 12:112): the speed is
    zero-padded to ``2**(ceil(log2 N) + padlevel)`` samples; its FFT magnitude ``V(f)`` is
    normalised by its DC value, ``V^(f) = V(f) / V(0)`` (for a speed, which is >= 0, V(0) is
    also the maximum); the spectrum is kept up to ``fc`` and then cut adaptively at the last
    frequency where ``V^ >= amp_th`` (``f_c``); SPARC is minus the arc length of ``V^`` over
    the frequency normalised by that cut-off,
    ``-sum_k sqrt((df_k / f_c)^2 + (dV^_k)^2)``. Unchanged by scaling the speed.
    """
    v = _speed(speed, 3)
    fs = _positive("fs", fs)
    if not (isinstance(padlevel, int | np.integer) and 0 <= padlevel <= 8):
        raise ValueError(f"padlevel: must be a whole number 0..8, got {padlevel!r}")
    if not (math.isfinite(fc) and 0 < fc <= fs / 2):
        raise ValueError(f"fc: must be > 0 and at most fs/2 = {fs / 2:g} Hz, got {fc!r}")
    amp_th = _share("amp_th", amp_th)
    nfft = 2 ** (math.ceil(math.log2(len(v))) + int(padlevel))
    # the speed is real: bins 0..fs/2 say it all, and only those up to fc are kept (k fs / nfft
    # <= fc); the rest of the spectrum is never normalised or searched
    n_keep = min(nfft // 2, math.floor(fc * nfft / fs)) + 1
    f = np.arange(n_keep) * fs / nfft
    n_keep = int(np.count_nonzero(f <= fc))  # the same test as on the whole axis, if fc rounds
    f = f[:n_keep]
    spectrum = np.fft.rfft(v, nfft)[:n_keep]
    mag = np.abs(spectrum)
    mag = mag / mag[0]  # V^(f) = V(f) / V(0)
    last = np.flatnonzero(mag >= amp_th)[-1]  # adaptive cut-off (V^(0) = 1 >= amp_th)
    f, mag = f[: last + 1], mag[: last + 1]
    if len(f) < 2:
        raise ValueError(
            f"speed: its spectrum falls below amp_th = {amp_th} within one frequency bin "
            f"({fs / nfft:g} Hz): record a longer movement or raise padlevel"
        )
    return float(-np.sum(np.hypot(np.diff(f) / (f[-1] - f[0]), np.diff(mag))))


def ldlj(speed: np.ndarray, fs: float) -> float:
    """Log dimensionless jerk (LDLJ) of a speed profile [-]; closer to 0 is smoother.

    Definition (Balasubramanian et al. 2015, J NeuroEng Rehabil 12:112; Melendez-Calderon,
    Shirota, Balasubramanian 2021, Front Bioeng Biotechnol 8:558771):
    ``LDLJ = -ln | (T^3 / v_peak^2) * integral (d^2 v / dt^2)^2 dt |``.

    Discretisation (the one of the authors' reference implementation, which gives -5.81636 on
    ``exp(-5 t^2)``, ``t = -1..0.99`` at 100 Hz): ``T = N / fs`` for N samples,
    ``v_peak = max |v|``, the second derivative is ``np.diff(v, 2) * fs**2`` and the integral a
    plain sum times ``dt = 1 / fs``. (``T = (N - 1) / fs``, ``np.gradient`` or the trapezoid
    rule move the third decimal.)

    Other normalisations exist and give other numbers: the amplitude may be normalised by the
    peak speed (here) or by the mean speed (``T^5 / D^2`` with D the path length); the jerk may
    be taken from position (third derivative) or from speed as here, which differ for curved
    paths; and some authors report the dimensionless jerk itself or its log without the minus
    sign (positive numbers, larger is less smooth). Compare values only within one convention.
    """
    v = _speed(speed, 3)
    fs = _positive("fs", fs)
    dt = 1.0 / fs
    duration = len(v) * dt  # T = N / fs
    v_peak = np.max(np.abs(v))
    jerk = np.diff(v, 2) / dt**2  # d^2 v / dt^2
    integral = np.sum(jerk**2) * dt
    if np.max(np.abs(np.diff(v, 2))) <= 1e-12 * v_peak:  # zero but for rounding
        raise ValueError(
            "speed: its second derivative is zero everywhere (a constant or linear profile): "
            "the log dimensionless jerk is undefined"
        )
    return float(-np.log(duration**3 / v_peak**2 * integral))


# --- timing and shape ---------------------------------------------------------------------------


def path_length_ratio(xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Length of the path ``xy`` over the straight distance from ``a`` to ``b`` [-].

    ``sum_k |x_{k+1} - x_k| / |b - a|``: 1 for a straight line from a to b, pi/2 for a
    semicircle on the segment ab; larger is less direct.
    """
    xy = as_planar("xy", xy)
    a, b = _point("a", a), _point("b", b)
    dist = float(np.linalg.norm(b - a))
    if dist == 0:
        raise ValueError("a, b: are the same point: the straight distance is zero")
    return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)) / dist)


def movement_span(speed: np.ndarray, threshold: float = 0.05) -> tuple[int, int]:
    """Indices of onset and offset: the first and the last sample whose speed is at least
    ``threshold`` times the peak speed (pauses in between belong to the movement)."""
    v = _speed(speed)
    threshold = _share("threshold", threshold)
    moving = np.flatnonzero(v >= threshold * np.max(v))
    return int(moving[0]), int(moving[-1])


def movement_time(t: np.ndarray, speed: np.ndarray, threshold: float = 0.05) -> float:
    """Time from onset to offset of the movement [s].

    Convention: onset is the first sample and offset the last sample at which the speed is at
    least ``threshold`` (a share of the peak speed, 5 % by default) times the peak speed, so a
    pause within the movement counts in its time (see :func:`movement_span`).
    """
    t = as_series("t", t)
    v = _speed(speed)
    if len(v) != len(t):
        raise ValueError(f"speed: has {len(v)} samples, t has {len(t)}")
    i, j = movement_span(v, threshold)
    return float(t[j] - t[i])


def n_speed_peaks(
    speed: np.ndarray,
    fs: float,
    height: float = 0.1,
    prominence: float = 0.05,
    min_interval: float = 0.1,
) -> int:
    """Number of peaks of the speed profile (sub-movements) [-]; 1 for a smooth reach.

    A peak is a local maximum whose speed is at least ``height`` times the peak speed, whose
    prominence (its height above the higher of the two minima separating it from higher
    peaks, as in scipy.signal.find_peaks) is at least ``prominence`` times the peak speed, and
    that lies at least ``min_interval`` seconds from a higher peak.
    """
    v = _speed(speed, 3)
    fs = _positive("fs", fs)
    height = _share("height", height)
    prominence = _share("prominence", prominence)
    if not (math.isfinite(min_interval) and min_interval >= 0):
        raise ValueError(f"min_interval: must be >= 0 s, got {min_interval!r}")
    peak = float(np.max(v))
    # a maximum at the first or last sample is a peak too: pad with zeros (speed is >= 0)
    padded = np.concatenate(([0.0], v, [0.0]))
    from scipy.signal import find_peaks  # scipy.signal takes 0.7 s to import: when used

    found, _ = find_peaks(
        padded,
        height=height * peak,
        prominence=prominence * peak,
        distance=max(1, round(min_interval * fs)),
    )
    return len(found)


def initial_direction_error(
    xy: np.ndarray, a: np.ndarray, b: np.ndarray, distance: float = 0.01
) -> float | None:
    """Signed angle from the straight line A->B to the initial movement direction [rad].

    The initial direction is that of the displacement from the first sample to the first
    sample at least ``distance`` (1 cm by default) from it: a fixed distance rather than a time
    or a speed, so a slow start and a fast one are measured at the same place. Positive is
    counter-clockwise of A->B; the result lies in (-pi, pi]. None if the path never gets that
    far from its start.
    """
    xy = as_planar("xy", xy)
    a, b = _point("a", a), _point("b", b)
    distance = _positive("distance", distance)
    line = b - a
    if not np.any(line):
        raise ValueError("a, b: are the same point: there is no straight line to B")
    away = np.flatnonzero(np.linalg.norm(xy - xy[0], axis=1) >= distance)
    if len(away) == 0:
        return None
    d = xy[away[0]] - xy[0]
    # atan2 of the cross and dot products: the signed angle from line to d
    return float(math.atan2(line[0] * d[1] - line[1] * d[0], line @ d))


# --- the learnt tube and the robot's help -------------------------------------------------------


def share_in_tube(xy: np.ndarray, mean: np.ndarray, cov: np.ndarray, n_sigma: float = 1.0) -> float:
    """Share of samples inside the GMR tube [-].

    A sample is inside when its Mahalanobis distance from the GMR mean at that time,
    ``sqrt((x - mu)^T Sigma^{-1} (x - mu))`` with the 2x2 GMR covariance Sigma (16), is at most
    ``n_sigma``. For samples drawn from that Gaussian the expected share is
    ``1 - exp(-n_sigma^2 / 2)`` (the chi-square law with 2 degrees of freedom).
    """
    xy = as_planar("xy", xy, min_len=1)
    mean = as_planar("mean", mean, n=len(xy), min_len=1)
    c = np.asarray(cov, dtype=float)
    if c.shape != (len(xy), 2, 2):
        raise ValueError(f"cov: must have shape ({len(xy)}, 2, 2), a 2x2 per sample, has {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("cov: holds NaN or infinite values")
    c00, c01, c10, c11 = c[:, 0, 0], c[:, 0, 1], c[:, 1, 0], c[:, 1, 1]
    # symmetric as np.allclose(c, c^T) judges it (rtol 1e-5, atol 1e-8, both ways); positive
    # definite as np.linalg.eigvalsh (lower triangle) judges it: a symmetric 2x2 has both
    # eigenvalues > 0 iff c00 > 0 and det = c00 c11 - c10^2 > 0 (Sylvester's criterion)
    gap = np.abs(c01 - c10)
    if np.any(gap > 1e-8 + 1e-5 * np.minimum(np.abs(c01), np.abs(c10))) or np.any(
        (c00 <= 0) | (c00 * c11 - c10 * c10 <= 0)
    ):
        raise ValueError("cov: every covariance must be symmetric positive definite")
    n_sigma = _positive("n_sigma", n_sigma)
    dx, dy = (xy - mean).T
    # d^T Sigma^-1 d with Sigma^-1 = adj(Sigma) / det(Sigma), adj = [[c11, -c01], [-c10, c00]]:
    # the same quadratic form as a linear solve, without one per sample
    d2 = (c11 * dx * dx - (c01 + c10) * dx * dy + c00 * dy * dy) / (c00 * c11 - c01 * c10)
    return float(np.mean(d2 <= n_sigma**2))


def work(force_xy: np.ndarray, xy: np.ndarray) -> float:
    """Work of a force along a path [J]: ``sum_k F_k . (x_{k+1} - x_k)`` (the force held over
    each sampling period, as :func:`app.metrics.compute_metrics` computes it)."""
    xy = as_planar("xy", xy)
    force_xy = as_planar("force_xy", force_xy, n=len(xy))
    return float(np.sum(force_xy[:-1] * np.diff(xy, axis=0)))


def share_opposing(
    f_robot_xy: np.ndarray,
    velocity_xy: np.ndarray,
    speed_dead_band: float = 0.005,
    force_dead_band: float = 0.0,
) -> float:
    """Share of the recording's samples in which the robot resists the handle's motion [-].

    A sample counts when the handle moves faster than ``speed_dead_band`` (5 mm/s by default:
    a handle standing still is never opposed) and the robot's force has a component along the
    direction of motion below ``-force_dead_band`` N. The share is of all samples, moving or
    not.
    """
    v = as_planar("velocity_xy", velocity_xy, min_len=1)
    f = as_planar("f_robot_xy", f_robot_xy, n=len(v), min_len=1)
    if not (math.isfinite(speed_dead_band) and speed_dead_band >= 0):
        raise ValueError(f"speed_dead_band: must be >= 0 m/s, got {speed_dead_band!r}")
    if not (math.isfinite(force_dead_band) and force_dead_band >= 0):
        raise ValueError(f"force_dead_band: must be >= 0 N, got {force_dead_band!r}")
    speed = np.linalg.norm(v, axis=1)
    moving = speed > speed_dead_band
    along = np.einsum("ni,ni->n", f[moving], v[moving]) / speed[moving]  # F . v / |v|
    return float(np.sum(along < -force_dead_band) / len(v))


def positive_work(force_xy: np.ndarray, xy: np.ndarray) -> float:
    """The positive part of a force's work along a path [J]: ``sum_k max(0, F_k . (x_{k+1} -
    x_k))``, the energy it puts into the motion (its braking is not subtracted)."""
    xy = as_planar("xy", xy)
    force_xy = as_planar("force_xy", force_xy, n=len(xy))
    power = np.einsum("ni,ni->n", force_xy[:-1], np.diff(xy, axis=0))
    return float(np.sum(np.maximum(power, 0.0)))


def work_share(f_robot_xy: np.ndarray, f_child_xy: np.ndarray, xy: np.ndarray) -> float | None:
    """The robot's share of the work that moves the handle [-]: ``W+_robot / (W+_robot +
    W+_child)`` with W+ the :func:`positive_work`; None when neither does positive work."""
    robot, child = positive_work(f_robot_xy, xy), positive_work(f_child_xy, xy)
    total = robot + child
    return robot / total if total > 0 else None


def time_against(
    f_robot_xy: np.ndarray,
    f_child_xy: np.ndarray,
    velocity_xy: np.ndarray,
    dt: float,
    speed_dead_band: float = 0.005,
    force_dead_band: float = 0.5,
) -> float:
    """How long the robot drives the hand against the child [s]: the samples (each ``dt``
    long) in which the handle moves faster than ``speed_dead_band``, the robot's force has a
    component along the motion over ``force_dead_band`` N and the child's force one against
    it over ``force_dead_band`` N (the robot carries the hand where the child resists going).

    Under admittance control the robot's force nearly always balances the child's
    (``F_m ~ -F_ch``), so "F_m against F_ch" alone would count nearly every sample."""
    v = as_planar("velocity_xy", velocity_xy, min_len=1)
    fc = as_planar("f_child_xy", f_child_xy, n=len(v))
    fr = as_planar("f_robot_xy", f_robot_xy, n=len(v))
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be > 0 s, got {dt!r}")
    speed = np.linalg.norm(v, axis=1)
    moving = speed > speed_dead_band
    u = v[moving] / speed[moving, None]
    robot_along = np.einsum("ni,ni->n", fr[moving], u) > force_dead_band
    child_against = np.einsum("ni,ni->n", fc[moving], u) < -force_dead_band
    return float(np.sum(robot_along & child_against) * dt)
