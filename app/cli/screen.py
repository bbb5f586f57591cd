"""`bearing-screen screen LOT.zip`: the whole screening offline, no server.

Reads a lot zip (``manifest.csv`` + recordings, :func:`app.recordings.parsers.iter_lot_zip`)
one recording at a time with a progress bar, takes each recording's rms with
:func:`engine.screening.measurement_rms` (as the service does: plain, the rms stored at
ingest; with ``--criterion model`` in the model's measurement band ``band_hz`` when its
params set one, as the service then takes it from the stored raw files), derives or
takes the criterion, screens every bearing (:func:`engine.screening.screen`),
prints a table and a summary, and writes ``--json`` / ``--csv`` / ``--report``.

Criterion, in this order of precedence:

- ``--reference-speed RPM --fault-speed RPM``: by hand;
- ``--criterion references``: from the lot's reference bearings;
- ``--criterion model --design design.json [--params params.json]``: the paper's
  three-step method (calibrate, x1.5, sweep), on ``--workers`` processes;
- none of these: references when the lot has nominal and under-lubricated ones,
  else exit 2 with what is missing.

Bad recordings (unreadable, wrong format, bad manifest line) are listed with
file, manifest line, column and what is wrong; the rest of the lot goes on.
Exit codes: 0 screened, 2 bad input (usage, unreadable zip, no criterion).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import zipfile
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from app.core.errors import output_file_problem
from app.recordings.parsers import LotEntry, LotError, LotZipError, iter_lot_zip, read_lot_manifest
from engine.design import BearingDesign, ParameterError, design_from_json
from engine.screening import (
    Criterion,
    CriterionError,
    Measurement,
    ScreeningResult,
    criterion_from_model,
    criterion_from_references,
    manual_criterion,
    measurement_rms,
    screen,
    speed_key,
)

__all__ = [
    "LotReading",
    "add_parser",
    "choose_criterion",
    "main_for_test",
    "print_result",
    "read_lot",
    "result_json",
    "screen_command",
    "write_report",
]


class _UsageError(Exception):
    """Bad input on the command line or in a file it names; printed, exit code 2."""


@dataclass(frozen=True)
class LotReading:
    """What was read from a lot zip.

    Attributes
    ----------
    measurements : list of Measurement
        One per recording that could be used.
    problems : list of LotError
        Every manifest line or recording that could not be used (file, row, column, message),
        problems of the whole lot first, then by manifest line.
    n_rows : int
        Valid manifest lines (recordings attempted).
    """

    measurements: list[Measurement]
    problems: list[LotError]
    n_rows: int


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``screen`` on the subcommand parsers of ``bearing-screen``."""
    p = sub.add_parser(
        "screen",
        help="screen a lot zip offline: R and a verdict per bearing",
        description="Screen every bearing of a lot zip (manifest.csv + recordings) for an "
        "under-lubricated condition: R = rms(s_ref) / rms(s_fault), pass when R > threshold.",
    )
    p.add_argument("lot", type=Path, metavar="LOT.zip", help="the lot zip")
    p.add_argument("--reference-speed", type=float, metavar="RPM", help="s_ref by hand [rpm]")
    p.add_argument("--fault-speed", type=float, metavar="RPM", help="s_fault by hand [rpm]")
    p.add_argument(
        "--criterion",
        choices=("references", "model"),
        help="derive the speeds from the lot's reference bearings, or from the model",
    )
    p.add_argument("--design", type=Path, help="design JSON (needed by --criterion model)")
    p.add_argument("--params", type=Path, help="model params JSON (--criterion model)")
    p.add_argument("--threshold", type=float, default=1.0, help="pass when R > this (default 1.0)")
    p.add_argument(
        "--under-factor",
        type=float,
        default=1.5,
        help="k_b multiplier of an under-lubricated bearing (--criterion model; default 1.5)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes for the model (--criterion model; default: all cores)",
    )
    p.add_argument("--json", type=Path, dest="json_out", help="write the result JSON here")
    p.add_argument("--csv", type=Path, dest="csv_out", help="write one CSV row per bearing here")
    p.add_argument("--report", type=Path, help="write a self-contained HTML report here")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=screen_command)
    return p


# --- Reading the lot ------------------------------------------------------------------------
def _count_rows(path: Path) -> tuple[int, int]:
    """(valid manifest lines, manifest problems) of the zip (for the progress bar's total)."""
    with zipfile.ZipFile(path) as zf:
        rows, errors = read_lot_manifest(zf)
    return len(rows), len(errors)


