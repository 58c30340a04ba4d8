"""The documentation against the code: the session format's field tables against the schema, its
decoding snippet and CSV columns against the code, every relative link and anchor, the Python
example of the architecture page, the slow modules of the testing page, and no committed file
pointing outside the repository."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import SLOW_MODULES

from app.arrays import encode
from app.export import COLUMNS
from app.session import Session
from app.storage.folder import Manifest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SESSION_FORMAT = DOCS / "session-format.md"
# the models a session file is made of; the doc must have a field table for each
REQUIRED_TABLES = ("Session", "Recording", "TrajectoryModel", "Tube", "SessionEvent", "Metrics",
                   "RecordingEntry")  # fmt: skip
# paths outside the repository that no committed file may name (written in two parts, so this
# file does not name them itself)
OUTSIDE = [
    "shared" + "/" + name
    for name in ("method", "seed", "design-card", "stack-notes", "architecture")
] + [".." + "/shared"]

FENCE = re.compile(r"^\s*(```|~~~)")
HEADING = re.compile(r"^(#{1,6})\s+(.+?)\s*#*\s*$")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HTML_ANCHOR = re.compile(r"<a\s+(?:id|name)=\"([^\"]+)\"")
TABLE_NAME = re.compile(r"^\|\s*`([A-Za-z_][A-Za-z0-9_]*)`\s*\|")


def _prose(text: str) -> list[str]:
    """The lines of a markdown text outside fenced code blocks."""
    lines, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            lines.append(line)
    return lines


def _code_blocks(text: str, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", text, flags=re.M | re.S)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link keeps its text
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a markdown file: its headings' slugs (repeats get -1, -2, ...) and any
    ``<a id="...">``."""
    seen: dict[str, int] = {}
    out = set()
    for line in _prose(path.read_text(encoding="utf-8")):
        out.update(HTML_ANCHOR.findall(line))
        m = HEADING.match(line)
        if m:
            s = slug(m[2])
            out.add(s if s not in seen else f"{s}-{seen[s]}")
            seen[s] = seen.get(s, 0) + 1
    return out


def _documents() -> list[Path]:
    docs = [ROOT / "README.md", *sorted(DOCS.glob("*.md")), ROOT / "bench" / "RESULTS.md"]
    # the folders' own notes (sessions/, static/), not those of hidden ones (a package may put
    # its README into .venv/)
    docs += sorted(p for p in ROOT.glob("*/README.md") if not p.parent.name.startswith("."))
    return [p for p in docs if p.exists()]


def _links(path: Path) -> list[str]:
    return [t for line in _prose(path.read_text(encoding="utf-8")) for t in LINK.findall(line)]


def broken_links(path: Path) -> list[str]:
    """Relative links of ``path`` that lead to no file of the repository or to no heading."""
    broken = []
    for target in _links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.is_relative_to(ROOT) or not dest.exists():
            broken.append(f"{target} (no such file)")
        elif anchor and (dest.suffix != ".md" or anchor not in anchors(dest)):
            broken.append(f"{target} (no such heading)")
    return broken


# --- the session format against the schema ----------------------------------------------------
def field_tables(path: Path) -> dict[str, list[str]]:
    """The field names of each ``### `Model` `` section's table, by model name."""
    tables: dict[str, list[str]] = {}
    current = None
    for line in _prose(path.read_text(encoding="utf-8")):
        m = HEADING.match(line)
        if m:
            name = re.fullmatch(r"`([A-Za-z]+)`", m[2])
            current = name[1] if m[1] == "###" and name else None
            if current:
                tables[current] = []
        elif current and (row := TABLE_NAME.match(line)):
            tables[current].append(row[1])
    return tables


def _schema_fields() -> dict[str, list[str]]:
    schema = Session.model_json_schema()
    fields = {
        name: list(d["properties"]) for name, d in schema["$defs"].items() if "properties" in d
    }
    fields["Session"] = list(schema["properties"])
    # a session folder's index: the same models, and the entry that stands for a recording
    fields["RecordingEntry"] = list(
        Manifest.model_json_schema()["$defs"]["RecordingEntry"]["properties"]
    )
    return fields


def test_the_session_format_has_a_field_table_for_each_model_of_the_file():
    tables = field_tables(SESSION_FORMAT)
    assert set(REQUIRED_TABLES) <= set(tables), sorted(set(REQUIRED_TABLES) - set(tables))


