"""Upgrade a database to the Alembic head (``bearing-screen serve`` does it first)."""

from __future__ import annotations

from alembic import command
from alembic.config import Config

from app.core.resources import migrations_dir


def alembic_config(url: str) -> Config:
    """An Alembic config for ``url`` with the service's migration scripts.

    Built in code, so an installed wheel needs no ``alembic.ini`` (the repository's
    ``alembic.ini`` is for the ``alembic`` command in a checkout).
    """
    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    config.set_main_option("path_separator", "os")
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def upgrade(url: str) -> None:
    """Create or upgrade every table at ``url`` to the head revision."""
    command.upgrade(alembic_config(url), "head")
