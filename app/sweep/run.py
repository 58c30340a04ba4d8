"""A whole sweep: the folder prepared, the cases run and appended as they finish, a progress
line on stderr, then the rows sorted, the summary and the plots. Ctrl-C keeps the finished
cases (``--resume`` goes on)."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from app.config import Scenario
from app.sim.batch import Engine
from app.sweep.engine import Backend, EngineError, check_backend, run_cases
from app.sweep.output import RUNS, OutputError, SweepFolder, summary_table, write_plots
from app.sweep.spec import (
    Case,
    SpecError,
    SweepSpec,
    inert_warnings,
    load_spec,
    make_cases,
    param_columns,
)

# what the CLI reports as a user's error (one message, exit 1)
SweepInputError = (SpecError, EngineError, OutputError)


@dataclass
class SweepResult:
    """What a sweep did."""

    rows: list[dict[str, Any]]
    summary: str
    n_cases: int
    ran: list[int] = field(default_factory=list)  # cases run now, in the order they finished
    skipped: int = 0  # done before (--resume)
    interrupted: bool = False
    plots: list[Path] = field(default_factory=list)


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    m, s = divmod(seconds, 60)
    return f"{m} min {s:02d} s" if m < 60 else f"{m // 60} h {m % 60:02d} min"


class Progress:
    """``sweep: 12/54 cases, 0.31 cases/s, about 2 min 15 s left`` on stderr: redrawn in place
    on a terminal, a line every ``every`` seconds otherwise (logs)."""

    def __init__(self, total: int, done: int, stream: TextIO, every: float = 10.0) -> None:
        self.total, self.done, self.stream, self.every = total, done, stream, every
        self.start = self.last = time.perf_counter()
        self.tty = stream.isatty()
        self.new = 0

    def step(self) -> None:
        """One more case finished."""
        self.done += 1
        self.new += 1
        now = time.perf_counter()
        if self.tty or now - self.last >= self.every or self.done == self.total:
            self.last = now
            rate = self.new / max(now - self.start, 1e-9)
            left = (self.total - self.done) / rate
            text = (
                f"sweep: {self.done}/{self.total} cases, {rate:.2f} cases/s, "
                f"about {_duration(left)} left"
            )
            self.stream.write(f"\r{text:<70}" if self.tty else text + "\n")
            self.stream.flush()

    def close(self) -> None:
        """End the line drawn in place."""
        if self.tty and self.new:
            self.stream.write("\n")
            self.stream.flush()


def run_sweep(
    spec: SweepSpec,
    base: Scenario,
    cases: list[Case],
    out: str | Path,
    *,
    workers: int = 1,
    backend: Backend = Backend.LOKY,
    scheduler: str | None = None,
    resume: bool = False,
    stderr: TextIO | None = None,
    engine: Engine = Engine.BATCH,
) -> SweepResult:
    """Run the cases not yet in ``out`` and write the sweep's outputs there.

    Rows are appended to runs.csv in the order cases finish and the file is sorted (case, demo
    seed, phase, trial, gains) at the end, also after Ctrl-C.
    """
    stderr = sys.stderr if stderr is None else stderr
    check_backend(workers, backend, scheduler)
    params = param_columns(spec, base)
    folder = SweepFolder(out, spec, base, params)
    done = folder.open(cases, resume)
    todo = [c for c in cases if c.index not in done]
    result = SweepResult(rows=[], summary="", n_cases=len(cases), skipped=len(done))
    progress = Progress(len(cases), len(done), stderr)
    if todo:
        results = run_cases(todo, workers, backend, scheduler, engine)
        try:
            for index, rows in results:
                folder.append(rows)
                result.ran.append(index)
                progress.step()
        except KeyboardInterrupt:
            result.interrupted = True
        finally:
            close = getattr(results, "close", None)
            if close is not None:
                close()  # stops the workers
            progress.close()
    result.rows = folder.finish()
    result.summary = summary_table(result.rows, spec.gains, list(spec.laws))
    folder.write_summary(result.summary)
    if not result.interrupted:
        result.plots = write_plots(folder.out, result.rows, params, spec.gains)
    return result


def sweep_command(
    spec_path: str | Path,
    out: str | Path,
    *,
    workers: int = 1,
    backend: Backend = Backend.LOKY,
    scheduler: str | None = None,
    resume: bool = False,
    engine: Engine = Engine.BATCH,
) -> int:
    """``python -m app sweep``: validate, warn, run, print the summary; the exit code."""
    try:
        spec, base = load_spec(spec_path)
        cases = make_cases(spec, base)
    except SpecError as e:
        raise SpecError(f"{spec_path}: invalid sweep spec\n{e}") from None
    for warning in inert_warnings(cases):
        print(f"warning: {warning}", file=sys.stderr)
    result = run_sweep(
        spec, base, cases, out, workers=workers, backend=Backend(backend),
        scheduler=scheduler, resume=resume, engine=Engine(engine),
    )  # fmt: skip
    runs = Path(out) / RUNS
    print(result.summary)
    if result.skipped:
        print(f"\n{result.skipped} of {result.n_cases} cases were done before (--resume)")
    if result.interrupted:
        print(
            f"interrupted: {result.skipped + len(result.ran)} of {result.n_cases} cases are in "
            f"{runs}; go on with --resume",
            file=sys.stderr,
        )
        return 130
    print(f"\n{len(result.rows)} rows of {result.n_cases} cases in {runs}")
    return 0
