"""`bearing-screen user create`: a browser user who logs in at /login.

It calls the same function as ``POST /api/v1/users`` (``app.auth.service.create_user``),
on the database the settings name (:mod:`app.cli._config` turns a bad one into an
``error:`` line naming it).
"""

from __future__ import annotations

import argparse

from app.auth.roles import USER_ROLES
from app.cli._console import SubParsers, read_new_password, subcommands_or_help


def add_parser(sub: SubParsers) -> None:
    """Register `user create`."""
    user = subcommands_or_help(
        sub.add_parser("user", help="browser users", description="Browser users."), "user_command"
    )
    create = user.add_parser("create", help="create a user who logs in at /login")
    create.add_argument("--name", required=True, help="the login name")
    create.add_argument(
        "--role", required=True, choices=USER_ROLES, help="what the user may do (README: roles)"
    )
    create.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from the first line of stdin (else typed twice at a terminal)",
    )
    create.add_argument("--data-dir", help="overrides BEARING_SCREEN_DATA_DIR")
    create.set_defaults(func=user_create_command)


def user_create_command(args: argparse.Namespace) -> int:
    """Create a browser user; the password comes from stdin or an interactive prompt."""
    # lazy: SQLAlchemy/pydantic (the ORM, the settings)
    from app.auth.service import CLI, create_user
    from app.cli._config import service_session

    password = read_new_password(args.password_stdin)
    with service_session(args) as session:
        create_user(session, name=args.name, role=args.role, password=password, actor=CLI.actor)
    print(f"user {args.name!r} ({args.role}) created; log in at /login")
    return 0
