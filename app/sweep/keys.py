"""Dotted scenario keys of a sweep spec (``child.stiffness``) and the uniform ranges drawn for
them: where a key points, reading and setting its value, its flattened columns, and its errors
with their place in the spec."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from app.config import Scenario, format_validation_error


class SpecError(ValueError):
    """A sweep spec that cannot run; the message names the place in the spec."""


def _section(model: type[BaseModel], where: str) -> str:
    return f"{where} has: {', '.join(model.model_fields)}"


def check_key(key: str, label: str) -> tuple[str, ...]:
    """The path of dotted ``key`` if it names a value (not a section) of the scenario."""
    parts = tuple(key.split("."))
    model: type[BaseModel] = Scenario
    for depth, part in enumerate(parts):
        where = ".".join(parts[:depth]) or "the scenario"
        if part not in model.model_fields:
            raise SpecError(
                f"{label}.{key}: no such field in the scenario ({_section(model, where)})"
            )
        ann = model.model_fields[part].annotation
        nested = isinstance(ann, type) and issubclass(ann, BaseModel)
        last = depth == len(parts) - 1
        if last and nested:
            raise SpecError(
                f"{label}.{key}: is a section, not a value ({_section(ann, key)}): name a field"
            )
        if not last and not nested:
            raise SpecError(
                f"{label}.{key}: {'.'.join(parts[: depth + 1])} is a value, not a section"
            )
        if nested:
            model = ann
    return parts


def get_path(data: Any, parts: tuple[str, ...]) -> Any:
    """The value at ``parts`` in a scenario dict or model."""
    for p in parts:
        data = data[p] if isinstance(data, dict) else getattr(data, p)
    return data


def set_path(data: dict, parts: tuple[str, ...], value: Any) -> dict:
    """A copy of the nested dict ``data`` with ``value`` at ``parts``."""
    head, *rest = parts
    out = dict(data)
    out[head] = set_path(data[head], tuple(rest), value) if rest else value
    return out


def flatten(key: str, value: Any) -> dict[str, Any]:
    """``{key: v}``, or ``{key.0: v0, key.1: v1}`` for a pair (recursively)."""
    if isinstance(value, list | tuple):
        out: dict[str, Any] = {}
        for i, v in enumerate(value):
            out |= flatten(f"{key}.{i}", v)
        return out
    return {key: value}


def field_errors(base: dict, parts: tuple[str, ...], value: Any) -> list[str]:
    """Errors of ``base`` with ``value`` at ``parts`` that concern that key only."""
    try:
        Scenario.model_validate(set_path(base, parts, value))
    except ValidationError as e:
        dotted = ".".join(parts)
        return [
            line
            for line in format_validation_error(e).splitlines()
            if line.startswith((dotted + ":", dotted + "."))
        ]
    return []


def uniform_ranges(
    key: str, ranges: list, base_value: Any, where: str = "random"
) -> list[tuple[float, float]]:
    """[(low, high)] per number in the key's value (one for a scalar; one per entry of a pair,
    and so on for pairs of pairs such as ``child.anchors``), in reading order."""
    label = f"{where}.uniform.{key}: {json.dumps(ranges)}"
    if not isinstance(base_value, list | tuple):
        if not isinstance(base_value, int | float) or isinstance(base_value, bool):
            raise SpecError(f"{label}: {key} is not a number and cannot be drawn uniformly")
        if not is_range(ranges):
            raise SpecError(f"{label}: give [low, high] of numbers")
        lo, hi = ranges
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise SpecError(f"{label}: the ends must be finite numbers")
        if lo > hi:
            raise SpecError(f"{label}: the low end {lo} is above the high end {hi}: swap them")
        return [(float(lo), float(hi))]
    nested = any(isinstance(v, list | tuple) for v in base_value)
    if (
        not isinstance(ranges, list)
        or len(ranges) != len(base_value)
        or (not nested and not all(map(is_range, ranges)))
    ):
        want = f"{len(base_value)} ranges [[low, high], ...]"
        if nested:
            want = f"{len(base_value)} entries, each as the value's entries are"
        raise SpecError(f"{label}: give {want} of numbers")
    out: list[tuple[float, float]] = []
    for i, (item, sub) in enumerate(zip(base_value, ranges, strict=True)):
        try:
            out += uniform_ranges(key, sub, item, where)
        except SpecError as e:
            where = f"entry {i}: " if nested else ""
            raise SpecError(f"{label}: {where}{str(e).split(': ', 2)[-1]}") from None
    return out


def is_range(r: Any) -> bool:
    return (
        isinstance(r, list)
        and len(r) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in r)
    )


def rebuild(shape: Any, numbers: Any) -> Any:
    """Numbers from the iterator ``numbers`` laid out as the value ``shape`` (scalar, pair,
    pair of pairs)."""
    if isinstance(shape, list | tuple):
        return [rebuild(item, numbers) for item in shape]
    return next(numbers)
