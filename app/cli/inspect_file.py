"""`bearing-screen inspect FILE`: one recording's features and its envelope spectrum's lines.

Prints the ingest features (rms, peak, crest factor, kurtosis, ISO velocity
bands), then the envelope spectrum (kurtosis-selected band unless ``--band``
is given): the kinematic fault lines scored as the shared data README does,
and the strongest peaks named by the characteristic frequency they match.
The work is :func:`app.recordings.inspect.inspect_recording`; this module
reads the file, maps the options to its parameters and prints.
"""

from __future__ import annotations

import argparse
import json
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.cli._console import (
    JsonFileError,
    SubParsers,
    UsageError,
    format_optional,
    load_json_file,
    output_file_problem,
)

if TYPE_CHECKING:
    from engine.design import BearingDesign

__all__ = ["add_parser", "inspect_command"]

_or_na = partial(format_optional, missing="n/a")
"""A number of the report, or "n/a" when it could not be measured."""


def add_parser(sub: SubParsers) -> argparse.ArgumentParser:
    """Register the ``inspect`` subcommand (``func=inspect_command``) on ``sub``."""
    p = sub.add_parser(
        "inspect",
        help="features and envelope-spectrum lines of one recording",
        description="Read one recording (csv, wav, npy, f32, tdms, mat), print its rms, "
        "crest factor, kurtosis and ISO velocity band values, and the strongest lines of "
        "its envelope spectrum named by the bearing frequency they match (FTF, BPFO, BPFI, "
        "BSF, 2xBSF, shaft harmonics).",
    )
    p.add_argument("file", type=Path, metavar="FILE", help="the recording")
    p.add_argument(
        "--variable",
        help=".mat variable or TDMS channel (default: the first; for CWRU files the *_DE_time one)",
    )
    p.add_argument(
        "--sample-rate-hz",
        type=float,
        dest="sample_rate_hz",
        help="sample rate [Hz], for files that do not store it",
    )
    p.add_argument(
        "--speed-rpm",
        type=float,
        dest="speed_rpm",
        help="shaft speed [rpm] (default: the file's X###RPM variable, if any)",
    )
    p.add_argument(
        "--units",
        default="m/s^2",
        choices=["m/s^2", "g"],
        help="units of the samples (default m/s^2)",
    )
    p.add_argument(
        "--design", type=Path, help="design JSON as for `simulate` (default: the Table 1 design)"
    )
    p.add_argument("--band", help="envelope band LO:HI [Hz] (default: kurtosis-selected)")
    p.add_argument("--peaks", type=int, default=10, help="how many envelope peaks (default 10)")
    p.add_argument("--json", type=Path, dest="json_out", help="write the result JSON here")
    p.set_defaults(func=inspect_command)
    return p


def _parse_band(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise UsageError(f"--band {text!r}: expected LO:HI in Hz, e.g. 2000:5000") from None
    return lo, hi


def _load_design(path: Path | None) -> BearingDesign:
    """The design of ``--design`` (default: Table 1), refused by the option's name."""
    # lazy: numpy (engine.design)
    from engine.design import BearingDesign, ParameterError, design_from_json

    if path is None:
        return BearingDesign()
    try:
        return design_from_json(load_json_file(path, "design"))
    except JsonFileError as exc:
        raise exc.option_error() from None
    except ParameterError as exc:
        raise UsageError(f"--design {path}: {exc}") from None


def _print_report(path: Path, r: dict[str, Any], fault_lines: tuple[str, ...]) -> None:
    """The features, the envelope band, the fault lines (in ``fault_lines`` order) and peaks."""
    n, fs = r["n_samples"], r["sample_rate_hz"]
    channel = f", {r['channel']}" if r["channel"] else ""
    print(
        f"{path}: {r['source_format']}{channel}, {n} samples at {fs:g} Hz ({n / fs:.2f} s), "
        f"shaft {r['speed_rpm']:g} rpm ({r['speed_rpm'] / 60:.2f} Hz)"
    )
    v = r["band_velocity_rms_mm_s"]
    print(
        f"  rms {r['rms_m_s2']:.4g} m/s^2, peak {r['peak_m_s2']:.4g} m/s^2, crest factor "
        f"{_or_na(r['crest_factor'], '.2f')}, kurtosis (excess) {_or_na(r['kurtosis'], '.2f')}"
    )
    print(
        f"  velocity rms [mm/s]: low 50-300 Hz {_or_na(v['low'], '.4g')}, medium 300-1800 Hz "
        f"{_or_na(v['medium'], '.4g')}, high 1800-10000 Hz {_or_na(v['high'], '.4g')}"
    )
    lo, hi = r["envelope_band_hz"]
    print(f"  envelope band {lo:g}-{hi:g} Hz")
    print("  fault lines (largest line within 3 %; dB over the median in [0.75 f, 1.25 f]):")
    for name in fault_lines:
        ln = r["fault_lines"][name]
        print(
            f"    {name:6s} {ln['target_hz']:8.2f} Hz: found {_or_na(ln['frequency_hz'], '8.2f')} Hz"
            f"  {_or_na(ln['prominence_db'], '5.1f')} dB"
        )
    verdict = r["fault_line"]
    if verdict["line"]:
        print(
            f"  most prominent fault line: {verdict['line'].upper()} "
            f"({verdict['prominence_db']:.1f} dB over its floor)"
        )
    else:
        print(
            f"  no fault line stands 10 dB over its floor (most prominent: "
            f"{verdict['most_prominent']}, {_or_na(verdict['prominence_db'], '.1f')} dB)"
        )
    print("  strongest envelope peaks:")
    for p in r["envelope_peaks"]:
        print(
            f"    {p['frequency_hz']:8.2f} Hz  {p['amplitude']:.3e} m/s^2  "
            f"{_or_na(p['prominence_db'], '5.1f')} dB  {p['match'] or '-'}"
        )


def inspect_command(args: argparse.Namespace) -> int:
    """Run ``inspect``: print the report, write ``--json``; exit code 0, or 2 on bad input."""
    # lazy: numpy/scipy (the parsers, the signal features)
    from app.recordings.formats import RecordingError
    from app.recordings.recording_report import inspect_recording
    from engine.signals import FAULT_LINES

    try:
        path: Path = args.file
        problem = args.json_out and output_file_problem(args.json_out, "--json")
        if problem:
            raise UsageError(problem)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None
        result = inspect_recording(
            data,
            filename=path.name,
            sample_rate_hz=args.sample_rate_hz,
            speed_rpm=args.speed_rpm,
            units=args.units,
            variable=args.variable,
            design=_load_design(args.design),
            band_hz=_parse_band(args.band),
            n_peaks=args.peaks,
        )
    except RecordingError as exc:
        hint = {
            "sample_rate_hz": " (on the command line: --sample-rate-hz N)",
            "variable": " (on the command line: --variable NAME)",
        }.get(exc.field or "", "")
        raise UsageError(f"{args.file}: {exc}{hint}") from None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _print_report(args.file, result, FAULT_LINES)
    if args.json_out is not None:
        args.json_out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json_out}")
    return 0
