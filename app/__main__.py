"""Command line: ``python -m app serve | demo | check | learn | scenario | export | report |
metrics``.

- ``serve [--host 127.0.0.1] [--port 8080] [--no-browser] [--session NAME] [--sessions DIR]``:
  the therapist's console in the browser.

- ``demo [--out DIR/NAME | FILE.json] [--seed N] [--json] [--scenario FILE]``: the whole method
  on a scenario (unassisted baseline, scripted demonstrations, learning, the six Table 1 assisted
  runs), saved as a session folder in the store DIR (or one file), one table row per run.
- ``check FILE``: validate a session file and summarise it, or say what is wrong (exit 1).
- ``learn SESSION [--k K] [--out SESSION]``: re-learn the session's model (a folder or a file)
  from its trials that placed the token in B (as the console's Learn does), save the session
  (atomically; to ``--out`` if given, named after that file or folder) and print the fit and
  what it does not show (notes). If it cannot learn (no trials, none in B, K too large, a trial
  that did not move...), it says why, exits 1 and leaves the session as it was.
- ``scenario``: print the default scenario as JSON, a starting point for ``--scenario``.
- ``export SESSION [--bids DIR] [--c3d DIR] [--samples FILE] [--sessions DIR]``: write a session
  (a file, or a session name in ``--sessions``) as a Motion-BIDS dataset into the new or empty
  folder given to ``--bids``, as one C3D file per recording into ``--c3d`` (needs the [c3d]
  extra), and/or every sample as CSV into ``--samples`` (``.csv``, or zipped ``.zip``).
- ``report SESSION [--sessions DIR] [--out report.html] [--trial N] [--run N]``: the session
  (a file, or a name in DIR) as one self-contained HTML report (Figs. 7-11, metrics, fit);
  ``report --child PSEUDONYM [--sessions DIR] [--out progress.html]``: a child's progress.
- ``metrics SESSION [--csv FILE] [--sessions DIR]``: every metric of every recording of a session
  (a file, or a name in DIR), one row each, as CSV on the standard output or into FILE.
- ``split SESSION [--sessions DIR] [--max-mb MB]``: cut a session (a file of any size, a
  folder, or a name in DIR) into sessions ``NAME-part1``, ``-part2``... in DIR that each export
  to one file under the limit (or MB); each keeps the baseline, the model and its trials.
- ``sweep SPEC.json --out DIR [--workers N] [--backend loky|dask] [--scheduler ADDRESS]
  [--resume]``: the method on a population of scenarios (docs/sweeps.md).

User errors end with a one-paragraph message and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from app.config import Scenario, ScenarioFileError, format_validation_error, load_scenario
from app.learn.dataset import LearningInputError
from app.metrics_table import format_table, summary_rows
from app.session import check_name, replace
from app.storage.exchange import write_session_file
from app.storage.folder import MANIFEST, is_folder_session
from app.store import SessionFileError, SessionStore, open_session, read_session, write_atomic

DEFAULT_OUT = Path("sessions") / "demo"


class UserError(Exception):
    """A problem with what the user asked for; printed without a traceback."""


def _load_scenario(path: str | None) -> Scenario:
    if path is None:
        return Scenario()
    try:
        return load_scenario(path)
    except ScenarioFileError as e:
        raise UserError(str(e)) from None


def _out_name(out: Path) -> str:
    """The session name an output ``NAME.json`` (one file) or ``DIR/NAME`` (a session folder in
    the store DIR) gives (raises UserError if not allowed)."""
    if out.suffix not in ("", ".json"):
        raise UserError(
            f"--out {out}: a session file must end in .json (a session folder has no extension)"
        )
    name = out.name.removesuffix(".json")
    try:
        SessionStore(out.parent).path(name)
    except ValueError as e:
        raise UserError(f"--out {out}: {e}") from None
    return name


class _File:
    """A session saved as one JSON file (``--out NAME.json``), as a store saves a folder."""

    def __init__(self, path: Path) -> None:
        self.file = path

    def save(self, session) -> Path:
        return write_session_file(self.file, session)

    def path(self, _name: str) -> Path:
        return self.file


def _sink(out: Path) -> SessionStore | _File:
    """Where ``--out`` saves: one file if it ends in .json, else a folder in the store."""
    return _File(out) if out.name.endswith(".json") else SessionStore(out.parent)


def _check_writable(out: Path, what: str) -> None:
    """Fail now, not after the work, if ``out`` cannot be written (its folder is created)."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{what}: cannot create folder {out.parent} ({e.strerror})") from None
    if not os.access(out.parent, os.W_OK):
        raise UserError(f"{what}: folder {out.parent} is not writable")
    if out.name.endswith(".json") and out.is_dir():
        raise UserError(f"{what}: is a folder, not a file")
    if not out.name.endswith(".json") and out.is_file():
        raise UserError(f"{what}: is a file, not a session folder (a session file ends in .json)")


