"""The rig-plan advisor (engine.advisor): its rates against a brute-force simulation, and its parts."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from engine.advisor import (
    NoiseModel,
    Population,
    RigPlan,
    RigTimes,
    advise,
    advisor_family,
    candidate_plans,
    evaluate_plan,
    family_peak_speed_rpm,
    family_rms,
    fit_noise_model,
    noise_model_from_json,
    rig_plan_criterion,
    rig_plan_measurements,
    rig_plan_speeds,
)
from engine.design import BearingDesign
from engine.dynamics import DEFAULT_PARAMS, simulate
from engine.screening import Measurement, screen

FAST = replace(DEFAULT_PARAMS, fs_sim=25e3, settle=0.15, record=0.1)
"""Short settle/record (app.simulation.FAST_PARAMS's values): the same peaks, 4x cheaper."""
POPULATION = Population(nominal_scatter=0.04, under_factor=1.1, under_scatter=0.04)
"""A hard population (under-lubricated only 1.1 x) and a noisy rig: error rates of a few %
and 30-40 % marginal, so that an advisor that got the noise or the curves wrong shows (one
without the noise model says 0-1 % marginal)."""
NOISE = NoiseModel(gain_scatter=0.15, rms_noise=0.05, speed_jitter_rpm=10.0, record_s=1.0)
N_BRUTE = 150
"""Bearings of each kind the brute force runs the model for (2 x 150 x 2 repeats x speeds)."""


@pytest.fixture(scope="module")
def family():
    """The advisor's family: one batched sweep of 16 factors x 61 speeds (10 rpm)."""
    return advisor_family(
        BearingDesign(), FAST, np.arange(3600.0, 4201.0, 10.0),
        factors=np.round(np.linspace(0.8, 1.55, 16), 3), under_lubrication_factor=1.1,
    )  # fmt: skip


def _brute_force(plan: RigPlan, n_per_group: int, seed: int, family) -> tuple[float, float, float]:
    """The rates by brute force: every recording its own RK4 run at the bearing's true factor and
    the speed the rig really ran, times its mounting's gain and its own scatter; screened as the
    advisor screens (the same criterion and family)."""
    rng = np.random.default_rng(seed)
    under = np.r_[np.zeros(n_per_group, bool), np.ones(n_per_group, bool)]
    z = rng.standard_normal(under.size)
    pop = POPULATION
    factor = np.where(
        under, pop.under_factor * (1 + pop.under_scatter * z), 1 + pop.nominal_scatter * z
    )
    speeds = np.asarray(plan.speeds_rpm)
    shape = (under.size, plan.repeats, speeds.size)
    actual = speeds + NOISE.speed_jitter_rpm * rng.standard_normal(shape)
    run = simulate(
        BearingDesign(), FAST, actual.ravel(), np.repeat(factor, plan.repeats * speeds.size)
    )
    clean = run.rms.reshape(shape)
    gain = np.exp(NOISE.gain_scatter * rng.standard_normal(shape[:2]))[:, :, None]
    rms = clean * gain * np.exp(NOISE.rms_noise * rng.standard_normal(shape))
    result = screen(
        rig_plan_measurements(rms, plan.speeds_rpm), rig_plan_criterion(family, POPULATION, plan.speeds_rpm),
        family=family, under_lubrication_factor=POPULATION.under_factor,
    )  # fmt: skip
    v = np.array([b.verdict for b in result.bearings])
    return (
        float(np.mean(v[under] == "pass")),
        float(np.mean(v[~under] == "fail")),
        float(np.mean(v == "marginal")),
    )


def _agree(p_adv: float, n_adv: int, p_brute: float, n_brute: int) -> bool:
    """Two binomial rates agree within 3 standard errors of their difference (plus one count)."""
    p = 0.5 * (p_adv + p_brute)
    se = math.sqrt(max(p * (1 - p), 1e-4) * (1 / n_adv + 1 / n_brute))
    return abs(p_adv - p_brute) <= 3 * se + 1 / n_brute


@pytest.mark.parametrize("n_speeds", [2, 5])
def test_advice_matches_a_brute_force_simulation(family, n_speeds):
    """R's rule (2 speeds) and the curve fit's (5 speeds): the advisor's false-accept, false-reject
    and marginal rates equal those of running the model for every recording of every bearing."""
    plan = RigPlan(rig_plan_speeds(family, POPULATION, n_speeds), 2, 1.0)
    adv = evaluate_plan(family, plan, NOISE, POPULATION, n_per_group=400, seed=1)
    assert adv.rule == ("ratio" if n_speeds == 2 else "stiffness_factor")
    brute = _brute_force(plan, N_BRUTE, seed=2, family=family)
    rates = (adv.false_accept_rate, adv.false_reject_rate, adv.marginal_rate)
    assert adv.false_accept_rate + adv.false_reject_rate > 0.01 and adv.marginal_rate > 0.1
    for p_adv, p_brute in zip(rates, brute, strict=True):
        assert _agree(p_adv, 400, p_brute, N_BRUTE), (rates, brute)


def test_the_family_interpolation_equals_the_model_between_its_grid_points(family):
    """family_rms at factors and speeds off the grid is within 2 % of the model run there."""
    factors = np.array([0.93, 1.07, 1.17, 1.31])
    speeds = np.array([3712.0, 3847.0, 3933.0, 4018.0])
    exact = simulate(BearingDesign(), FAST, speeds, factors).rms
    approx = family_rms(family, factors, speeds[:, None])[:, 0]
    np.testing.assert_allclose(approx, exact, rtol=0.02)


def test_rig_plan_speeds_hold_both_peaks_and_the_criterion_uses_them(family):
    s_ref, s_fault = family_peak_speed_rpm(family, 1.0), family_peak_speed_rpm(family, 1.1)
    assert 3790 < s_ref < 3840 and s_ref < s_fault
    for k in (2, 4, 8):
        speeds = rig_plan_speeds(family, POPULATION, k)
        assert len(speeds) == k and list(speeds) == sorted(speeds)
        crit = rig_plan_criterion(family, POPULATION, speeds)
        assert round(s_ref / 5) * 5 in speeds and crit.reference_speed_rpm == round(s_ref / 5) * 5
        assert crit.fault_speed_rpm == round(s_fault / 5) * 5


def test_rig_time_and_the_recommended_plan(family):
    """The recommended plan is the cheapest whose rates meet the targets; the table is ordered."""
    plans = candidate_plans(
        family, POPULATION, speed_counts=(2, 5), repeats=(1, 2), record_s=(1.0,)
    )
    rig = RigTimes(mount_s=30.0, speed_change_s=5.0)
    advice = advise(family, NOISE, POPULATION, plans=plans, rig=rig, n_per_group=60,
                    target_false_accept=0.5, target_false_reject=0.5)  # fmt: skip
    keys = [(len(r.plan.speeds_rpm), r.plan.repeats) for r in advice.rates]
    assert keys == sorted(keys)
    assert advice.rates[0].rig_time_s == 1 * (30.0 + 2 * (5.0 + 1.0))
    assert advice.recommended == 0  # every plan meets targets of 50 %: the cheapest is the first
    strict = advise(family, NOISE, POPULATION, plans=plans[:1], n_per_group=60,
                    target_false_accept=0.0, target_false_reject=0.0)  # fmt: skip
    assert strict.recommended is None or strict.rates[0].false_accept_rate == 0.0
    data = advice.to_json()
    assert data["plans"][0]["speeds_rpm"] == list(plans[0].speeds_rpm)
    assert set(data["plans"][0]) >= {"false_accept_rate", "false_reject_rate", "rig_time_s"}


def test_noise_model_fitted_from_a_lot_recovers_gain_and_noise():
    """Known per-repeat gain scatter and per-recording scatter are found within 15 %."""
    rng = np.random.default_rng(3)
    speeds = np.linspace(3500.0, 4200.0, 8)
    curve = np.exp(-(((speeds - 3815.0) / 200.0) ** 2))
    ms = []
    for b in range(150):
        for r in (1, 2, 3):
            g = np.exp(0.2 * rng.standard_normal())
            for v, c in zip(speeds, curve, strict=True):
                rms = c * g * np.exp(0.04 * rng.standard_normal())
                ms.append(Measurement(f"B{b}", "unknown", None, float(v), r, float(rms)))
    model = fit_noise_model(ms, record_s=2.0)
    assert model.gain_scatter == pytest.approx(0.2, rel=0.15)
    assert model.rms_noise == pytest.approx(0.04, rel=0.15)
    assert model.record_s == 2.0 and model.rms_noise_at(8.0) == pytest.approx(model.rms_noise / 2)
    with pytest.raises(ValueError, match="2 or more repeats"):
        fit_noise_model([m for m in ms if m.repeat == 1], record_s=2.0)


def test_noise_json_refuses_unknown_keys_and_non_numbers():
    with pytest.raises(ValueError, match="unknown noise-model key"):
        noise_model_from_json({"gain": 0.1})
    with pytest.raises(ValueError, match="gain_scatter: must be a number"):
        noise_model_from_json({"gain_scatter": "a lot"})
    with pytest.raises(ValueError, match="record_s must be > 0"):
        noise_model_from_json({"record_s": 0})
