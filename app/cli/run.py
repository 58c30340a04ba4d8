"""The long-running commands: ``serve`` (the console) and ``sweep`` (a population)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import (
    UserError,
    add_accounts,
    add_sessions,
    port_arg,
    session_name_arg,
    workers_arg,
)
from app.store import SessionStore


def device_arg(text: str) -> str:
    """``--device``: ``sim`` or ``emulator:HOST:PORT`` (checked now, with what is wrong)."""
    from app.device import DeviceSpecError, device_words

    try:
        device_words(text)
    except DeviceSpecError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text.strip()


def cmd_serve(args: argparse.Namespace) -> int:
    """Start the console and block until Ctrl-C."""
    from app.console.server import check_host, is_loopback, serve  # viser: the console only

    try:
        check_host(args.host)
    except OSError as e:
        raise UserError(str(e)) from None
    remote = None
    if args.remote or args.cert or args.self_signed or not is_loopback(args.host):
        remote = remote_setup(args)
    serve(
        SessionStore(args.sessions, release=True),  # recordings leave memory once saved
        session=args.session,
        host=args.host,
        port=args.port,
        open_browser=not args.no_browser,
        remote=remote,
        device=args.device,
    )
    return 0


def remote_setup(args: argparse.Namespace):
    """What ``serve --remote`` needs, or a UserError saying what is missing."""
    from app.accounts import AccountsError, Role, read_accounts
    from app.console.login import RemoteSetup, tls_context
    from app.console.tls import self_signed

    path = Path(args.accounts)
    try:
        accounts = read_accounts(path)
    except AccountsError as e:
        raise UserError(str(e)) from None
    if not any(a.role is Role.THERAPIST for a in accounts.accounts):
        raise UserError(
            f"a remote console needs a login, and {path} has no therapist account yet: "
            "python -m app users add NAME --role therapist"
        )
    if args.self_signed:
        if args.cert or args.key:
            raise UserError("give either --cert and --key, or --self-signed, not both")
        cert, key = self_signed(path.parent, args.host)
    elif args.cert and args.key:
        cert, key = Path(args.cert), Path(args.key)
    else:
        raise UserError(
            f"--host {args.host} or --remote serves the console to other machines, which is "
            "done over TLS only (never plain http): give --cert FILE --key FILE (a certificate "
            "of this machine's name, e.g. from the clinic's IT), or --self-signed to make one "
            "(docs/therapist-guide.md: opening a session to a colleague or a parent)"
        )
    try:
        tls_context(cert, key)
    except OSError as e:
        raise UserError(str(e)) from None
    return RemoteSetup(accounts=path, cert=cert, key=key)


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
    master = {}
    for name in ("max_force", "max_stiffness"):
        value = getattr(args, name)
        if value is not None:
            if not value > 0.0:  # (NaN too)
                raise UserError(f"--{name.replace('_', '-')} must be a positive number")
            master[name] = value
    try:
        return main(args.port, args.host, faults, realtime=not args.no_realtime, master=master)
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
    serve.add_argument(
        "--device", type=device_arg, default="sim",
        help="the robots: sim (simulated, the default) or emulator:HOST:PORT (docs/devices.md)",
    )  # fmt: skip
    add_sessions(serve)
    remote = serve.add_argument_group(
        "remote sessions", "over TLS, with a login (implied by a --host beyond this machine)"
    )
    remote.add_argument("--remote", action="store_true", help="require TLS and a login")
    remote.add_argument("--cert", help="the TLS certificate (PEM) of this machine's name")
    remote.add_argument("--key", help="the certificate's private key (PEM)")
    remote.add_argument(
        "--self-signed", action="store_true",
        help="make (once) and use a self-signed certificate beside the accounts file",
    )  # fmt: skip
    add_accounts(remote)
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
    emu.add_argument(
        "--max-force", type=float, help="report (and clamp to) a master of at most this force [N]"
    )
    emu.add_argument(
        "--max-stiffness", type=float,
        help="report a master that renders at most this stiffness [N/m]",
    )  # fmt: skip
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
