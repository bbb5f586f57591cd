"""The data directory's files private to the service's user (the SQLite file holds the password
hashes: with the default umask it would be 0644, readable by every local user).

Directories are made 0700 and the SQLite database 0600 before SQLite first opens it
(SQLite gives its ``-wal`` and ``-shm`` files the database's mode). Raw recordings are
0400 (``app.recordings.store``). Files and directories that exist already keep their
mode: the service does not change what an administrator set.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from sqlalchemy.engine import make_url

PRIVATE_DIR = 0o700
PRIVATE_FILE = 0o600


def private_dir(path: Path) -> Path:
    """``path`` made (with its missing parents) as 0700; returned as given."""
    path.mkdir(parents=True, exist_ok=True, mode=PRIVATE_DIR)
    return path


def precreate_sqlite(url: str) -> None:
    """Create an SQLite URL's database file empty and 0600 if it does not exist yet (in a
    folder that exists: the data directory is made by ``Settings.make_data_dir``).

    Parameters
    ----------
    url
        A SQLAlchemy URL; anything but a file-backed SQLite URL is left alone.
    """
    parsed = make_url(url)
    database = parsed.database
    if not parsed.drivername.startswith("sqlite") or not database or database == ":memory:":
        return
    if database.startswith("file:"):
        return  # a URI filename: SQLite's own business
    path = Path(database)
    if not path.parent.is_dir():
        return  # SQLite says the database cannot be opened (a URL naming no folder is a mistake)
    with contextlib.suppress(FileExistsError):
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, PRIVATE_FILE))
