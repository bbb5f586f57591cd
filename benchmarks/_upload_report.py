"""The Markdown section the upload benchmark writes into docs/PERFORMANCE.md.

``runs`` are the results of bench_upload.py's runs: ``bare`` (the bare endpoint),
``service`` and ``threads`` (per database: counts, rates, CPU ms per recording, the
ratio to the run's compute limit), ``limit`` and ``necessary_ms``; ``floor`` the CPU ms
of the steps every upload must take (sha256, parse, features, of which the FFT),
measured in the benchmark's process.
"""

from __future__ import annotations

import argparse
import statistics
import time

from benchmarks._procstat import load_text
from benchmarks.perfdoc import machine, replace_section

DATABASE_NAMES = {"sqlite": "SQLite", "postgresql": "PostgreSQL"}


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
    baseline = ""
    if getattr(args, "baseline_tree", None):
        baseline = f" --baseline-tree {args.baseline_tree} --baseline-label '{args.baseline_label}'"
    databases = ",".join(args.databases)
    return (
        f".venv/bin/python benchmarks/bench_upload.py --seconds {args.seconds:g} "
        f"--clients {args.clients} --runs {args.runs} --databases {databases}{workers}{threads}"
        f"{baseline}"
    )


def run_rows(runs: list[dict], kind: str) -> str:
    """One table row per run and database: the limit of the run, the rate, the ratio."""
    rows = []
    for i, r in enumerate(runs):
        b = r["bare"]
        for db, s in r[kind].items():
            rows.append(
                f"| {i + 1} | {DATABASE_NAMES[db]} | {b['load_before']} | {b['rec_per_s']:.0f} "
                f"| {b['server_cpu_ms']:.2f} | {r['necessary_ms']:.2f} | {r['limit']:.0f} "
                f"| {s['load_before']} | {s['recordings']} ({s['stored']}) | {s['rec_per_s']:.1f} "
                f"| {s['server_cpu_ms']:.1f} + {s['children_cpu_ms']:.1f} "
                f"| {s['client_cpu_ms']:.1f} | {s['cpu_ratio']:.2f} | **{s['ratio']:.2f}** |"
            )
    return "\n".join(rows)


