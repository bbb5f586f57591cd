"""`bearing-screen serve | token create | user create`: the service's commands.

They call the same functions as the REST routes (``app.auth.service``), on the
database the settings name (``BEARING_SCREEN_DATABASE_URL`` / ``_DATA_DIR``).
"""

from __future__ import annotations

import argparse
import getpass
import os
import sys

from app.core.models import ROLES


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register `serve`, `token create` and `user create`."""
    serve = sub.add_parser(
        "serve",
        help="migrate the database, then serve the web app and REST API",
        description="Upgrade the database to the Alembic head, then serve with uvicorn. "
        "Configured by BEARING_SCREEN_* environment variables (see README).",
    )
    serve.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)"
    )
    serve.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    serve.add_argument("--data-dir", help="overrides BEARING_SCREEN_DATA_DIR")
    serve.add_argument(
        "--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"]
    )
    serve.set_defaults(func=serve_command)

    token = sub.add_parser("token", help="API tokens").add_subparsers(
        dest="token_command", required=True
    )
    create = token.add_parser(
        "create",
        help="create a bearer token; prints it alone on the last line, once",
        description="Create an API token. Only its hash is stored: copy it now.",
    )
    create.add_argument("--role", required=True, choices=ROLES)
    create.add_argument("--name", required=True, help="who or what uses it, e.g. rig-07")
    create.add_argument("--data-dir", help="overrides BEARING_SCREEN_DATA_DIR")
    create.set_defaults(func=token_create_command)

    user = sub.add_parser("user", help="browser users").add_subparsers(
        dest="user_command", required=True
    )
    ucreate = user.add_parser("create", help="create a user who logs in at /login")
    ucreate.add_argument("--name", required=True)
    ucreate.add_argument("--role", required=True, choices=ROLES)
    ucreate.add_argument(
        "--password-stdin", action="store_true", help="read the password from stdin"
    )
    ucreate.add_argument("--data-dir", help="overrides BEARING_SCREEN_DATA_DIR")
    ucreate.set_defaults(func=user_create_command)


class ConfigError(Exception):
    """The settings or the database they name cannot be used; the message says how to fix it."""


def load_settings(**overrides: object):  # type: ignore[no-untyped-def]
    """``Settings(**overrides)``, a bad ``BEARING_SCREEN_*`` variable raised as a ConfigError naming it."""
    from pydantic import ValidationError

    from app.core.settings import Settings

    try:
        return Settings(**overrides)  # type: ignore[arg-type]
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            field = ".".join(str(part) for part in err.get("loc", ())) or "settings"
            var = f"BEARING_SCREEN_{field.upper()}"
            value = os.environ.get(var)
            got = f" (it is {value!r})" if value is not None else ""
            problems.append(f"{var}: {err.get('msg', 'invalid')}{got}")
        raise ConfigError(
            "; ".join(problems) + ". Fix or unset the environment variable (README: Service)"
        ) from None


def describe_database_error(exc: BaseException, url: str) -> str:
    """What went wrong opening or migrating the database, and which setting to change."""
    from sqlalchemy.exc import ArgumentError, OperationalError

    shown = url.split("@")[-1] if "@" in url else url  # never echo a password
    if isinstance(exc, ArgumentError):
        return (
            f"BEARING_SCREEN_DATABASE_URL: {shown!r} is not a database URL this install can use "
            f"({exc}); give sqlite:///path/to/file.sqlite3 or postgresql+psycopg://..., or leave "
            "it empty for SQLite in the data directory"
        )
    if isinstance(exc, ModuleNotFoundError):
        return (
            f"BEARING_SCREEN_DATABASE_URL: {shown!r} needs the Python package {exc.name!r}, "
            f"which is not installed; install it (pip install {exc.name}) or use SQLite"
        )
    if isinstance(exc, OperationalError):
        return (
            f"cannot open the database {shown!r} ({exc.orig}); check BEARING_SCREEN_DATABASE_URL "
            "(or BEARING_SCREEN_DATA_DIR for the default SQLite file): the folder must exist and "
            "be writable, the server must answer"
        )
    return f"cannot open the database {shown!r}: {exc}"


def _database_errors() -> tuple[type[BaseException], ...]:
    from sqlalchemy.exc import ArgumentError, OperationalError

    return (ArgumentError, OperationalError, ModuleNotFoundError)


def _settings(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    if getattr(args, "data_dir", None):
        os.environ["BEARING_SCREEN_DATA_DIR"] = args.data_dir
    settings = load_settings()
    try:
        settings.resolved_data_dir  # noqa: B018 -- creates the folder
    except OSError as exc:
        raise ConfigError(
            f"BEARING_SCREEN_DATA_DIR (or --data-dir): cannot create {settings.data_dir} "
            f"({exc.strerror}); give a folder you can write to"
        ) from None
    return settings


def _factory(settings):  # type: ignore[no-untyped-def]
    from app.core.db import make_engine, make_sessionmaker

    _upgrade(settings)
    return make_sessionmaker(make_engine(settings.resolved_database_url))


def _upgrade(settings) -> None:  # type: ignore[no-untyped-def]
    from app.core.migrate import upgrade

    url = settings.resolved_database_url
    try:
        upgrade(url)
    except _database_errors() as exc:
        raise ConfigError(describe_database_error(exc, url)) from None


def serve_command(args: argparse.Namespace) -> int:
    """Migrate, then run uvicorn in this process (one process: the dispatcher lives here)."""
    import uvicorn

    from app.main import create_app

    try:
        settings = _settings(args)
        _upgrade(settings)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"bearing-screen: data in {settings.resolved_data_dir}", file=sys.stderr)
    uvicorn.run(
        create_app(settings, migrate=False),
        host=args.host,
        port=args.port,
        log_level=args.log_level,
    )
    return 0


def token_create_command(args: argparse.Namespace) -> int:
    """Create a token; the token is the last line of stdout, printed this once."""
    from app.auth.service import CLI, create_token
    from app.core.db import session_scope
    from app.core.errors import ServiceError

    try:
        settings = _settings(args)
        with session_scope(_factory(settings)) as session:
            row, plaintext = create_token(session, role=args.role, name=args.name, actor=CLI.actor)
            token_id = row.id
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ServiceError as exc:
        print(f"error: {exc.detail}", file=sys.stderr)
        return 2
    print(
        f"token {token_id} for {args.name!r}, role {args.role}; only its hash is stored, copy it now:"
    )
    print(plaintext)
    return 0


def user_create_command(args: argparse.Namespace) -> int:
    """Create a browser user; the password comes from stdin or an interactive prompt."""
    from app.auth.service import CLI, create_user
    from app.core.db import session_scope
    from app.core.errors import ServiceError

    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\r\n")
    else:
        password = getpass.getpass("password: ")
        if password != getpass.getpass("again: "):
            print("error: the passwords differ", file=sys.stderr)
            return 2
    try:
        settings = _settings(args)
        with session_scope(_factory(settings)) as session:
            create_user(session, name=args.name, role=args.role, password=password, actor=CLI.actor)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ServiceError as exc:
        print(f"error: {exc.detail}", file=sys.stderr)
        return 2
    print(f"user {args.name!r} ({args.role}) created; log in at /login")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run these commands alone (``python -m app.cli.service``), without the other CLI modules."""
    parser = argparse.ArgumentParser(prog="bearing-screen")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
