"""What a device allows the console to set: the largest stiffness of the gains, force limit and
workspace margin, read from its :class:`~app.device.types.Capabilities` and the configuration's
bounds (never restated), and the settings in use brought within them.

The panels render these bounds (their sliders' maxima) and say what was lowered; the rule is
here. The simulated robots report the configuration's upper bounds as their capabilities
(:func:`app.device.plant.sim_capabilities`), so on them nothing is bounded more than before.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.config import AssistanceConfig, AssistGains, ImpedanceGains, SafetyConfig, Scenario, bounds
from app.device.types import Capabilities

NBSP = "\u00a0"  # a number and its unit never break apart


@dataclass(frozen=True)
class DeviceLimits:
    """The largest values a device allows (its master's capabilities within the config's bounds)."""

    who: str  # the device, in a therapist's words (for notices)
    stiffness: float  # the largest virtual stiffness k_T, k_N it renders stably [N/m]
    force: float  # the largest master force limit [N]
    margin: float  # the largest workspace margin past the table [m]


def device_limits(caps: Capabilities, scenario: Scenario, who: str) -> DeviceLimits:
    """The bounds the device ``caps`` puts on the settings of ``scenario``'s sessions.

    Stiffness: the master's ``max_stiffness`` (within ``ImpedanceGains.k``'s bound); force: its
    ``max_force`` (within ``SafetyConfig.master_force_limit``'s); margin: how far its workspace
    reaches past the table on its nearest side (within ``SafetyConfig.workspace_margin``'s) — for
    a real device only: a simulator's workspace is the table it draws, and its arms reach past it.
    """
    master = caps.master
    margin_lo, margin_hi = bounds(SafetyConfig, "workspace_margin")
    margin = margin_hi
    if not caps.emulated:
        x0, x1, y0, y1 = master.workspace
        w, d = scenario.field.table_size
        room = min(-w / 2 - x0, x1 - w / 2, -d / 2 - y0, y1 - d / 2)
        margin = min(margin_hi, max(room, margin_lo))
    return DeviceLimits(
        who=who,
        stiffness=min(bounds(ImpedanceGains, "k")[1], master.max_stiffness),
        force=min(bounds(SafetyConfig, "master_force_limit")[1], master.max_force),
        margin=margin,
    )


def _lowered(what: str, old: float, new: float, unit: str, scale: float = 1.0) -> str:
    return f"{what} {old * scale:g} → {new * scale:g}{NBSP}{unit}"


def bound_gains(gains: AssistGains, limits: DeviceLimits) -> tuple[AssistGains, list[str]]:
    """``gains`` with k_T and k_N at most the device's stiffness, and what was lowered (in
    words; empty: nothing). A lowered set is no Table 1 preset any more."""
    changes, directions = [], {}
    for direction, where in (("tangential", "along the path"), ("normal", "across the path")):
        g: ImpedanceGains = getattr(gains, direction)
        if g.k > limits.stiffness:
            changes.append(_lowered(f"stiffness {where}", g.k, limits.stiffness, "N/m"))
            g = g.model_copy(update={"k": limits.stiffness})
        directions[direction] = g
    if not changes:
        return gains, []
    return AssistGains(**directions), changes


def bound_safety(safety: SafetyConfig, limits: DeviceLimits) -> tuple[SafetyConfig, list[str]]:
    """``safety`` with the force limit and the workspace margin within the device's, and what
    was lowered (in words)."""
    changes, update = [], {}
    if safety.master_force_limit > limits.force:
        changes.append(_lowered("hardest push", safety.master_force_limit, limits.force, "N"))
        update["master_force_limit"] = limits.force
    if safety.workspace_margin > limits.margin:
        changes.append(
            _lowered("past the table's edge", safety.workspace_margin, limits.margin, "cm", 100)
        )
        update["workspace_margin"] = limits.margin
    if not update:
        return safety, []
    return SafetyConfig.model_validate({**safety.model_dump(), **update}), changes


def bound_assistance(
    law: AssistanceConfig, limits: DeviceLimits
) -> tuple[AssistanceConfig, list[str]]:
    """``law`` with the range of a k_N drawn from the demonstrations within the device's
    stiffness, and what was lowered (in words)."""
    changes, update = [], {}
    for name, words in (("k_normal_min", "softest"), ("k_normal_max", "firmest")):
        value = getattr(law, name)
        if value > limits.stiffness:
            changes.append(_lowered(f"{words} across the path", value, limits.stiffness, "N/m"))
            update[name] = limits.stiffness
    if not update:
        return law, []
    return AssistanceConfig.model_validate({**law.model_dump(), **update}), changes
