"""`bearing-screen screen LOT.zip`: the whole screening offline, no server.

Parses the options, screens the lot with :mod:`app.lots.offline` (read the zip with a
progress bar, take or derive the criterion, screen every bearing), prints a table and a
summary, and writes ``--json`` / ``--csv`` / ``--report``.

Criterion, in this order of precedence:

- ``--reference-speed RPM --fault-speed RPM``: by hand;
- ``--criterion references``: from the lot's reference bearings;
- ``--criterion model --design design.json [--params params.json]``: the paper's
  three-step method (calibrate, x1.5, sweep), on ``--workers`` processes or the Dask
  cluster of ``--executor tcp://host:port``;
- none of these: references when the lot has nominal and under-lubricated ones,
  else exit 2 with what is missing.

Each bearing's stiffness factor k / k_b is fitted to its whole rms-speed curve
(docs/MODEL.md section 7): to the model's curves for ``--design`` (one batched sweep,
with any criterion; give the lot's design to get the service's verdicts), else to the
references' measured curves; it rules the verdict when its fit is valid, R otherwise.

Bad recordings (unreadable, wrong format, bad manifest line) are listed with
file, manifest line, column and what is wrong; the rest of the lot goes on.
Exit codes: 0 screened, 2 bad input (usage, unreadable zip, no criterion).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import zipfile
from collections.abc import Iterator
from concurrent.futures import Executor
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.cli._console import (
    JsonFileError,
    SubParsers,
    UsageError,
    count_bar,
    format_optional,
    fraction_bar,
    load_json_file,
    output_file_problem,
)

if TYPE_CHECKING:
    from app.lots.offline import LotReading
    from app.recordings.formats import LotError
    from engine.screening import Criterion, ScreeningResult

__all__ = ["add_parser", "print_result", "screen_command"]


def add_parser(sub: SubParsers) -> argparse.ArgumentParser:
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
    p.add_argument(
        "--design",
        type=Path,
        help="design JSON (needed by --criterion model; with any criterion, the model's curves "
        "for the stiffness factor)",
    )
    p.add_argument("--params", type=Path, help="model params JSON (with --design)")
    p.add_argument("--threshold", type=float, default=1.0, help="pass when R > this (default 1.0)")
    p.add_argument(
        "--under-factor",
        type=float,
        default=1.5,
        help="k_b multiplier of an under-lubricated bearing (the model's criterion and the "
        "stiffness factor's threshold; default 1.5)",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes for the model (--criterion model, --design; default: all cores)",
    )
    where.add_argument(
        "--executor",
        metavar="tcp://HOST:PORT",
        help="run the model on a Dask cluster instead (--criterion model; needs the "
        "cluster extra; BEARING_SCREEN_EXECUTOR_TIMEOUT_S, default 5 s)",
    )
    p.add_argument("--json", type=Path, dest="json_out", help="write the result JSON here")
    p.add_argument("--csv", type=Path, dest="csv_out", help="write one CSV row per bearing here")
    p.add_argument("--report", type=Path, help="write a self-contained HTML report here")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=screen_command)
    return p


# --- The options ----------------------------------------------------------------------------
def _check_criterion_options(args: argparse.Namespace) -> None:
    """Refuse contradictory or incomplete criterion options."""
    manual = (args.reference_speed, args.fault_speed)
    if (manual[0] is None) != (manual[1] is None):
        raise UsageError("give both --reference-speed and --fault-speed, or neither")
    if manual[0] is not None and args.criterion is not None:
        raise UsageError("give either the speeds by hand or --criterion, not both")
    if args.criterion == "model" and args.design is None:
        raise UsageError("--criterion model needs --design design.json (the lot's bearing design)")
    if args.params is not None and args.design is None:
        raise UsageError("--params needs --design design.json (the model they parameterise)")
    if args.executor and args.design is None:
        raise UsageError("--executor runs the model: it needs --design design.json")


def _check_numbers_and_outputs(args: argparse.Namespace) -> None:
    """Refuse a number out of range, named by its option, and an output that cannot be written."""
    if not (math.isfinite(args.threshold) and args.threshold > 0):
        raise UsageError(f"--threshold must be > 0 and finite, got {args.threshold}")
    for option, value in (
        ("--reference-speed", args.reference_speed),
        ("--fault-speed", args.fault_speed),
    ):
        # Named by the option here; the engine's message would name its field.
        if value is not None and not (math.isfinite(value) and 0 < value <= 100_000):
            raise UsageError(f"{option} must be a speed > 0 and <= 100000 rpm, got {value}")
    if args.under_factor is not None and not (
        math.isfinite(args.under_factor) and args.under_factor > 0
    ):
        raise UsageError(f"--under-factor must be > 0 and finite, got {args.under_factor}")
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    for option, out in (
        ("--json", args.json_out),
        ("--csv", args.csv_out),
        ("--report", args.report),
    ):
        problem = out and output_file_problem(out, option)  # before the work, not after
        if problem:
            raise UsageError(problem)


# --- The work -------------------------------------------------------------------------------
def _read(args: argparse.Namespace, band_hz: tuple[float, float] | None) -> LotReading:
    """The lot read with a progress bar; refused when no recording of it can be used."""
    # lazy: numpy/scipy (the parsers, engine.screening)
    from app.lots.offline import count_rows, read_lot

    if not args.lot.is_file():
        raise UsageError(f"{args.lot}: no such file")
    try:
        n_rows = count_rows(args.lot)[0]
    except (zipfile.BadZipFile, OSError):
        n_rows = 0  # iter_lot_zip says what is wrong
    with count_bar(n_rows, "recordings", "rec", disable=args.quiet) as advance:
        reading = read_lot(args.lot, band_hz=band_hz, progress=advance)
    reason = reading.unusable_reason()
    if reason is not None:
        _print_problems_to_stderr(reading.problems, warnings=True)
        raise UsageError(f"{args.lot}: {reason}")
    return reading


def _criterion(
    args: argparse.Namespace, reading: LotReading, design: Any, params: Any
) -> Criterion:
    """The criterion the options ask for; what was left out is listed when there is none."""
    # lazy: numpy/scipy (engine.screening, the model)
    from app.lots.offline import ScreeningInputError, choose_criterion
    from engine.screening import CriterionError

    options: dict[str, Any] = {
        "reference_speed_rpm": args.reference_speed,
        "fault_speed_rpm": args.fault_speed,
        "mode": args.criterion,
        "threshold": args.threshold,
        "under_factor": args.under_factor,
        "design": design,
        "params": params,
        "workers": args.workers,
    }
    try:
        if args.criterion != "model":
            return choose_criterion(reading.measurements, **options)
        with (
            _model_executor(args.executor) as executor,
            fraction_bar("model", disable=args.quiet) as progress,
        ):
            return choose_criterion(
                reading.measurements, progress=progress, executor=executor, **options
            )
    except (CriterionError, ScreeningInputError):
        # What was left out may be why there is no criterion.
        _print_problems_to_stderr(reading.problems, warnings=False)
        raise


def _family(
    args: argparse.Namespace, reading: LotReading, criterion: Criterion, design: Any, params: Any
) -> Any:
    """The model's curve family for ``--design`` (one batched sweep), else None (the references')."""
    # lazy: numpy/scipy (engine.screening, the model)
    from app.lots.offline import model_family

    if design is None:
        return None
    with (
        _model_executor(args.executor) as executor,
        fraction_bar("curves", disable=args.quiet) as progress,
    ):
        return model_family(
            reading.measurements,
            criterion,
            design,
            params,
            under_factor=args.under_factor,
            workers=args.workers,
            progress=progress,
            executor=executor,
        )


@contextmanager
def _model_executor(address: str | None) -> Iterator[Executor | None]:
    """The Dask cluster of ``--executor`` for the model's batches (None: local processes).

    Raises
    ------
    UsageError
        No scheduler answers, ``distributed`` is missing, a bad setting, or a worker was
        lost while the model ran (said in one line).
    """
    if not address:
        yield None
        return
    # lazy: pydantic (the settings) and the cluster client (distributed, only with --executor)
    from app.cli._config import ConfigError, load_settings
    from app.jobs.cluster import ClusterError, WorkerLost, connect

    try:
        executor = connect(address, load_settings().executor_timeout_s)
    except (ConfigError, ClusterError) as exc:
        raise UsageError(str(exc)) from None
    try:
        yield executor
    except WorkerLost as exc:
        raise UsageError(f"{exc}; the model did not finish, run the command again") from None
    finally:
        executor.shutdown(cancel_futures=True)


def _print_problems_to_stderr(problems: list[LotError], *, warnings: bool) -> None:
    for p in problems:
        if warnings or not p.warning:
            print(f"  {p}", file=sys.stderr)


# --- Output ---------------------------------------------------------------------------------
def _percent(x: float | None, spec: str = ".0f") -> str:
    return "-" if x is None else f"{100 * x:{spec}}%"


def _factor_text(b: Any) -> str:
    """``1.023 [0.998, 1.049]`` or ``-``."""
    if b.stiffness_factor is None or b.stiffness_factor_interval is None:
        return "-"
    lo, hi = b.stiffness_factor_interval
    return f"{b.stiffness_factor:.3f} [{lo:.3f}, {hi:.3f}]"


def _print_bearings(result: ScreeningResult, file: Any) -> None:
    """One line per bearing: serial, role ("to screen" or "reference"), R, u_R and R's verdict,
    the stiffness factor with its interval and its verdict, the verdict (by which, and why)."""
    # lazy: the wording imports engine.screening (numpy), not needed for --help
    from app.reports.wording import ROLE_WORDS

    width = max([len("serial"), *(len(b.serial) for b in result.bearings)])
    print(
        f"{'serial':<{width}}  {'role':<9}  {'R':>8}  {'u_R':>7}  {'R says':<10}  "
        f"{'k/k_b [95 % interval]':<23}  {'k says':<8}  verdict",
        file=file,
    )
    for b in result.bearings:
        note = f"  ({b.note})" if b.note else ""
        ratio, u_ratio = (
            format_optional(b.ratio, ".3f"),
            format_optional(b.ratio_uncertainty, ".3f"),
        )
        by = "k" if b.verdict_basis.startswith("stiffness_factor") else "R"
        print(
            f"{b.serial:<{width}}  {ROLE_WORDS.get(b.role, b.role):<9}  {ratio:>8}  {u_ratio:>7}  "
            f"{b.ratio_verdict or '-':<10}  {_factor_text(b):<23}  {b.stiffness_verdict or '-':<8}  "
            f"{b.verdict} (by {by}){note}",
            file=file,
        )


def _print_stiffness(result: ScreeningResult, file: Any) -> None:
    """Where the curves came from, the factor's threshold and which verdict rules."""
    st = result.summary.get("stiffness") or {}
    fam, thr = st.get("family"), st.get("threshold")
    if fam is None or thr is None:
        print("stiffness factor: not fitted (no design and no references of both kinds)", file=file)
        return
    print(
        f"stiffness factor: fitted to the {fam['source']}' curves ({fam['n_factors']} factors "
        f"{fam['factor_range'][0]:.2f}-{fam['factor_range'][1]:.2f}); {thr['description']}",
        file=file,
    )
    print(f"  which rules: {result.summary['verdict_rule']}", file=file)


