"""`bearing-screen sampling-plan`: the ISO 2859-1 single sampling plan for a lot, for QA.

From the lot size and inspection level, Table 1 gives the code letter; from the
letter and AQL, Table 2-A (normal), 2-B (tightened) or 2-C (reduced) gives the
sample size n, Ac and Re, after the tables' arrows. The work is
:func:`engine.sampling.sampling_plan`; this module checks the input (one line and
exit code 2 for what is not allowed), prints the plan and writes ``--json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from app.cli._console import SubParsers, UsageError, output_file_problem

__all__ = ["LEVELS", "SEVERITIES", "add_parser", "sampling_plan_command"]

# Written out so that --help does not import the engine (a test holds them to engine.sampling).
LEVELS = ("S-1", "S-2", "S-3", "S-4", "I", "II", "III")
SEVERITIES = ("normal", "tightened", "reduced")


def add_parser(sub: SubParsers) -> argparse.ArgumentParser:
    """Register the ``sampling-plan`` subcommand (``func=sampling_plan_command``) on ``sub``."""
    p = sub.add_parser(
        "sampling-plan",
        help="the ISO 2859-1 single sampling plan (n, Ac, Re) for a lot",
        description="ISO 2859-1 (= ANSI/ASQ Z1.4) single sampling: the code letter from the lot "
        "size and inspection level (Table 1), then the sample size n, acceptance number Ac and "
        "rejection number Re for the AQL (Tables 2-A normal, 2-B tightened, 2-C reduced), the "
        "tables' arrows followed. A sample as big as the lot means 100 %% inspection.",
    )
    p.add_argument("--lot-size", required=True, dest="lot_size", help="units in the lot (>= 2)")
    p.add_argument(
        "--level", default="II", help=f"inspection level: {', '.join(LEVELS)} (default II)"
    )
    p.add_argument(
        "--aql", required=True, help="acceptance quality limit, a column of Table 2-A (e.g. 1.0)"
    )
    p.add_argument(
        "--severity",
        default="normal",
        help=f"inspection severity: {', '.join(SEVERITIES)} (default normal)",
    )
    p.add_argument("--json", type=Path, dest="json_out", help="write the plan as JSON here")
    p.set_defaults(func=sampling_plan_command)
    return p


def _checked(args: argparse.Namespace) -> tuple[int, float]:
    """The lot size and AQL as numbers; UsageError naming what is allowed."""
    try:
        lot_size = int(args.lot_size)
    except ValueError:
        raise UsageError(f"--lot-size {args.lot_size!r}: give a whole number >= 2") from None
    if lot_size < 2:
        raise UsageError(f"--lot-size {lot_size}: a lot has at least 2 units; give >= 2")
    if args.level not in LEVELS:
        raise UsageError(f"--level {args.level!r}: use one of {', '.join(LEVELS)}")
    if args.severity not in SEVERITIES:
        raise UsageError(f"--severity {args.severity!r}: use one of {', '.join(SEVERITIES)}")
    try:
        aql = float(args.aql)
    except ValueError:
        aql = float("nan")
    problem = args.json_out and output_file_problem(args.json_out, "--json")
    if problem:
        raise UsageError(problem)
    return lot_size, aql


def _print_plan(plan: Any) -> None:
    print(
        f"ISO 2859-1 single sampling, {plan.severity} inspection (Table {plan.table}), "
        f"level {plan.level}, AQL {plan.aql}"
    )
    print(f"lot size {plan.lot_size}: code letter {plan.table_letter} (Table 1)")
    if plan.arrow is not None:
        print(
            f"arrow {plan.arrow} from {plan.table_letter} to {plan.code_letter}: "
            f"the plan of letter {plan.code_letter}"
        )
    print(
        f"sample size n = {plan.sample_size}, accept Ac = {plan.accept}, reject Re = {plan.reject}"
    )
    if plan.hundred_percent:
        print(f"the sample reaches the lot size: inspect all {plan.lot_size} units (100 %)")


def sampling_plan_command(args: argparse.Namespace) -> int:
    """Run ``sampling-plan``: print the plan, write ``--json``; exit code 0, or 2 on bad input."""
    # lazy: numpy/scipy (the OC curve's binomial), kept out of `bearing-screen --help`
    from engine.sampling import AQLS, sampling_plan

    try:
        lot_size, aql = _checked(args)
        if not any(abs(aql - a) <= 1e-9 * a for a in AQLS):
            allowed = ", ".join(f"{a:g}" for a in AQLS)
            raise UsageError(
                f"--aql {args.aql}: not a column of ISO 2859-1 Table 2-A; use one of {allowed}"
            )
        plan = sampling_plan(lot_size, args.level, aql, args.severity)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _print_plan(plan)
    if args.json_out is not None:
        args.json_out.write_text(json.dumps(plan.to_json(), indent=2) + "\n")
        print(f"wrote {args.json_out}")
    return 0
