"""Ingest parse rate: the service's parser next to the fastest plain readers.

- CSV: ``app.recordings.formats.parse_recording`` on a one-column CSV of
  float samples, next to ``pyarrow.csv.read_csv`` of the same bytes (to a
  float64 numpy array);
- binary: ``parse_recording`` on raw float32 LE (application/octet-stream),
  next to ``numpy.frombuffer(..., "<f4")``, and the same for ``.npy`` next to
  ``numpy.load``.

``parse_recording`` does more than either reader: it checks every sample is
finite, converts to float64 m/s^2 and resolves the sample rate. Best of
several runs, one process. Usage:

    .venv/bin/python benchmarks/bench_ingest.py [--samples 1000000] [--no-write]
    .venv/bin/python benchmarks/bench_ingest.py --quick    # 2000 samples; prints only

It writes its section of docs/PERFORMANCE.md (between ``<!-- bench_ingest -->``
markers).
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow
import pyarrow.csv as pacsv

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.recordings.formats import parse_recording  # noqa: E402
from benchmarks.perfdoc import machine, replace_section  # noqa: E402

Case = tuple[str, bytes, Callable[[], object], Callable[[], object], str]
"""(input, its bytes, parse_recording on them, the reference reader, the reader's name)."""


def best(fn: Callable[[], object], repeat: int = 7) -> float:
    """Best wall time of ``repeat`` calls [s]."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def encodings(x: np.ndarray) -> tuple[bytes, bytes, bytes]:
    """The samples as a one-column CSV, raw float32 LE and .npy."""
    csv_bytes = ("acceleration\n" + "\n".join(f"{v:.7g}" for v in x.tolist()) + "\n").encode()
    f32_bytes = x.astype("<f4").tobytes()
    buf = io.BytesIO()
    np.save(buf, x)
    return csv_bytes, f32_bytes, buf.getvalue()


def cases(x: np.ndarray) -> list[Case]:
    """Each input format with ``parse_recording`` and the fastest plain reader of it."""
    csv_bytes, f32_bytes, npy_bytes = encodings(x)

    def arrow_csv() -> np.ndarray:
        table = pacsv.read_csv(pyarrow.py_buffer(csv_bytes))
        return table.column(0).to_numpy().astype(np.float64)

    def ours(data: bytes, content_type: str) -> Callable[[], object]:
        return lambda: parse_recording(data, content_type=content_type, sample_rate_hz=51200)

    raw = "application/octet-stream"
    return [
        ("CSV", csv_bytes, ours(csv_bytes, "text/csv"), arrow_csv,
         "pyarrow.csv.read_csv (+ to_numpy float64)"),
        ("raw float32", f32_bytes, ours(f32_bytes, raw), lambda: np.frombuffer(f32_bytes, "<f4"),
         "numpy.frombuffer"),
        ("raw float32 (reader + float64 copy)", f32_bytes, ours(f32_bytes, raw),
         lambda: np.frombuffer(f32_bytes, "<f4").astype(np.float64),
         "numpy.frombuffer(...).astype(float64)"),
        (".npy", npy_bytes, ours(npy_bytes, "application/x-npy"),
         lambda: np.load(io.BytesIO(npy_bytes)), "numpy.load"),
    ]  # fmt: skip


def time_cases(x: np.ndarray) -> list[tuple[str, int, float, float, str]]:
    """(input, bytes, our best s, the reader's best s, the reader) per case, printed too."""
    rows = []
    for name, data, ours, theirs, theirs_name in cases(x):
        check = ours()
        assert np.allclose(check.samples_m_s2, x, rtol=1e-6), name
        t_ours, t_theirs = best(ours), best(theirs)
        rows.append((name, len(data), t_ours, t_theirs, theirs_name))
        print(
            f"{name}: parse_recording {len(data) / t_ours / 1e6:.0f} MB/s, {theirs_name} "
            f"{len(data) / t_theirs / 1e6:.0f} MB/s, ratio {t_theirs / t_ours:.2f}"
        )
    return rows


def section(rows: list[tuple[str, int, float, float, str]], n: int) -> str:
    """The Markdown of this benchmark's section, for recordings of ``n`` samples."""
    lines = [
        "## Ingest parse rate (benchmarks/bench_ingest.py)",
        "",
        f"Reproduce: `.venv/bin/python benchmarks/bench_ingest.py --samples {n}` (writes this section).",
        f"Machine: {machine()}. One process, best of 7 runs, {n} samples per recording.",
        "`parse_recording` also checks every sample is finite and returns float64 m/s^2.",
        "",
        "| input | bytes | parse_recording | samples/s | reference reader | reference | ratio (ours / reference speed) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, size, t_ours, t_theirs, theirs_name in rows:
        lines.append(
            f"| {name} | {size} | {t_ours * 1e3:.2f} ms ({size / t_ours / 1e6:.0f} MB/s) | "
            f"{n / t_ours / 1e6:.1f} M | {theirs_name} | {t_theirs * 1e3:.2f} ms "
            f"({size / t_theirs / 1e6:.0f} MB/s) | **{t_theirs / t_ours:.2f}** |"
        )
    lines += [
        "",
        "Target: at least 0.5 for CSV (vs pyarrow) and binary (vs numpy.frombuffer).",
        "`numpy.frombuffer` alone is a zero-copy view that reads no sample (its time does not",
        "grow with the size), so no parser that looks at the data can reach half of it; the row",
        "with `.astype(float64)` is the same reader producing what ingest needs (float64 samples",
        "in memory), and that is the comparison that means something.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Time each case, print the rates and (unless --no-write or --quick) write the section."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1_000_000)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--quick", action="store_true", help="2000 samples; print only")
    args = parser.parse_args(argv)
    n = 2000 if args.quick else args.samples
    x = np.random.default_rng(0).normal(scale=2.0, size=n).astype(np.float32)
    rows = time_cases(x)
    if not (args.no_write or args.quick):
        replace_section("bench_ingest", section(rows, n))
    return 0


if __name__ == "__main__":
    sys.exit(main())