def read_lot(
    path: Path,
    *,
    band_hz: tuple[float, float] | None = None,
    progress: Callable[[int], None] | None = None,
) -> LotReading:
    """Every usable recording's rms as a Measurement, and every problem, from a lot zip.

    Parameters
    ----------
    path : Path
        The lot zip.
    band_hz : (float, float), optional
        Measurement band [Hz] for the rms (the model's band, when it has one).
    progress : callable, optional
        Called with 1 after each manifest line handled (a tqdm ``update``).

    Returns
    -------
    LotReading

    Raises
    ------
    LotZipError
        Not a zip, or no usable manifest.
    """
    try:
        n_rows, n_manifest_errors = _count_rows(path)
    except (zipfile.BadZipFile, OSError):
        n_rows, n_manifest_errors = 0, 0  # iter_lot_zip raises with the reason
    measurements: list[Measurement] = []
    problems: list[LotError] = []
    first_line: dict[tuple[str, float, str], int] = {}  # (serial, speed, sha256) -> manifest line
    roles: dict[str, tuple[str, float | None, int]] = {}  # serial -> (role, grease, first line)
    for item in iter_lot_zip(path):
        if isinstance(item, LotError):
            problems.append(item)  # the manifest's own problems come first
            if len(problems) > n_manifest_errors and progress is not None:
                progress(1)
            continue
        grease = item.grease_fraction if item.role == "reference" else None  # else ignored
        role_line = roles.setdefault(item.serial, (item.role, grease, item.row))
        if role_line[:2] != (item.role, grease):
            # As the service: the bearing keeps the role of its first line; say which line differs.
            role, grease_first, first = role_line
            problems.append(
                LotError(
                    item.file,
                    item.row,
                    "role" if role != item.role else "grease_fraction",
                    f"Bearing {item.serial} is role {role} (grease_fraction {grease_first}) on manifest "
                    f"line {first}, but this line says role {item.role} (grease_fraction "
                    f"{grease}); one bearing has one role. The recording was used "
                    f"with the first line's role; correct the manifest.",
                    warning=True,
                )
            )
            item = replace(item, role=role, grease_fraction=grease_first)
        line = first_line.setdefault((item.serial, item.speed_rpm, item.sha256), item.row)
        if line != item.row:
            # As the service: the same bytes for the same bearing and speed count once.
            problem = LotError(
                item.file,
                item.row,
                "file",
                f"The recording has the same bytes as the one on manifest line {line} (bearing "
                f"{item.serial} at {item.speed_rpm:g} rpm); one recording counts once, not as "
                f"another repeat. Remove the duplicate line, or name the repeat's own recording.",
            )
        else:
            problem = _measure(item, band_hz, measurements)
        if problem is not None:
            problems.append(problem)
        if progress is not None:
            progress(1)
    problems.sort(key=lambda p: (p.row is not None, p.row or 0))  # lot-wide first, then by line
    return LotReading(measurements, problems, n_rows)


def _measure(
    entry: LotEntry, band_hz: tuple[float, float] | None, out: list[Measurement]
) -> LotError | None:
    """Append the entry's Measurement to ``out``, or return why it cannot be used."""
    band = band_hz
    if band is not None and band[1] >= 0.5 * entry.sample_rate_hz:
        column = "sample_rate_hz"  # measurement_rms says why: the rate is below the band's
    else:
        column = None
    try:
        value = measurement_rms(entry.samples_m_s2, entry.sample_rate_hz, band)
        out.append(
            Measurement(
                serial=entry.serial,
                role=entry.role,
                grease_fraction=entry.grease_fraction,
                speed_rpm=float(entry.speed_rpm),
                repeat=int(entry.repeat),
                rms_m_s2=value,
                band_hz=band,
            )
        )
    except ValueError as exc:
        return LotError(entry.file, entry.row, column, str(exc))
    return None