def _print_counts(result: ScreeningResult, file: Any) -> None:
    """The bearings to screen by verdict and their pass rate, then the references' line
    and the counts of every bearing."""
    # lazy: the wording imports engine.screening (numpy), not needed for --help
    from app.reports.wording import references_line, role_summary

    s = result.summary
    roles = role_summary(s)
    mine, c = roles["to_screen"], roles["to_screen"]["counts"]
    print("", file=file)
    print(
        f"bearings to screen: {mine['n']} ({c['pass']} pass, {c['fail']} fail, "
        f"{c['marginal']} marginal, {c['incomplete']} incomplete)",
        file=file,
    )
    print(
        f"pass rate: {_percent(mine['pass_rate'], '.1f')} "
        f"(pass / bearings to screen with a verdict other than incomplete)",
        file=file,
    )
    refs = references_line(roles["references"])
    if refs:
        a = s["counts"]
        print(f"{refs}", file=file)
        print(
            f"  all {s['n_bearings']} bearings, references included: {a['pass']} pass, "
            f"{a['fail']} fail, {a['marginal']} marginal, {a['incomplete']} incomplete",
            file=file,
        )


def _print_criterion(crit: Criterion, file: Any) -> None:
    """The criterion, its refined peaks and its warnings."""
    print(f"criterion: {crit.describe()}", file=file)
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


