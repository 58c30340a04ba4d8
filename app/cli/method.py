"""The method's commands: ``demo``, ``check``, ``learn``, ``scenario``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from app.cli.common import (
    DEFAULT_OUT,
    UserError,
    check_writable,
    out_name,
    scenario_arg,
    seed_arg,
    sink,
)
from app.config import Scenario, format_validation_error
from app.learn.dataset import LearningInputError
from app.metrics_table import format_table, summary_rows
from app.session import replace
from app.storage.folder import MANIFEST, is_folder_session
from app.store import read_session


def cmd_demo(args: argparse.Namespace) -> int:
    """Run the whole pipeline and save the session."""
    from app.pipeline import run_demo

    out = Path(args.out)
    name = out_name(out)
    store = sink(out)
    scenario = scenario_arg(args.scenario)
    check_writable(out, f"--out {out}")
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
        name = out_name(out)
        if name != session.name:  # a store finds a session by its file's name
            session = replace(session, name=name)
    check_writable(out, str(out))
    try:
        learnt = learn_placed(session, args.k)
    except ValidationError as e:
        raise UserError(f"--k {args.k}: {format_validation_error(e)}") from None
    except NothingToLearnError as e:
        hint = "" if session.trials else " (python -m app serve, or python -m app demo)"
        raise UserError(f"{path}: {e}{hint}") from None
    except LearningInputError as e:
        raise UserError(f"{path}: cannot learn from these demonstrations: {e}") from None
    sink(out).save(learnt)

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


def cmd_scenario(_args: argparse.Namespace) -> int:
    """Print the default scenario."""
    print(Scenario().model_dump_json(indent=2))
    return 0


def add(sub: argparse._SubParsersAction) -> None:
    """The method's sub-commands."""
    demo = sub.add_parser("demo", help="run baseline, demonstrations, learning and Table 1 runs")
    demo.add_argument(
        "--out", default=str(DEFAULT_OUT),
        help=f"session folder DIR/NAME, or one file NAME.json (default {DEFAULT_OUT})",
    )  # fmt: skip
    demo.add_argument(
        "--seed", type=seed_arg, default=0, help="seed of the scripted therapist (>= 0)"
    )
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
    scen = sub.add_parser("scenario", help="print the default scenario as JSON")
    scen.set_defaults(func=cmd_scenario)