def cmd_demo(args: argparse.Namespace) -> int:
    """Run the whole pipeline and save the session."""
    from app.pipeline import run_demo

    out = Path(args.out)
    name = _out_name(out)
    store = _sink(out)
    scenario = _load_scenario(args.scenario)
    _check_writable(out, f"--out {out}")
    progress = None if args.json else (lambda msg: print(f"  {msg} ...", file=sys.stderr))
    session = run_demo(scenario, seed=args.seed, name=name, store=store, progress=progress)
    failed = [t.id for t in session.trials if not t.metrics.success]
    if failed:
        print(
            f"warning: demonstrations {failed} did not place the token; the model learnt "
            "from them too",
            file=sys.stderr,
        )
    rows = summary_rows(session)
    if args.json:
        print(json.dumps({"session": str(store.path(name)), "runs": rows}, indent=2))
    else:
        print(format_table(rows))
        print(f"\nsession saved to {store.path(name)}")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    """Validate a session file and summarise it."""
    session = read_session(args.file)
    path = Path(args.file)
    index = path / MANIFEST if is_folder_session(path) else path
    written = json.loads(index.read_bytes()).get("schema_version")  # it parsed above
    read_as = "" if written == session.schema_version else f", read as {session.schema_version}"
    print(f"{args.file}: valid session (schema version {written}{read_as})")
    print(
        f"  name: {session.name}   child: {session.scenario.child.pseudonym}   "
        f"created: {session.created}"
    )
    print(
        f"  baseline: {'yes' if session.baseline else 'no'}   trials: {len(session.trials)}   "
        f"runs: {len(session.runs)}"
    )
    if session.model is not None:
        m = session.model
        print(
            f"  model: K = {m.n_components}, {len(m.trial_ids)} trials, duration "
            f"{m.duration:.2f} s, log-likelihood {m.log_likelihood:.1f}, "
            f"{'converged' if m.converged else 'NOT converged'} in {m.n_iter} iterations, "
            f"covariance rule {m.covariance_rule}"
        )
    else:
        print("  model: none")
    for event in session.events:
        print(
            f"  event {event.time}: {event.kind}" + (f" — {event.detail}" if event.detail else "")
        )
    rows = summary_rows(session)
    if rows:
        print(format_table(rows))
    return 0


