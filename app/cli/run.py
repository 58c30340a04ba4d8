"""The long-running commands: ``serve`` (the console) and ``sweep`` (a population)."""

from __future__ import annotations

import argparse

from app.cli.common import UserError, add_sessions, port_arg, session_name_arg, workers_arg
from app.store import SessionStore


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


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run a population sweep (docs/sweeps.md)."""
    from app.sweep.run import SweepInputError, sweep_command

    try:
        return sweep_command(
            args.spec, args.out, workers=args.workers, backend=args.backend,
            scheduler=args.scheduler, resume=args.resume, engine=args.engine,
        )  # fmt: skip
    except SweepInputError as e:
        raise UserError(str(e)) from None


def add(sub: argparse._SubParsersAction) -> None:
    """The long-running sub-commands."""
    serve = sub.add_parser("serve", help="start the therapist's console (viser, in the browser)")
    serve.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine)"
    )
    serve.add_argument(
        "--port", type=port_arg, default=8080, help="port (default 8080; 0 = any free)"
    )
    serve.add_argument("--no-browser", action="store_true", help="do not open a browser")
    serve.add_argument("--session", type=session_name_arg, help="session to open or create by name")
    add_sessions(serve)
    serve.set_defaults(func=cmd_serve)
    from app.sweep.engine import Backend

    sweep = sub.add_parser("sweep", help="run the method on a population of scenarios")
    sweep.add_argument("spec", help="sweep spec JSON file (docs/sweeps.md)")
    sweep.add_argument("--out", required=True, help="output folder (runs.csv, plots, ...)")
    sweep.add_argument(
        "--workers", type=workers_arg, default=1, help="worker processes (default 1)"
    )
    sweep.add_argument("--backend", type=Backend, choices=list(Backend), default=Backend.LOKY)
    sweep.add_argument("--scheduler", help="address of a Dask scheduler (with --backend dask)")
    sweep.add_argument("--resume", action="store_true", help="skip the cases already in --out")
    from app.sim.batch import Engine

    sweep.add_argument(
        "--engine", type=Engine, choices=list(Engine), default=Engine.BATCH,
        help="simulator of the assisted runs: batch (default; the reference World for what it "
        "does not step) or reference",
    )  # fmt: skip
    sweep.set_defaults(func=cmd_sweep)
