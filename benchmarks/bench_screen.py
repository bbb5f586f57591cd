"""Benchmark of recording features and of screening a big lot from a zip.

Run from the repository root::

    .venv/bin/python benchmarks/bench_screen.py            # full run, writes docs/PERFORMANCE.md
    .venv/bin/python benchmarks/bench_screen.py --quick    # 100 bearings, prints only

1. Features of one 10 s, 51.2 kHz recording (512 000 samples): ``engine.signals.rms``,
   ``recording_features`` (the ingest features), ``amplitude_spectrum`` and
   ``envelope_spectrum``; best and median of repeats.
2. Parsing one recording of the lot's size in each file format
   (``app.recordings.formats.parse_recording``).
3. A lot of 1000 bearings x 12 speeds x 3 repeats = 36 000 recordings, made once by
   ``app.simulation.write_test_lot`` from the model itself (no noise-only shortcut was
   needed: the stiffness scatter is quantised to 3 levels per group, so the whole
   lot is ONE batch of 2 x 3 x 12 = 72 scenarios at docs/MODEL.md's default settings;
   the recordings differ by re-mounting gain and white noise), written as a zip in
   every file format in turn, then screened like ``bearing-screen screen LOT.zip``
   does: read + parse + rms of every recording (``app.lots.offline.read_lot``), the
   criterion from the references, the verdicts, the JSON. Time per recording.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.lots.offline import read_lot  # noqa: E402
from app.recordings.formats import parse_recording  # noqa: E402
from app.simulation import FORMATS as ALL_FORMATS  # noqa: E402
from app.simulation import NOMINAL, encode_recording, write_test_lot  # noqa: E402
from benchmarks.perfdoc import replace_section  # noqa: E402
from engine.dynamics import DEFAULT_PARAMS  # noqa: E402
from engine.screening import criterion_from_references, screen  # noqa: E402
from engine.signals import amplitude_spectrum, envelope_spectrum, recording_features, rms  # noqa: E402

DOC = ROOT / "docs" / "PERFORMANCE.md"
MARK_BEGIN, MARK_END = "<!-- bench_screen -->", "<!-- /bench_screen -->"
LOAD_AT_START = os.getloadavg()
SPEEDS_12 = (
    3300.0,
    3480.0,
    3560.0,
    3650.0,
    3740.0,
    3815.0,
    3890.0,
    3960.0,
    4030.0,
    4100.0,
    4200.0,
    4300.0,
)


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """(best, median) wall time of ``fn`` over ``repeats`` calls [s]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def bench_features(repeats: int) -> list[tuple[str, float, float]]:
    """Feature timings on a 10 s, 51.2 kHz synthetic recording (tone + impacts + noise)."""
    fs = 51_200.0
    t = np.arange(int(10 * fs)) / fs
    rng = np.random.default_rng(0)
    x = 0.5 * np.sin(2 * np.pi * 546.3 * t) + 0.05 * rng.standard_normal(t.size)
    x[:: int(fs / 107.0)] += 3.0  # impacts at ~107 Hz
    out = []
    for name, fn in (
        ("rms", lambda: rms(x)),
        ("recording_features (ingest: rms, peak, crest, kurtosis, ISO velocity bands)",
         lambda: recording_features(x, fs)),
        ("amplitude_spectrum (Hann)", lambda: amplitude_spectrum(x, fs)),
        ("envelope_spectrum (kurtosis-selected band, Hilbert)", lambda: envelope_spectrum(x, fs)),
    ):  # fmt: skip
        best, med = timed(fn, repeats)
        out.append((name, best, med))
        log(f"features: {name}: best {best * 1e3:.1f} ms")
    return out


def bench_parsers(n_samples: int, rate: float, repeats: int) -> list[tuple[str, int, float]]:
    """Parse time of one recording of n_samples in each format: (format, bytes, best seconds)."""
    x = np.random.default_rng(1).standard_normal(n_samples) * 1e-3
    out = []
    for fmt in ALL_FORMATS:
        data = encode_recording(x, rate, fmt)
        best, _ = timed(
            lambda data=data, fmt=fmt: parse_recording(
                data, filename=f"r.{fmt}", sample_rate_hz=rate, units="m/s^2"
            ),
            repeats,
        )
        out.append((fmt, len(data), best))
        log(f"parse {fmt}: {len(data)} bytes, {best * 1e6:.0f} us")
    return out


