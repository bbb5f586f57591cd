"""The Markdown section the upload benchmark writes into docs/PERFORMANCE.md.

``runs`` are the results of bench_upload.py's runs (bare, service and, with
``--also-threads``, threads: dicts of counts, rates and CPU ms per recording),
``floor`` the CPU ms of the steps every upload must take (sha256, parse,
features, FFT), measured in the benchmark's process.
"""

from __future__ import annotations

import argparse
import os
import time

from benchmarks._procstat import load_text
from benchmarks.perfdoc import machine, replace_section


def placement(ingest_workers: int | None) -> str:
    """Where the service parses and computes features, in words."""
    if ingest_workers is None:
        return "default: one ingest process per core"
    if ingest_workers == 0:
        return "parse + features in the web process's threads"
    return f"{ingest_workers} ingest processes"


def reproduce_command(args: argparse.Namespace) -> str:
    """The command line that repeats this run (it writes the section)."""
    workers = "" if args.ingest_workers is None else f" --ingest-workers {args.ingest_workers}"
    threads = " --also-threads" if args.also_threads else ""
    return (
        f".venv/bin/python benchmarks/bench_upload.py --seconds {args.seconds:g} "
        f"--clients {args.clients} --runs {args.runs}{workers}{threads}"
    )


def run_rows(runs: list[dict]) -> str:
    """One table row per run: bare and service side by side, and their ratio."""
    return "\n".join(
        f"| {i + 1} | {r['bare']['load_before']} | {r['bare']['rec_per_s']:.0f} | {r['bare']['mb_per_s']:.0f} "
        f"| {r['bare']['server_cpu_ms']:.2f} | {r['service']['load_before']} | {r['service']['recordings']} "
        f"({r['service']['stored']}) | {r['service']['rec_per_s']:.1f} | {r['service']['mb_per_s']:.1f} "
        f"| {r['service']['server_cpu_ms']:.1f} + {r['service']['children_cpu_ms']:.1f} "
        f"| {r['service']['client_cpu_ms']:.1f} | **{r['ratio']:.2f}** |"
        for i, r in enumerate(runs)
    )


def threads_part(runs: list[dict]) -> str:
    """The table of the service runs with parse and features in the web process's threads."""
    threads_rows = "\n".join(
        f"| {i + 1} | {r['threads']['load_before']} | {r['threads']['recordings']} ({r['threads']['stored']}) "
        f"| {r['threads']['rec_per_s']:.1f} | {r['threads']['mb_per_s']:.1f} "
        f"| {r['threads']['server_cpu_ms']:.1f} | **{r['threads_ratio']:.2f}** |"
        for i, r in enumerate(runs)
    )
    return f"""
The other placement, run right after each service run above:
`BEARING_SCREEN_INGEST_WORKERS=0`, parse and features in the web process's worker threads
(no second process reads the file; numpy and pocketfft release the GIL for the heavy part):

| run | load before | recordings (stored, with warm-up) | rec/s | MB/s | CPU ms/rec (web process) | ratio to the same run's bare |
|---|---|---|---|---|---|---|
{threads_rows}
"""


def results_part(runs: list[dict], args: argparse.Namespace) -> str:
    """Title, how to reproduce, the machine and the setup, the tables and the ratio."""
    ratios = sorted(r["ratio"] for r in runs)
    reached = "reached" if ratios[-1] >= 0.5 else "not reached on this machine"
    threads = threads_part(runs) if args.also_threads else ""
    return f"""## Upload throughput: 1 MB recordings from {args.clients} concurrent clients (benchmarks/bench_upload.py)

Reproduce: `{reproduce_command(args)}` (writes this section).
Machine: {machine()}; {time.strftime("%Y-%m-%d", time.gmtime())}. Clients, servers and the ingest
pool all share this machine (loopback), which other jobs may share too: the load
average (1/5/15 min) before each phase is in the table. Both servers are started
by the same `uvicorn.run(app, host, port, log_level="warning")` call, one process
each; the service is `bearing-screen serve` ({placement(args.ingest_workers)}). Each run is the bare
endpoint then the service, each on a fresh process (and data dir), each after a 3 s warm-up
that is not counted.

| run | load before (bare) | bare rec/s | bare MB/s | bare CPU ms/rec | load before (service) | service recordings (stored, with warm-up) | service rec/s | service MB/s | service CPU ms/rec (web + ingest pool) | clients CPU ms/rec | ratio |
|---|---|---|---|---|---|---|---|---|---|---|---|
{run_rows(runs)}

{threads}
**Ratio service / bare: {ratios[-1]:.2f} best, {ratios[len(ratios) // 2]:.2f} median of {len(runs)}** (target: at least 0.5; {reached}).
"""


