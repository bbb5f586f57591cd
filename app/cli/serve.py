"""`bearing-screen serve`: migrate the database, then serve the web app and REST API.

On the database the settings name (``BEARING_SCREEN_DATABASE_URL`` / ``_DATA_DIR``;
:mod:`app.cli._config` turns a bad one into an ``error:`` line naming it).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fastapi import FastAPI

from app.cli._console import SubParsers, UsageError, port_in_use

WORKER_HEALTHCHECK_S = 60
"""How long ``serve --workers N``'s supervisor waits for a web process to answer its ping."""


def add_parser(sub: SubParsers) -> None:
    """Register `serve`."""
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
        "--log-level",
        default="info",
        choices=["critical", "error", "warning", "info", "debug"],
        help="uvicorn's log level (default info)",
    )
    serve.add_argument(
        "--workers",
        type=int,
        default=1,
        help="web processes (uvicorn workers) on the port, default 1; each runs its own job "
        "dispatcher and job worker pool (BEARING_SCREEN_WORKERS processes, or the Dask cluster), "
        "claiming jobs through the database (docs/DEPLOY.md)",
    )
    serve.set_defaults(func=serve_command)


def serve_command(args: argparse.Namespace) -> int:
    """Migrate, check the Dask scheduler if one is set, then run uvicorn.

    One web process runs the app here; ``--workers N`` has uvicorn start N processes,
    each building the app with :func:`served_app` (the database is migrated once, here).
    """
    busy = port_in_use(args.host, args.port)  # before the imports and the migration
    if busy:
        raise UsageError(busy)
    # lazy: uvicorn (only serve and demo run a server)
    import uvicorn

    # lazy: SQLAlchemy/pydantic (the app, its settings); distributed only with a cluster
    from app.cli._config import settings_of, upgrade_database
    from app.core.limits import uvicorn_options
    from app.core.logs import logging_config
    from app.core.metrics import MULTIPROC_ENV, multiprocess_dir_for
    from app.jobs.cluster import ClusterError, check_scheduler
    from app.main import create_app

    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    settings = settings_of(args)
    upgrade_database(settings)
    if settings.executor:
        try:
            check_scheduler(settings.executor, settings.executor_timeout_s)
        except ClusterError as exc:
            raise UsageError(str(exc)) from None
    where = f"bearing-screen: data in {settings.resolved_data_dir}"
    if settings.log_format == "json":  # every line of the log one JSON object, this one too
        where = json.dumps({"logger": "bearing_screen", "event": where, "pid": os.getpid()})
        # Nor the resource tracker's (a process of its own) note at exit about the killed
        # pool workers' semaphores, which it then frees: a plain-text line in the JSON.
        os.environ["PYTHONWARNINGS"] = ",".join(
            filter(None, [os.environ.get("PYTHONWARNINGS"), "ignore:resource_tracker:UserWarning"])
        )
    print(where, file=sys.stderr)
    served = dict(
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        # One event per request from app.core.logs (request id, caller) instead of uvicorn's.
        log_config=logging_config(settings.log_format, args.log_level),
        access_log=False,
        # head size limit, keep-alive, connection cap; on SIGTERM uvicorn stops accepting
        # and gives the requests in flight timeout_graceful_shutdown, then the lifespan
        # hands the running jobs back (app.main) and the process exits.
        **uvicorn_options(settings),
    )
    if args.workers == 1:
        uvicorn.run(create_app(settings, migrate=False), **served)
    else:  # each process reads its settings from the same BEARING_SCREEN_* environment
        if args.data_dir:
            os.environ["BEARING_SCREEN_DATA_DIR"] = args.data_dir  # inherited by the processes
        if not os.environ.get(MULTIPROC_ENV):  # every process's counts, summed by a scrape
            folder = multiprocess_dir_for(settings.resolved_data_dir)
            os.environ[MULTIPROC_ENV] = str(folder)
        uvicorn.run(
            "app.cli.serve:served_app",
            factory=True,
            workers=args.workers,
            # A process starting up (imports, the pools, the Dask client) on a busy machine
            # can miss uvicorn's 5 s health check and be killed in a loop: wait longer.
            timeout_worker_healthcheck=WORKER_HEALTHCHECK_S,
            **served,
        )
    return 0


def served_app() -> FastAPI:
    """The app of one of ``serve --workers N``'s processes (the database already migrated)."""
    # lazy: the app (this module is imported by bearing-screen --help)
    from app.main import create_app

    return create_app(migrate=False)