def _print_roc(result: ScreeningResult, file: Any) -> None:
    """The ROC of R on the references, when there is one."""
    roc = result.roc
    if roc is None:
        return
    print(
        f"ROC on {roc.n_nominal} nominal + {roc.n_under_lubricated} under-lubricated references: "
        f"AUC {roc.auc:.3f}, best threshold {roc.best_threshold:.3f} (Youden's J {roc.best_j:.2f}); "
        f"at threshold {roc.default_threshold:g}: TPR {roc.default_tpr:.2f}, FPR {roc.default_fpr:.2f}",
        file=file,
    )


def _print_problems(
    result: ScreeningResult, problems: list[LotError], n_rows: int, file: Any
) -> None:
    """The recordings not used, the warnings, and how many recordings were used."""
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


def print_result(
    result: ScreeningResult, problems: list[LotError], n_rows: int, file: Any = None
) -> None:
    """The table of bearings, the summary and the problems, for people."""
    file = file or sys.stdout
    _print_bearings(result, file)
    _print_counts(result, file)
    _print_criterion(result.criterion, file)
    _print_stiffness(result, file)
    _print_roc(result, file)
    _print_problems(result, problems, n_rows, file)


def _write_outputs(args: argparse.Namespace, result: ScreeningResult, reading: LotReading) -> None:
    """``--json``, ``--csv`` and ``--report``, each said when written."""
    # lazy: numpy/scipy (app.lots.offline, engine.screening)
    from app.lots.offline import result_json, write_report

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


