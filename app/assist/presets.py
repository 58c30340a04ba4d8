"""Table 1 impedance presets and the design rule (31)-(32)."""

from __future__ import annotations

import math

from app.assist import words
from app.assist.words import long_words
from app.config import AssistGains, ImpedanceGains

# Table 1 base rows (m, c, k) before scaling by ST or SN.
_SOFT = (50.0, 140.0, 200.0)
_STIFF = (100.0, 280.0, 400.0)
SCALES = (1, 2, 3)


def _row(base: tuple[float, float, float], scale: float) -> ImpedanceGains:
    m, c, k = base
    return ImpedanceGains(m=m * scale, c=c * scale, k=k * scale)


def table1(family: str, scale: int) -> AssistGains:
    """A Table 1 row: family 'T<N' (scale ST) or 'N<T' (scale SN), scale in {1, 2, 3}."""
    if scale not in SCALES:
        raise ValueError(f"Table 1 scale must be one of {SCALES}, got {scale!r}")
    if family == "T<N":
        return AssistGains(
            tangential=_row(_SOFT, scale), normal=_row(_STIFF, scale), preset=f"T<N ST={scale}"
        )
    if family == "N<T":
        return AssistGains(
            tangential=_row(_STIFF, scale), normal=_row(_SOFT, scale), preset=f"N<T SN={scale}"
        )
    raise ValueError(f"Table 1 family must be 'T<N' or 'N<T', got {family!r}")


def table1_presets() -> dict[str, AssistGains]:
    """All six Table 1 rows by name, in the paper's order."""
    out = {}
    for family in ("T<N", "N<T"):
        for scale in SCALES:
            g = table1(family, scale)
            out[g.preset] = g
    return out


# a preset in a therapist's words: T<N is soft along the path and stiff across it (the child sets
# the pace, the path is held); N<T the other way round (the pace is led, the child may stray)
_FAMILY_WORDS = {"T<N": "Guide along the path", "N<T": "Lead along the path"}
_SCALE_WORDS = {1: "gentle", 2: "medium", 3: "firm"}


def preset_words(name: str) -> str:
    """A Table 1 preset's name in plain words with the paper's name in brackets (its space a
    non-breaking one): 'T<N ST=1' -> 'Guide along the path, gentle (T<N ST=1)'."""
    for family in _FAMILY_WORDS:
        for scale in SCALES:
            if table1(family, scale).preset == name:
                paper = name.replace(" ", "\u00a0")  # never broken across lines
                return f"{_FAMILY_WORDS[family]}, {_SCALE_WORDS[scale]} ({paper})"
    raise ValueError(f"{name!r} is not a Table 1 preset; they are {', '.join(table1_presets())}")


# the laws' choices in the therapist's long words (the console's lists, the report): one
# vocabulary with the run table's short words, in app.assist.words
TARGET_WORDS = long_words(words.TARGET)
STIFFNESS_WORDS = long_words(words.STIFFNESS)
RULE_WORDS = long_words(words.RULE)
FADE_WORDS = long_words(words.FADE)
law_words = words.law_words


def design(damping_ratio: float, natural_frequency: float, mass: float) -> ImpedanceGains:
    """(c, k) for a virtual mass m giving xi and omega_n.

    k = m omega_n^2 from (32), c = 2 xi sqrt(m k) from (31).
    """
    for name, v in (
        ("damping_ratio", damping_ratio),
        ("natural_frequency", natural_frequency),
        ("mass", mass),
    ):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    k = mass * natural_frequency**2
    return ImpedanceGains(m=mass, c=2.0 * damping_ratio * math.sqrt(mass * k), k=k)
