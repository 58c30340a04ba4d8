"""A sweep's folder: runs.csv (appended as cases finish, sorted at the end), runs.parquet when
pyarrow is importable, spec.json and scenario.json (what ran), summary.txt and the plots."""

from __future__ import annotations

import csv
import io
import itertools
import math
import os
import statistics
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from app.config import Scenario
from app.kinds import RecordingKind
from app.metrics import Metrics
from app.metrics_table import cell
from app.sweep.case import METRIC_COLUMNS, PHASE_ORDER, columns
from app.sweep.spec import Case, SweepSpec

RUNS, PARQUET, SPEC, BASE, SUMMARY = (
    "runs.csv", "runs.parquet", "spec.json", "scenario.json", "summary.txt"
)  # fmt: skip
SUCCESS_PLOT, DEVIATION_PLOT = "success_map.png", "rms_dev_n_by_gains.png"
INT_COLUMNS = {"case", "demo_seed", "therapist_seed", "trial", "run", "n_learnt"}
TEXT_COLUMNS = {"group", "phase", "gains", "law", "note"}
BOOL_METRICS = {METRIC_COLUMNS[n] for n, f in Metrics.model_fields.items()
                if f.annotation in (bool, bool | None)}  # fmt: skip


class OutputError(ValueError):
    """The folder cannot take this sweep (another sweep's results, not writable...)."""


def parse_cell(column: str, text: str) -> Any:
    """The value of a CSV cell of ``column`` (the inverse of :func:`cell`)."""
    if text == "":
        return None
    if column in TEXT_COLUMNS:
        return text
    if column in BOOL_METRICS:
        return text == "true"
    if column in INT_COLUMNS:
        return int(text)
    try:
        return int(text) if text.lstrip("-").isdigit() else float(text)
    except ValueError:
        return text  # a swept text setting (e.g. master.elbow)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