# --- The command ----------------------------------------------------------------------------
def screen_command(args: argparse.Namespace) -> int:
    """Run ``screen``; exit code 0, or 2 on bad input."""
    # lazy: numpy/scipy (the engine, the parsers)
    from app.designs.model import model_from_json
    from app.lots.offline import ScreeningInputError
    from app.recordings.formats import LotZipError
    from engine.design import ParameterError
    from engine.screening import CriterionError, screen

    try:
        _check_criterion_options(args)
        _check_numbers_and_outputs(args)
        design = params = None
        if args.design is not None:
            try:
                design, params = model_from_json(
                    load_json_file(args.design, "design"), load_json_file(args.params, "params")
                )
            except ParameterError as exc:
                raise UsageError(f"model: {exc}") from None
        reading = _read(args, params.band if args.criterion == "model" and params else None)
        criterion = _criterion(args, reading, design, params)
        family = _family(args, reading, criterion, design, params)
        result = screen(
            reading.measurements,
            criterion,
            family=family,
            under_lubrication_factor=args.under_factor,
            unmeasured=reading.unmeasured,
        )
    except LotZipError as exc:
        raise UsageError(f"{args.lot}: {exc}") from None
    except JsonFileError as exc:
        raise exc.option_error() from None
    except (CriterionError, ScreeningInputError) as exc:
        raise UsageError(str(exc)) from None
    except ValueError as exc:  # e.g. one serial with two roles in the manifest
        raise UsageError(f"{args.lot}: {exc}") from None
    print_result(result, reading.problems, reading.n_rows)
    _write_outputs(args, result, reading)
    return 0
