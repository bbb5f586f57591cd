"""`bearing-screen token create`: an API token, printed once (only its hash is stored).

It calls the same function as ``POST /api/v1/tokens`` (``app.auth.service.create_token``),
on the database the settings name (:mod:`app.cli._config` turns a bad one into an
``error:`` line naming it).
"""

from __future__ import annotations

import argparse

from app.auth.roles import USER_ROLES
from app.cli._console import SubParsers, subcommands_or_help


def add_parser(sub: SubParsers) -> None:
    """Register `token create`."""
    token = subcommands_or_help(
        sub.add_parser("token", help="API tokens", description="API tokens."), "token_command"
    )
    create = token.add_parser(
        "create",
        help="create a bearer token; prints it alone on the last line, once",
        description="Create an API token. Only its hash is stored: copy it now.",
    )
    create.add_argument(
        "--role", required=True, choices=USER_ROLES, help="what the token may do (README: roles)"
    )
    create.add_argument("--name", required=True, help="who or what uses it, e.g. rig-07")
    create.add_argument("--data-dir", help="overrides BEARING_SCREEN_DATA_DIR")
    create.set_defaults(func=token_create_command)


def token_create_command(args: argparse.Namespace) -> int:
    """Create a token; the token is the last line of stdout, printed this once."""
    # lazy: SQLAlchemy/pydantic (the ORM, the settings)
    from app.auth.service import CLI, create_token
    from app.cli._config import service_session

    with service_session(args) as session:
        row, plaintext = create_token(session, role=args.role, name=args.name, actor=CLI.actor)
        token_id = row.id
    print(
        f"token {token_id} for {args.name!r}, role {args.role}; only its hash is stored, copy it now:"
    )
    print(plaintext)
    return 0
