"""Several processes migrating one empty database at once: one migrates, all succeed.

On the run's database (SQLite here, PostgreSQL in ``pytest --postgres``): the upgrade
runs under ``app.core.migrate``'s lock (PostgreSQL's advisory lock, a file lock beside
the SQLite file). Without it, PostgreSQL failed 1 in 3 tries with
``UniqueViolation pg_type_typname_nsp_index``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text

from app.core.db import make_engine
from app.core.migrate import alembic_config
from app.core.models import Base
from tests.pg import database_url_for
from tests.servers import ROOT, server_env

PROCESSES = 4
CHILD = """
import sys, time
from app.core.migrate import upgrade
start_at, url = float(sys.argv[1]), sys.argv[2]
time.sleep(max(0.0, start_at - time.time()))
upgrade(url)
"""


def test_processes_migrating_an_empty_database_at_once_all_succeed(tmp_path: Path) -> None:
    url = database_url_for(tmp_path)
    start_at = time.time() + 3.0  # after every interpreter has imported the app
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", CHILD, str(start_at), url],
            cwd=ROOT,
            env=server_env(tmp_path),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for _ in range(PROCESSES)
    ]
    outputs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0] * PROCESSES, outputs
    head = ScriptDirectory.from_config(alembic_config(url)).get_current_head()
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            versions = conn.execute(text("SELECT version_num FROM alembic_version")).all()
            tables = set(inspect(conn).get_table_names())
    finally:
        engine.dispose()
    assert versions == [(head,)]
    assert set(Base.metadata.tables) <= tables
