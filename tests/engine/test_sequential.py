"""The sequential rule (engine.sequential): Wald's thresholds, clear bearings stop early with the
right verdict, the maximum plan bounds every bearing, and simulated error rates hold the targets.

The bearings come from the analytic family of tests/engine/stiffness_lots.py (a resonance that
moves up with the stiffness factor, as the model's), so hundreds cost no simulation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.advisor import NoiseModel
from engine.screening import Measurement, manual_criterion
from engine.sequential import (
    SequentialModel,
    SequentialRule,
    Step,
    next_step,
    path_rig_time_s,
    run_sequential,
    sprt_thresholds,
)
from tests.engine.stiffness_lots import family, log_curve

SPEEDS = (3700.0, 3760.0, 3815.0, 3870.0, 3920.0, 3961.0, 4020.0, 4100.0)
CRITERION = manual_criterion(3815.0, 3961.0)
NOISE = NoiseModel(gain_scatter=0.10, rms_noise=0.02, speed_jitter_rpm=5.0)


@pytest.fixture(scope="module")
def fam():
    return family(np.arange(3400.0, 4401.0, 10.0))


def _rule(fa: float = 0.01, fr: float = 0.05, repeats: int = 3, **kw) -> SequentialRule:
    return SequentialRule(fa, fr, SPEEDS, max_repeats=repeats, max_mounts=repeats, **kw)


def _play(fam, rule, noise, factor, rng, gains=(0.3, -0.2, 0.1), limit=100):
    """next_step until done on a bearing of ``factor``: (final step, recordings)."""
    taken: list[Measurement] = []
    for _ in range(limit):
        step = next_step(fam, noise, CRITERION, rule, taken)
        if step.action == "done":
            return step, taken
        assert step.speed_rpm is not None and step.repeat is not None
        v = step.speed_rpm + noise.speed_jitter_rpm * rng.standard_normal()
        y = gains[step.repeat - 1] + log_curve(factor, v) + noise.rms_noise * rng.standard_normal()
        taken.append(Measurement("B1", "unknown", None, step.speed_rpm, step.repeat, math.exp(y)))
    raise AssertionError("the rule did not stop")


def test_sprt_thresholds_follow_from_the_target_rates():
    a, b = sprt_thresholds(false_accept_rate=0.01, false_reject_rate=0.05)
    assert a == pytest.approx(0.99 / 0.05) and b == pytest.approx(0.01 / 0.95)  # Wald's A, B
    assert _rule().thresholds == (a, b)
    with pytest.raises(ValueError, match="rates must be in"):
        sprt_thresholds(0.0, 0.05)


@pytest.mark.parametrize(("factor", "verdict"), [(1.0, "pass"), (1.5, "fail")])
def test_a_clear_bearing_stops_after_few_recordings_with_the_right_verdict(fam, factor, verdict):
    # R = rms(s_ref) / rms(s_fault) about 2 for the nominal, about 0.4 for the 1.5 x stiff one
    r = math.exp(log_curve(factor, 3815.0) - log_curve(factor, 3961.0))
    assert (r > 1.5) if verdict == "pass" else (r < 0.6)
    rng = np.random.default_rng(3)
    step, taken = _play(fam, _rule(), NOISE, factor, rng)
    assert step.verdict == verdict and len(taken) <= 3
    assert {m.repeat for m in taken} == {1}  # no remount
    assert step.error_probability is not None and step.error_probability < 0.01


def test_the_rule_never_exceeds_the_maximum_plan(fam):
    # bearings right between the two populations with a noisy rig: the hardest to decide
    rule = _rule(fa=0.001, fr=0.001, repeats=2, nominal_scatter=0.0, under_scatter=0.0)
    noise = NoiseModel(gain_scatter=0.3, rms_noise=0.3, speed_jitter_rpm=20.0)
    rng = np.random.default_rng(5)
    step, taken = _play(fam, rule, noise, 1.22, rng)
    assert step.action == "done" and step.verdict in ("pass", "fail", "marginal")
    per_speed = {v: sum(m.speed_rpm == v for m in taken) for v in SPEEDS}
    assert max(per_speed.values()) <= 2 and len({m.repeat for m in taken}) <= 2
    assert len(taken) <= 2 * len(SPEEDS)
    # and in bulk: no bearing takes more than the plan, and its rig time at most the plan's
    model = SequentialModel.of(fam, noise, CRITERION, rule)
    speeds = np.asarray(rule.speeds_rpm)

    def measure(b, j, m):
        y = log_curve(1.22, speeds[j] + 20.0 * rng.standard_normal(b.size))
        return np.exp(y + 0.3 * rng.standard_normal(b.size))

    run = run_sequential(model, measure, 200)
    assert run.n_recordings.max() <= 2 * len(SPEEDS) and run.n_mounts.max() <= 2
    assert run.rig_time_s.max() <= rule.max_plan_s() + 1e-9
    assert set(run.verdict) <= {"pass", "fail", "marginal"}


def test_simulated_error_rates_hold_the_targets_within_binomial_scatter(fam):
    # populations close enough (1 vs 1.15) on a noisy rig that most bearings need several
    # recordings and the thresholds, not the first look, make the error rates
    rule = _rule(fa=0.05, fr=0.05, nominal_scatter=0.02, under_scatter=0.02)
    noise = NoiseModel(gain_scatter=0.2, rms_noise=0.2, speed_jitter_rpm=10.0)
    n = 300
    rng = np.random.default_rng(11)
    under = np.r_[np.zeros(n, bool), np.ones(n, bool)]
    factor = np.where(under, 1.15, 1.0) * (1 + 0.02 * rng.standard_normal(2 * n))
    fam_h = fam.__class__(fam.factors, fam.speeds_rpm, fam.log_rms, under_lubrication_factor=1.15)
    gain = 0.2 * rng.standard_normal((2 * n, 3))
    speeds = np.asarray(rule.speeds_rpm)

    def measure(b, j, m):
        y = log_curve(factor[b], speeds[j] + 10.0 * rng.standard_normal(b.size))
        return np.exp(y + gain[b, m] + 0.2 * rng.standard_normal(b.size))

    run = run_sequential(SequentialModel.of(fam_h, noise, CRITERION, rule), measure, 2 * n)
    fa = np.mean(run.verdict[under] == "pass")
    fr = np.mean(run.verdict[~under] == "fail")
    se = math.sqrt(0.05 * 0.95 / n)
    assert fa <= 0.05 + 2 * se and fr <= 0.05 + 2 * se
    assert np.median(run.n_recordings) > 2  # the thresholds were needed, not the first look
    decided = run.verdict != "marginal"
    right = np.where(under, run.verdict == "fail", run.verdict == "pass")
    assert np.mean(right[decided]) > 0.9


def test_next_step_plays_as_the_batch_rule_and_answers_one_object(fam):
    rule = _rule()
    rng = np.random.default_rng(2)
    step, taken = _play(fam, rule, NOISE, 1.0, rng)
    js = [rule.speeds_rpm.index(m.speed_rpm) for m in taken]
    ys = iter(m.rms_m_s2 for m in taken)
    run = run_sequential(
        SequentialModel.of(fam, NOISE, CRITERION, rule), lambda b, j, m: np.array([next(ys)]), 1
    )
    assert run.path[0, : len(js)].tolist() == js and run.verdict[0] == step.verdict
    assert path_rig_time_s(rule, taken) == pytest.approx(run.rig_time_s[0])
    assert set(Step("measure").to_json()) == {
        "action", "speed_rpm", "repeat", "remount", "verdict", "error_probability",
        "likelihood_ratio", "n_recordings",
    }  # fmt: skip
    zeros = [Measurement("B", "unknown", None, 3815.0, r, 0.0) for r in range(1, 25)]
    assert next_step(fam, NOISE, CRITERION, rule, zeros).action == "done"  # 24: the plan's size
    with pytest.raises(ValueError, match="not a set point of the plan"):
        next_step(fam, NOISE, CRITERION, rule, [Measurement("B", "unknown", None, 3333.0, 1, 1.0)])


def test_the_factor_and_r_together_decide_where_the_factor_alone_straddles():
    # 4 speeds (2 residual degrees of freedom: a wide factor interval) x 3 repeats (a tight
    # paired R): factors spread evenly over 1-1.5, the midpoint threshold 1.25 among them
    from engine.screening import screen
    from tests.engine.stiffness_lots import SPEEDS_RPM, Noise, bearing_rms
    from tests.engine.stiffness_lots import family as analytic_family

    speeds = np.array([3600.0, float(SPEEDS_RPM[5]), float(SPEEDS_RPM[6]), 4200.0])
    criterion = manual_criterion(float(SPEEDS_RPM[5]), float(SPEEDS_RPM[6]))
    fam_12 = analytic_family()
    rng = np.random.default_rng(4)
    noise = Noise(sigma=0.08, jitter_rpm=15.0, repeat_gain=0.2, width=0.05)
    rows = []
    for _ in range(3):
        ms, truth = [], {}
        for i in range(40):
            truth[f"B{i}"] = s = float(rng.uniform(1.0, 1.5))
            for r, d in bearing_rms(rng, s, 3, noise, speeds).items():
                ms += [Measurement(f"B{i}", "unknown", None, v, r, x) for v, x in d.items()]
        for b in screen(ms, criterion, family=fam_12).bearings:
            rows.append((b, truth[b.serial] > 1.25))
    rescued = [(b, up) for b, up in rows if b.stiffness_verdict == "marginal" and b.verdict != "marginal"]  # fmt: skip
    r_decisive = [(b, up) for b, up in rescued if b.ratio_verdict in ("pass", "fail")]
    assert len(r_decisive) >= 8  # R decisive, the factor straddling: decided together
    assert all((b.verdict == "fail") == up for b, up in r_decisive)
    assert all("and R together" in b.verdict_basis for b, _ in rescued)
    wrong = [b for b, up in rows if b.verdict in ("pass", "fail") and (b.verdict == "fail") != up]
    assert len(wrong) <= 2 and len(rescued) >= 12


def test_the_advisors_sequential_row_on_a_clear_lot(fam):
    from dataclasses import replace

    from engine.advisor import Population, RigPlan, evaluate_sequential, sequential_rule_of

    # the advisor's own draw (engine.advisor): 1 x against 1.5 x, scattering 5 %
    fam_a = replace(fam, under_lubrication_factor=1.5)
    rule = sequential_rule_of(RigPlan(SPEEDS, 3, 1.0), Population(),
                              target_false_accept=0.01, target_false_reject=0.05)  # fmt: skip
    rates = evaluate_sequential(fam_a, rule, NOISE, Population(), n_per_group=150, seed=1)
    assert rates.false_accept_rate <= 0.01 + 2 * math.sqrt(0.01 * 0.99 / 150)
    assert rates.false_reject_rate <= 0.05 + 2 * math.sqrt(0.05 * 0.95 / 150)
    # one mounting, two set points (the first only sets the level): 60 + 2 x (10 + 1) s
    assert rates.rig_time_median_s == 82.0 and rates.recordings_median == 2
    assert rates.rig_time_p95_s <= rates.max_plan_s == RigPlan(SPEEDS, 3, 1.0).rig_time_s()
    assert rates.to_json()["rig_time_median_s"] == 82.0


def test_the_stopping_thresholds_are_powers_of_walds():
    a, b = sprt_thresholds(0.01, 0.05)
    assert _rule().thresholds == (a, b)  # the default: Wald's bounds
    loose = _rule(fail_scale=0.5, pass_scale=0.25).thresholds
    assert loose == pytest.approx((a**0.5, b**0.25))
    with pytest.raises(ValueError, match="fail_scale"):
        _rule(fail_scale=0.0)


def test_calibration_loosens_walds_thresholds_to_the_class_targets(fam):
    from dataclasses import replace

    from engine.advisor import Population, RigPlan, calibrate_sequential, sequential_rule_of

    # overlapping populations (1 vs 1.1, scattering 5 %): Wald's per-bearing bounds leave the
    # class rates far below the targets, so the calibrated thresholds are looser
    pop = Population(nominal_scatter=0.05, under_factor=1.1, under_scatter=0.05)
    fam_h = replace(fam, under_lubrication_factor=1.1)
    rule = sequential_rule_of(RigPlan(SPEEDS[::2], 2, 1.0), pop,
                              target_false_accept=0.05, target_false_reject=0.05)  # fmt: skip
    cal = calibrate_sequential(fam_h, rule, NOISE, pop, n_per_group=120, seed=3, iterations=5)
    assert len(cal.steps) == 5
    assert cal.rule.fail_scale < 1 and cal.rule.pass_scale < 1
    # the scales kept are ones whose try met its target (on the calibration's own bearings)
    met_f = [k for k, _, _, fr in cal.steps if fr <= 0.05]
    met_p = [k for _, k, fa, _ in cal.steps if fa <= 0.05]
    assert cal.rule.fail_scale == pytest.approx(min(met_f))
    assert cal.rule.pass_scale == pytest.approx(min(met_p))
    a, b = cal.rule.thresholds
    wald_a, wald_b = rule.thresholds
    assert a < wald_a and b > wald_b


def test_final_call_is_the_rules_call_once_its_maximum_plan_is_taken(fam):
    from engine.sequential import final_call

    rule = _rule(repeats=2, nominal_scatter=0.02, under_scatter=0.02)
    noise = NoiseModel(gain_scatter=0.2, rms_noise=0.25, speed_jitter_rpm=15.0)
    fam_h = fam.__class__(fam.factors, fam.speeds_rpm, fam.log_rms, under_lubrication_factor=1.2)
    model = SequentialModel.of(fam_h, noise, CRITERION, rule)
    rng = np.random.default_rng(4)
    factors = (1.0, 1.1, 1.12, 1.2, 1.05)
    y = np.empty((len(factors), 2, len(SPEEDS)))
    for i, f in enumerate(factors):
        for m in range(2):
            v = np.asarray(SPEEDS) + 15.0 * rng.standard_normal(len(SPEEDS))
            y[i, m] = (
                0.2 * rng.standard_normal() + log_curve(f, v) + 0.25 * rng.standard_normal(v.size)
            )
    verdict, err = final_call(model, y)
    for i in range(len(factors)):
        taken = [Measurement("B", "unknown", None, s, m + 1, math.exp(y[i, m, j]))
                 for m in range(2) for j, s in enumerate(SPEEDS)]  # fmt: skip
        step = next_step(fam_h, noise, CRITERION, rule, taken, model=model)
        assert step.action == "done"  # the plan is exhausted: the rule's final call
        assert step.verdict == verdict[i]
        assert step.error_probability == pytest.approx(err[i], rel=1e-12)
    assert set(verdict) <= {"pass", "fail", "marginal"} and np.all((err >= 0) & (err <= 0.5))


def test_stopping_early_saves_rig_time_over_the_same_plan_judged_whole(fam):
    from dataclasses import replace

    from engine.advisor import (
        Population,
        RigPlan,
        evaluate_plan_by_likelihood,
        evaluate_sequential,
        sequential_rule_of,
    )

    # separable populations (1 vs 1.2, scattering 2 %) recorded by a noisy rig: Wald's point,
    # the same likelihood stopping when sure needs far fewer recordings than the plan whole
    pop = Population(nominal_scatter=0.02, under_factor=1.2, under_scatter=0.02)
    noise = NoiseModel(gain_scatter=0.15, rms_noise=0.25, speed_jitter_rpm=20.0)
    fam_h = replace(fam, under_lubrication_factor=1.2)
    plan = RigPlan(SPEEDS, 2, 1.0)
    kw = {"target_false_accept": 0.01, "target_false_reject": 0.05}
    whole = evaluate_plan_by_likelihood(fam_h, plan, noise, pop, n_per_group=150, seed=9, **kw)
    rule = sequential_rule_of(plan, pop, **kw)
    seq = evaluate_sequential(fam_h, rule, noise, pop, n_per_group=150, seed=9)
    assert whole.rig_time_median_s == whole.rig_time_mean_s == plan.rig_time_s()
    assert whole.recordings_median == 2 * len(SPEEDS)
    se = math.sqrt(0.05 * 0.95 / 150)
    for r in (whole, seq):  # both within their targets
        assert r.false_accept_rate <= 0.01 + 2 * se and r.false_reject_rate <= 0.05 + 2 * se
    assert seq.marginal_rate <= whole.marginal_rate + 0.05
    assert seq.rig_time_mean_s < 0.6 * whole.rig_time_mean_s


def test_calibration_keeps_walds_thresholds_where_loosening_gains_nothing(fam):
    from dataclasses import replace

    from engine.advisor import Population, RigPlan, calibrate_sequential, sequential_rule_of

    # a clear lot (1 x against 1.5 x, a quiet rig): every bearing stops at two recordings with
    # its verdict under Wald's thresholds, so every try meets the targets; looser thresholds
    # would only weaken the evidence each call rests on
    pop = Population(nominal_scatter=0.02, under_factor=1.5, under_scatter=0.02)
    fam_c = replace(fam, under_lubrication_factor=1.5)
    rule = sequential_rule_of(RigPlan(SPEEDS, 2, 1.0), pop,
                              target_false_accept=0.01, target_false_reject=0.05)  # fmt: skip
    cal = calibrate_sequential(fam_c, rule, NOISE, pop, n_per_group=100, seed=3, iterations=4)
    assert all(fa <= 0.01 and fr <= 0.05 for _, _, fa, fr in cal.steps)  # every try met them
    assert cal.rule == rule  # Wald's kept
