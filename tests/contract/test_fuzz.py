"""schemathesis against a live server on the demo database: every check, a fixed seed,
about two minutes, no failure. The rules a schema cannot state are named, one line each
with its reason, in tests/contract/schemathesis.toml (``make fuzz`` runs it longer)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.contract.helpers import require
from tests.servers import ROOT, cli, start_server, stop_server, token_header

CONFIG = Path(__file__).with_name("schemathesis.toml")
SECONDS = int(os.environ.get("FUZZ_SECONDS", "60"))
"""The fuzzer's budget: 60 s in ``make test`` (kept short for the suite's time); ``make fuzz``
sets ``FUZZ_SECONDS`` (600) for the long run (not a ``BEARING_SCREEN_`` variable:
tests/conftest.py clears those)."""


@pytest.mark.slow
def test_schemathesis_finds_no_failure_on_the_demo_database(tmp_path: Path) -> None:
    require("schemathesis", "schemathesis is not installed (pip install -e '.[test]')")
    schemathesis = Path(sys.executable).parent / "schemathesis"
    data = tmp_path / "data"
    demo = cli(data, "demo", "--no-serve", "--data-dir", str(data), timeout_s=300)
    assert demo.returncode == 0, demo.stderr
    auth = token_header(data, "admin", "fuzzer")["Authorization"]
    server = start_server(data)
    try:
        run = subprocess.run(
            [
                str(schemathesis),
                "--config-file",
                str(CONFIG),
                "run",
                f"{server.url}/openapi.json",
                "--header",
                f"Authorization: {auth}",
                "--max-time",
                str(SECONDS),
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=SECONDS + 240,
        )
    finally:
        stop_server(server)
    report = run.stdout + run.stderr
    artifacts = os.environ.get("BEARING_SCREEN_ARTIFACTS")
    if artifacts:
        Path(artifacts, "schemathesis.txt").write_text(report)
    assert run.returncode == 0, report[-20_000:]
    assert "No issues found" in report or " passed" in report, report[-5_000:]
