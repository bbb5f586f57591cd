"""The sequential rule against the best fixed plan at the same error rates, on simulated lots.

    .venv/bin/python benchmarks/bench_sequential.py            # writes docs/VALIDITY.md's section
    .venv/bin/python benchmarks/bench_sequential.py --quick    # fewer bearings, no brute force

For each lot (drawn as the advisor draws, engine/advisor.py): every fixed plan's error rates
(``engine.advisor.evaluate_plan``: the screening's verdict) and the sequential rule's
(``engine.advisor.evaluate_sequential``, the longest plan its maximum plan) on the same
population; the best fixed plan is the one of least rig time whose false-accept and
false-reject rates are within the targets; the rule's median and 95th-percentile rig time
against it. Then a brute-force check: the rule played on a sample of bearings whose every
recording is its own RK4 run of the model (engine.dynamics.simulate) at the bearing's true
factor and the speed the rig really ran, against the family-based simulation.

The model's family (one batched sweep) is cached on disk (the system's temp dir).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.perfdoc import machine, replace_section  # noqa: E402
from engine.advisor import (  # noqa: E402
    NoiseModel,
    Population,
    RigPlan,
    RigTimes,
    advisor_family,
    calibrate_sequential,
    candidate_plans,
    draw_bearings,
    evaluate_plan,
    evaluate_plan_by_likelihood,
    evaluate_sequential,
    rig_plan_criterion,
    rig_plan_measurements,
    sequential_rule_of,
)
from engine.design import BearingDesign  # noqa: E402
from engine.dynamics import DEFAULT_PARAMS, simulate  # noqa: E402
from engine.screening import CurveFamily, screen  # noqa: E402
from engine.sequential import SequentialModel, run_sequential  # noqa: E402

DOC = ROOT / "docs" / "VALIDITY.md"
CACHE = Path(tempfile.gettempdir()) / "bearing-screen-bench-sequential"
FAST = replace(DEFAULT_PARAMS, fs_sim=25e3, settle=0.15, record=0.1)
"""The advisor check's short model (tests/engine/test_advisor.py): the same peaks, 4x cheaper."""
SPEEDS = np.arange(3500.0, 4301.0, 10.0)
FACTORS = np.round(np.exp(np.linspace(math.log(0.8), math.log(1.9), 30)), 4)
TARGET_FA, TARGET_FR = 0.01, 0.05


@dataclass(frozen=True)
class Lot:
    """One lot recipe: its population and noise model."""

    name: str
    population: Population
    noise: NoiseModel


LOTS = (
    Lot("issue-like (the advisor's defaults)", Population(), NoiseModel()),
    Lot(
        "hard: 1.1 x, factors 5 %, gain 15 %, rms 5 %, jitter 10 rpm",
        Population(nominal_scatter=0.05, under_factor=1.1, under_scatter=0.05),
        NoiseModel(gain_scatter=0.15, rms_noise=0.05, speed_jitter_rpm=10.0),
    ),
    Lot(
        "the demo's (factors 2 %, gain 10 %, rms 3 %, no jitter)",
        Population(nominal_scatter=0.02, under_factor=1.5, under_scatter=0.02),
        NoiseModel(gain_scatter=0.10, rms_noise=0.03, speed_jitter_rpm=0.0),
    ),
    # separable populations, noisy recordings: where one mounting's recordings may not
    # suffice and repeats pay (a worn rig, a noisy plant floor)
    Lot(
        "noisy rig: 1.2 x, factors 2 %, gain 15 %, rms 25 %, jitter 20 rpm",
        Population(nominal_scatter=0.02, under_factor=1.2, under_scatter=0.02),
        NoiseModel(gain_scatter=0.15, rms_noise=0.25, speed_jitter_rpm=20.0),
    ),
)


def model_family() -> tuple[CurveFamily, float]:
    """The model's family on SPEEDS x FACTORS: one batched sweep, from the disk cache after."""
    key = json.dumps([FACTORS.tolist(), SPEEDS.tolist(), repr(FAST)])
    path = CACHE / f"family-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"
    if path.exists():
        with np.load(path) as data:
            return CurveFamily(data["factors"], data["speeds"], data["log_rms"]), 0.0
    t0 = time.perf_counter()
    fam = advisor_family(BearingDesign(), FAST, SPEEDS, factors=FACTORS)
    seconds = time.perf_counter() - t0
    CACHE.mkdir(exist_ok=True)
    np.savez(path, factors=fam.factors, speeds=fam.speeds_rpm, log_rms=fam.log_rms)
    return fam, seconds


