"""A large speed grid on a Dask LocalCluster of 2 single-thread workers against one process.

Run from the repository root::

    .venv/bin/python benchmarks/bench_cluster.py            # full run, writes docs/PERFORMANCE.md
    .venv/bin/python benchmarks/bench_cluster.py --quick    # smoke run, prints only

In one run, side by side, on the same grid (full: 4000 speeds, 2000-5999 rpm in steps
of 1 rpm, x factors 1 and 1.5, the default model; quick: 200 speeds, a short settle and
record):

1. one process: ``engine.sweep.sweep`` here, the compiled kernel, no executor;
2. cluster: the same call with ``executor`` a ``app.jobs.cluster.ClusterExecutor`` on a
   ``distributed.LocalCluster(n_workers=2, threads_per_worker=1)`` on 127.0.0.1 and
   ``n_parts=2`` (the cluster's threads), the path a simulate job takes on a cluster.
   This process keeps the batch's static equilibrium; each task settles, records and
   takes the rms of its part on its worker and sends back only the rms.

The cluster is started and its workers warmed (the warm-up plugin) before timing; the
rounds alternate (one process, cluster, one process, ...) because the machine may be
shared, and the section gives every round, the best and the load average. The two
results are checked equal to the last bit.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from app.jobs.cluster import connect  # noqa: E402
from benchmarks._sweep_host import git_state, log  # noqa: E402
from benchmarks.perfdoc import bench_arguments, command_of, machine, replace_section  # noqa: E402
from engine.design import BearingDesign  # noqa: E402
from engine.dynamics import DEFAULT_PARAMS, ModelParams, warm_up_compiled_kernel  # noqa: E402
from engine.sweep import SweepResult, sweep  # noqa: E402

SECTION = "bench_cluster"
FACTORS = (1.0, 1.5)
FULL_SPEEDS = (2000.0, 6000.0, 1.0)  # start, stop (excluded), step [rpm]: 4000 speeds
QUICK_SPEEDS = (3000.0, 4000.0, 5.0)  # 200 speeds
QUICK_PARAMS = replace(DEFAULT_PARAMS, settle=0.05, record=0.02)


@dataclass(frozen=True)
class Workload:
    """The grid and the model of a run."""

    speeds_rpm: np.ndarray
    factors: tuple[float, ...]
    params: ModelParams
    label: str


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line (``benchmarks.perfdoc.bench_arguments``)."""
    return bench_arguments(
        __doc__.split("\n\n")[0], "200 speeds, short records, 1 round"
    ).parse_args(argv)


def workload(quick: bool) -> Workload:
    """The grid: 4000 speeds x 2 factors at the default model, or the quick one."""
    start, stop, step = QUICK_SPEEDS if quick else FULL_SPEEDS
    speeds = np.arange(start, stop, step)
    params = QUICK_PARAMS if quick else DEFAULT_PARAMS
    label = (
        f"{speeds.size} speeds ({start:g}-{speeds[-1]:g} rpm, step {step:g}) x factors "
        f"{', '.join(f'{f:g}' for f in FACTORS)} = {speeds.size * len(FACTORS)} scenarios, "
        f"fs_sim {params.fs_sim:g} Hz, settle {params.settle:g} s, record {params.record:g} s"
    )
    return Workload(speeds, FACTORS, params, label)


def timed_sweep(
    work: Workload, executor: object | None, n_parts: int | None
) -> tuple[float, SweepResult]:
    """(wall seconds, result) of one sweep of the workload."""
    started = time.perf_counter()
    result = sweep(
        BearingDesign(), work.params, work.speeds_rpm, work.factors,
        executor=executor, n_parts=n_parts, kernel="compiled",
    )  # fmt: skip
    return time.perf_counter() - started, result