def why_part(best: dict, f: dict[str, float]) -> str:
    """Where the CPU time of one recording goes, in the best run and in this process."""
    b, s = best["bare"], best["service"]
    service_cpu = s["server_cpu_ms"] + s["children_cpu_ms"]
    steps = f["sha256_ms"] + f["parse_ms"] + f["features_ms"]
    return f"""Why, per recording (CPU time, median, measured in this process unless said):
sha256 {f["sha256_ms"]:.1f} ms, `parse_recording` {f["parse_ms"]:.1f} ms (read, check finite, to float64),
`engine.signals.recording_features` {f["features_ms"]:.1f} ms (of which the FFT of the whole
record for the velocity bands, `scipy.fft.rfft` of 2^18 float64 samples, {f["fft_ms"]:.1f} ms); together {steps:.1f} ms that every
accepted upload must spend (measured after the runs, at load {load_text()}). Under the run, the
service as a whole spent {service_cpu:.1f} ms per recording in the best run (from /proc): the web
process {s["server_cpu_ms"]:.1f} ms (HTTP, streaming the body to a temp file with sha256 on the way,
token look-up, target check, fsync of file and directory, one write transaction, the response) and
the ingest pool {s["children_cpu_ms"]:.1f} ms (read the file, parse, features, hand back the result).
CPU times of the same steps grow with the load (shared caches and cores): compare runs at
similar load. The bare endpoint spends {b["server_cpu_ms"]:.2f} ms per recording; the clients, on the
same cores, {s["client_cpu_ms"]:.1f} ms.
"""


def floor_part(best: dict, f: dict[str, float], cores: int) -> str:
    """The CPU budget half the bare rate leaves per recording, against the unavoidable steps."""
    b, s = best["bare"], best["service"]
    service_cpu = s["server_cpu_ms"] + s["children_cpu_ms"]
    steps = f["sha256_ms"] + f["parse_ms"] + f["features_ms"]
    budget = 1e3 * cores / (0.5 * b["rec_per_s"])
    versus = (
        f"less than the features alone ({f['features_ms']:.1f} ms)"
        if budget < f["features_ms"]
        else f"against {service_cpu:.1f} ms measured"
    )
    over = " already over that budget" if steps + b["server_cpu_ms"] > budget else ""
    return f"""The floor: {cores} cores / {service_cpu:.1f} ms = {1e3 * cores / service_cpu:.0f} recordings/s if the service had every
core to itself, against {b["rec_per_s"]:.0f}/s for a body that is only read. Half of the bare rate
({0.5 * b["rec_per_s"]:.0f}/s) would need at most {budget:.1f} ms of CPU per recording for the whole
pipeline on {cores} cores, {versus}. The steps no honest ingest can skip (sha256, parse, features
once: {steps:.1f} ms) plus what the bare endpoint itself spends on HTTP ({b["server_cpu_ms"]:.1f} ms) come to
{steps + b["server_cpu_ms"]:.1f} ms{over}, before any disk, database or process hand-over work.
The features are computed once at ingest and stored for every later reader; cheaper only by computing less
(a float32 FFT would save ~1 ms but moves the band values by up to 4e-6 relative on a tonal
record, outside the 1e-6 kept here). With more cores the rate should grow (the ingest pool,
`BEARING_SCREEN_INGEST_WORKERS`, takes parse and features off the web process; the web process's
own {s["server_cpu_ms"]:.1f} ms per recording then bounds one uvicorn process at about
{1e3 / s["server_cpu_ms"]:.0f} recordings/s); not measured here, on {cores} cores.
"""


def upload_section(runs: list[dict], floor: dict[str, float], args: argparse.Namespace) -> str:
    """The whole section of one benchmark run."""
    best = max(runs, key=lambda r: r["ratio"])
    cores = os.cpu_count() or 1
    return (
        results_part(runs, args)
        + "\n"
        + why_part(best, floor)
        + "\n"
        + floor_part(best, floor, cores)
    )


def write_section(runs: list[dict], floor: dict[str, float], args: argparse.Namespace) -> None:
    """Replace the upload benchmark's section of docs/PERFORMANCE.md."""
    replace_section("bench_upload", upload_section(runs, floor, args))