def cmd_learn(args: argparse.Namespace) -> int:
    """Re-learn a session's model from its trials that placed the token in B, and save it."""
    from app.assist.reference import reference_for
    from app.pipeline import NothingToLearnError, learn_placed

    path = Path(args.file)
    session = read_session(path)
    if path.name == MANIFEST and is_folder_session(path.parent):
        path = path.parent
    out = path if args.out is None else Path(args.out)
    if args.out is not None or not out.name.endswith(".json"):
        name = _out_name(out)
        if name != session.name:  # a store finds a session by its file's name
            session = replace(session, name=name)
    _check_writable(out, str(out))
    try:
        learnt = learn_placed(session, args.k)
    except ValidationError as e:
        raise UserError(f"--k {args.k}: {format_validation_error(e)}") from None
    except NothingToLearnError as e:
        hint = "" if session.trials else " (python -m app serve, or python -m app demo)"
        raise UserError(f"{path}: {e}{hint}") from None
    except LearningInputError as e:
        raise UserError(f"{path}: cannot learn from these demonstrations: {e}") from None
    _sink(out).save(learnt)

    model, config = learnt.model, learnt.scenario.learn
    left, right = reference_for(model, learnt.scenario.control.heading_speed).tube_borders(1.0)
    sd_n = 0.5 * np.hypot(*(left - right).T)  # sigma_N of (16) along the normal of (19)
    skipped = [t.id for t in session.trials if not t.metrics.success]
    print(
        f"learnt from trial{'s' if len(model.trial_ids) > 1 else ''} "
        f"{', '.join(map(str, model.trial_ids))} of session {learnt.name!r}"
        + (
            f" (not from trial(s) {', '.join(map(str, skipped))}: they did not place the token "
            "in B)"
            if skipped
            else ""
        )
    )
    print(
        f"  model: K = {model.n_components}, version {model.version}, duration "
        f"{model.duration:.2f} s, log-likelihood {model.log_likelihood:.1f}, "
        f"{'converged' if model.converged else 'NOT converged'} in {model.n_iter} "
        f"iterations, covariance rule {model.covariance_rule}"
    )
    print(
        f"  tube: sd along the normal {sd_n.min() * 1e3:.2f} to {sd_n.max() * 1e3:.2f} mm "
        f"(regularisation width {config.reg_position * 1e3:.2f} mm)"
    )
    for note in model.notes:
        print(f"note: {note}")
    print(f"session saved to {out}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Write a session's HTML report, or a child's progress page."""
    from app.report.build import ReportError, write_progress, write_report

    if (args.session is None) == (args.child is None):
        raise UserError("report: give either a SESSION (file or name) or --child PSEUDONYM")
    try:
        if args.child is not None:
            done = write_progress(args.child, args.sessions, args.out or "progress.html")
        else:
            out = args.out or "report.html"
            done = write_report(args.session, args.sessions, out, args.trial, args.run)
    except ReportError as e:
        raise UserError(str(e)) from None
    if done.skipped:
        print(f"warning: {done.skipped} session file(s) could not be read", file=sys.stderr)
    print(f"report written to {done.path} ({done.size / 1e6:.2f} MB, {done.seconds:.1f} s)")
    return 0


def cmd_scenario(_args: argparse.Namespace) -> int:
    """Print the default scenario."""
    print(Scenario().model_dump_json(indent=2))
    return 0


def cmd_metrics(args: argparse.Namespace) -> int:
    """Every metric of every recording of a session, as CSV."""
    from app.metrics_table import metrics_csv, recordings

    session = open_session(args.session, args.sessions)
    text = metrics_csv(session)
    if args.csv is None:
        sys.stdout.write(text)
        return 0
    out = Path(args.csv)
    _check_writable(out, f"--csv {out}")
    write_atomic(out, text)
    n = len(recordings(session))
    print(f"metrics of {n} recording{'s' if n != 1 else ''} of session {session.name!r} written "
          f"to {out}")  # fmt: skip
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """Write a session in standard formats (Motion-BIDS, C3D)."""
    from app.bids import BidsExportError, export_bids
    from app.c3d import C3DExportError, export_c3d

    if args.bids is None and args.c3d is None and args.samples is None:
        raise UserError(
            "export: give --bids DIR, --c3d DIR and/or --samples FILE.csv|FILE.zip (where to write)"
        )
    if args.samples is not None and Path(args.samples).suffix not in (".csv", ".zip"):
        raise UserError(f"export --samples {args.samples}: the file must end in .csv or .zip")
    session = open_session(args.session, args.sessions)
    try:
        if args.samples is not None:
            rows = _write_samples(session, Path(args.samples))
            print(f"session {session.name!r}: {rows} samples written to {args.samples}")
        if args.bids is not None:
            files = export_bids(session, args.bids)
            print(
                f"session {session.name!r} written as Motion-BIDS to {args.bids} "
                f"({len(files)} files)"
            )
        if args.c3d is not None:
            files = export_c3d(session, args.c3d)
            print(f"session {session.name!r} written as C3D to {args.c3d} ({len(files)} files)")
    except (BidsExportError, C3DExportError) as e:
        raise UserError(str(e)) from None
    return 0


def _write_samples(session, path: Path) -> int:
    """Every sample of the session as CSV (a zip holding it, for .zip), written atomically."""
    from app.export import write_session_csv, write_session_csv_zip

    part = path.with_name(f".{path.name}.part")
    try:
        if path.suffix == ".zip":
            rows = write_session_csv_zip(session, part)
        else:
            with part.open("w", encoding="utf-8", newline="") as out:
                rows = write_session_csv(session, out)
        part.replace(path)
    except OSError as e:
        part.unlink(missing_ok=True)
        raise UserError(f"export --samples {path}: cannot write it ({e.strerror})") from None
    return rows


def _add_export(sub: argparse._SubParsersAction) -> None:
    export = sub.add_parser(
        "export", help="write a session as Motion-BIDS, C3D and/or its samples as CSV"
    )
    export.add_argument("session", help="session file, or a session name in --sessions")
    export.add_argument("--bids", help="new or empty folder for the Motion-BIDS dataset")
    export.add_argument("--c3d", help="folder for the C3D files, one per recording")
    export.add_argument(
        "--samples",
        help="file for every sample of every recording as CSV (.csv), or zipped (.zip)",
    )
    export.add_argument(
        "--sessions", default="sessions", help="folder of session files (default sessions/)"
    )
    export.set_defaults(func=cmd_export)
    metrics = sub.add_parser("metrics", help="every metric of a session's recordings, as CSV")
    metrics.add_argument("session", help="session file, or a session name in --sessions")
    metrics.add_argument("--csv", help="write the CSV to this file (default: standard output)")
    metrics.add_argument(
        "--sessions", default="sessions", help="folder of session files (default sessions/)"
    )
    metrics.set_defaults(func=cmd_metrics)


def cmd_split(args: argparse.Namespace) -> int:
    """Cut a session into pieces that each fit in one file."""
    from app.storage.exchange import split_into_store
    from app.storage.files import MAX_FILE_BYTES

    limit = MAX_FILE_BYTES if args.max_mb is None else int(args.max_mb * 2**20)
    if not 0 < limit <= MAX_FILE_BYTES:
        raise UserError(f"--max-mb {args.max_mb}: give 0 to {MAX_FILE_BYTES // 2**20} MB")
    pieces = split_into_store(args.session, args.sessions, limit)
    for name, size in pieces:
        print(f"{name}: {size / 2**20:.1f} MB as one file")
    print(f"session {args.session!r} split into {len(pieces)} sessions in {args.sessions}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run a population sweep (docs/sweeps.md)."""
    from app.sweep.run import SweepInputError, sweep_command

    try:
        return sweep_command(
            args.spec, args.out, workers=args.workers, backend=args.backend,
            scheduler=args.scheduler, resume=args.resume,
        )  # fmt: skip
    except SweepInputError as e:
        raise UserError(str(e)) from None


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"{value} is out of range: use 0 <= seed < 2**63")
    return value


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0..65535, got {port}")
    return port


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= value <= 1024:
        raise argparse.ArgumentTypeError(f"{value}: use 1 to 1024 workers")
    return value


def _session_name(text: str) -> str:
    try:
        return check_name(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def cmd_serve(args: argparse.Namespace) -> int:
    """Start the console and block until Ctrl-C."""
    from app.console.server import check_host, serve  # viser is imported only for the console

    try:
        check_host(args.host)
    except OSError as e:
        raise UserError(str(e)) from None
    serve(
        SessionStore(args.sessions, release=True),  # recordings leave memory once saved
        session=args.session,
        host=args.host,
        port=args.port,
        open_browser=not args.no_browser,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m app``."""
    parser = argparse.ArgumentParser(
        prog="python -m app",
        description="Robot-assisted play learnt from a therapist's demonstration.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="start the therapist's console (viser, in the browser)")
    serve.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine)"
    )
    serve.add_argument("--port", type=_port, default=8080, help="port (default 8080; 0 = any free)")
    serve.add_argument("--no-browser", action="store_true", help="do not open a browser")
    serve.add_argument("--session", type=_session_name, help="session to open or create by name")
    serve.add_argument(
        "--sessions", default="sessions", help="folder of session files (default sessions/)"
    )
    serve.set_defaults(func=cmd_serve)
    demo = sub.add_parser("demo", help="run baseline, demonstrations, learning and Table 1 runs")
    demo.add_argument(
        "--out", default=str(DEFAULT_OUT),
        help=f"session folder DIR/NAME, or one file NAME.json (default {DEFAULT_OUT})",
    )  # fmt: skip
    demo.add_argument("--seed", type=_seed, default=0, help="seed of the scripted therapist (>= 0)")
    demo.add_argument("--json", action="store_true", help="print the table as JSON")
    demo.add_argument("--scenario", help="scenario JSON file (see `python -m app scenario`)")
    demo.set_defaults(func=cmd_demo)
    check = sub.add_parser("check", help="validate a session file and summarise it")
    check.add_argument("file")
    check.set_defaults(func=cmd_check)
    learn = sub.add_parser(
        "learn", help="re-learn a session's model from its trials that placed the token in B"
    )
    learn.add_argument("file", help="session file or folder")
    learn.add_argument("--k", type=int, help="number of Gaussians K (default: the session's)")
    learn.add_argument("--out", help="save there instead (DIR/NAME folder or NAME.json file)")
    learn.set_defaults(func=cmd_learn)
    report = sub.add_parser("report", help="a session's HTML report, or a child's progress")
    report.add_argument("session", nargs="?", help="session file, or a session name in --sessions")
    report.add_argument("--child", help="a child's progress page over the sessions in --sessions")
    report.add_argument("--sessions", default="sessions", help="session folder (default sessions/)")
    report.add_argument("--out", help="HTML file (default report.html; progress.html with --child)")
    report.add_argument("--trial", type=int, help="Fig. 9 for this demonstration only (from 1)")
    report.add_argument("--run", type=int, help="Fig. 11 for this run (from 1; default T<N ST=2)")
    report.set_defaults(func=cmd_report)
    scen = sub.add_parser("scenario", help="print the default scenario as JSON")
    scen.set_defaults(func=cmd_scenario)
    _add_export(sub)
    split = sub.add_parser("split", help="cut a session into pieces that each fit in one file")
    split.add_argument("session", help="session file or folder, or a session name in --sessions")
    split.add_argument("--sessions", default="sessions", help="session folder (default sessions/)")
    split.add_argument("--max-mb", type=float, help="largest piece as one file (default: limit)")
    split.set_defaults(func=cmd_split)
    from app.sweep.engine import Backend

    sweep = sub.add_parser("sweep", help="run the method on a population of scenarios")
    sweep.add_argument("spec", help="sweep spec JSON file (docs/sweeps.md)")
    sweep.add_argument("--out", required=True, help="output folder (runs.csv, plots, ...)")
    sweep.add_argument("--workers", type=_workers, default=1, help="worker processes (default 1)")
    sweep.add_argument("--backend", type=Backend, choices=list(Backend), default=Backend.LOKY)
    sweep.add_argument("--scheduler", help="address of a Dask scheduler (with --backend dask)")
    sweep.add_argument("--resume", action="store_true", help="skip the cases already in --out")
    sweep.set_defaults(func=cmd_sweep)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (UserError, SessionFileError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except ValidationError as e:
        print(f"error: invalid input\n{format_validation_error(e)}", file=sys.stderr)
        return 1
    except LearningInputError as e:
        print(f"error: cannot learn from these demonstrations: {e}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the reader went away (`... | head`): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:
        print(f"error: {e.filename or ''}: {e.strerror}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
