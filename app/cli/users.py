"""``python -m app users add NAME --role therapist|observer | list | remove NAME``: the accounts
of remote sessions (app/accounts.py)."""

from __future__ import annotations

import argparse
import getpass
import sys
from pathlib import Path

from app.cli.common import UserError, add_accounts


def _password(args: argparse.Namespace) -> str:
    """The new account's password: one line of the standard input (``--password-stdin``), or
    typed twice without echo."""
    if args.password_stdin:
        return sys.stdin.readline().rstrip("\r\n")
    first = getpass.getpass(f"password for {args.name}: ")
    if getpass.getpass("the same again: ") != first:
        raise UserError("the two passwords differ: nothing was changed")
    return first


def cmd_users(args: argparse.Namespace) -> int:
    """Add, list or remove an account."""
    from app.accounts import AccountsError, Role, add_account, read_accounts, remove_account

    path = Path(args.accounts)
    try:
        if args.action == "add":
            account = add_account(path, args.name, Role(args.role), _password(args))
            print(f"added {account.name} ({account.role}) to {path}")
        elif args.action == "remove":
            account = remove_account(path, args.name)
            print(f"removed {account.name} ({account.role}) from {path}; a console that runs "
                  "disconnects its pages within seconds")  # fmt: skip
        else:
            accounts = read_accounts(path).accounts
            if not accounts:
                print(f"no accounts in {path} (python -m app users add NAME --role therapist)")
            for a in accounts:
                print(f"{a.name}\t{a.role}\tcreated {a.created}")
    except AccountsError as e:
        raise UserError(str(e)) from None
    return 0


def add(sub: argparse._SubParsersAction) -> None:
    """The ``users`` sub-command."""
    from app.accounts import Role

    users = sub.add_parser("users", help="accounts of remote sessions (serve --remote)")
    actions = users.add_subparsers(dest="action", required=True)
    adding = actions.add_parser("add", help="add an account (asks for its password)")
    adding.add_argument("name")
    adding.add_argument("--role", required=True, choices=[r.value for r in Role],
                        help="therapist: every control; observer: sees, E-stop only")  # fmt: skip
    adding.add_argument("--password-stdin", action="store_true",
                        help="read the password from the standard input (one line)")  # fmt: skip
    removing = actions.add_parser("remove", help="remove an account")
    removing.add_argument("name")
    actions.add_parser("list", help="list the accounts (names and roles)")
    for parser in actions.choices.values():
        add_accounts(parser)
    users.set_defaults(func=cmd_users)
