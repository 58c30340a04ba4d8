"""Normal stiffness from the demonstrations' variability (beyond the paper).

Minimal intervention (Calinon's learning from demonstration): stiff where the demonstrations
agree, compliant where they vary. With the tube's normal variance at model time t,
``sigma_N^2(t) = n(t)^T S(t) n(t)``, ``n = (-sin theta_t, cos theta_t)`` the normal of (19) and
S(t) the GMR covariance (16):

    k_N(t) = clip( k_ref sigma_ref^2 / sigma_N^2(t),  k_min, k_max )

k_ref is the chosen gains' k_N and sigma_ref^2 the median of sigma_N^2 along the path, so the
chosen k_N holds where the variability is typical. The normal mass and damping are scaled by the
same factor r(t) = k_N(t) / k_ref as k_N, so xi (31) and omega_n (32) keep their values; the
mass-spring-damper then reads ``x'' + (c/m) x' + (k/m) x = F / (m r)``: only the input is
scaled, and the exact zero-order-hold step of :mod:`app.assist.impedance` stays exact.
"""

from __future__ import annotations

import numpy as np

from app.assist.reference import ReferenceTrajectory
from app.config import AssistanceConfig, AssistGains


def normal_variance(reference: ReferenceTrajectory, t: np.ndarray) -> np.ndarray:
    """sigma_N^2 at model times t: the GMR covariance (16) along the normal of (19) [m^2]."""
    t = np.asarray(t, float)
    cov = reference.model.regress(t).covariance
    theta = reference.heading_at(t)
    n = np.column_stack([-np.sin(theta), np.cos(theta)])
    return np.einsum("ni,nij,nj->n", n, cov, n)


def normal_stiffness_profile(
    reference: ReferenceTrajectory,
    gains: AssistGains,
    config: AssistanceConfig,
    t: np.ndarray,
) -> np.ndarray:
    """k_N at model times t [N/m] (the profile to draw along the path): clip(k_ref
    sigma_ref^2 / sigma_N^2(t), k_min, k_max), sigma_ref^2 the median along the model's whole
    time base (not only at the times asked for)."""
    var = normal_variance(reference, t)
    ref = reference_variance(reference)
    k = gains.normal.k * ref / var
    return np.clip(k, config.k_normal_min, config.k_normal_max)


def reference_variance(reference: ReferenceTrajectory) -> float:
    """sigma_ref^2: the median of sigma_N^2 on the tube's time grid [m^2]."""
    return float(np.median(normal_variance(reference, reference.model.tube.t)))
