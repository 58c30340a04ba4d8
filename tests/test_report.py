"""The session report and the progress page: one self-contained HTML file whose figures and
tables hold the session's own numbers, missing parts said, text escaped, CLI exit codes."""

from __future__ import annotations

import base64
import struct
import types
import typing
from html.parser import HTMLParser

import numpy as np
import pytest
from matplotlib.dates import date2num

from app.__main__ import main
from app.assist.reference import reference_for
from app.config import AssistGains
from app.metrics import Metrics
from app.pipeline import current_model, relearn
from app.report import figures as fg
from app.report import progress
from app.report.html import METRIC_COLUMNS, MISSING, render_report
from app.report.progress import child_sessions, fig_progress, render_progress, summarise
from app.session import Session, SessionEvent, now_iso, replace
from app.store import SessionStore

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class Page(HTMLParser):
    """The parts of a report the tests read: tags, tables (rows of cells), figures, text."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.tables: dict[str, list[dict]] = {}
        self.figures: dict[str, dict] = {}
        self.missing: list[str] = []
        self.sections: list[str] = []
        self._table = self._row = self._cell = self._figure = None
        self._caption = False
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "section":
            self.sections.append(a["id"])
        elif tag == "table":
            self._table = self.tables.setdefault(a["id"], [])
        elif tag == "tr" and self._table is not None:
            self._row = {"attrs": a, "cells": []}
            self._table.append(self._row)
        elif tag in ("td", "th") and self._row is not None:
            self._cell = {"tag": tag, "attrs": a, "text": ""}
            self._row["cells"].append(self._cell)
        elif tag == "figure":
            self._figure = self.figures.setdefault(a["id"], {"caption": ""})
        elif tag == "img" and self._figure is not None:
            self._figure["img"] = a
        elif tag == "figcaption":
            self._caption = True
        elif tag == "p" and "data-missing" in a:
            self.missing.append(a["data-missing"])

    def handle_endtag(self, tag):
        if tag == "table":
            self._table = None
        elif tag == "tr":
            self._row = None
        elif tag in ("td", "th"):
            self._cell = None
        elif tag == "figure":
            self._figure = None
        elif tag == "figcaption":
            self._caption = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell["text"] += data
        if self._caption:
            self._figure["caption"] += data

    def body_rows(self, table_id: str) -> list[dict]:
        return [r for r in self.tables[table_id] if r["cells"] and r["cells"][0]["tag"] == "td"]


def png_size(uri: str) -> tuple[int, int]:
    """Width and height from the IHDR chunk of a data-URI PNG (checks it is a PNG)."""
    prefix = "data:image/png;base64,"
    assert uri.startswith(prefix)
    data = base64.b64decode(uri[len(prefix) :], validate=True)
    assert data[:8] == PNG_SIGNATURE and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def lines(fig, gid: str, ax_index: int | None = None):
    axes = fig.axes if ax_index is None else [fig.axes[ax_index]]
    return [ln for ax in axes for ln in ax.lines if ln.get_gid() == gid]


@pytest.fixture(scope="module")
def demo_html(demo_session: Session) -> str:
    return render_report(demo_session)


@pytest.fixture(scope="module")
def demo_page(demo_html: str) -> Page:
    return Page(demo_html)


def test_one_self_contained_file(demo_session, demo_html, demo_page):
    assert demo_html.startswith("<!DOCTYPE html>")
    assert "http://" not in demo_html and "https://" not in demo_html
    assert not [t for t, _ in demo_page.tags if t in ("script", "link", "iframe", "object")]
    for tag, a in demo_page.tags:
        assert "src" not in a or a["src"].startswith("data:image/png;base64,"), tag
        assert "href" not in a or a["href"].startswith("#"), a["href"]
    imgs = [a for t, a in demo_page.tags if t == "img"]
    assert len(imgs) == 6  # Figs. 7, 8, 9, 10, 11 and one page of small multiples
    for a in imgs:
        w, h = png_size(a["src"])
        assert (w, h) == (int(a["width"]), int(a["height"]))
        assert w == round(fg.WIDTH_IN * fg.DPI)
    fig7 = demo_page.figures["fig7"]["img"]
    assert png_size(fig7["src"]) == fg.pixel_size(fg.fig7_baseline(demo_session))
    assert "@media print" in demo_html and "@page { size: A4" in demo_html


def test_figures_and_tables_present(demo_page):
    assert demo_page.sections == [
        "summary-page", "help", "baseline", "demonstrations", "therapist-forces", "assisted",
        "deviations", "metrics", "fit",
    ]  # fmt: skip
    for n in (7, 8, 9, 10, 11):
        assert demo_page.figures[f"fig{n}"]["caption"].startswith(f"Fig. {n}.")
    assert "T<N ST=2" in demo_page.figures["fig11"]["caption"]
    assert "(a) N<T, more" in demo_page.figures["fig10"]["caption"]
    assert "(b) T<N, more" in demo_page.figures["fig10"]["caption"]
    assert "fig11-multiples-1" in demo_page.figures
    assert {"metrics-table", "fit-table"} <= set(demo_page.tables)
    assert demo_page.missing == []


def test_metrics_table_holds_the_session_metrics(demo_session, demo_page):
    rows = demo_page.body_rows("metrics-table")
    recs = [rec for _, rec in demo_session.recordings()]
    assert len(rows) == len(recs) == 12
    for row, rec in zip(rows, recs, strict=True):
        cells = row["cells"]
        assert row["attrs"]["data-kind"] == cells[1]["text"] == rec.kind
        assert int(cells[2]["attrs"]["data-value"]) == rec.id
        for cell, (name, _, scale, digits) in zip(cells[3:], METRIC_COLUMNS, strict=False):
            value = getattr(rec.metrics, name)
            stored = cell["attrs"]["data-value"]
            if value is None:
                assert stored == "" and cell["text"] == "–"
            elif isinstance(value, bool):
                assert stored == str(value).lower() and cell["text"] == ("yes" if value else "no")
            else:
                assert float(stored) == value  # exact: repr round-trips a float
                assert cell["text"] == f"{value * scale:.{digits}f}"
        assert "stale" not in cells[-1]["text"]
    baseline = rows[0]["cells"]
    assert baseline[3]["text"] == "no" and baseline[4]["text"] == "–"  # never reached B


def test_fit_table_holds_the_model(demo_session, demo_page):
    m = demo_session.model
    got = {r["attrs"]["data-key"]: r["cells"][1] for r in demo_page.tables["fit-table"][1:]}
    assert int(got["n_components"]["attrs"]["data-value"]) == m.n_components == 6
    assert got["trial_ids"]["text"] == ", ".join(map(str, m.trial_ids))
    assert float(got["log_likelihood"]["attrs"]["data-value"]) == m.log_likelihood
    assert got["converged"]["attrs"]["data-value"] == str(m.converged).lower()
    assert int(got["n_iter"]["attrs"]["data-value"]) == m.n_iter
    assert got["covariance_rule"]["text"] == m.covariance_rule
    assert int(got["version"]["attrs"]["data-value"]) == m.version
    assert float(got["duration"]["attrs"]["data-value"]) == m.duration


def test_figure_data_is_the_session(demo_session):
    s = demo_session
    (base,) = lines(fg.fig7_baseline(s), "baseline")
    np.testing.assert_array_equal(base.get_xydata(), s.baseline.slave_xy)

    fig8 = fg.fig8_demonstrations(s)
    assert len(fig8.axes) == 3
    for rec in s.trials:
        (ln,) = lines(fig8, f"trial:{rec.id}")
        np.testing.assert_array_equal(ln.get_xydata(), rec.master_xy)
    model = current_model(s)
    for n_sigma in (1, 2):
        for k, outline in enumerate(model.ellipses(n_sigma)):
            (ln,) = lines(fig8, f"ellipse:{n_sigma}:{k}")
            np.testing.assert_allclose(ln.get_xydata(), np.vstack([outline, outline[:1]]))
    # ellipse radii: sqrt of the eigenvalues of each position block times n_sigma (8)
    xy = lines(fig8, "ellipse:2:0")[0].get_xydata()[:-1] - s.model.means[0, :2]
    vals = np.linalg.eigvalsh(s.model.covariances[0, :2, :2])
    r = np.hypot(*xy.T)
    np.testing.assert_allclose([r.min(), r.max()], 2 * np.sqrt(vals), rtol=1e-3)
    (mean,) = lines(fig8, "tube-mean")
    np.testing.assert_array_equal(mean.get_xydata(), s.model.tube.mean)
    # the borders lie 2 sigma_N away along the normal: sigma_N^2 = n^T S n of the stored tube
    theta = reference_for(model, s.scenario.control.heading_speed).heading_at(s.model.tube.t)
    normal = np.column_stack([-np.sin(theta), np.cos(theta)])
    sd_n = np.sqrt(np.einsum("na,nab,nb->n", normal, s.model.tube.cov, normal))
    (left,) = lines(fig8, "tube-left")
    (right,) = lines(fig8, "tube-right")
    np.testing.assert_allclose(left.get_xydata(), s.model.tube.mean + 2 * sd_n[:, None] * normal)
    np.testing.assert_allclose(right.get_xydata(), s.model.tube.mean - 2 * sd_n[:, None] * normal)

    fig9 = fg.fig9_therapist_forces(s)
    for row in (0, 1):
        for rec in s.trials:
            (ln,) = lines(fig9, f"trial:{rec.id}", row)
            np.testing.assert_array_equal(ln.get_xdata(), rec.t - rec.t[0])
            np.testing.assert_array_equal(ln.get_ydata(), rec.f_therapist_tn[:, row])
    one = fg.fig9_therapist_forces(s, trial_id=3)
    assert [ln.get_gid() for ln in one.axes[0].lines if ln.get_gid() != "zero"] == ["trial:3"]

    fig10 = fg.fig10_assisted(s)
    assert [ax.get_title() for ax in fig10.axes] == ["(a) N<T", "(b) T<N"]
    for rec in s.runs:
        (ln,) = lines(fig10, f"run:{rec.id}")
        np.testing.assert_array_equal(ln.get_xydata(), rec.slave_xy)
        assert ln.get_label().startswith(rec.gains.preset)
        assert ("not in B" in ln.get_label()) == (not rec.metrics.success)
    assert not s.runs[0].metrics.success  # T<N ST=1: too little tangential help (Fig. 10b)

    st2 = next(r for r in s.runs if r.gains.preset == "T<N ST=2")
    fig11 = fg.fig11_deviations(s)
    (dev_n,) = lines(fig11, f"dev-n:{st2.id}")
    np.testing.assert_array_equal(dev_n.get_ydata(), st2.dev_tn[:, 1] * 1e3)
    (f_t,) = lines(fig11, f"f-child-t:{st2.id}")
    np.testing.assert_array_equal(f_t.get_ydata(), st2.f_child_tn[:, 0])
    multiples = fg.fig11_small_multiples(s)
    assert len(multiples.axes) == 3 * len(s.runs)
    last = s.runs[-1]
    (ln,) = lines(multiples, f"dev-t:{last.id}")
    np.testing.assert_array_equal(ln.get_ydata(), last.dev_tn[:, 0] * 1e3)


def test_missing_parts_are_said(demo_session, scenario):
    empty = Page(render_report(Session.new("empty", scenario)))
    assert set(empty.missing) == {"baseline", "trials", "runs", "model", "recordings"}
    assert not empty.figures and not [t for t, _ in empty.tags if t == "img"]

    # the model removed and no runs: Fig. 8 (a) only, no T-N signals for Fig. 9
    no_model = relearn(replace(demo_session, runs=[]), [])
    assert no_model.model is None and no_model.trials[0].f_therapist_tn is None
    page = Page(render_report(no_model))
    assert page.missing == ["model", "tn", "runs", "runs", "model"]
    assert len(fg.fig8_demonstrations(no_model).axes) == 1
    assert set(page.figures) == {"fig7", "fig8"}
    assert len(page.body_rows("metrics-table")) == 1 + len(no_model.trials)
    html = render_report(no_model)
    for key in ("model", "tn", "runs"):
        assert MISSING[key].replace("'", "&#x27;") in html


def test_stale_runs_are_marked(demo_session):
    relearnt = relearn(demo_session)  # model version 2; the runs followed version 1
    assert relearnt.model.version == 2
    page = Page(render_report(relearnt))
    runs = [r for r in page.body_rows("metrics-table") if r["attrs"]["data-kind"] == "assisted"]
    assert len(runs) == 6
    assert all(
        r["attrs"]["class"] == "stale" and r["cells"][-1]["text"] == "v1 (stale)" for r in runs
    )
    others = [r for r in page.body_rows("metrics-table") if r["attrs"]["data-kind"] != "assisted"]
    assert all(r["attrs"]["class"] == "" for r in others)


def test_user_text_is_escaped(demo_session):
    event = SessionEvent(time=now_iso(), kind="estop", detail="<script>alert(1)</script> & co")
    run = demo_session.runs[0]
    gains = AssistGains(tangential=run.gains.tangential, normal=run.gains.normal, preset="<b>x")
    session = replace(
        demo_session,
        events=[event],
        runs=[replace(run, gains=gains)],
        trials=demo_session.trials[:2],
        model=None,  # learnt from trials no longer in the session
    )
    html = render_report(session)
    assert "<script>" not in html and "<b>x" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; co" in html
    assert "run 1: &lt;b&gt;x" in html
    assert "tube: (a) gains outside Table 1." in html  # Fig. 10's one panel
    page = Page(html)
    assert page.tables["events-table"][1]["cells"][3]["text"] == event.detail


def _child(session: Session, pseudonym: str) -> Session:
    scenario = session.scenario
    child = {**scenario.child.model_dump(), "pseudonym": pseudonym}
    scenario = type(scenario).model_validate({**scenario.model_dump(), "child": child})
    return replace(session, scenario=scenario)


@pytest.fixture(scope="module")
def child_store(demo_session, tmp_path_factory):
    """Three sessions of child "lion 7" (names not in date order) and one of another child."""
    store = SessionStore(tmp_path_factory.mktemp("sessions"))
    lion = _child(demo_session, "lion 7")
    for name, created, runs in (
        ("a-second", "2026-01-10T10:00:00+00:00", lion.runs[:1]),
        ("b-first", "2026-01-03T09:30:00+00:00", lion.runs),
        ("c-third", "2026-01-17T11:00:00+00:00", []),
    ):
        store.save(replace(lion, name=name, created=created, runs=runs))
    store.save(replace(_child(demo_session, "tiger"), name="d-other"))
    (store.directory / "broken.json").write_text("{")
    return store


def test_progress_page(demo_session, child_store):
    sessions, skipped = child_sessions(child_store.directory, "lion 7")
    assert [s.name for s in sessions] == ["b-first", "a-second", "c-third"]  # by date
    assert len(skipped) == 1 and "broken.json" in skipped[0]
    page = Page(render_progress("lion 7", sessions, skipped))
    table = page.tables["progress-table"]
    dates = [c["text"] for c in table[0]["cells"][1:]]
    assert dates == ["2026-01-03 09:30", "2026-01-10 10:00", "2026-01-17 11:00"]
    rows = {r["attrs"]["data-key"]: r["cells"][1:] for r in table[1:]}
    assert [c["text"] for c in rows["session"]] == ["b-first", "a-second", "c-third"]
    runs = demo_session.runs
    expected = [sum(r.metrics.success for r in runs) / len(runs), 0.0]
    rates = [c["attrs"]["data-value"] for c in rows["success_rate"]]
    assert [float(v) for v in rates[:2]] == expected and rates[2] == ""
    assert expected[0] == 5 / 6  # ST = 1 alone misses B (Fig. 10b)
    # every numeric field of Metrics has a row of session means
    numeric = [
        n
        for n, f in Metrics.model_fields.items()
        if set(typing.get_args(f.annotation) or (f.annotation,)) - {types.NoneType} <= {float}
    ]
    assert len(numeric) > 10 and set(numeric) <= set(rows)
    mean_n = np.mean([r.metrics.rms_dev_n for r in runs])
    assert float(rows["rms_dev_n"][0]["attrs"]["data-value"]) == pytest.approx(mean_n, rel=1e-12)
    assert rows["rms_dev_n"][0]["text"] == f"{mean_n * 1e3:.3f}"
    assert rows["presets"][0]["text"].split(", ") == [r.gains.preset for r in runs]
    assert len(page.body_rows("runs-table")) == len(runs) + 1
    fig = fig_progress(summarise(sessions))
    (rate,) = lines(fig, "success_rate")
    np.testing.assert_allclose(
        rate.get_xdata(), date2num([progress.session_date(s) for s in sessions])
    )
    np.testing.assert_allclose(rate.get_ydata(), [100 * expected[0], 0.0, np.nan])
    (k_t,) = lines(fig, "k_T")
    assert list(k_t.get_ydata()) == [r.gains.tangential.k for s in sessions for r in s.runs]


def test_a_new_metric_gets_a_progress_row(monkeypatch):
    stored = {c.name: c.unit for c in progress.numeric_metrics()}
    assert stored["sparc"] == "-" and stored["n_speed_peaks"] == "-"  # the movement metrics
    assert stored["peak_speed"] == "m/s" and "share_in_tube" in stored

    class WithMore(Metrics):
        mean_speed: float | None = None  # a metric added later

    WithMore.model_fields["mean_speed"].description = "mean speed of the handle [m/s]"
    monkeypatch.setattr(progress, "Metrics", WithMore)
    names = [c.name for c in progress.numeric_metrics()]
    assert names[-1] == "mean_speed" and "success" not in names
    units = {c.name: c.unit for c in progress.numeric_metrics()}
    assert units["rms_dev_n"] == "mm" and units["work_child"] == "J" and units["sparc"] == "-"
    assert units["mean_speed"] == "m/s"


def test_cli_report_and_exit_codes(demo_session, child_store, tmp_path, capsys):
    small = replace(demo_session, name="small", runs=demo_session.runs[1:2])
    path = SessionStore(tmp_path).save(small)
    out = tmp_path / "r.html"
    assert main(["report", str(path), "--out", str(out)]) == 0
    assert "report written to" in capsys.readouterr().out
    page = Page(out.read_text(encoding="utf-8"))
    assert "fig11" in page.figures and len(page.body_rows("metrics-table")) == 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html", "small"]  # no temp

    by_name = tmp_path / "by-name.html"
    assert main(["report", "small", "--sessions", str(tmp_path), "--out", str(by_name)]) == 0
    assert by_name.exists()
    capsys.readouterr()

    missing_dir = tmp_path / "nowhere" / "r.html"
    assert main(["report", str(path), "--out", str(missing_dir)]) == 1
    assert "nowhere does not exist" in capsys.readouterr().err
    assert not missing_dir.parent.exists()

    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 1')
    assert main(["report", str(bad), "--out", str(tmp_path / "x.html")]) == 1
    assert "not valid JSON" in capsys.readouterr().err
    assert main(["report", "ghost", "--sessions", str(tmp_path)]) == 1
    assert "no session 'ghost'" in capsys.readouterr().err
    assert main(["report", str(path), "--trial", "9", "--out", str(tmp_path / "x.html")]) == 1
    assert "has no trial 9 (it has 1, 2, 3, 4, 5)" in capsys.readouterr().err
    assert main(["report", "--out", str(tmp_path / "x.html")]) == 1
    assert main(["report", str(path), "--child", "lion 7"]) == 1
    assert not (tmp_path / "x.html").exists()
    capsys.readouterr()

    prog = tmp_path / "progress.html"
    args = ["report", "--child", "lion 7", "--sessions", str(child_store.directory)]
    assert main([*args, "--out", str(prog)]) == 0
    assert "1 session file(s) could not be read" in capsys.readouterr().err
    assert "Progress: lion 7" in prog.read_text(encoding="utf-8")
    assert main([*args[:2], "nobody", *args[3:], "--out", str(prog)]) == 1
    assert "no session of this child" in capsys.readouterr().err