HEADER = (
    "| run | database | load before (bare) | bare rec/s | bare HTTP CPU ms/rec "
    "| necessary CPU ms/rec | compute limit rec/s | load before (service) "
    "| service recordings (stored, with warm-up) | service rec/s "
    "| service CPU ms/rec (web + ingest pool) | clients CPU ms/rec "
    "| necessary / service CPU | **ratio to the limit** |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def best_line(runs: list[dict], kind: str) -> str:
    """The best and median ratio per database."""
    parts = []
    for db in runs[0][kind]:
        ratios = [r[kind][db]["ratio"] for r in runs]
        parts.append(
            f"{DATABASE_NAMES[db]} {max(ratios):.2f} best, {statistics.median(ratios):.2f} "
            f"median of {len(runs)}"
        )
    return "; ".join(parts)


def results_part(
    runs: list[dict], floor: dict[str, float], args: argparse.Namespace, cores: int
) -> str:
    """Title, how to reproduce, the machine and the setup, the tables and the ratios."""
    steps = floor["sha256_ms"] + floor["parse_ms"] + floor["features_ms"]
    threads = ""
    if args.also_threads:
        threads = f"""
The other placement, right after each service run: `BEARING_SCREEN_INGEST_WORKERS=0`,
parse and features in the web process's worker threads:

{HEADER}
{run_rows(runs, "threads")}

Ratio to the limit, threads: {best_line(runs, "threads")}.
"""
    baseline = ""
    if getattr(args, "baseline_tree", None):
        label = args.baseline_label or str(args.baseline_tree)
        baseline = f"""
**Side by side, the baseline**: the service of {label} (another checkout, `--baseline-tree`),
right after each service run above, on the same database kind, the same bodies and the
same limit:

{HEADER}
{run_rows(runs, "baseline")}

Ratio to the limit, baseline: {best_line(runs, "baseline")}.
"""
    return f"""## Upload throughput against the compute limit: 1 MB recordings from {args.clients} concurrent clients (benchmarks/bench_upload.py)

Reproduce: `{reproduce_command(args)}` (writes this section).
Machine: {machine()}; {time.strftime("%Y-%m-%d", time.gmtime())}. Clients, servers, PostgreSQL and the
ingest pool all share this machine (loopback), and so did other agents' work: the load
average (1/5/15 min) before each phase is in the table, and every rate here moves with it;
the ratios are measured side by side in one run.

**The compute limit** is what {cores} cores could store if they did only the work every
accepted recording needs, each step measured in this run: sha256 {floor["sha256_ms"]:.2f} ms,
`parse_recording` {floor["parse_ms"]:.2f} ms, `engine.signals.recording_features`
{floor["features_ms"]:.2f} ms (of which the FFT {floor["fft_ms"]:.2f} ms), together {steps:.2f} ms
(CPU time, median of 15, in the benchmark's process, at load {load_text()} after the runs), plus
the bare endpoint's HTTP (a Starlette route that only reads the body, its own uvicorn
process; CPU per recording from /proc, in each run). Limit = cores / necessary CPU.
The service is `bearing-screen serve` ({placement(args.ingest_workers)}), on a fresh data
dir and database each run; PostgreSQL is a throwaway server (tests/pg.py) with fsync and
synchronous commit on. Each phase has a 3 s warm-up that is not counted.

{HEADER}
{run_rows(runs, "service")}

**Ratio achieved / compute limit: {best_line(runs, "service")}** (target: at least 0.6;
{reached(runs)}).
"Necessary / service CPU" is the same comparison in CPU time per recording (what the
service spent, web process and ingest pool, against the necessary steps): it does not
depend on how much of the machine other work left to the service, and bounds the ratio
the service could reach with both cores to itself ({cpu_bound(runs)}).
{baseline}{threads}"""


def reached(runs: list[dict]) -> str:
    """Whether any run of the service reached 0.6 of its limit, in words."""
    best = max(s["ratio"] for r in runs for s in r["service"].values())
    return "reached" if best >= 0.6 else "not reached on this machine"


def cpu_bound(runs: list[dict]) -> str:
    """The range of the CPU ratios over the runs, both placements."""
    ratios = [s["cpu_ratio"] for r in runs for k in ("service", "threads") for s in r[k].values()]
    # (the baseline's are in its own table)
    return f"{min(ratios):.2f}-{max(ratios):.2f} here"


HOW = """How an upload is stored (`app.recordings.router`, `store.py`, `ingest.py`, `write.py`):
uvicorn's httptools protocol, guarded by `app.core.connections` (head deadline, connection
shares, a 16 KiB head limit, the JSON 503s); the rig token looked up (a read transaction in
a worker thread); the lot and bearing checked before the body is read, once per database
and bearing (lots and bearings are never deleted: a target found is remembered, and the
write transaction checks again); the body streamed to a temp file with sha256 on the event
loop; the ingest pool reads the file again, parses it and computes its features; a worker
thread fsyncs the file, hard-links it into place with its folder's fsync, and commits one
transaction per upload (SQLite: BEGIN, one query for "the same bytes" and the top repeat,
the blob, recording and audit inserts; the bearing's id remembered as the target is), each
request answered after its own commit.

Where the web process's CPU went before this path (branch `uploads2`, 2026-12-22, py-spy
and the CPU of each thread from /proc, under this benchmark's load, not a benchmarks/
script): the event loop's thread about 4.2 ms per recording (sha256 0.64 ms and the bare
HTTP are in it; uvicorn's h11 about 0.5 ms more than httptools for a 1 MB body), the worker
threads about 2.9 ms (`store_upload` alone, one thread, 60 uploads: 1.5-2.4 ms of CPU, of it
about 1 ms in the kernel: the fsyncs, the link), the process pool's manager and feeder
threads about 0.5 ms. What is left is spread thin: FastAPI's routing and its solving of
the route's 17 parameters, the ASGI middlewares each piece of the body and the answer pass
through, the token look-up's thread hop (about 0.1 ms) and query (about 0.2 ms), the
session and 5 statements of the write; nothing of it above a few tenths of a millisecond.

Tried and not merged (branch `uploads`, 2026-12-22): bodies up to 16 MiB held in memory and
parsed, measured and hashed once from the bytes (no second read), a group committer (every
upload waiting at once: raw files hard-linked into place, one fsync per folder, one
transaction with a savepoint per upload, each request answered after its group's commit),
freed memory kept mapped in the web process. Side by side with main, this script, 10 s, 16
clients, SQLite, load average about 2: main 103.3 recordings/s (0.27 of the limit, 8.4 ms
of web-process CPU per recording), the branch 91.6 (0.27, 9.1 ms). No gain. Also measured
on `uploads2` (`--also-threads`, 8 s, SQLite, load 5-6): parse and features in the web
process's threads spend as much CPU as the pool (12.7 ms against 7.0 + 5.9 ms per
recording) at a lower rate (39 against 49 recordings/s): the pool stays the default.
And an ingest pool without `ProcessPoolExecutor` (a pipe per spawned worker, the call sent
and its answer read on the event loop, no manager or feeder thread): its threads' 0.35 ms
moved to the event loop's thread, and side by side with this path (`--baseline-tree`, 10 s,
16 clients, SQLite, 2 runs, load about 5) 72.1 / 82.3 recordings/s against 78.0 / 86.8,
CPU ratio 0.44 / 0.42 against 0.45 / 0.45: a worker that finishes waits for the busy event
loop to hand it the next call, where `ProcessPoolExecutor` has one queued. Not kept.

Next, by the figures above: a write without an ORM Session on the hot path (about 0.08 ms),
the route's query parameters validated as one model, fewer ASGI middlewares around the
upload route; the compute
limit's 0.6 needs the service's own CPU under about 7.5 ms per recording, of which the
features in the pool are 3.6-4.8 already.
"""


def upload_section(
    runs: list[dict], floor: dict[str, float], args: argparse.Namespace, cores: int
) -> str:
    """The whole section of one benchmark run."""
    return results_part(runs, floor, args, cores) + "\n" + HOW


def write_section(
    runs: list[dict], floor: dict[str, float], args: argparse.Namespace, cores: int
) -> None:
    """Replace the upload benchmark's section of docs/PERFORMANCE.md."""
    replace_section("bench_upload", upload_section(runs, floor, args, cores))
