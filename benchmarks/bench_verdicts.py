"""Validation study of the verdicts: R alone and the curve fit, on simulated lots.

Run from the repository root::

    .venv/bin/python benchmarks/bench_verdicts.py            # full study, writes docs/VALIDITY.md
    .venv/bin/python benchmarks/bench_verdicts.py --quick    # a few conditions, short model; prints only

The script holds the truth (:mod:`benchmarks._verdicts_lots`: each bearing's true
stiffness factor and grease); the code under test is :func:`engine.screening.screen`
with the references' criterion (R) and, given the model's family of curves
(:func:`engine.screening.family_from_model`), the per-bearing curve fit. Every
condition is a lot recipe (:class:`Condition`) changed one knob at a time from the
hard lot (:data:`HARD`); each is drawn ``--lots`` times with its own seed.

Per condition and rule, over the bearings to screen (24 per lot):

- errors per 24: decided verdicts that contradict the truth (pass for an
  under-lubricated bearing, fail for a nominal one);
- marginal per 24;
- accuracy: correct verdicts / bearings (a marginal one is not correct);
- confidently wrong: wrong / decided;
- AUC: the ROC area of the rule's score (1 / R, the fitted factor) against the
  truth, per lot (Mann-Whitney), averaged;
- far marginal: marginal bearings whose true factor is at least 10 % away from the
  factor threshold, per bearing;
- threshold errors: wrong verdicts that agree with the bearing's true factor against
  the factor threshold the screening used (the threshold sat on the wrong side of the
  bearing, not the estimate), and that threshold's mean and range over the lots;
- errors at the best threshold: per lot, the fewest wrong verdicts any threshold on the
  rule's score would give (hindsight, no marginal band): what the estimate alone allows.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._verdicts_lots import Condition, Lot, draw_lot, truth_family  # noqa: E402
from benchmarks._verdicts_report import write_doc  # noqa: E402
from engine.design import BearingDesign  # noqa: E402
from engine.dynamics import DEFAULT_PARAMS  # noqa: E402
from engine.screening import (  # noqa: E402
    CriterionError,
    criterion_from_references,
    manual_criterion,
    screen,
)

try:  # the curve fit and its factor threshold
    from engine.screening import family_from_model  # noqa: E402
except ImportError:  # pragma: no cover - before the fit existed
    family_from_model = None

DOC = ROOT / "docs" / "VALIDITY.md"
FIG_DIR = ROOT / "docs" / "validity"
SPEEDS_12 = (3300.0, 3480.0, 3560.0, 3650.0, 3740.0, 3815.0, 3890.0, 3960.0, 4030.0, 4100.0, 4200.0, 4300.0)  # fmt: skip
"""The hard lot's 12 speeds (those of benchmarks/bench_screen.py): dense around both peaks."""
SPEED_SETS = {
    "12 around the peaks": SPEEDS_12,
    "4 at the peaks": (3740.0, 3815.0, 3890.0, 3960.0),
    "6 (app.simulation)": (3480.0, 3650.0, 3815.0, 3960.0, 4100.0, 4300.0),
    "12 even 3000-4600": tuple(float(v) for v in np.linspace(3000.0, 4600.0, 12).round()),
    "24 even 3400-4400": tuple(float(v) for v in np.linspace(3400.0, 4400.0, 24).round()),
}
HARD = Condition("hard lot", speeds_rpm=SPEEDS_12, speeds_label="12 around the peaks")
"""The hard lot: nominal 8 % (2 of 24 at 1.20-1.25), under-lubricated 1.45 x +-10 %,
speed +-10 rpm, gain +-20 %, 2 repeats at 12 speeds; "+-x" read as 2 sd."""
HARD_1SD = replace(
    HARD, name="hard lot, +-x as 1 sd", under_scatter=0.10, jitter_rpm=10.0, gain_scatter=0.20
)
"""The same lot with each "+-x" read as one standard deviation (the harsher reading)."""


