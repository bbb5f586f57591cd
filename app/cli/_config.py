"""The settings and database of the service commands, with errors that say what to fix.

``serve``, ``token create``, ``user create`` and ``demo`` read the settings
(``BEARING_SCREEN_*`` environment variables) and open the database they name;
a bad variable or an unusable database is a :class:`ConfigError` (a usage error) whose
message names the variable, printed by :func:`app.cli.main` as one ``error:`` line with
exit status 2.

Imported by the commands' run functions (pydantic, SQLAlchemy and Alembic are
not needed by ``bearing-screen --help``).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from pydantic import ValidationError
from sqlalchemy.exc import ArgumentError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from app.cli._console import UsageError
from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.errors import ServiceError
from app.core.migrate import upgrade
from app.core.settings import Settings

__all__ = [
    "ConfigError",
    "describe_database_error",
    "load_settings",
    "migrated_sessions",
    "service_session",
    "settings_of",
    "upgrade_database",
]


class ConfigError(UsageError):
    """The settings or the database they name cannot be used; the message says how to fix it."""


def load_settings(**overrides: Any) -> Settings:
    """``Settings(**overrides)``, a bad ``BEARING_SCREEN_*`` variable raised as a ConfigError naming it.

    Raises
    ------
    ConfigError
        Every variable that cannot be used, with its value and what is wrong.
    """
    try:
        return Settings(**overrides)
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
    """What went wrong opening or migrating the database, and which setting to change.

    Parameters
    ----------
    exc : BaseException
        What opening or migrating raised.
    url : str
        The database URL (a password in it is not echoed).

    Returns
    -------
    str
    """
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


def settings_of(args: argparse.Namespace) -> Settings:
    """The settings, ``--data-dir`` overriding ``BEARING_SCREEN_DATA_DIR``; the folder created.

    Raises
    ------
    ConfigError
        A bad variable, or a data directory that cannot be created.
    """
    data_dir = getattr(args, "data_dir", None)
    settings = load_settings(data_dir=data_dir) if data_dir else load_settings()
    try:
        settings.make_data_dir()
    except OSError as exc:
        raise ConfigError(
            f"BEARING_SCREEN_DATA_DIR (or --data-dir): cannot create {settings.data_dir} "
            f"({exc.strerror}); give a folder you can write to"
        ) from None
    return settings


def upgrade_database(settings: Settings) -> None:
    """Upgrade the settings' database to the Alembic head.

    Raises
    ------
    ConfigError
        The database cannot be opened or migrated (:func:`describe_database_error`).
    """
    url = settings.resolved_database_url
    try:
        upgrade(url)
    except (ArgumentError, OperationalError, ModuleNotFoundError) as exc:
        raise ConfigError(describe_database_error(exc, url)) from None


def migrated_sessions(settings: Settings) -> sessionmaker[Session]:
    """Sessions on the settings' database, upgraded to the Alembic head first."""
    upgrade_database(settings)
    return make_sessionmaker(make_engine(settings.resolved_database_url))


@contextmanager
def service_session(args: argparse.Namespace) -> Iterator[Session]:
    """A session on the database of the command's settings (``--data-dir`` honoured),
    upgraded to the Alembic head first, committed at the end.

    Raises
    ------
    ConfigError
        The settings or the database cannot be used.
    UsageError
        The service refused what the command asked (a ``ServiceError``), with its detail.
    """
    settings = settings_of(args)
    try:
        with session_scope(migrated_sessions(settings)) as session:
            yield session
    except ServiceError as exc:
        raise UsageError(exc.detail) from None
