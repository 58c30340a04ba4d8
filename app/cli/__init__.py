"""Command line: ``python -m app serve | demo | check | learn | scenario | export | report |
metrics | split | sweep | emulator``.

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
- ``serve --remote [--cert FILE --key FILE | --self-signed] [--accounts FILE]``: the console
  for other machines, over TLS and behind a login (implied by a ``--host`` beyond this machine).
- ``users add NAME --role therapist|observer [--password-stdin] | list | remove NAME
  [--accounts FILE]``: the accounts of remote sessions.
- ``sweep SPEC.json --out DIR [--workers N] [--backend loky|dask] [--scheduler ADDRESS]
  [--resume]``: the method on a population of scenarios (docs/sweeps.md).
- ``emulator --port P [--delay MS --jitter MS --loss F --stall-at S --stall-ms MS
  --disconnect-at S --seed N --no-realtime --max-force N --max-stiffness N/M]``: the simulated
  robots in their own process behind the UDP protocol (docs/devices.md), until killed; the last
  two make it a smaller master.

User errors end with a one-paragraph message and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys

from pydantic import ValidationError

from app.cli import data, method, run, users
from app.cli.common import UserError
from app.config import format_validation_error
from app.learn.dataset import LearningInputError
from app.store import SessionFileError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m app``."""
    parser = argparse.ArgumentParser(
        prog="python -m app",
        description="Robot-assisted play learnt from a therapist's demonstration.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for commands in (run, method, data, users):
        commands.add(sub)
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
