"""Fuzzing the session-file loader: a corrupted file is refused with a SessionFileError that says
which field is wrong, never another exception, a hang, a memory blow-up or a silent accept.

One small session (2 demonstrations at 250 Hz, K = 2) is built once; each test mutates its JSON
in one family of ways. The last test prints how many cases ran per family.
"""

from __future__ import annotations

import base64
import functools
import itertools
import json
import math
import re
import tempfile
import time
import tracemalloc
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from messages import assert_says

from app import arrays
from app.assist.presets import table1_presets
from app.config import Scenario
from app.pipeline import (
    add_run,
    add_trial,
    current_model,
    record_assisted,
    record_baseline,
    record_scripted_trial,
    relearn,
    set_baseline,
)
from app.session import SCHEMA_VERSION, Session, SessionEvent, now_iso, replace
from app.sim.world import World
from app.store import SessionFileError, parse_session, read_session

FUZZ = settings(
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
CASES: Counter[str] = Counter()
FAMILIES = {  # family: max_examples of its test
    "truncated JSON": 180,
    "wrong-type leaf": 260,
    "NaN / Infinity": 150,
    "huge arrays": 120,
    "mismatched lengths": 140,
    "schema versions": 160,
    "deep nesting": 110,
    "random bytes": 150,
}
SOURCE = "fuzz.json"


def counted(family: str) -> Callable:
    """Count the cases of ``family`` that ran to the end (put it under @given)."""

    def wrap(test: Callable) -> Callable:
        @functools.wraps(test)
        def run(*args: Any, **kwargs: Any) -> None:
            test(*args, **kwargs)
            CASES[family] += 1

        return run

    return wrap


def _small_session() -> Session:
    """Baseline, 2 successful demonstrations, a K = 2 model, 1 assisted run and 1 event."""
    scenario = Scenario(
        trial={"time_limit": 2.0, "hold_time": 0.1},
        script={"duration": 1.0, "duration_sd": 0.05},
        control={"rate_hz": 250.0},
        learn={"n_components": 2},
        n_demonstrations=2,
    )
    world = World(scenario)
    session = set_baseline(Session.new("fuzz", scenario), record_baseline(scenario, world))
    for i in range(2):
        session = add_trial(session, record_scripted_trial(scenario, 0, i, world), seed=0)
    session = relearn(session)
    gains = table1_presets()["T<N ST=3"]
    run = record_assisted(scenario, current_model(session), gains, world)
    session = add_run(session, run, gains)
    event = SessionEvent(
        time=now_iso(),
        kind="estop",
        during="assisted",
        sim_time=0.5,
        master_xy=(0.01, -0.02),
        slave_xy=(0.01, -0.02),
        detail="halted — F_ch ≥ limit",  # non-ASCII: bytes can be cut inside a character
    )
    return replace(session, events=[event])


BASE = _small_session()
TEXT = BASE.model_dump_json()
DOC = json.loads(TEXT)
RECORDINGS = [label for label, _ in BASE.recordings()]


def _path(label: str) -> tuple:
    """'trials.0' -> ('trials', 0)."""
    return tuple(int(p) if p.isdigit() else p for p in label.split("."))


def _walk(node: Any, path: tuple = ()) -> Iterator[tuple[tuple, Any]]:
    """Every (path, node) of a JSON tree, parents first."""
    yield path, node
    if isinstance(node, dict | list):
        for key, child in node.items() if isinstance(node, dict) else enumerate(node):
            yield from _walk(child, (*path, key))


def _is_array(node: Any) -> bool:
    return isinstance(node, dict) and node.get("encoding") == arrays.ENCODING


def _in_array(path: tuple) -> bool:
    """True for paths inside an encoded array ({dtype, shape, encoding, data})."""
    return any(_is_array(_get(DOC, path[:i])) for i in range(len(path)))


def _get(doc: Any, path: tuple) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def _set(doc: Any, path: tuple, value: Any) -> None:
    _get(doc, path[:-1])[path[-1]] = value


LEAVES = [p for p, v in _walk(DOC) if not isinstance(v, dict | list) or not v]
NUMBERS = [p for p in LEAVES if type(_get(DOC, p)) in (int, float)]
DICTS = [p for p, v in _walk(DOC) if isinstance(v, dict)]
LISTS = [p for p, v in _walk(DOC) if isinstance(v, list)]
ARRAYS = [p for p, v in _walk(DOC) if _is_array(v)]
DECODED = {p: arrays.decode(_get(DOC, p)) for p in ARRAYS}


def _fresh() -> dict:
    """A private copy of the session's JSON tree."""
    return json.loads(TEXT)


def _refusal(text: str | bytes) -> str:
    """The message of the SessionFileError the text must raise (any other exception fails)."""
    with pytest.raises(SessionFileError) as info:
        parse_session(text, SOURCE)
    message = str(info.value)
    assert message.startswith(f"{SOURCE}: "), message
    _assert_short(message)
    return message


def _assert_short(message: str) -> None:
    """No line echoes a long input (a file may hold megabyte strings or 4000-digit numbers)."""
    for line in message.splitlines():
        got = re.search(r"\(got (.*)\)$", line)
        assert len(line) <= 600 and (got is None or len(got[1]) <= 60), line


def _names(message: str, path: tuple) -> bool:
    """The message names the field at ``path``: a dotted prefix of it (two parts at least, or the
    whole path, as format_validation_error prints them), or its nearest key."""
    parts = [str(p) for p in path]
    for k in range(len(parts), min(2, len(parts)) - 1, -1):
        if re.search(rf"(?<![\w.]){re.escape('.'.join(parts[:k]))}(?!\w)", message):
            return True
    key = next((p for p in reversed(path) if isinstance(p, str)), None)
    return key is not None and re.search(rf"(?<!\w){re.escape(key)}(?!\w)", message) is not None


def _round_trips(session: Session) -> str:
    """The session's file, checked to load back to the same file."""
    text = session.model_dump_json()
    assert parse_session(text, "again.json").model_dump_json() == text
    return text


def _same_value(stored: Any, written: Any) -> bool:
    """The value a file holds is the one written: true is not 1, an integer in a float field is
    that float (2**53 + 1 becomes 2**53)."""
    if isinstance(stored, bool) or isinstance(written, bool):
        return type(stored) is type(written) and stored == written
    if isinstance(stored, float) and type(written) is int:
        return stored == float(written)
    return stored == written


def test_the_small_session_parses_in_a_few_ms():
    start = time.perf_counter()
    for _ in range(10):
        assert parse_session(TEXT, SOURCE).model_dump_json() == TEXT
    assert (time.perf_counter() - start) / 10 < 0.05
    assert len(ARRAYS) > 40 and len(LEAVES) > 300 and RECORDINGS[:2] == ["baseline", "trials.0"]
    assert all(a.size for a in DECODED.values())


# 1. truncated JSON ------------------------------------------------------------------------------

PRETTY = json.dumps(DOC, indent=1, ensure_ascii=False)


@functools.cache
def _non_ascii(whole: str | bytes) -> list[int]:
    """Offsets of the non-ASCII characters (or bytes)."""
    return [i for i, c in enumerate(whole) if (c if isinstance(c, int) else ord(c)) > 127]


@settings(FUZZ, max_examples=FAMILIES["truncated JSON"])
@given(data=st.data())
@counted("truncated JSON")
def test_a_truncated_file_says_where_the_json_ends(data):
    text = data.draw(st.sampled_from([TEXT, PRETTY]), label="layout")
    as_bytes = data.draw(st.booleans(), label="bytes")
    whole = text.encode() if as_bytes else text
    wide = _non_ascii(whole)
    cut = data.draw(
        st.one_of(  # anywhere, or next to a non-ASCII character (inside it, for bytes)
            st.integers(0, len(whole) - 1),
            st.sampled_from(wide).flatmap(lambda i: st.integers(i, i + 3)),
        ),
        label="cut",
    )
    message = _refusal(whole[:cut])
    found = re.search(r"not valid JSON \(line (\d+), column (\d+): ", message)
    if found is None:  # cut inside a UTF-8 character
        assert as_bytes and "utf-8" in message and "unexpected end of data" in message, message
        return
    prefix = whole[:cut].decode(errors="ignore") if as_bytes else whole[:cut]
    line, column = int(found[1]), int(found[2])
    lines = prefix.split("\n")
    assert line <= len(lines) and column <= len(lines[line - 1]) + 1, message


# 2. a leaf replaced by a value of the wrong type ------------------------------------------------

WRONG = st.one_of(
    st.text(max_size=12),
    st.booleans(),
    st.none(),
    st.lists(st.integers(-3, 3), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(-3, 3), max_size=2),
    st.sampled_from([10**400, -(10**400)]),
    st.integers(max_value=-1),
    st.floats(max_value=-0.0, allow_nan=False, allow_infinity=False),
)


NOT_A_NUMBER = st.one_of(
    st.text(max_size=6), st.booleans(), st.none(), st.just([]), st.just({}), st.just(10**400)
)


@settings(FUZZ, max_examples=FAMILIES["wrong-type leaf"])
@given(data=st.data(), in_list=st.integers(0, 3).map(lambda i: i == 0))
@counted("wrong-type leaf")
def test_a_leaf_of_the_wrong_type_is_named_or_valid(data, in_list):
    doc = _fresh()
    if in_list:  # an entry of an array written as plain nested lists
        path = data.draw(st.sampled_from(ARRAYS), label="array")
        rows = DECODED[path].tolist()
        index = data.draw(st.tuples(*(st.integers(0, n - 1) for n in DECODED[path].shape)))
        value = data.draw(NOT_A_NUMBER, label="value")
        _set(rows, index, value)
        _set(doc, path, rows)
    else:
        path = data.draw(st.sampled_from(LEAVES), label="leaf")
        value = data.draw(WRONG, label="value")
        _set(doc, path, value)
    text = json.dumps(doc)
    try:
        session = parse_session(text, SOURCE)
    except SessionFileError as e:
        message = str(e)
        # a trial's id may be any number, but the model then names the trial it lost
        lost = path[:1] == ("trials",) and f"trial_ids: trials [{path[1]}] are not" in message
        assert _names(message, path) or lost, (path, value, message)
        _assert_short(message)
        return
    # accepted: only a value the schema allows, kept as written, and the file round-trips
    assert not in_list, (path, value)
    again = json.loads(_round_trips(session))
    if not _in_array(path):
        assert _same_value(_get(again, path), value), (path, value, _get(again, path))


# 3. NaN, Infinity and -Infinity -----------------------------------------------------------------

NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])