def start_cluster() -> tuple[object, object]:
    """A LocalCluster of 2 single-thread worker processes and its executor (workers warmed)."""
    # Here: distributed is the optional cluster extra; only this benchmark needs it.
    from distributed import LocalCluster

    cluster = LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        scheduler_port=0, dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
    )  # fmt: skip
    executor = connect(cluster.scheduler_address, 30.0)  # registers the warm-up plugin
    executor.client.wait_for_workers(2)
    return cluster, executor


def rounds(work: Workload, executor: object, n_rounds: int) -> dict[str, list]:
    """Alternating timings; each entry (seconds, load average before)."""
    times: dict[str, list] = {"one process": [], "cluster": []}
    results = {}
    for i in range(n_rounds):
        for name in times:
            load = os.getloadavg()[0]
            ex, parts = (None, None) if name == "one process" else (executor, 2)
            seconds, results[name] = timed_sweep(work, ex, parts)
            times[name].append((seconds, load))
            log(f"round {i + 1} {name}: {seconds:.1f} s (load {load:.1f})")
    a, b = results["one process"], results["cluster"]
    times["equal"] = [
        bool(np.array_equal(a.rms, b.rms) and np.array_equal(a.rms_halves, b.rms_halves))
    ]
    return times


def section(work: Workload, times: dict[str, list], command: str) -> str:
    """The Markdown section of docs/PERFORMANCE.md."""
    best = {k: min(s for s, _ in times[k]) for k in ("one process", "cluster")}
    median = {k: statistics.median(s for s, _ in times[k]) for k in best}
    speedup = best["one process"] / best["cluster"]
    smoke = (
        ["", "A smoke run (`--quick`): not the figures of record. Those come from "
         "`python benchmarks/bench_cluster.py` on a quiet machine, which replaces this section."]
        if "--quick" in command else []
    )  # fmt: skip
    lines = [
        "## A large grid on a Dask cluster (`benchmarks/bench_cluster.py`)",
        *smoke,
        "",
        f"Command: `{command}` ({git_state()}; {machine()}).",
        "",
        f"Workload: {work.label}; compiled kernel. One process: `engine.sweep.sweep` here. "
        "Cluster: the same call with `executor=app.jobs.cluster.ClusterExecutor` on a "
        "`distributed.LocalCluster` of 2 worker processes x 1 thread on 127.0.0.1 and "
        "`n_parts=2` (sent as 2 x `engine.dynamics.TASKS_PER_PART` tasks), as a simulate "
        "job on a cluster runs: the static equilibrium stays in the calling process, each "
        "task settles, records and takes the rms on its worker and returns only the rms.",
        "",
        "| round | one process [s] | load before | cluster [s] | load before |",
        "|---|---|---|---|---|",
    ]
    for i, ((s1, l1), (s2, l2)) in enumerate(
        zip(times["one process"], times["cluster"], strict=True)
    ):
        lines.append(f"| {i + 1} | {s1:.1f} | {l1:.1f} | {s2:.1f} | {l2:.1f} |")
    lines += [
        "",
        f"Best: one process {best['one process']:.1f} s, cluster {best['cluster']:.1f} s: "
        f"**{speedup:.2f}x** (target >= 1.7x); medians {median['one process']:.1f} s and "
        f"{median['cluster']:.1f} s. Results equal to the last bit: {times['equal'][0]}.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the comparison; print the section, and write it unless ``--quick``."""
    args = parse_args(argv)
    work = workload(args.quick)
    n_rounds = args.rounds or (1 if args.quick else 2)
    write = args.write if args.write is not None else not args.quick
    log(f"workload: {work.label}")
    warm_up_compiled_kernel()
    cluster, executor = start_cluster()
    try:
        times = rounds(work, executor, n_rounds)
    finally:
        executor.shutdown()
        cluster.close()
    command = command_of("bench_cluster.py", args)
    text = section(work, times, command)
    print(text)
    if write:
        replace_section(SECTION, text)
        log("wrote docs/PERFORMANCE.md")
    return 0 if times["equal"][0] else 1


if __name__ == "__main__":
    sys.exit(main())
