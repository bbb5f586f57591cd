"""The Markdown section the upload benchmark writes into docs/PERFORMANCE.md.

``runs`` are the results of bench_upload.py's runs: ``bare`` (the bare endpoint),
``service`` and ``threads`` (per database: counts, rates, CPU ms per recording, the
ratio to the run's compute limit), ``limit`` and ``necessary_ms``; ``floor`` the CPU ms
of the steps every upload must take (sha256, parse, features, of which the FFT),
measured in the benchmark's process.
"""

from __future__ import annotations

import argparse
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
        ratios = sorted(r[kind][db]["ratio"] for r in runs)
        parts.append(
            f"{DATABASE_NAMES[db]} {ratios[-1]:.2f} best, {ratios[len(ratios) // 2]:.2f} "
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
the body streams to a temp file with sha256 on the event loop; the ingest pool reads the
file again, parses it and computes its features; the web process places the raw file
(fsync of the file and its folder) and commits one transaction per upload, each request
answered after its own commit.

Where the time goes (py-spy on `serve` under this load, and a CPU count of each step in one
process, on branch `uploads`): the second read and the hand-over to the pool; a folder
fsync and a commit per upload, one after the other under the write lock (their waits, not
CPU: fsyncs took 13 ms median on this shared disk); the rest is Python: uvicorn's h11,
FastAPI's solving of the route's 17 parameters, the token look-up and the target check (a
read transaction each), the rows' SQL (about 8 statements per upload), each a few tenths of
a millisecond, on the web process's one GIL.

Tried and not merged (branch `uploads`, 2026-12-22): bodies up to 16 MiB held in memory and
parsed, measured and hashed once from the bytes (no second read), a group committer (every
upload waiting at once: raw files hard-linked into place, one fsync per folder, one
transaction with a savepoint per upload, each request answered after its group's commit),
freed memory kept mapped in the web process. Side by side with main, this script, 10 s, 16
clients, SQLite, load average about 2: main 103.3 recordings/s (0.27 of the limit, 8.4 ms
of web-process CPU per recording), the branch 91.6 (0.27, 9.1 ms). No gain, so main keeps
its path; the next attempt starts from the per-upload Python above (batching the rows' SQL
across a group, fewer per-request steps), not from the fsyncs.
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