def conditions(quick: bool) -> list[Condition]:
    """The study's lot recipes: the hard lot, then one knob at a time."""
    if quick:
        return [
            HARD,
            HARD_1SD,
            replace(HARD, name="repeats 1", repeats=1),
            replace(HARD, name="speeds 6", speeds_rpm=SPEED_SETS["6 (app.simulation)"],
                    speeds_label="6 (app.simulation)"),
        ]  # fmt: skip
    out = [HARD, HARD_1SD]
    out += [
        replace(HARD, name=f"stiffness scatter {s:.0%}", nominal_scatter=s)
        for s in (0.03, 0.05, 0.10)
    ]
    out += [replace(HARD, name=f"under factor {u:g}", under_factor=u) for u in (1.3, 1.6)]
    out += [replace(HARD, name=f"jitter +-{2 * j:g} rpm", jitter_rpm=j) for j in (0.0, 7.5)]
    out += [replace(HARD, name=f"gain +-{2 * g:.0%}", gain_scatter=g) for g in (0.0, 0.125)]
    out += [replace(HARD, name=f"noise {n:.0%}", noise=n) for n in (0.01, 0.05)]
    out += [replace(HARD, name=f"repeats {r}", repeats=r) for r in (1, 3, 5)]
    out += [
        replace(HARD, name=f"speeds {label}", speeds_rpm=speeds, speeds_label=label)
        for label, speeds in SPEED_SETS.items()
        if speeds != SPEEDS_12
    ]
    return out  # fmt: skip


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def auc(neg: np.ndarray, pos: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties half (Mann-Whitney U / (n m))."""
    if neg.size == 0 or pos.size == 0:
        return float("nan")
    diff = pos[:, None] - neg[None, :]
    return float(np.mean((diff > 0) + 0.5 * (diff == 0)))


def best_threshold_errors(score: np.ndarray, under: np.ndarray) -> int:
    """The fewest wrong calls of any threshold t on the score (fail when score > t)."""
    ok = np.isfinite(score)
    s, u = score[ok], under[ok]
    cuts = np.concatenate([[-np.inf], np.sort(s)])
    wrong = [int(np.sum((s > t) & ~u) + np.sum((s <= t) & u)) for t in cuts]
    return min(wrong) + int(np.sum(~ok))


@dataclass
class Tally:
    """Counts of one rule over the lots of one condition."""

    n: int = 0
    wrong: int = 0
    marginal: int = 0
    far_marginal: int = 0
    lots: int = 0
    worst_lot: int = 0
    lots_at_most_one: int = 0
    aucs: list[float] | None = None
    threshold_errors: int = 0
    thresholds: list[float] | None = None
    best_errors: int = 0

    def add(
        self,
        verdicts: list[str],
        under: np.ndarray,
        score: np.ndarray,
        far: np.ndarray,
        stiff_side: np.ndarray,
        threshold: float,
    ) -> None:
        v = np.array(verdicts)
        wrong = int(np.sum((v == "pass") & under) + np.sum((v == "fail") & ~under))
        self.n += v.size
        self.wrong += wrong
        self.marginal += int(np.sum(v == "marginal"))
        self.far_marginal += int(np.sum((v == "marginal") & far))
        wrong_v = ((v == "pass") & under) | ((v == "fail") & ~under)
        self.threshold_errors += int(np.sum(wrong_v & ((v == "fail") == stiff_side)))
        self.thresholds = (self.thresholds or []) + [threshold]
        self.best_errors += best_threshold_errors(score, under)
        self.lots += 1
        self.worst_lot = max(self.worst_lot, wrong)
        self.lots_at_most_one += wrong <= 1
        ok = np.isfinite(score)
        self.aucs = (self.aucs or []) + [auc(score[ok & ~under], score[ok & under])]

    def row(self) -> dict[str, float]:
        decided = self.n - self.marginal
        return {
            "lots": self.lots,
            "errors_per_24": 24 * self.wrong / self.n,
            "marginal_per_24": 24 * self.marginal / self.n,
            "accuracy": (self.n - self.wrong - self.marginal) / self.n,
            "confidently_wrong": self.wrong / decided if decided else float("nan"),
            "auc": float(np.nanmean(self.aucs)) if self.aucs else float("nan"),
            "far_marginal": self.far_marginal / self.n,
            "worst_lot_errors": self.worst_lot,
            "lots_with_at_most_1_error": self.lots_at_most_one / max(self.lots, 1),
            "threshold_errors_per_24": 24 * self.threshold_errors / self.n,
            "best_threshold_errors_per_24": 24 * self.best_errors / self.n,
            "threshold_mean": float(np.mean(self.thresholds)) if self.thresholds else float("nan"),
            "threshold_range": (min(self.thresholds), max(self.thresholds))
            if self.thresholds
            else None,
        }


def _factor_threshold(result, c: Condition) -> float:
    """The factor threshold the screening used (its summary), else the midpoint of 1 and the truth's."""
    stiffness = result.summary.get("stiffness") or {}
    threshold = stiffness.get("threshold") or {}
    if threshold.get("value"):
        return float(threshold["value"])
    return 0.5 * (1.0 + c.under_factor)


def screen_lot(lot: Lot, c: Condition, family) -> tuple[dict, dict, dict]:
    """(R's tally inputs, the fit's tally inputs, the points for the scatter figure) of one lot."""
    try:
        criterion, r_ok = criterion_from_references(lot.measurements), True
    except CriterionError:  # both peaks nearest one set point: no R; the fit still runs
        criterion, r_ok = manual_criterion(c.speeds_rpm[0], c.speeds_rpm[-1]), False
    result = (
        screen(lot.measurements, criterion, family=family)
        if family is not None
        else screen(lot.measurements, criterion)
    )
    by = {b.serial: b for b in result.bearings}
    serials = lot.unknown
    under = np.array([lot.under[s] for s in serials])
    truth = np.array([lot.true_factor[s] for s in serials])
    threshold = _factor_threshold(result, c)
    far = np.abs(truth / threshold - 1.0) >= 0.10
    side = {"stiff_side": truth > threshold, "threshold": threshold}
    r_verdicts = [getattr(by[s], "ratio_verdict", None) or by[s].verdict for s in serials]
    ratio = np.array([by[s].ratio if by[s].ratio else np.nan for s in serials])
    out_r = {"verdicts": r_verdicts, "under": under, "score": 1.0 / ratio, "far": far, **side}
    out_r = out_r if r_ok else None
    out_f = None
    if family is not None:
        fit_v = [getattr(by[s], "stiffness_verdict", None) or "marginal" for s in serials]
        factor = np.array([getattr(by[s], "stiffness_factor", None) or np.nan for s in serials])
        out_f = {"verdicts": fit_v, "under": under, "score": factor, "far": far, **side}
    points = {"truth": truth, "under": under, "ratio": ratio,
              "factor": out_f["score"] if out_f else None, "threshold": _factor_threshold(result, c)}  # fmt: skip
    return out_r, out_f, points


def run_condition(c: Condition, truth, family, n_lots: int, seed: int) -> dict:
    """Both rules' tallies over ``n_lots`` lots of one condition."""
    tallies = {"R alone": Tally(), "curve fit": Tally()}
    points = []
    for k in range(n_lots):
        lot = draw_lot(truth, c, np.random.default_rng([seed, k]))
        out_r, out_f, pts = screen_lot(lot, c, family)
        if out_r is not None:
            tallies["R alone"].add(**out_r)
        if out_f is not None:
            tallies["curve fit"].add(**out_f)
        points.append(pts)
    rows = {name: t.row() for name, t in tallies.items() if t.n}
    return {"condition": c, "rows": rows, "points": points}


def fit_families(design, params, speed_sets: set[tuple[float, ...]]) -> tuple[dict, float]:
    """The code under test's family for each set of speeds (one sweep each), and their seconds."""
    if family_from_model is None:
        return {}, 0.0
    t0 = time.perf_counter()
    fams = {}
    for speeds in sorted(speed_sets):
        log(f"fit family: family_from_model at {len(speeds)} speeds")
        fams[speeds] = family_from_model(design, params, speeds)
    return fams, time.perf_counter() - t0


def settings(quick: bool) -> dict:
    """The model and grids: the defaults of docs/MODEL.md, or a shorter model for --quick."""
    if quick:
        params = replace(DEFAULT_PARAMS, fs_sim=25e3, settle=0.15, record=0.1)
        return {"params": params, "factors": np.round(np.arange(0.7, 2.001, 0.05), 3),
                "speeds": np.arange(3200.0, 4401.0, 20.0), "lots": 4}  # fmt: skip
    return {"params": DEFAULT_PARAMS, "factors": np.round(np.arange(0.7, 2.101, 0.025), 4),
            "speeds": np.arange(2950.0, 4651.0, 10.0), "lots": 30}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick", action="store_true", help="4 conditions, 4 lots, short model; print only"
    )
    ap.add_argument(
        "--lots", type=int, default=None, help="lots per condition (default 30, quick 4)"
    )
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--write", action=argparse.BooleanOptionalAction, default=None,
                    help="write docs/VALIDITY.md (default: not with --quick)")  # fmt: skip
    args = ap.parse_args(argv)
    started = time.perf_counter()
    s = settings(args.quick)
    n_lots = args.lots or s["lots"]
    design = BearingDesign()
    truth, truth_s = truth_family(design, s["params"], s["factors"], s["speeds"], log)
    conds = conditions(args.quick)
    families, family_s = fit_families(design, s["params"], {c.speeds_rpm for c in conds})
    results = []
    for i, c in enumerate(conds):
        t0 = time.perf_counter()
        results.append(run_condition(c, truth, families.get(c.speeds_rpm), n_lots, args.seed + i))
        log(f"{c.name}: {_short(results[-1]['rows'])} ({time.perf_counter() - t0:.1f} s)")
    meta = {
        "quick": args.quick,
        "lots": n_lots,
        "seed": args.seed,
        "truth_grid": (s["factors"], s["speeds"]),
        "params": s["params"],
        "truth_s": truth_s,
        "family_s": family_s,
        "total_s": time.perf_counter() - started,
        "fit_available": family_from_model is not None,
        "machine": f"{os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}",
        "load": os.getloadavg(),
        "truth": truth,
    }
    if args.write if args.write is not None else not args.quick:
        write_doc(DOC, FIG_DIR, results, meta)
        log(f"wrote {DOC.relative_to(ROOT)} and {FIG_DIR.relative_to(ROOT)}/")
    log(f"done in {meta['total_s']:.0f} s")
    return 0


def _short(rows: dict) -> str:
    return "; ".join(
        f"{name}: {r['errors_per_24']:.2f} errors, {r['marginal_per_24']:.2f} marginal per 24, "
        f"AUC {r['auc']:.3f}, threshold errors {r['threshold_errors_per_24']:.2f}, threshold "
        f"{r['threshold_mean']:.3f}"
        for name, r in rows.items()
    )


if __name__ == "__main__":
    raise SystemExit(main())