class SweepFolder:
    """The output folder of one sweep."""

    def __init__(self, out: str | Path, spec: SweepSpec, base: Scenario, params: list[str]):
        self.out = Path(out)
        self.spec, self.base = spec, base
        self.columns = columns(params)
        self.params = params

    def _csv_text(self, rows: Iterable[dict[str, Any]], header: bool) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        if header:
            w.writerow(self.columns)
        w.writerows([cell(r.get(c)) for c in self.columns] for r in rows)
        return buf.getvalue()

    def open(self, cases: list[Case], resume: bool) -> set[int]:
        """Prepare the folder; the indices of the cases already done (``resume``)."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError(
                f"--out {self.out}: cannot create the folder ({e.strerror})"
            ) from None
        if not os.access(self.out, os.W_OK):
            raise OutputError(f"--out {self.out}: the folder is not writable")
        runs = self.out / RUNS
        if not resume:
            if runs.exists() and self._has_rows(runs):
                raise OutputError(
                    f"--out {self.out}: already holds a sweep ({RUNS}): add --resume to go on "
                    "with it, or choose another folder"
                )
            self._write_inputs()
            _write_atomic(runs, self._csv_text([], header=True).encode())
            return set()
        self._check_same_sweep()
        if not runs.exists():
            _write_atomic(runs, self._csv_text([], header=True).encode())
            return set()
        expected = {c.index: c.n_rows for c in cases}
        rows = self.read_rows()
        counts: dict[int, int] = {}
        for r in rows:
            counts[r["case"]] = counts.get(r["case"], 0) + 1
        done = {i for i, n in counts.items() if expected.get(i) == n}
        kept = [r for r in rows if r["case"] in done]  # a half-written case runs again
        _write_atomic(runs, self._csv_text(kept, header=True).encode())
        return done

    @staticmethod
    def _has_rows(runs: Path) -> bool:
        with open(runs, encoding="utf-8") as f:
            return sum(1 for _ in itertools.islice(f, 2)) > 1  # a header, then a row

    def _write_inputs(self) -> None:
        _write_atomic(self.out / SPEC, (self.spec.model_dump_json(indent=2) + "\n").encode())
        _write_atomic(self.out / BASE, (self.base.model_dump_json(indent=2) + "\n").encode())

    def _check_same_sweep(self) -> None:
        spec_path = self.out / SPEC
        if not spec_path.exists():
            raise OutputError(f"--resume: {self.out} has no {SPEC}: it is not a sweep's folder")
        try:
            old = SweepSpec.model_validate_json(spec_path.read_text(encoding="utf-8"))
            old_base = Scenario.model_validate_json((self.out / BASE).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise OutputError(
                f"--resume: {self.out}: cannot read the sweep it holds: {e}"
            ) from None
        if old.model_dump_json() != self.spec.model_dump_json():  # key order makes the cases
            raise OutputError(
                f"--resume: {spec_path} is another spec than the one given: resume with the same "
                "spec, or write this sweep to another --out"
            )
        if old_base != self.base:
            raise OutputError(
                f"--resume: the base scenario changed since the sweep started (see "
                f"{self.out / BASE}): resume with the same base, or use another --out"
            )

    def append(self, rows: list[dict[str, Any]]) -> None:
        """Add one finished case's rows to runs.csv (one write, flushed)."""
        with open(self.out / RUNS, "a", encoding="utf-8", newline="") as f:
            f.write(self._csv_text(rows, header=False))
            f.flush()

    def read_rows(self) -> list[dict[str, Any]]:
        """runs.csv's rows, typed; a line cut short (a killed sweep) is left out."""
        with open(self.out / RUNS, encoding="utf-8", newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header != self.columns:
                raise OutputError(
                    f"{self.out / RUNS}: its columns are not this sweep's: use another --out"
                )
            return [
                {c: parse_cell(c, v) for c, v in zip(self.columns, line, strict=True)}
                for line in reader
                if len(line) == len(self.columns)
            ]

    def _sort_key(self, r: dict[str, Any]) -> tuple:
        gains = {g: i for i, g in enumerate(self.spec.gains)}
        seeds = {s: i for i, s in enumerate(self.spec.demo_seeds)}
        laws = {name: i for i, name in enumerate(self.spec.laws)}
        return (
            r["case"],
            seeds.get(r["demo_seed"], -1),
            PHASE_ORDER[r["phase"]],
            -1 if r["trial"] is None else r["trial"],
            gains.get(r["gains"], -1),
            laws.get(r["law"], -1),
            r["run"] or 0,
        )

    def finish(self) -> list[dict[str, Any]]:
        """Sort runs.csv by case, demo seed, phase, trial, gains, law and run; write Parquet;
        the rows."""
        rows = sorted(self.read_rows(), key=self._sort_key)
        _write_atomic(self.out / RUNS, self._csv_text(rows, header=True).encode())
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            return rows
        table = pa.Table.from_pylist(rows, schema=self._arrow_schema(pa, rows))
        tmp = self.out / (PARQUET + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.out / PARQUET)
        return rows

    def _arrow_schema(self, pa, rows: list[dict[str, Any]]):
        def kind(c: str):
            if c in INT_COLUMNS:
                return pa.int64()
            if c in TEXT_COLUMNS:
                return pa.string()
            if c in BOOL_METRICS:
                return pa.bool_()
            if c in self.params and any(isinstance(r[c], str) for r in rows):
                return pa.string()
            return pa.float64()

        return pa.schema([(c, kind(c)) for c in self.columns])

    def write_summary(self, text: str) -> None:
        """summary.txt."""
        _write_atomic(self.out / SUMMARY, (text + "\n").encode())


def _median(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.median(kept) if kept else None


def summary_table(
    rows: list[dict[str, Any]], gains: list[str], laws: list[str] | None = None
) -> str:
    """Per group (baseline, demonstrations, each gains setting under each law, all runs of a
    series): runs, success rate, the rate of success with control (placed slower than
    ``trial.placement_speed``, not flung) and the medians of time to B (runs that placed the
    token), RMS normal deviation and peak force. With one law the groups are named by the gains
    only."""
    laws = laws or [None]
    groups = [(RecordingKind.UNASSISTED.phase, None, None)]
    groups += [(RecordingKind.DEMONSTRATION.phase, None, None)]
    groups += [(RecordingKind.ASSISTED.phase, g, law) for g in gains for law in laws]
    width = max([16] + [len(f"{g} {law}") + 1 for g in gains for law in laws if len(laws) > 1])
    t_col, n_col, f_col = (METRIC_COLUMNS[k] for k in ("time_to_b", "rms_dev_n", "peak_f_child"))
    c_col = METRIC_COLUMNS["controlled"]
    head = (
        f"{'setting':<{width}} {'runs':>5} {'success':>8} {'controlled':>10} "
        f"{'median time to B [s]':>21} "
        f"{'median RMS N [mm]':>18} {'median peak F_ch [N]':>21}"
    )
    lines = [head, "-" * len(head)]

    def show(v: float | None, scale: float = 1.0) -> str:
        return "-" if v is None or not math.isfinite(v) else f"{v * scale:.2f}"

    for phase, g, law in groups:
        sel = [r for r in rows if r["phase"] == phase and (g is None or r["gains"] == g)
               and (law is None or r.get("law") == law)]  # fmt: skip
        if not sel:
            continue
        rate = sum(bool(r["success"]) for r in sel) / len(sel)
        controlled = sum(bool(r[c_col]) for r in sel) / len(sel)
        label = g if len(laws) == 1 else f"{g} {law}" if g else None
        lines.append(
            f"{label or phase:<{width}} {len(sel):>5} {rate * 100:>7.0f}% "
            f"{controlled * 100:>9.0f}% "
            f"{show(_median([r[t_col] for r in sel if r['success']])):>21} "
            f"{show(_median([r[n_col] for r in sel]), 1e3):>18} "
            f"{show(_median([r[f_col] for r in sel])):>21}"
        )
    return "\n".join(lines)


def write_plots(
    out: Path, rows: list[dict[str, Any]], params: list[str], gains: list[str]
) -> list[Path]:
    """The PNG plots (matplotlib, Agg): the success map when exactly two scalars are swept,
    and the RMS normal deviation per gains setting. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    assisted = [r for r in rows if r["phase"] == RecordingKind.ASSISTED.phase]
    n_col = METRIC_COLUMNS["rms_dev_n"]
    data = [[r[n_col] * 1e3 for r in assisted if r["gains"] == g and r[n_col] is not None]
            for g in gains]  # fmt: skip
    if any(data):
        fig, ax = plt.subplots(figsize=(1.2 * len(gains) + 3, 4))
        ax.boxplot([d or [math.nan] for d in data], tick_labels=gains)
        ax.set_ylabel("RMS deviation along N [mm]")
        ax.set_title(f"RMS normal deviation of the {sum(map(len, data))} assisted runs")
        fig.tight_layout()
        fig.savefig(out / DEVIATION_PLOT, dpi=100)
        plt.close(fig)
        written.append(out / DEVIATION_PLOT)
    varying = [p for p in params if len({r[p] for r in assisted}) > 1]  # one value: not swept
    numeric = all(isinstance(r[p], int | float) for p in varying for r in assisted)
    if len(varying) == 2 and numeric:
        x, y = varying
        n = len(gains)
        cols = min(n, 3)
        rows_ = math.ceil(n / cols)
        fig, axes = plt.subplots(
            rows_, cols, figsize=(4 * cols + 1, 3.6 * rows_), squeeze=False, layout="constrained"
        )
        for ax, g in zip(axes.flat, gains, strict=False):
            cases: dict[int, list[dict[str, Any]]] = {}
            for r in assisted:
                if r["gains"] == g:
                    cases.setdefault(r["case"], []).append(r)
            pts = [(rs[0][x], rs[0][y], sum(r["success"] for r in rs) / len(rs))
                   for rs in cases.values()]  # fmt: skip
            xs, ys, rate = zip(*pts, strict=True)
            sc = ax.scatter(xs, ys, c=rate, cmap="RdYlGn", vmin=0, vmax=1, s=30)
            ax.set_title(g)
            ax.set_xlabel(x)
            ax.set_ylabel(y)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        fig.colorbar(sc, ax=axes, label="success rate over the demo seeds")
        fig.savefig(out / SUCCESS_PLOT, dpi=100)
        plt.close(fig)
        written.append(out / SUCCESS_PLOT)
    return written
