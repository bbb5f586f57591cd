"""Wall time of `bearing-screen --help`: the CLI's first impression (target: under 0.3 s).

Run from the repository root on a quiet machine::

    .venv/bin/python benchmarks/bench_cli_help.py            # 20 runs, writes docs/PERFORMANCE.md
    .venv/bin/python benchmarks/bench_cli_help.py --quick    # 3 runs, prints only

Each run starts the console script in a fresh process (``bearing-screen --help``, from
the venv of this Python, output discarded) and takes its wall time: interpreter start,
the imports of ``app.cli`` (the parser: every heavy import is inside a command) and the
help text. One warm-up run first (the file cache); the best and the median are reported.
Exit status 1 when the median is 0.3 s or more.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.perfdoc import machine, replace_section  # noqa: E402

TARGET_S = 0.3


def script() -> list[str]:
    """The console script beside this Python (the venv's), else ``python -m app.cli``."""
    found = Path(sys.executable).with_name("bearing-screen")
    return [str(found)] if found.exists() else [sys.executable, "-m", "app.cli"]


def help_times(runs: int) -> list[float]:
    """Wall times [s] of ``runs`` starts of ``bearing-screen --help``, after one warm-up."""
    cmd = [*script(), "--help"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    times = []
    for i in range(runs + 1):
        start = time.perf_counter()
        subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
        if i:  # the first run warms the file cache
            times.append(time.perf_counter() - start)
    return times


def section(times: list[float]) -> str:
    """The docs/PERFORMANCE.md section: the command, the figures, the machine."""
    best, median = min(times), statistics.median(times)
    verdict = "under" if median < TARGET_S else "NOT under"
    return (
        "## CLI start-up: `bearing-screen --help` (benchmarks/bench_cli_help.py)\n\n"
        "`.venv/bin/python benchmarks/bench_cli_help.py` starts `bearing-screen --help` in a "
        f"fresh process {len(times)} times (one warm-up before): median **{median:.3f} s**, "
        f"best {best:.3f} s wall time, {verdict} the {TARGET_S} s target. The parser imports "
        "no numpy, scipy, SQLAlchemy or engine (each command imports its own, "
        "tests/cli/test_parser.py checks it).\n\n"
        f"Machine: {machine()}; {dt.date.today().isoformat()}.\n"
    )


def main(argv: list[str] | None = None) -> int:
    """Run, print the section and (unless --quick) write it; 1 when the median is too slow."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 runs; print only")
    ap.add_argument("--runs", type=int, default=None, help="timed runs (default 20, quick 3)")
    args = ap.parse_args(argv)
    times = help_times(args.runs or (3 if args.quick else 20))
    text = section(times)
    print(text)
    if not args.quick:
        replace_section("bench_cli_help", text)
    return 0 if statistics.median(times) < TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
