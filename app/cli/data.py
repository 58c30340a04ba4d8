"""The data commands: ``report``, ``metrics``, ``export``, ``split``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.cli.common import UserError, add_sessions, check_writable
from app.store import open_session, write_atomic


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


def cmd_metrics(args: argparse.Namespace) -> int:
    """Every metric of every recording of a session, as CSV."""
    from app.metrics_table import metrics_csv, recordings

    session = open_session(args.session, args.sessions)
    text = metrics_csv(session)
    if args.csv is None:
        sys.stdout.write(text)
        return 0
    out = Path(args.csv)
    check_writable(out, f"--csv {out}")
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
    add_sessions(export)
    export.set_defaults(func=cmd_export)
    metrics = sub.add_parser("metrics", help="every metric of a session's recordings, as CSV")
    metrics.add_argument("session", help="session file, or a session name in --sessions")
    metrics.add_argument("--csv", help="write the CSV to this file (default: standard output)")
    add_sessions(metrics)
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


def add(sub: argparse._SubParsersAction) -> None:
    """The data sub-commands."""
    report = sub.add_parser("report", help="a session's HTML report, or a child's progress")
    report.add_argument("session", nargs="?", help="session file, or a session name in --sessions")
    report.add_argument("--child", help="a child's progress page over the sessions in --sessions")
    add_sessions(report)
    report.add_argument("--out", help="HTML file (default report.html; progress.html with --child)")
    report.add_argument("--trial", type=int, help="Fig. 9 for this demonstration only (from 1)")
    report.add_argument("--run", type=int, help="Fig. 11 for this run (from 1; default T<N ST=2)")
    report.set_defaults(func=cmd_report)
    _add_export(sub)
    split = sub.add_parser("split", help="cut a session into pieces that each fit in one file")
    split.add_argument("session", help="session file or folder, or a session name in --sessions")
    add_sessions(split)
    split.add_argument("--max-mb", type=float, help="largest piece as one file (default: limit)")
    split.set_defaults(func=cmd_split)