def test_every_field_of_the_schema_is_in_the_session_format():
    text = SESSION_FORMAT.read_text(encoding="utf-8")
    schema = _schema_fields()
    missing = [
        f"{model}.{name}"
        for model in REQUIRED_TABLES
        for name in schema[model]
        if f"`{name}`" not in text
    ]
    assert not missing, f"fields of the schema not in {SESSION_FORMAT.name}: {missing}"


def test_every_field_table_lists_exactly_its_models_fields():
    schema = _schema_fields()
    for model, names in field_tables(SESSION_FORMAT).items():
        assert model in schema, f"{SESSION_FORMAT.name} has a table for {model}, not in the schema"
        unknown = [n for n in names if n not in schema[model]]
        assert not unknown, f"{model}: the doc lists fields the schema does not have: {unknown}"
        absent = [n for n in schema[model] if n not in names]
        assert not absent, f"{model}: the doc's table lacks {absent}"
        assert len(names) == len(set(names)), f"{model}: a field is listed twice"


def test_the_decoding_snippet_reads_the_stored_arrays():
    (snippet,) = _code_blocks(SESSION_FORMAT.read_text(encoding="utf-8"), "python")
    namespace: dict = {}
    exec(compile(snippet, str(SESSION_FORMAT), "exec"), namespace)  # the doc's own code
    rng = np.random.default_rng(0)
    for dtype, shape in (("<f4", (7, 2)), ("<f8", (5,)), ("<f8", (3, 3, 3))):
        a = rng.normal(size=shape).astype(dtype)
        out = namespace["decode"](encode(a, dtype))
        assert out.dtype == np.dtype(dtype) and out.shape == shape
        assert np.array_equal(out, a)


def test_every_csv_column_is_in_the_session_format():
    text = SESSION_FORMAT.read_text(encoding="utf-8")
    assert [c for c in COLUMNS if f"`{c}`" not in text] == []


# --- links ----------------------------------------------------------------------------------
@pytest.mark.parametrize("path", _documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path):
    assert broken_links(path) == []


def test_slugs_and_link_checks_catch_what_github_would_not_find(tmp_path, monkeypatch):
    assert slug("What the simulation reproduces") == "what-the-simulation-reproduces"
    assert slug("The `Recording` (v2), A/B: ok") == "the-recording-v2-ab-ok"
    page = tmp_path / "page.md"
    page.write_text(
        "# Top\n## Top\n```\n# not a heading\n[x](nowhere.md)\n```\n"
        "[a](#top-1) [b](#not-a-heading) [c](page.md#top) [d](missing.md) [e](https://x.org)\n",
        encoding="utf-8",
    )
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    assert anchors(page) == {"top", "top-1"}
    assert broken_links(page) == ["#not-a-heading (no such heading)", "missing.md (no such file)"]


# --- nothing points outside the repository --------------------------------------------------
def _repository_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            cwd=ROOT, capture_output=True, check=True, timeout=60,
        ).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / name for name in out.decode().split("\0") if name]


def test_no_file_names_a_path_outside_the_repository():
    offending = []
    for path in _repository_files():
        if not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data:  # a binary file
            continue
        text = data.decode("utf-8", "replace")
        offending += [f"{path.relative_to(ROOT)}: {o}" for o in OUTSIDE if o in text]
    assert offending == []


# --- the other pages against the code -------------------------------------------------------
def test_the_architecture_example_runs():
    text = (DOCS / "architecture.md").read_text(encoding="utf-8")
    (example,) = _code_blocks(text, "python")
    namespace: dict = {}
    exec(compile(example, "docs/architecture.md", "exec"), namespace)  # the doc's own code
    session = namespace["session"]
    assert len(session.trials) == 5 and session.model is not None and len(session.runs) == 1
    assert session.runs[0].metrics.success  # T<N ST=2 reaches B (claim 4)


def test_the_testing_page_names_every_slow_module():
    text = (DOCS / "testing.md").read_text(encoding="utf-8")
    for module in SLOW_MODULES:
        assert (ROOT / "tests" / module).exists(), f"conftest.SLOW_MODULES names {module}"
        assert f"tests/{module}" in text, f"docs/testing.md does not say {module} is slow"
