"""A large batch in one process, advanced as one block of scenarios or in blocks.

Run from the repository root::

    .venv/bin/python benchmarks/bench_block.py            # full run, writes docs/PERFORMANCE.md
    .venv/bin/python benchmarks/bench_block.py --quick    # smoke run, prints only

``engine.dynamics.simulate`` advances a part of more than ``BLOCK_SCENARIOS`` scenarios in
blocks of at most that many, one after the other, each block measured (its rms) as soon as
it is done, so only one block's record is held at a time. This runs the same sweep (full:
4000 speeds at the default model, settle and record included, the compiled kernel, one
process) with the blocks and with the whole batch as one block (``block_scenarios``
set to the batch's size), in alternating rounds, and gives the wall time and the peak of
memory numpy allocated (``tracemalloc``, which counts numpy's arrays), and checks the two
give the same rms to the last bit.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from benchmarks._sweep_host import git_state, log  # noqa: E402
from benchmarks.perfdoc import bench_arguments, command_of, machine, replace_section  # noqa: E402
from engine.design import BearingDesign  # noqa: E402
from engine.dynamics import (  # noqa: E402
    BLOCK_SCENARIOS,
    DEFAULT_PARAMS,
    ModelParams,
    SimulationResult,
    simulate,
    warm_up_compiled_kernel,
)

SECTION = "bench_block"
WAYS = ("blocks", "one block")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line (``benchmarks.perfdoc.bench_arguments``)."""
    return bench_arguments(
        __doc__.split("\n\n")[0], "1200 scenarios, short run, 1 round"
    ).parse_args(argv)


def timed(
    way: str, speeds: np.ndarray, params: ModelParams
) -> tuple[float, float, SimulationResult]:
    """(wall seconds, peak MB numpy allocated, result) of the sweep run ``way``."""
    block = BLOCK_SCENARIOS if way == "blocks" else speeds.size
    try:
        tracemalloc.start()
        started = time.perf_counter()
        result = simulate(BearingDesign(), params, speeds, kernel="compiled", block_scenarios=block)
        seconds = time.perf_counter() - started
        peak_mb = tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()
    return seconds, peak_mb, result


def section(
    label: str, times: dict[str, list[tuple[float, float]]], equal: bool, command: str
) -> str:
    """The Markdown section of docs/PERFORMANCE.md."""
    smoke = (
        ["", "A smoke run (`--quick`): not the figures of record."] if "--quick" in command else []
    )
    lines = [
        "## A large batch in blocks of scenarios (`benchmarks/bench_block.py`)",
        *smoke,
        "",
        f"Command: `{command}` ({git_state()}; {machine()}).",
        "",
        f"Workload: {label}; `engine.dynamics.simulate` in one process, compiled kernel. "
        f"Blocks: of at most `BLOCK_SCENARIOS` = {BLOCK_SCENARIOS} scenarios, each measured "
        "when done; one block: the whole batch at once (as before blocks). Peak: the most "
        "memory numpy held at once (`tracemalloc`). Rounds alternate.",
        "",
        "| way | wall per round [s] | best [s] | peak memory [MB] |",
        "|---|---|---|---|",
    ]
    best = {w: min(t for t, _ in times[w]) for w in WAYS}
    peak = {w: max(m for _, m in times[w]) for w in WAYS}
    for way in WAYS:
        walls = ", ".join(f"{t:.1f}" for t, _ in times[way])
        lines.append(f"| {way} | {walls} | {best[way]:.1f} | {peak[way]:.0f} |")
    lines += [
        "",
        f"Blocks against one block: {best['one block'] / best['blocks']:.2f}x the speed "
        f"(best rounds), {peak['one block'] / peak['blocks']:.1f}x less memory at the peak. "
        f"rms and halves equal to the last bit: {equal}.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Time both ways in alternating rounds; print the section, write it unless --quick."""
    args = parse_args(argv)
    n_scenarios = 1200 if args.quick else 4000
    params = replace(DEFAULT_PARAMS, settle=0.05, record=0.05) if args.quick else DEFAULT_PARAMS
    n_rounds = args.rounds or (1 if args.quick else 2)
    write = args.write if args.write is not None else not args.quick
    warm_up_compiled_kernel()
    speeds = np.linspace(2000.0, 6000.0, n_scenarios)
    label = (
        f"{n_scenarios} speeds (2000-6000 rpm) at the default model (fs_sim "
        f"{params.fs_sim:g} Hz, settle {params.settle:g} s, record {params.record:g} s)"
    )
    log(f"workload: {label}; load {os.getloadavg()[0]:.1f}")
    times: dict[str, list[tuple[float, float]]] = {w: [] for w in WAYS}
    results: dict[str, SimulationResult] = {}
    for i in range(n_rounds):
        for way in WAYS:
            seconds, peak_mb, results[way] = timed(way, speeds, params)
            times[way].append((seconds, peak_mb))
            log(f"round {i + 1} {way}: {seconds:.1f} s, peak {peak_mb:.0f} MB")
    a, b = results["blocks"], results["one block"]
    equal = bool(np.array_equal(a.rms, b.rms) and np.array_equal(a.rms_halves, b.rms_halves))
    command = command_of("bench_block.py", args)
    text = section(label, times, equal, command)
    print(text)
    if write:
        replace_section(SECTION, text)
        log("wrote docs/PERFORMANCE.md")
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