@settings(FUZZ, max_examples=FAMILIES["NaN / Infinity"])
@given(data=st.data(), value=NONFINITE, in_list=st.booleans())
@counted("NaN / Infinity")
def test_nan_and_infinity_are_refused_naming_the_field(data, value, in_list):
    doc = _fresh()
    if in_list:  # inside an array written as plain nested lists
        path = data.draw(st.sampled_from(ARRAYS), label="array")
        a = DECODED[path].copy()
        a.flat[data.draw(st.integers(0, a.size - 1), label="index")] = value
        _set(doc, path, a.tolist())
    else:
        path = data.draw(st.sampled_from(NUMBERS), label="number")
        _set(doc, path, value)
    text = json.dumps(doc)
    assert re.search(r"\b(NaN|-?Infinity)\b", text)
    message = _refusal(text)
    assert _names(message, path), (path, message)
    if in_list:
        assert "NaN or infinity" in message, message


# 4. huge arrays ---------------------------------------------------------------------------------

MAX = arrays.MAX_ELEMENTS


@functools.cache
def _zeros_deflated(n_bytes: int) -> str:
    """base64 of a zlib stream that inflates to n_bytes zero bytes (a decompression bomb)."""
    z = zlib.compressobj(9)
    chunk = bytes(2**20)
    parts = [z.compress(chunk) for _ in range(n_bytes // len(chunk))]
    parts += [z.compress(bytes(n_bytes % len(chunk))), z.flush()]
    return base64.b64encode(b"".join(parts)).decode("ascii")


def _claims(path: tuple, n_elements: int) -> list[int]:
    """A shape of the array's form that holds about n_elements."""
    tail = _get(DOC, path)["shape"][1:]
    return [max(1, n_elements // math.prod(tail)), *tail]


def _huge_variant(draw: Any, path: tuple) -> tuple[str, Any]:
    """A huge or absurd form for the encoded array at path, and its name."""
    enc = dict(_get(DOC, path))
    item = 4 if enc["dtype"] == "<f4" else 8
    kind = draw(st.sampled_from(["claim", "bomb", "bomb-over", "list", "zero-dim", "many-dims"]))
    if kind == "claim":  # claims far more elements than its data holds
        enc["shape"] = _claims(path, draw(st.integers(10**7, 10**12)))
    elif kind == "bomb":  # data that really inflates to the claimed 10^7..MAX elements
        enc["shape"] = _claims(path, draw(st.sampled_from([10**7, MAX])))
        enc["data"] = _zeros_deflated(math.prod(enc["shape"]) * item)
    elif kind == "bomb-over":  # data that inflates far beyond its (true) shape
        enc["data"] = _zeros_deflated(10**8)
    elif kind == "list":  # a plain list far too long
        rows = draw(st.integers(10**3, 10**4))  # up to 20 times the length of t: 0.5 MB
        row = DECODED[path][0].tolist() if len(DECODED[path]) else 0.0
        return kind, [row] * rows
    elif kind == "zero-dim":  # no elements, but an absurd dimension
        huge = draw(st.sampled_from([2**31, 2**63 - 1, 2**63, 2**64, 10**400]))
        enc["shape"] = draw(st.permutations([0, huge]))
        enc["data"] = base64.b64encode(zlib.compress(b"")).decode()
    else:
        enc["shape"] = [1] * draw(st.integers(3, 200))
    return kind, enc


def _timed_refusal(text: str) -> tuple[str, float]:
    start = time.perf_counter()
    message = _refusal(text)
    return message, time.perf_counter() - start


@settings(FUZZ, max_examples=FAMILIES["huge arrays"])
@given(data=st.data())
@counted("huge arrays")
def test_huge_arrays_are_refused_quickly_in_bounded_memory(data):
    path = data.draw(st.sampled_from(ARRAYS), label="array")
    kind, value = _huge_variant(data.draw, path)
    doc = _fresh()
    _set(doc, path, value)
    text = json.dumps(doc)
    message, elapsed = _timed_refusal(text)
    if elapsed >= 0.5:  # once more, in case a garbage collection paused it
        elapsed = min(elapsed, _timed_refusal(text)[1])
    assert elapsed < 0.5, (kind, path, elapsed)
    assert _names(message, path), (kind, path, message)
    tracemalloc.start()
    try:
        _refusal(text)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20 + 20 * len(text), (kind, path, peak / 2**20)


def test_arrays_of_matching_length_that_inflate_a_thousandfold_are_refused_quickly():
    """Every array of the baseline a 5-million-sample bomb of the same length: each one is
    plausible alone, so the file's total inflation is what stops it."""
    doc = _fresh()
    n = 5_000_000
    for value in list(doc["baseline"].values()):
        if _is_array(value):
            width = math.prod(value["shape"][1:])
            item = 4 if value["dtype"] == "<f4" else 8
            value["shape"] = [n, *value["shape"][1:]]
            value["data"] = _zeros_deflated(n * width * item)
    text = json.dumps(doc)
    assert len(text) < 2**20
    tracemalloc.start()
    try:
        message, elapsed = _timed_refusal(text)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert_says(message, "inflate", "far more than a session of its size")
    assert message.count("baseline") >= 1 and elapsed < 1.5, elapsed
    assert peak < 200 * 2**20, peak / 2**20


# 5. signals of different lengths ----------------------------------------------------------------

GROUPS = [*RECORDINGS, "model.tube", "model"]


def _group_arrays(label: str) -> list[str]:
    node = _get(DOC, _path(label))
    return [k for k, v in node.items() if _is_array(v)]


@settings(FUZZ, max_examples=FAMILIES["mismatched lengths"])
@given(data=st.data(), plain=st.booleans())
@counted("mismatched lengths")
def test_arrays_of_different_lengths_are_named(data, plain):
    label = data.draw(st.sampled_from(GROUPS), label="group")
    name = data.draw(st.sampled_from(_group_arrays(label)), label="array")
    path = (*_path(label), name)
    a = DECODED[path]
    n = len(a)
    length = data.draw(st.integers(0, 2 * n).filter(lambda m: m != n), label="length")
    if name == "t":  # still evenly spaced, so only its length is wrong
        step = a[1] - a[0]
        new = a[0] + step * np.arange(length)
    else:
        new = np.resize(a, (length, *a.shape[1:]))
    doc = _fresh()
    _set(doc, path, new.tolist() if plain else arrays.encode(new, _get(DOC, path)["dtype"]))
    message = _refusal(json.dumps(doc))
    if label == "model":
        expected = ["model: priors, means and covariances must each have K = 2"]
    elif label == "model.tube":
        expected = ["model.tube: tube: t, mean and cov must have the same length"]
    elif name == "t":
        expected = [f"{label}: master_xy: has {n} samples, t has {length}"]
        if length < 2:
            expected.append(f"{label}: t: a recording needs at least 2 samples, has {length}")
    else:
        expected = [f"{label}: {name}: has {length} samples, t has {n}"]
    if plain and length == 0:  # [] has no shape to tell its rows from
        expected.append(f"{label}.{name}: array must have shape")
    assert any(e in message for e in expected), message


# 6. schema versions -----------------------------------------------------------------------------


def _as_version_2(doc: dict) -> dict:
    """The session as the version-2 program wrote it (ids from 0, no learning notes)."""
    doc = json.loads(json.dumps(doc))
    for rec in [doc["baseline"], *doc["trials"], *doc["runs"]]:
        if rec is not None:
            rec["id"] -= 1
    if doc["model"] is not None:
        doc["model"]["trial_ids"] = [i - 1 for i in doc["model"]["trial_ids"]]
        doc["model"].pop("notes")
    return doc


def _as_version_1(doc: dict) -> dict:
    """The session as the version-1 program wrote it (force limit in control, no events)."""
    doc = _as_version_2(doc)
    safety = doc["scenario"].pop("safety")
    doc["scenario"]["control"]["master_force_limit"] = safety["master_force_limit"]
    del doc["events"], doc["models_learnt"]
    return doc


MISSING = object()


class Digits(int):
    """An integer written with more digits than Python's int() reads from text (4300)."""


VERSIONS = st.one_of(
    st.sampled_from([1, 2, 3, MISSING]),
    st.integers(),
    st.integers(-(10**400), 10**400),
    st.integers(4301, 20_000).map(Digits),
    st.floats(),
    st.text(max_size=6),
    st.booleans(),
    st.none(),
    st.lists(st.integers(0, 3), max_size=2),
    st.dictionaries(st.text(max_size=3), st.integers(0, 3), max_size=1),
)


@settings(FUZZ, max_examples=FAMILIES["schema versions"])
@given(version=VERSIONS)
@counted("schema versions")
def test_schema_versions_migrate_load_or_say_why_not(version):
    old = {1: _as_version_1, 2: _as_version_2}
    doc = old[version](DOC) if type(version) is int and version in old else _fresh()
    if version is MISSING:
        del doc["schema_version"]
        assert_says(_refusal(json.dumps(doc)), "no schema_version", "not a session file")
        return
    if isinstance(version, Digits):
        doc["schema_version"] = "<digits>"
        text = json.dumps(doc).replace('"<digits>"', "7" * version)
        assert_says(_refusal(text), "not a readable JSON", "number with too many digits")
        return
    doc["schema_version"] = version
    text = json.dumps(doc)
    if type(version) is not int:
        assert_says(_refusal(text), "schema_version: ", "whole number")
    elif version in (1, 2):  # their models had no notes (this short one has one: it ends off B)
        model = BASE.model.model_copy(update={"notes": []})
        events = [] if version == 1 else BASE.events
        expected = replace(BASE, events=events, model=model).model_dump_json()
        assert parse_session(text, SOURCE).model_dump_json() == expected
    elif version in (3, 4):
        assert parse_session(text, SOURCE).model_dump_json() == TEXT
    else:
        message = _refusal(text)
        shown = str(version) if len(str(version)) <= 40 else f"{str(version)[:20]}..."
        assert f"schema_version: {shown}" in message, message
        readable = f"reads versions 1 to {SCHEMA_VERSION}"
        if version > SCHEMA_VERSION:
            assert_says(message, "newer version", readable, "update")
        else:
            assert_says(message, re.compile(r"not a version .*ever wrote"), readable)


# 7. deep nesting --------------------------------------------------------------------------------

HOLE = "<deep>"


@settings(FUZZ, max_examples=FAMILIES["deep nesting"])
@given(
    data=st.data(),
    depth=st.one_of(st.integers(1000, 200_000), st.integers(1, 999)),
    brackets=st.sampled_from([("[", "]", ""), ('{"k": ', "}", "0")]),
    place=st.sampled_from(["leaf", "new key", "list item", "whole file"]),
)
@counted("deep nesting")
def test_deep_nesting_is_refused_without_recursion_errors(data, depth, brackets, place):
    doc = _fresh()
    if place == "leaf":
        path = data.draw(st.sampled_from(LEAVES), label="leaf")
        _set(doc, path, HOLE)
    elif place == "new key":
        path = (*data.draw(st.sampled_from(DICTS), label="dict"), "deep_key")
        _set(doc, path, HOLE)
    elif place == "list item":
        path = data.draw(st.sampled_from(LISTS), label="list")
        _get(doc, path).append(HOLE)
    else:
        path, doc = (), HOLE
    opening, closing, core = brackets
    nested = opening * depth + core + closing * depth
    message = _refusal(json.dumps(doc).replace(json.dumps(HOLE), nested, 1))
    if "nested too deeply" in message or "recursion limit exceeded" in message:
        return  # by json (Python's stack) or by pydantic's JSON parser (200 levels)
    if place == "whole file":
        assert "JSON object, not list" in message or "no schema_version" in message, message
    else:
        assert _names(message, path), (place, path, depth, message)


# random bytes and invalid UTF-8 -----------------------------------------------------------------

RAW = TEXT.encode()
BAD_UTF8 = st.sampled_from([0x80, 0xBF, 0xC0, 0xC1, 0xF5, 0xF8, 0xFE, 0xFF]).map(
    lambda b: bytes([b])
)
KNOWN_REFUSALS = re.compile(
    r"not valid JSON \(line \d+, column \d+|not a readable JSON text|JSON object, not"
    r"|no schema_version|schema_version|invalid session"
)


FILE_NUMBERS = itertools.count()


@pytest.fixture(scope="module")
def folder() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


@settings(FUZZ, max_examples=FAMILIES["random bytes"])
@given(data=st.data(), kind=st.sampled_from(["garbage", "bad byte", "overwritten"]))
@counted("random bytes")
def test_random_bytes_are_refused(folder, data, kind):
    offset = data.draw(st.integers(0, len(RAW) - 1), label="offset")
    if kind == "garbage":
        content = data.draw(st.binary(max_size=2000), label="bytes")
    elif kind == "bad byte":
        content = RAW[:offset] + data.draw(BAD_UTF8, label="byte") + RAW[offset:]
    else:
        patch = data.draw(st.binary(min_size=1, max_size=8), label="patch")
        content = RAW[:offset] + patch + RAW[offset + len(patch) :]
    if data.draw(st.booleans(), label="from a file"):
        path = folder / f"{next(FILE_NUMBERS)}.json"
        path.write_bytes(content)
        load, source = (lambda: read_session(path)), str(path)
    else:
        load, source = (lambda: parse_session(content, SOURCE)), SOURCE
    try:
        session = load()
    except SessionFileError as e:
        message = str(e)
        assert message.startswith(f"{source}: ") and KNOWN_REFUSALS.search(message), message
        if kind == "bad byte":
            found = re.search(r"invalid utf-8 at byte (\d+)", message)
            assert found and offset - 3 <= int(found[1]) <= offset, message
        return
    assert kind == "overwritten", "garbage or invalid UTF-8 accepted"
    _round_trips(session)


# the count ------------------------------------------------------------------------------------


def test_cases_per_family(capsys):
    """Runs last: prints the number of cases per family (and checks the total when all ran)."""
    with capsys.disabled():
        print("\nsession fuzz cases: " + ", ".join(f"{k} {CASES[k]}" for k in FAMILIES))
        print(f"session fuzz cases in total: {sum(CASES.values())}")
    if set(CASES) != set(FAMILIES):
        pytest.skip("not every family ran")
    assert sum(FAMILIES.values()) >= 1200
    assert sum(CASES.values()) >= 1000