def bench_lot(workdir: Path, n_bearings: int, repeats: int) -> dict[str, float | int | str]:
    """Make the lot zip once, then screen it; timings and checks."""
    n_ref = max(2, n_bearings // 50)  # 2% nominal + 2% under-lubricated references
    n_unknown = n_bearings - 2 * n_ref
    n_fault = n_unknown // 10  # 10% of the production lot under-lubricated
    t0 = time.perf_counter()
    lot = write_test_lot(
        workdir / "lot.zip", n_ref, n_ref, n_unknown - n_fault, n_fault,
        speeds_rpm=SPEEDS_12, repeats=repeats, seed=7, params=DEFAULT_PARAMS,
    )  # fmt: skip
    t_make = time.perf_counter() - t0
    size = lot.path.stat().st_size
    log(f"lot: {lot.n_recordings} recordings, {size / 2**20:.0f} MiB, made in {t_make:.1f} s")

    t0 = time.perf_counter()
    reading = read_lot(lot.path)
    t_read = time.perf_counter() - t0
    log(
        f"read + parse + rms: {t_read:.1f} s ({t_read / lot.n_recordings * 1e3:.2f} ms per recording)"
    )
    t0 = time.perf_counter()
    crit = criterion_from_references(reading.measurements)
    t_crit = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = screen(reading.measurements, crit)
    t_screen = time.perf_counter() - t0
    t0 = time.perf_counter()
    text = json.dumps(result.to_json(), allow_nan=False)
    t_json = time.perf_counter() - t0
    wrong = sum(
        b.verdict != ("pass" if lot.truth[b.serial] == NOMINAL else "fail") for b in result.bearings
    )
    total = t_read + t_crit + t_screen + t_json
    return {
        "n_bearings": n_bearings,
        "n_recordings": lot.n_recordings,
        "samples_per_recording": int(round(DEFAULT_PARAMS.record * lot.sample_rate_hz)),
        "rate_hz": lot.sample_rate_hz,
        "zip_mib": size / 2**20,
        "make_s": t_make,
        "read_s": t_read,
        "criterion_s": t_crit,
        "screen_s": t_screen,
        "json_s": t_json,
        "json_kib": len(text) / 1024,
        "total_s": total,
        "per_recording_ms": total / lot.n_recordings * 1e3,
        "problems": len(reading.problems),
        "wrong_verdicts": wrong,
        "criterion": crit.describe(),
    }


def section(features, parsers, lot, quick: bool) -> str:
    """The Markdown of this benchmark's section."""
    cpu = platform.processor() or platform.machine()
    lines = [
        "## Screening: recording features and a lot from a zip (benchmarks/bench_screen.py)",
        "",
        "Reproduce: `.venv/bin/python benchmarks/bench_screen.py` (writes this section; "
        "`--quick` for a 100-bearing smoke run that writes nothing).",
        f"Machine: {os.cpu_count()} cores ({cpu}), Python {platform.python_version()}, "
        f"numpy {np.__version__}; one process; wall times; load average "
        f"{LOAD_AT_START[0]:.1f} at the start of the run, {os.getloadavg()[0]:.1f} at the end "
        "(other jobs share the machine).",
        "",
        "### Features of one 10 s, 51.2 kHz recording (512 000 samples)",
        "",
        "| feature | best | median |",
        "|---|---|---|",
    ]
    lines += [f"| {n} | {b * 1e3:.1f} ms | {m * 1e3:.1f} ms |" for n, b, m in features]
    lines += [
        "",
        f"### Parsing one lot recording ({lot['samples_per_recording']} samples) per format",
        "",
        "| format | bytes | parse (best) |",
        "|---|---|---|",
    ]
    lines += [f"| {f} | {n} | {t * 1e6:.0f} us |" for f, n, t in parsers]
    lines += [
        "",
        f"### Screening {lot['n_bearings']} bearings x 12 speeds x 3 repeats from a zip"
        + (" (quick run)" if quick else ""),
        "",
        f"The lot ({lot['n_recordings']} recordings of {lot['samples_per_recording']} samples at "
        f"{lot['rate_hz']:g} Hz, every file format in turn, {lot['zip_mib']:.0f} MiB stored zip) was "
        "made by `app.simulation.write_test_lot` from the model at docs/MODEL.md's default settings: one batch of "
        "72 scenarios (2 groups x 3 stiffness levels x 12 speeds), then per-recording gain and noise; "
        f"{lot['make_s']:.0f} s including writing the zip (not part of the screening time).",
        "",
        "| step | time |",
        "|---|---|",
        f"| read + parse + rms of every recording (`app.lots.offline.read_lot`) | {lot['read_s']:.1f} s |",
        f"| criterion from the references | {lot['criterion_s'] * 1e3:.0f} ms |",
        f"| verdicts + summary + ROC (`engine.screening.screen`) | {lot['screen_s'] * 1e3:.0f} ms |",
        f"| JSON ({lot['json_kib']:.0f} KiB) | {lot['json_s'] * 1e3:.0f} ms |",
        f"| **total** | **{lot['total_s']:.1f} s = {lot['per_recording_ms']:.2f} ms per recording** |",
        "",
        f"Criterion found: {lot['criterion']}; {lot['wrong_verdicts']} wrong verdicts against the "
        f"simulated truth, {lot['problems']} problems.",
        "",
    ]
    return "\n".join(lines)


def write_section(text: str) -> None:
    """Replace this benchmark's section of docs/PERFORMANCE.md."""
    replace_section("bench_screen", text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100 bearings; print only")
    ap.add_argument("--bearings", type=int, default=None, help="lot size (default 1000, quick 100)")
    ap.add_argument("--write", action=argparse.BooleanOptionalAction, default=None,
                    help="write docs/PERFORMANCE.md's section (default: yes unless --quick)")  # fmt: skip
    args = ap.parse_args(argv)
    n = args.bearings or (100 if args.quick else 1000)
    features = bench_features(3 if args.quick else 7)
    with tempfile.TemporaryDirectory() as tmp:
        lot = bench_lot(Path(tmp), n, 3)
    parsers = bench_parsers(lot["samples_per_recording"], lot["rate_hz"], 20 if args.quick else 200)
    text = section(features, parsers, lot, args.quick)
    print(text)
    if args.write if args.write is not None else not args.quick:
        write_section(text)
        log(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
