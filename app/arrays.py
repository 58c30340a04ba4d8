"""numpy arrays as pydantic fields, stored compactly inside JSON.

An array is written as ``{"dtype": "<f4", "shape": [N, 2], "encoding": "shuffle-zlib-base64",
"data": "..."}``: little-endian floats, bytes shuffled by significance then deflated (smooth signals
compress well) and base64-encoded. Sampled signals are stored as float32 (7 significant digits:
nanometres on a 0.3 m table, micro-newtons on forces of a few newtons), which halves the files;
model parameters as float64. Values are rounded to the field's precision when they are set, so a
session round-trips through its file exactly. Readers also accept plain nested JSON lists, so a
researcher can write a file by hand. Every array is checked for shape and finiteness.
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import math
import zlib
from collections.abc import Iterator
from contextvars import ContextVar
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, PlainSerializer, WithJsonSchema

ENCODING = "shuffle-zlib-base64"
MAX_ELEMENTS = 20_000_000  # per array: 160 MB of float64, far beyond any session
MAX_DIMENSIONS = 32  # numpy allows 64; the schema's arrays have at most 3
_DTYPES = {"<f4": 4, "<f8": 8}


def encode(a: np.ndarray, dtype: str = "<f8") -> dict[str, Any]:
    """The JSON form of an array, stored as ``dtype`` ('<f4' or '<f8')."""
    item = _DTYPES[dtype]
    a = np.ascontiguousarray(a, dtype=dtype)
    shuffled = a.view(np.uint8).reshape(-1, item).T.tobytes()
    return {
        "dtype": dtype,
        "shape": list(a.shape),
        "encoding": ENCODING,
        "data": base64.b64encode(zlib.compress(shuffled, 6)).decode("ascii"),
    }


def decode(obj: Any) -> np.ndarray:
    """An array from its JSON form (or from nested lists); raises ValueError with the reason."""
    if isinstance(obj, np.ndarray):
        a = obj.astype(float, copy=False)
    elif isinstance(obj, list):
        wrong = _not_a_number(obj)
        if wrong is not None:
            raise ValueError(f"not a list of numbers: it holds {wrong}")
        try:
            a = np.asarray(obj, dtype=float)
        except (ValueError, TypeError, OverflowError) as e:
            raise ValueError(f"not a rectangular list of numbers ({e})") from None
    elif isinstance(obj, dict):
        a = _decode_dict(obj)
    else:
        raise ValueError(
            f"expected an encoded array or a list of numbers, got {type(obj).__name__}"
        )
    if a.size > MAX_ELEMENTS:
        raise ValueError(f"array of {a.size} elements exceeds the limit of {MAX_ELEMENTS}")
    if not np.all(np.isfinite(a)):
        raise ValueError("array contains NaN or infinity")
    return a


_JSON_NAMES = {str: "a string", bool: "true or false", type(None): "null", dict: "an object"}


def _not_a_number(rows: list) -> str | None:
    """What the first entry of nested lists that is not a number is, or None."""
    stack = [rows]
    while stack:
        for x in stack.pop():
            if type(x) is float or type(x) is int:
                continue
            if isinstance(x, list):
                stack.append(x)
            elif isinstance(x, bool | np.bool_) or not isinstance(x, int | float | np.number):
                return _JSON_NAMES.get(type(x), type(x).__name__)
    return None


_BUDGET: ContextVar[list[int] | None] = ContextVar("inflation_budget", default=None)


@contextlib.contextmanager
def inflation_budget(max_bytes: int) -> Iterator[None]:
    """Within the block, encoded arrays may inflate to ``max_bytes`` in all (as float64), so a
    small file of compressed zeros cannot take gigabytes and minutes to refuse."""
    token = _BUDGET.set([max_bytes])
    try:
        yield
    finally:
        _BUDGET.reset(token)


def _spend(count: int) -> None:
    budget = _BUDGET.get()
    if budget is None:
        return
    budget[0] -= count * 8
    if budget[0] < 0:
        raise ValueError(
            "the file's arrays inflate to far more than a session of its size holds "
            "(compressed filler?): refused"
        )


def _decode_dict(obj: dict) -> np.ndarray:
    unknown = set(obj) - {"dtype", "shape", "encoding", "data"}
    if unknown:
        raise ValueError(f"unknown keys in an encoded array: {sorted(unknown)}")
    dtype = obj.get("dtype")
    if not isinstance(dtype, str) or dtype not in _DTYPES or obj.get("encoding") != ENCODING:
        raise ValueError(
            f"unsupported array format: dtype must be '<f4' or '<f8' and encoding '{ENCODING}'"
        )
    item = _DTYPES[dtype]
    shape = obj.get("shape")
    if not (
        isinstance(shape, list)
        and len(shape) <= MAX_DIMENSIONS
        and all(type(s) is int and s >= 0 for s in shape)
    ):
        raise ValueError(f"shape must be a list of at most {MAX_DIMENSIONS} non-negative integers")
    count = math.prod(shape)
    if count > MAX_ELEMENTS or max(shape, default=0) > MAX_ELEMENTS:  # [0, 10**400] too
        raise ValueError(f"shape {_shown(shape)} exceeds the limit of {MAX_ELEMENTS} elements")
    data = obj.get("data")
    if not isinstance(data, str):
        raise ValueError("data must be a base64 string")
    _spend(count)
    try:
        raw = base64.b64decode(data, validate=True)
        d = zlib.decompressobj()
        shuffled = d.decompress(raw, count * item + 1)  # bounded: no decompression bombs
    except (binascii.Error, zlib.error) as e:
        raise ValueError(f"array data is corrupt ({e})") from None
    if len(shuffled) != count * item or d.unconsumed_tail:
        raise ValueError(
            f"array data has {len(shuffled)} bytes, shape {shape} needs {count * item}"
        )
    flat = np.frombuffer(shuffled, np.uint8).reshape(item, count).T.copy().view(dtype)
    return flat.reshape(shape).astype(float)


def _shown(shape: list[int]) -> str:
    """The shape as written, cut short (its numbers may have hundreds of digits)."""
    text = str(shape)
    return text if len(text) <= 40 else f"{text[:30]}...]"


def stored_length(obj: Any) -> int | None:
    """The number of rows an encoded array claims, read without inflating its data; None for
    any other form, or a claim no array could meet. (Plain lists cost only what their text costs;
    compressed data can inflate a thousandfold.)"""
    shape = obj.get("shape") if isinstance(obj, dict) else None
    if not (isinstance(shape, list) and shape and type(shape[0]) is int):
        return None
    return shape[0] if 0 <= shape[0] <= MAX_ELEMENTS else None


def _shape_checker(ndim: int, tail: tuple[int, ...], dtype: str):
    def check(obj: Any) -> np.ndarray:
        a = decode(obj)
        if a.ndim != ndim or a.shape[1:] != tail:
            want = "(N" + "".join(f", {d}" for d in tail) + ")"
            raise ValueError(f"array must have shape {want}, got {a.shape}")
        if dtype == "<f4":
            with np.errstate(over="ignore"):
                a = a.astype(np.float32).astype(float)
            if not np.all(np.isfinite(a)):
                raise ValueError("array values exceed the float32 range")
        return a

    return check


def ArrayField(ndim: int, *tail: int, dtype: str = "<f8"):  # noqa: N802 - used as a type
    """An annotated numpy array type of shape (N, *tail), stored as ``dtype``."""
    return Annotated[
        np.ndarray,
        BeforeValidator(_shape_checker(ndim, tail, dtype)),
        PlainSerializer(lambda a: encode(a, dtype), return_type=dict, when_used="json"),
        WithJsonSchema({"type": "object", "description": f"{dtype} array of shape (N, *{tail})"}),
    ]


SignalPlanar = ArrayField(2, 2, dtype="<f4")  # sampled signal (N, 2)
Series = ArrayField(1)  # (N,)
Planar = ArrayField(2, 2)  # (N, 2)
Covariances2 = ArrayField(3, 2, 2)  # (N, 2, 2)
Vector3 = ArrayField(2, 3)  # (K, 3)
Covariances3 = ArrayField(3, 3, 3)  # (K, 3, 3)


MAX_COUNT = 2**63 - 1  # ids, seeds, versions: whole numbers a program can count to


class Stored(BaseModel):
    """The base of every model stored in a session file: unknown fields and NaN refused."""

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True, allow_inf_nan=False)