# --- The criterion --------------------------------------------------------------------------
def _load_json(path: Path | None, what: str) -> dict[str, Any] | None:
    """A JSON object from a file, or None without a path."""
    if path is None:
        return None
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise _UsageError(f"--{what}: file {path} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise _UsageError(f"--{what}: cannot read {path} ({exc})") from None
    except json.JSONDecodeError as exc:
        raise _UsageError(f"--{what}: {path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise _UsageError(f"--{what}: {path} must hold a JSON object")
    return data


def _check_args(args: argparse.Namespace) -> None:
    """Refuse contradictory or incomplete criterion options."""
    manual = (args.reference_speed, args.fault_speed)
    if (manual[0] is None) != (manual[1] is None):
        raise _UsageError("give both --reference-speed and --fault-speed, or neither")
    if manual[0] is not None and args.criterion is not None:
        raise _UsageError("give either the speeds by hand or --criterion, not both")
    if args.criterion == "model" and args.design is None:
        raise _UsageError("--criterion model needs --design design.json (the lot's bearing design)")
    if args.criterion != "model" and (args.design is not None or args.params is not None):
        raise _UsageError("--design and --params are used only with --criterion model")
    if not (math.isfinite(args.threshold) and args.threshold > 0):
        raise _UsageError(f"--threshold must be > 0 and finite, got {args.threshold}")
    for option, value in (
        ("--reference-speed", args.reference_speed),
        ("--fault-speed", args.fault_speed),
    ):
        # Named by the option here; the engine's message would name its field.
        if value is not None and not (math.isfinite(value) and 0 < value <= 100_000):
            raise _UsageError(f"{option} must be a speed > 0 and <= 100000 rpm, got {value}")
    if args.under_factor is not None and not (
        math.isfinite(args.under_factor) and args.under_factor > 0
    ):
        raise _UsageError(f"--under-factor must be > 0 and finite, got {args.under_factor}")
    if args.workers < 1:
        raise _UsageError(f"--workers must be >= 1, got {args.workers}")
    for option, out in (
        ("--json", args.json_out),
        ("--csv", args.csv_out),
        ("--report", args.report),
    ):
        problem = out and output_file_problem(out, option)  # before the work, not after
        if problem:
            raise _UsageError(problem)


def _reference_counts(measurements: list[Measurement]) -> tuple[int, int]:
    """(nominal references, under-lubricated references) by distinct serial."""
    nominal = {
        m.serial for m in measurements if m.role == "reference" and (m.grease_fraction or 0) >= 1
    }
    under = {
        m.serial
        for m in measurements
        if m.role == "reference" and m.grease_fraction is not None and m.grease_fraction < 1
    }
    return len(nominal), len(under)


def choose_criterion(
    args: argparse.Namespace,
    measurements: list[Measurement],
    *,
    design: BearingDesign | None = None,
    params: Any = None,
    quiet: bool = False,
) -> Criterion:
    """The criterion the options ask for (module docstring); CriterionError when impossible."""
    if args.reference_speed is not None:
        try:
            crit = manual_criterion(args.reference_speed, args.fault_speed, args.threshold)
        except ValueError as exc:
            raise _UsageError(str(exc)) from None
        measured = {speed_key(m.speed_rpm) for m in measurements}
        for option, speed in (
            ("--reference-speed", crit.reference_speed_rpm),
            ("--fault-speed", crit.fault_speed_rpm),
        ):
            if speed_key(speed) not in measured:
                listed = ", ".join(
                    speed_key(v) for v in sorted({m.speed_rpm for m in measurements})
                )
                raise _UsageError(
                    f"{option} {speed:g}: the lot has no usable recording at {speed:g} rpm, so "
                    f"every bearing would be incomplete. Its measured speeds [rpm]: {listed}"
                )
        return crit
    mode = args.criterion
    if mode is None:
        n_nom, n_under = _reference_counts(measurements)
        if n_nom and n_under:
            mode = "references"
        else:
            missing = []
            if not n_nom:
                missing.append("nominal reference bearings (role reference, grease_fraction 1.0)")
            if not n_under:
                missing.append(
                    "under-lubricated reference bearings (role reference, grease_fraction < 1)"
                )
            raise CriterionError(
                "no criterion given, and the lot cannot supply one: it has no "
                + " and no ".join(missing)
                + f" ({n_nom} nominal, {n_under} under-lubricated references). Give "
                "--reference-speed RPM --fault-speed RPM, or --criterion model --design design.json"
            )
    if mode == "references":
        return criterion_from_references(measurements, args.threshold)
    assert design is not None and params is not None
    with tqdm(
        total=100,
        desc="model",
        unit="%",
        disable=quiet,
        bar_format="{l_bar}{bar}| {elapsed}<{remaining}",
    ) as bar:

        def progress(fraction: float) -> None:
            bar.n = round(100 * fraction)
            bar.refresh()

        kwargs = {"threshold": args.threshold, "under_lubrication_factor": args.under_factor}
        if args.workers > 1:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(args.workers, mp_context=ctx) as pool:
                return criterion_from_model(
                    measurements, design, params, progress=progress, executor=pool, **kwargs
                )
        return criterion_from_model(measurements, design, params, progress=progress, **kwargs)


# --- Output ---------------------------------------------------------------------------------
def _fmt(x: float | None, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def _percent(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def _problem_json(p: LotError) -> dict[str, Any]:
    return {
        "file": p.file,
        "row": p.row,
        "column": p.column,
        "message": p.message,
        "warning": p.warning,
    }


def result_json(result: ScreeningResult, problems: list[LotError]) -> dict[str, Any]:
    """``result.to_json()`` with the unusable recordings listed in ``summary.problems``."""
    out = result.to_json()
    out["summary"] = {**out["summary"], "problems": [_problem_json(p) for p in problems]}
    return out


def print_result(result: ScreeningResult, problems: list[LotError], n_rows: int, file=None) -> None:
    """The table of bearings, the summary and the problems, for people."""
    file = file or sys.stdout
    width = max([len("serial"), *(len(b.serial) for b in result.bearings)])
    print(f"{'serial':<{width}}  {'role':<9}  {'R':>8}  {'u_R':>7}  verdict", file=file)
    for b in result.bearings:
        note = f"  ({b.note})" if b.note else ""
        print(
            f"{b.serial:<{width}}  {b.role:<9}  {_fmt(b.ratio):>8}  {_fmt(b.ratio_uncertainty):>7}  "
            f"{b.verdict}{note}",
            file=file,
        )
    s = result.summary
    c = s["counts"]
    print("", file=file)
    print(
        f"bearings: {s['n_bearings']} ({c['pass']} pass, {c['fail']} fail, {c['marginal']} marginal, "
        f"{c['incomplete']} incomplete)",
        file=file,
    )
    rate = s["pass_rate"]
    print(
        f"pass rate: {'-' if rate is None else f'{100 * rate:.1f}%'} "
        f"(pass / bearings with a verdict other than incomplete)",
        file=file,
    )
    unknown = s["by_role"].get("unknown")
    if unknown and s["by_role"].get("reference"):
        ur = unknown["pass_rate"]
        print(
            f"  bearings to screen: {unknown['n']}, pass rate {'-' if ur is None else f'{100 * ur:.1f}%'}; "
            f"references agree with their grease: {_percent(s['reference_agreement'])}",
            file=file,
        )
    print(f"criterion: {result.criterion.describe()}", file=file)
    crit = result.criterion
    if crit.reference_peak_rpm is not None and crit.fault_peak_rpm is not None:
        print(
            f"  refined peaks: {crit.reference_peak_rpm:.0f} rpm (reference), "
            f"{crit.fault_peak_rpm:.0f} rpm (fault)",
            file=file,
        )
    if crit.source == "references" and (
        crit.details.get("reference_peak_at_edge") or crit.details.get("fault_peak_at_edge")
    ):
        print(
            "  warning: a reference group's highest median rms is at the edge of its measured "
            "speeds, so its true peak may lie outside them (measure speeds on both sides)",
            file=file,
        )
    if crit.source == "model":
        d = crit.details
        print(
            f"  calibrated on {d['calibrated_on']}: k_b x {d['calibration_factor']:.3f}, "
            f"under-lubricated x {d['under_lubrication_factor']:g}: model peaks "
            f"{d['model_nominal_peak_rpm']:.0f} / {d['model_fault_peak_rpm']:.0f} rpm",
            file=file,
        )
        if any(d["model_peak_at_edge"]):
            print(
                "  warning: a model peak is at the edge of the measured speed range; "
                "the true peak may lie outside it (measure a wider range)",
                file=file,
            )
    if result.roc is not None:
        roc = result.roc
        print(
            f"ROC on {roc.n_nominal} nominal + {roc.n_under_lubricated} under-lubricated references: "
            f"AUC {roc.auc:.3f}, best threshold {roc.best_threshold:.3f} (Youden's J {roc.best_j:.2f}); "
            f"at threshold {roc.default_threshold:g}: TPR {roc.default_tpr:.2f}, FPR {roc.default_fpr:.2f}",
            file=file,
        )
    refused = [p for p in problems if not p.warning]
    warnings = [p for p in problems if p.warning]
    if refused:
        print(f"\n{len(refused)} problem(s) in the lot; these recordings were not used:", file=file)
        for p in refused:
            print(f"  {p}", file=file)
    if warnings:
        print(f"\n{len(warnings)} warning(s) (nothing was left out for these):", file=file)
        for p in warnings:
            print(f"  {p}", file=file)
    n_used = sum(
        n for by in result.summary["groups"].values() for n in (st["n"] for st in by.values())
    )
    print(f"recordings used: {n_used} of {n_rows} valid manifest lines", file=file)


def write_report(
    result: ScreeningResult, path: Path, problems: list[LotError] | None = None
) -> Path:
    """A self-contained HTML report of a screening (plotly.js inlined once; opens offline).

    The shared lot report of :func:`app.reports.service.build_lot_report_html`
    (summary, criterion, the lot figures, the bearings) plus the problems.

    Parameters
    ----------
    result : ScreeningResult
    path : Path
        The HTML file to write.
    problems : list of LotError, optional
        Unusable recordings, listed in the report.

    Returns
    -------
    Path
    """
    from app.reports.service import LotReportData, build_lot_report_html

    path = Path(path)
    # The report lists its problems under "Recordings not used": warnings left nothing out.
    js = result_json(result, [p for p in problems or [] if not p.warning])
    # The lot's name is not known here: the report says "Lot screening report".
    data = LotReportData(code="", source_note="screened offline with bearing-screen screen")
    path.write_text(build_lot_report_html(js, data), encoding="utf-8")
    return path


# --- The command ----------------------------------------------------------------------------
def screen_command(args: argparse.Namespace) -> int:
    """Run ``screen``; exit code 0, or 2 on bad input."""
    try:
        _check_args(args)
        design = params = None
        if args.criterion == "model":
            from engine.dynamics import params_from_json

            try:
                design = design_from_json(_load_json(args.design, "design"))
                params = params_from_json(_load_json(args.params, "params"), design)
            except ParameterError as exc:
                raise _UsageError(f"model: {exc}") from None
        if not args.lot.is_file():
            raise _UsageError(f"{args.lot}: no such file")
        band = getattr(params, "band", None)
        try:
            n_rows = _count_rows(args.lot)[0]
        except (zipfile.BadZipFile, OSError):
            n_rows = 0  # iter_lot_zip says what is wrong
        with tqdm(total=n_rows, desc="recordings", unit="rec", disable=args.quiet) as bar:
            reading = read_lot(args.lot, band_hz=band, progress=bar.update)
        if not reading.measurements:
            for p in reading.problems:
                print(f"  {p}", file=sys.stderr)
            if not reading.n_rows and not any(not p.warning for p in reading.problems):
                raise _UsageError(
                    f"{args.lot}: manifest.csv lists no recordings (it has only its header); add "
                    "one line per recording: serial,speed_rpm,file"
                )
            raise _UsageError(f"{args.lot}: no usable recording in the lot")
        try:
            criterion = choose_criterion(
                args, reading.measurements, design=design, params=params, quiet=args.quiet
            )
        except (CriterionError, _UsageError):
            for p in reading.problems:  # what was left out may be why there is no criterion
                if not p.warning:
                    print(f"  {p}", file=sys.stderr)
            raise
        result = screen(reading.measurements, criterion)
    except LotZipError as exc:
        print(f"error: {args.lot}: {exc}", file=sys.stderr)
        return 2
    except (CriterionError, _UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # e.g. one serial with two roles in the manifest
        print(f"error: {args.lot}: {exc}", file=sys.stderr)
        return 2
    print_result(result, reading.problems, reading.n_rows)
    if args.json_out is not None:
        args.json_out.write_text(
            json.dumps(result_json(result, reading.problems), indent=1, allow_nan=False)
        )
        print(f"wrote {args.json_out}")
    if args.csv_out is not None:
        args.csv_out.write_text(result.to_csv())
        print(f"wrote {args.csv_out}")
    if args.report is not None:
        write_report(result, args.report, reading.problems)
        print(f"wrote {args.report}")
    return 0


def main_for_test(argv: list[str]) -> int:
    """Parse ``argv`` (without the leading 'screen') and run; for tests without app.cli."""
    parser = argparse.ArgumentParser(prog="bearing-screen")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["screen", *argv])
    return int(args.func(args))
