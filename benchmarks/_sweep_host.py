"""The machine and the process a sweep benchmark ran on, and the compiled kernel's first use.

Logging, CPU seconds of other processes from /proc, the commit measured, the
library versions, and the import and first-call costs of the compiled kernel in
fresh processes.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
import scipy

from benchmarks._procstat import cpu_seconds
from benchmarks._sweep_engine import FIRST_USE_SCRIPT

ROOT = Path(__file__).resolve().parent.parent


def log(msg: str) -> None:
    """Print ``msg`` to stderr with the time of day."""
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def proc_cpu(pid: int) -> float:
    """CPU seconds (user + system) of a process so far, from /proc (Linux); NaN when gone."""
    return cpu_seconds(pid, gone=math.nan)


def git_state() -> str:
    """The commit and whether engine/ has uncommitted changes (the code that was measured)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "engine"], cwd=ROOT, capture_output=True,
            text=True,
        ).stdout.strip()  # fmt: skip
    except OSError:
        return "unknown commit"
    return f"commit {head}" + (" with uncommitted changes in engine/" if dirty else "")


def machine() -> dict[str, str]:
    """Cores, CPU model, OS and the versions of Python, numpy, scipy and numba."""
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(
            (
                ln.split(":", 1)[1].strip()
                for ln in lscpu.splitlines()
                if ln.startswith("Model name")
            ),
            "?",
        )
    except OSError:
        model = "?"
    return {
        "nproc": str(os.cpu_count()),
        "cpu": model,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE", "not set"),
        "os": platform.platform(),
    }


def first_use_costs() -> dict[str, dict[str, list[float]]]:
    """Wall and CPU s of importing the compiled kernel (numba) and of its first call, in
    fresh processes: "compile" with an empty cache, "cached" with that cache written,
    "in_tree" with the default cache (__pycache__ next to the kernel, as an editable
    install has it)."""

    def fresh(env: dict[str, str]) -> dict[str, list[float]]:
        out = subprocess.run(
            [sys.executable, "-c", FIRST_USE_SCRIPT], env=env, cwd=ROOT, capture_output=True,
            text=True, check=True,
        ).stdout  # fmt: skip
        return json.loads(out.strip().splitlines()[-1])

    costs = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)  # numba's first choice of cache place
        costs["compile"] = fresh(env)
        costs["cached"] = fresh(env)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    costs["in_tree"] = fresh(env)
    return costs