def binomial_se(p: float, n: int) -> float:
    """Standard error of a rate p from n bearings (at least that of one count)."""
    return math.sqrt(max(p, 1.0 / n) * (1 - max(p, 1.0 / n)) / n)


def brute_force(
    family: CurveFamily, lot: Lot, rule_plan: RigPlan, n_per_group: int, seed: int
) -> tuple[float, float, float, float, float]:
    """The rule on bearings whose every recording is an RK4 run of the model: (false accept,
    false reject, marginal, median rig time, 95th percentile)."""
    pop, noise = lot.population, lot.noise
    rule = sequential_rule_of(rule_plan, pop, target_false_accept=TARGET_FA,
                              target_false_reject=TARGET_FR)  # fmt: skip
    rng = np.random.default_rng(seed)
    under = np.r_[np.zeros(n_per_group, bool), np.ones(n_per_group, bool)]
    z = rng.standard_normal(under.size)
    factor = np.where(under, pop.under_factor * (1 + pop.under_scatter * z),
                      1 + pop.nominal_scatter * z)  # fmt: skip
    gain = noise.gain_scatter * rng.standard_normal((under.size, rule.max_mounts))
    speeds = np.asarray(rule.speeds_rpm)
    sigma = noise.rms_noise_at(rule.record_s)

    def measure(b: np.ndarray, j: np.ndarray, m: np.ndarray) -> np.ndarray:
        actual = speeds[j] + noise.speed_jitter_rpm * rng.standard_normal(b.size)
        clean = simulate(BearingDesign(), FAST, actual, factor[b]).rms
        return clean * np.exp(gain[b, m] + sigma * rng.standard_normal(b.size))

    criterion = rig_plan_criterion(family, pop, rule.speeds_rpm)
    run = run_sequential(SequentialModel.of(family, noise, criterion, rule), measure, under.size)
    v, t = run.verdict, run.rig_time_s
    return (float(np.mean(v[under] == "pass")), float(np.mean(v[~under] == "fail")),
            float(np.mean(v == "marginal")), float(np.median(t)), float(np.percentile(t, 95)))  # fmt: skip


def feature_rates(
    family: CurveFamily, lot: Lot, plan: RigPlan, n: int, seed: int
) -> dict[str, tuple[float, float, float]]:
    """(false accept, false reject, marginal) of the verdict (the factor and R together), the
    factor's own verdict and R's own, on one simulated lot screened as the advisor screens."""
    rng = np.random.default_rng(seed)
    under, _, rms = draw_bearings(family, lot.population, lot.noise, plan, n, n, rng)
    result = screen(rig_plan_measurements(rms, plan.speeds_rpm),
                    rig_plan_criterion(family, lot.population, plan.speeds_rpm), family=family,
                    under_lubrication_factor=lot.population.under_factor)  # fmt: skip
    out = {}
    for name, attr in (("together", "verdict"), ("factor alone", "stiffness_verdict"),
                       ("R alone", "ratio_verdict")):  # fmt: skip
        v = np.array([getattr(b, attr) or "incomplete" for b in result.bearings])
        out[name] = (float(np.mean(v[under] == "pass")), float(np.mean(v[~under] == "fail")),
                     float(np.mean(v == "marginal")))  # fmt: skip
    return out


def cheapest_at(fixed, seq):  # type: ignore[no-untyped-def]
    """The fixed plan of least rig time whose false-accept and false-reject rates are no higher
    than the rule's within two standard errors of their difference (binomial), or None."""

    ok = [r for r in fixed
          if no_worse(r.false_accept_rate, r.n_under, seq.false_accept_rate, seq.n_under)
          and no_worse(r.false_reject_rate, r.n_nominal, seq.false_reject_rate, seq.n_nominal)]  # fmt: skip
    return min(ok, key=lambda r: r.rig_time_s) if ok else None


def pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick", action="store_true", help="200 bearings of each kind, no brute force"
    )
    ap.add_argument("--bearings", type=int, default=None, help="per kind (default 600)")
    ap.add_argument("--brute", type=int, default=60, help="brute-force bearings of each kind")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--write", action=argparse.BooleanOptionalAction, default=None)
    args = ap.parse_args()
    n = args.bearings or (200 if args.quick else 600)
    write = args.write if args.write is not None else not args.quick
    t_all = time.perf_counter()
    base, sweep_s = model_family()
    rig = RigTimes()
    n_cal = max(n * 5 // 3, 100)  # a 1 % rate needs many bearings a try: 1000 see ~10
    rows, brute_rows, fixed_tables, features, floors = [], [], [], [], []
    same_likelihood: list = []
    for lot in LOTS:
        pop = lot.population
        fam = replace(base, under_lubrication_factor=pop.under_factor)
        plans = candidate_plans(fam, pop, speed_counts=(2, 4, 6, 8), repeats=(1, 2, 3),
                                record_s=(1.0,))  # fmt: skip
        t0 = time.perf_counter()
        fixed = [evaluate_plan(fam, p, lot.noise, pop, n_per_group=n, seed=args.seed, rig=rig)
                 for p in plans]  # fmt: skip
        t_fixed = time.perf_counter() - t0
        longest = max(plans, key=lambda p: (len(p.speeds_rpm), p.repeats))
        meets = [r for r in fixed
                 if r.false_accept_rate <= TARGET_FA and r.false_reject_rate <= TARGET_FR]  # fmt: skip
        best = min(meets, key=lambda r: r.rig_time_s) if meets else None
        t0 = time.perf_counter()
        rule = sequential_rule_of(longest, pop, target_false_accept=TARGET_FA,
                                  target_false_reject=TARGET_FR, rig=rig)  # fmt: skip
        seq = evaluate_sequential(fam, rule, lot.noise, pop, n_per_group=n, seed=args.seed + 1)
        t_seq = time.perf_counter() - t0
        rows.append((lot, best, seq, "best fixed"))
        by_likelihood = judged_by_likelihood(fam, plans, lot, n, args.seed + 1, rig)
        same_likelihood.append((lot, seq, by_likelihood))
        # the thresholds calibrated by simulation (their own bearings) to the class targets,
        # the rates then measured on the same bearings as Wald's row
        cal = calibrate_sequential(fam, rule, lot.noise, pop, n_per_group=n_cal,
                                   seed=args.seed + 5).rule  # fmt: skip
        rows.append((lot, None, evaluate_sequential(fam, cal, lot.noise, pop, n_per_group=n,
                                                    seed=args.seed + 1), "calibrated"))  # fmt: skip
        if best is None:
            near = nearest_fixed(fixed)
            rows += rows_at(fam, lot, longest, near, n, n_cal, args.seed, rig)
        floors.append((lot, rule.mount_s + 2 * (rule.speed_change_s + rule.record_s),
                       (best if best is not None else near).rig_time_s))  # fmt: skip
        fixed_tables.append((lot, fixed))
        print(f"{lot.name}: fixed {t_fixed:.1f} s, sequential {t_seq:.1f} s", flush=True)
        for k in (4, 8):
            plan = next(p for p in plans if len(p.speeds_rpm) == k and p.repeats == 2)
            features.append((lot, plan, feature_rates(fam, lot, plan, n, args.seed + 4)))
        if not args.quick and args.brute:
            t0 = time.perf_counter()
            bf = brute_force(fam, lot, longest, args.brute, args.seed + 2)
            small = evaluate_sequential(
                fam, rule, lot.noise, pop, n_per_group=n, seed=args.seed + 3
            )
            brute_rows.append((lot, bf, small, time.perf_counter() - t0))
            print(f"  brute force {time.perf_counter() - t0:.1f} s: {bf}", flush=True)
    body = report(args, n, n_cal, rows, brute_rows, fixed_tables, floors, sweep_s,
                  time.perf_counter() - t_all)  # fmt: skip
    body += same_likelihood_report(same_likelihood, n)
    body += combined_report(features, n)
    print(body)
    if write:
        replace_section("bench_sequential", body, DOC)
        print(f"wrote {DOC.relative_to(ROOT)}")


def nearest_fixed(fixed):  # type: ignore[no-untyped-def]
    """The fixed plan nearest the targets (the least of its rates' ratios to them)."""
    return min(fixed, key=lambda r: (max(r.false_accept_rate / TARGET_FA,
                                         r.false_reject_rate / TARGET_FR), r.rig_time_s))  # fmt: skip


def rows_at(fam, lot, longest, near, n, n_cal, seed, rig) -> list:  # type: ignore[no-untyped-def]
    """The rule, Wald's and calibrated, with the nearest fixed plan's rates as its targets."""
    pop = lot.population
    at = sequential_rule_of(
        longest,
        pop,
        target_false_accept=min(max(near.false_accept_rate, 0.005), 0.45),
        target_false_reject=min(max(near.false_reject_rate, 0.005), 0.45),
        rig=rig,
    )
    seq_at = evaluate_sequential(fam, at, lot.noise, pop, n_per_group=n, seed=seed + 1)
    cal_at = calibrate_sequential(fam, at, lot.noise, pop, n_per_group=n_cal, seed=seed + 5).rule
    cal_rates = evaluate_sequential(fam, cal_at, lot.noise, pop, n_per_group=n, seed=seed + 1)
    return [(lot, near, seq_at, "nearest fixed (targets not met)"),
            (lot, near, cal_rates, "calibrated")]  # fmt: skip


def judged_by_likelihood(fam, plans, lot, n, seed, rig) -> list:  # type: ignore[no-untyped-def]
    """Every fixed plan judged by the rule's own likelihood and final call, on the same
    bearings' factors as the rule's run: what is left between the two is the stopping alone."""
    return [
        evaluate_plan_by_likelihood(
            fam,
            p,
            lot.noise,
            lot.population,
            target_false_accept=TARGET_FA,
            target_false_reject=TARGET_FR,
            n_per_group=n,
            seed=seed,
            rig=rig,
        )  # fmt: skip
        for p in plans
    ]


def rule_rows(rows, fixed_tables) -> list[str]:  # type: ignore[no-untyped-def]
    """The main table's rows: each fixed plan of reference and the rules compared with it."""
    out: list[str] = []
    fixed_of = {lot.name: fixed for lot, fixed in fixed_tables}
    ref_plan = None
    for lot, best, seq, label in rows:
        nn, nu = seq.n_nominal, seq.n_under
        if label != "calibrated":
            ref_plan = best
            if best is None:
                out.append(f"| {lot.name} | no fixed plan meets both targets | | | | | | | | |")
            else:
                p, t = best.plan, best.rig_time_s
                out.append(
                    f"| {lot.name} | {label}: {len(p.speeds_rpm)} speeds x {p.repeats} | "
                    f"{pct(best.false_accept_rate)} +- {pct(binomial_se(best.false_accept_rate, best.n_under))} | "
                    f"{pct(best.false_reject_rate)} +- {pct(binomial_se(best.false_reject_rate, best.n_nominal))} | "
                    f"{pct(best.marginal_rate)} | {t:.0f} s | {t:.0f} s | {t:.0f} s | | |"
                )  # fmt: skip
        r = seq.rule
        targets = f"targets {pct(r.false_accept_rate)} / {pct(r.false_reject_rate)}"
        name = (f"calibrated ({targets}; A, B to the powers {r.fail_scale:.2f}, {r.pass_scale:.2f})"
                if label == "calibrated" else f"sequential, Wald's ({targets})")  # fmt: skip
        if ref_plan is not None:
            cut = pct(1 - seq.rig_time_median_s / ref_plan.rig_time_s)
        else:
            cut = f"{pct(1 - seq.rig_time_median_s / seq.max_plan_s)} (vs the max plan)"
        cheap = cheapest_at(fixed_of[lot.name], seq)
        at = ("none" if cheap is None else
              f"{len(cheap.plan.speeds_rpm)} x {cheap.plan.repeats} ({pct(cheap.false_accept_rate)} / "
              f"{pct(cheap.false_reject_rate)} / {pct(cheap.marginal_rate)} marginal, "
              f"{cheap.rig_time_s:.0f} s): cut {pct(1 - seq.rig_time_median_s / cheap.rig_time_s)}")  # fmt: skip
        out.append(
            f"| {lot.name} | {name} | {pct(seq.false_accept_rate)} +- "
            f"{pct(binomial_se(seq.false_accept_rate, nu))} | {pct(seq.false_reject_rate)} +- "
            f"{pct(binomial_se(seq.false_reject_rate, nn))} | {pct(seq.marginal_rate)} | "
            f"{seq.rig_time_median_s:.0f} s | {seq.rig_time_p95_s:.0f} s | "
            f"{seq.rig_time_mean_s:.0f} s | {cut} | {at} |"
        )
    return out


def report(args, n, n_cal, rows, brute_rows, fixed_tables, floors, sweep_s, total_s) -> str:  # type: ignore[no-untyped-def]
    """The VALIDITY.md section."""
    cmd = "python benchmarks/bench_sequential.py" + (" --quick" if args.quick else "")
    out = [
        "## The sequential rule against the best fixed plan (written by `benchmarks/bench_sequential.py`)",
        "",
        f"Reproduce: `.venv/bin/python benchmarks/bench_sequential.py` (seed {args.seed}, {n} "
        f"bearings of each kind per lot; `--quick` for a short check). This run: `{cmd}`, "
        f"{total_s:.0f} s in all on a shared, loaded machine ({machine()}); the model's family "
        f"{sweep_s:.0f} s (0: from the cache), {FACTORS.size} factors x {SPEEDS.size} speeds.",
        "",
        f"Targets: false accept <= {pct(TARGET_FA)}, false reject <= {pct(TARGET_FR)}. The fixed "
        "plans: 2, 4, 6, 8 set points (engine.advisor.rig_plan_speeds) x 1-3 repeats x 1 s "
        "records, screened as the service screens; the best is the one of least rig time within "
        "both targets. The sequential rule's maximum plan is the longest of them (8 set points x "
        "3 mountings, 444 s). Rig time: 60 s a mounting, 10 s to a set point, 1 s a record. "
        "+- is one binomial standard error.",
        "",
        "",
        '"Sequential" is the rule with Wald\'s thresholds from its targets; "calibrated" the same '
        "rule with its thresholds loosened by simulation until its class rates meet its targets "
        f"(`engine.advisor.calibrate_sequential`: 8 tries of {n_cal} bearings of each kind, their "
        "own seed; the rates shown are measured on the same bearings as the row above it). "
        "The median cut is against the fixed plan of the row group (the best, else the nearest); "
        "the last column compares each rule with the cheapest fixed plan whose false-accept and "
        "false-reject rates are no higher than the rule's within two binomial standard errors "
        "of the difference (its marginal share shown: a marginal bearing is a re-test). Mean "
        "rig time is what sets a rig's throughput.",
        "",
        "| lot | rule | false accept | false reject | marginal | rig time median | 95th percentile | mean | median cut | cheapest fixed plan at the rule's rates |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    out += rule_rows(rows, fixed_tables)
    out += [
        "",
        "The least rig time of any verdict (one mounting, two set points: the curve's level is "
        "not trusted) against the fixed plan the rule is compared with, i.e. the most any rule "
        "could cut its median:",
        "",
    ]
    for lot, floor_s, ref_s in floors:
        out.append(f"- {lot.name}: {floor_s:.0f} s against {ref_s:.0f} s, at most "
                   f"{pct(1 - floor_s / ref_s)}")  # fmt: skip
    out += ["", "Every fixed plan (false accept / false reject / marginal, rig time):", ""]
    for lot, fixed in fixed_tables:
        cells = "; ".join(
            f"{len(r.plan.speeds_rpm)}x{r.plan.repeats}: {pct(r.false_accept_rate)} / "
            f"{pct(r.false_reject_rate)} / {pct(r.marginal_rate)}, {r.rig_time_s:.0f} s"
            for r in fixed
        )
        out.append(f"- {lot.name}: {cells}")
    if brute_rows:
        out += [
            "",
            "**The brute-force check**: the rule played on bearings whose every recording is its "
            "own RK4 run of the model at the bearing's true factor and the speed the rig really "
            f"ran ({args.brute} of each kind per lot), against the family-based simulation above "
            "(its own seed):",
            "",
            "| lot | run | false accept | false reject | marginal | rig time median | 95th percentile |",
            "|---|---|---|---|---|---|---|",
        ]
        for lot, bf, small, secs in brute_rows:
            out.append(
                f"| {lot.name} | brute force ({secs:.0f} s) | {pct(bf[0])} | {pct(bf[1])} | "
                f"{pct(bf[2])} | {bf[3]:.0f} s | {bf[4]:.0f} s |"
            )
            out.append(
                f"| {lot.name} | family | {pct(small.false_accept_rate)} | "
                f"{pct(small.false_reject_rate)} | {pct(small.marginal_rate)} | "
                f"{small.rig_time_median_s:.0f} s | {small.rig_time_p95_s:.0f} s |"
            )
    return "\n".join(out) + "\n"


def no_worse(p_fixed: float, n_fixed: int, p_seq: float, n_seq: int) -> bool:
    """The fixed plan's rate is no higher than the rule's within two standard errors of the
    difference (binomial)."""
    se = math.hypot(binomial_se(p_fixed, n_fixed), binomial_se(p_seq, n_seq))
    return p_fixed <= p_seq + 2 * se


def same_likelihood_report(same_likelihood, n) -> str:  # type: ignore[no-untyped-def]
    """The table of the rule against each fixed plan judged by the rule's own likelihood."""
    out = [
        "",
        "### The stopping alone: the rule against fixed plans judged by the same likelihood",
        "",
        f"The same lots and bearings' factors ({n} of each kind), every fixed plan's recordings "
        "all taken and then judged by the rule's own likelihood and final call "
        "(`engine.advisor.evaluate_plan_by_likelihood`, `engine.sequential.final_call`: the "
        "rule whose maximum plan is that plan, never stopping early), targets "
        f"{pct(TARGET_FA)} / {pct(TARGET_FR)} for both. The best fixed plan is the one of "
        "least rig time whose false-accept, false-reject and marginal rates are each no higher "
        "than the rule's within two binomial standard errors (a marginal bearing has no "
        "verdict: it is a re-test). The cuts are the rule's median and mean rig time against "
        "that plan's.",
        "",
        "| lot | sequential rule (false accept / false reject / marginal) | its median / 95th percentile / mean | best fixed plan, same likelihood | its rates | median cut | mean cut |",
        "|---|---|---|---|---|---|---|",
    ]
    for lot, seq, fixed in same_likelihood:
        ok = [
            r for r in fixed
            if no_worse(r.false_accept_rate, r.n_under, seq.false_accept_rate, seq.n_under)
            and no_worse(r.false_reject_rate, r.n_nominal, seq.false_reject_rate, seq.n_nominal)
            and no_worse(r.marginal_rate, r.n_under + r.n_nominal, seq.marginal_rate,
                         seq.n_under + seq.n_nominal)
        ]  # fmt: skip
        best = min(ok, key=lambda r: r.rig_time_median_s) if ok else None
        rates = " / ".join(pct(x) for x in (seq.false_accept_rate, seq.false_reject_rate,
                                            seq.marginal_rate))  # fmt: skip
        times = (f"{seq.rig_time_median_s:.0f} s / {seq.rig_time_p95_s:.0f} s / "
                 f"{seq.rig_time_mean_s:.0f} s")  # fmt: skip
        if best is None:
            out.append(f"| {lot.name} | {rates} | {times} | none | | | |")
            continue
        t = best.rig_time_median_s
        out.append(
            f"| {lot.name} | {rates} | {times} | {len(best.rule.speeds_rpm)} x "
            f"{best.rule.max_mounts} ({t:.0f} s) | "
            + " / ".join(
                pct(x) for x in (best.false_accept_rate, best.false_reject_rate, best.marginal_rate)
            )  # fmt: skip
            + f" | {pct(1 - seq.rig_time_median_s / t)} | {pct(1 - seq.rig_time_mean_s / t)} |"
        )
    out += ["", "Every fixed plan judged by the same likelihood (false accept / false reject / "
            "marginal, rig time):", ""]  # fmt: skip
    for lot, _seq, fixed in same_likelihood:
        cells = "; ".join(
            f"{len(r.rule.speeds_rpm)}x{r.rule.max_mounts}: {pct(r.false_accept_rate)} / "
            f"{pct(r.false_reject_rate)} / {pct(r.marginal_rate)}, {r.rig_time_median_s:.0f} s"
            for r in fixed
        )
        out.append(f"- {lot.name}: {cells}")
    return "\n".join(out) + "\n"


def combined_report(features, n) -> str:  # type: ignore[no-untyped-def]
    """The table of the verdict from the factor and R together against each alone."""
    out = [
        "",
        "### One verdict from all the evidence: the factor and R together against each alone",
        "",
        f"The same lots, {n} bearings of each kind, 4 and 8 set points x 2 repeats, screened "
        "as the service screens (`engine.screening.screen`, the model's family, the midpoint "
        "threshold); the verdict is the factor's and R's together (docs/MODEL.md section 7), "
        "beside the factor's own verdict (what ruled before) and R's own "
        "(false accept / false reject / marginal):",
        "",
        "| lot | plan | together | factor alone | R alone |",
        "|---|---|---|---|---|",
    ]
    for lot, plan, rates in features:
        cells = " | ".join(
            " / ".join(pct(x) for x in rates[k]) for k in ("together", "factor alone", "R alone")
        )
        out.append(f"| {lot.name} | {len(plan.speeds_rpm)} x {plan.repeats} | {cells} |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    main()
