"""The upload benchmark's baseline server: a Starlette app that only reads the body.

Run as ``python benchmarks/_upload_bare.py PORT`` (bench_upload.py starts it): the
same ``uvicorn.run(app, host, port, log_level="warning")`` call as
``bearing-screen serve``, one process, and nothing of the service imported.
"""

from __future__ import annotations

import sys

import uvicorn
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.routing import Route


async def sink(request: Request) -> JSONResponse:
    """Read the whole body (``request.stream()``) and answer 201 with its length."""
    n = 0
    async for chunk in request.stream():
        n += len(chunk)
    return JSONResponse({"bytes": n}, status_code=201)


def bare_app() -> Starlette:
    """A Starlette app with one route, POST /upload: the web stack's own limit."""
    return Starlette(routes=[Route("/upload", sink, methods=["POST"])])


if __name__ == "__main__":
    uvicorn.run(bare_app(), host="127.0.0.1", port=int(sys.argv[1]), log_level="warning")
