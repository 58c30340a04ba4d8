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


def cmd_emulator(args: argparse.Namespace) -> int:
    """The simulated robots behind the UDP protocol, until killed (docs/devices.md)."""
    from app.device.emulator import Faults, main

    for name in ("delay", "jitter", "stall_ms"):
        if getattr(args, name) < 0:
            raise UserError(f"--{name.replace('_', '-')} must be 0 or more milliseconds")
    if not 0.0 <= args.loss < 1.0:
        raise UserError(f"--loss is a fraction of packets from 0 to below 1, got {args.loss}")
    faults = Faults(
        delay=args.delay / 1e3, jitter=args.jitter / 1e3, loss=args.loss,
        stall_at=args.stall_at, stall=args.stall_ms / 1e3, disconnect_at=args.disconnect_at,
        seed=args.seed,
    )  # fmt: skip
    try:
        return main(args.port, args.host, faults, realtime=not args.no_realtime)
    except OSError as e:
        raise UserError(f"cannot listen on udp://{args.host}:{args.port}: {e.strerror}") from None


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
    emu = sub.add_parser("emulator", help="the simulated robots in their own process, over UDP")
    emu.add_argument("--port", type=port_arg, required=True, help="UDP port (0 = any free)")
    emu.add_argument("--host", default="127.0.0.1", help="address (default 127.0.0.1)")
    emu.add_argument("--delay", type=float, default=0.0, help="one-way delay [ms]")
    emu.add_argument("--jitter", type=float, default=0.0, help="+- jitter around it [ms]")
    emu.add_argument("--loss", type=float, default=0.0, help="fraction of packets lost [0-1)")
    emu.add_argument("--stall-at", type=float, help="stall at this many s after activation")
    emu.add_argument("--stall-ms", type=float, default=0.0, help="how long the stall lasts [ms]")
    emu.add_argument("--disconnect-at", type=float, help="go silent this many s after activation")
    emu.add_argument("--seed", type=int, default=0, help="seed of the loss and jitter")
    emu.add_argument(
        "--no-realtime", action="store_true", help="do not ask for real-time scheduling"
    )
    emu.set_defaults(func=cmd_emulator)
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
