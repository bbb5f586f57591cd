"""The sequential rule's row of the advice: its rule from the longest plan, and its error rates
and rig time on simulated bearings, drawn as :mod:`engine.advisor` draws them.

:mod:`engine.advisor` re-exports every name here. Pure numerics; no I/O, no global state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from engine._advisor_model import (
    NoiseModel,
    Population,
    RigPlan,
    RigTimes,
    rig_plan_criterion,
)
from engine._json import finite_json
from engine.screening import CurveFamily
from engine.sequential import SequentialModel, SequentialRule, final_call, run_sequential

__all__ = [
    "Calibration",
    "SequentialRates",
    "calibrate_sequential",
    "evaluate_plan_by_likelihood",
    "evaluate_sequential",
    "interp_rows",
    "sequential_rule_of",
]


@dataclass(frozen=True)
class SequentialRates:
    """The sequential rule's error rates and rig time by simulation (:func:`evaluate_sequential`).

    Attributes
    ----------
    rule : engine.sequential.SequentialRule
        Its targets and maximum plan.
    false_accept_rate, false_reject_rate, marginal_rate : float
        As :class:`RigPlanRates` (marginal: at the maximum plan without a sure call).
    rig_time_median_s, rig_time_p95_s, rig_time_mean_s : float
        Rig time per bearing [s]: median, 95th percentile, mean.
    max_plan_s : float
        Rig time of the whole maximum plan [s].
    recordings_median : float
        Recordings per bearing, median.
    n_nominal, n_under : int
    """

    rule: SequentialRule
    false_accept_rate: float
    false_reject_rate: float
    marginal_rate: float
    rig_time_median_s: float
    rig_time_p95_s: float
    rig_time_mean_s: float
    max_plan_s: float
    recordings_median: float
    n_nominal: int
    n_under: int

    def to_json(self) -> dict[str, object]:
        """The advice's ``sequential`` row."""
        r = self.rule
        return finite_json(
            {
                "speeds_rpm": list(r.speeds_rpm),
                "n_speeds": len(r.speeds_rpm),
                "max_repeats": r.max_repeats,
                "max_mounts": r.max_mounts,
                "record_s": r.record_s,
                "target_false_accept": r.false_accept_rate,
                "target_false_reject": r.false_reject_rate,
                "false_accept_rate": self.false_accept_rate,
                "false_reject_rate": self.false_reject_rate,
                "marginal_rate": self.marginal_rate,
                "rig_time_median_s": self.rig_time_median_s,
                "rig_time_p95_s": self.rig_time_p95_s,
                "rig_time_mean_s": self.rig_time_mean_s,
                "max_plan_s": self.max_plan_s,
                "recordings_median": self.recordings_median,
                "n_nominal": self.n_nominal,
                "n_under": self.n_under,
            }
        )


def sequential_rule_of(
    plan: RigPlan,
    population: Population,
    *,
    target_false_accept: float,
    target_false_reject: float,
    rig: RigTimes = RigTimes(),
) -> SequentialRule:
    """The sequential rule whose maximum plan is ``plan`` (its speeds, repeats as mountings)."""
    return SequentialRule(
        float(target_false_accept), float(target_false_reject), plan.speeds_rpm,
        max_repeats=plan.repeats, max_mounts=plan.repeats, record_s=plan.record_s,
        mount_s=rig.mount_s, speed_change_s=rig.speed_change_s,
        nominal_scatter=population.nominal_scatter, under_scatter=population.under_scatter,
    )  # fmt: skip


def interp_rows(
    grid: NDArray[np.float64],
    rows: NDArray[np.float64],
    which: NDArray[np.intp],
    x: NDArray[np.float64],
) -> NDArray[np.float64]:
    """rows[which[i]] linearly interpolated at x[i] on ``grid`` (np.interp per row, vectorised)."""
    x = np.clip(x, grid[0], grid[-1])
    i = np.clip(np.searchsorted(grid, x) - 1, 0, grid.size - 2)
    t = (x - grid[i]) / (grid[i + 1] - grid[i])
    out: NDArray[np.float64] = (1 - t) * rows[which, i] + t * rows[which, i + 1]
    return out


Measure = Callable[[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]], NDArray[np.float64]]


def _draw_lot(
    family: CurveFamily,
    rule: SequentialRule,
    noise: NoiseModel,
    population: Population,
    n_per_group: int,
    seed: int,
) -> tuple[NDArray[np.bool_], Measure]:
    """``n_per_group`` nominal then as many under-lubricated bearings, drawn as
    :func:`draw_bearings` draws (a factor each, a gain per mounting), and the rig that records
    them: ``measure(bearing, set point index of rule, mounting)`` -> rms [m/s^2], each
    recording at the set point plus jitter, times its own scatter."""
    rng = np.random.default_rng(seed)
    under = np.r_[np.zeros(n_per_group, bool), np.ones(n_per_group, bool)]
    z = rng.standard_normal(under.size)
    factor = np.where(
        under,
        population.under_factor * (1 + population.under_scatter * z),
        1 + population.nominal_scatter * z,
    )
    gain = noise.gain_scatter * rng.standard_normal((under.size, rule.max_mounts))
    grid = family.speeds_rpm
    curves = family.log_rms_at(grid, np.clip(factor, family.factors[0], family.factors[-1]))
    speeds = np.asarray(rule.speeds_rpm)
    sigma = noise.rms_noise_at(rule.record_s)

    def measure(
        b: NDArray[np.intp], j: NDArray[np.intp], m: NDArray[np.intp]
    ) -> NDArray[np.float64]:
        actual = speeds[j] + noise.speed_jitter_rpm * rng.standard_normal(b.size)
        log_rms = interp_rows(grid, curves, b, actual) + gain[b, m]
        return np.exp(log_rms + sigma * rng.standard_normal(b.size))

    return under, measure


def evaluate_sequential(
    family: CurveFamily,
    rule: SequentialRule,
    noise: NoiseModel,
    population: Population,
    *,
    n_per_group: int = 500,
    seed: int = 0,
) -> SequentialRates:
    """The sequential rule's rates and rig time on simulated bearings (the module docstring's draw).

    Each bearing is drawn as :func:`draw_bearings` draws (its factor, a gain per mounting,
    each recording at the set point plus jitter, times its own scatter), recorded only where
    the rule asks (:func:`engine.sequential.run_sequential`, all bearings at once); the
    criterion's s_ref (:func:`rig_plan_criterion`) is the first set point.

    Returns
    -------
    SequentialRates
    """
    under, measure = _draw_lot(family, rule, noise, population, n_per_group, seed)
    criterion = rig_plan_criterion(family, population, rule.speeds_rpm)
    model = SequentialModel.of(family, noise, criterion, rule)
    run = run_sequential(model, measure, under.size)
    v, t = run.verdict, run.rig_time_s
    return SequentialRates(
        rule=rule,
        false_accept_rate=float(np.mean(v[under] == "pass")),
        false_reject_rate=float(np.mean(v[~under] == "fail")),
        marginal_rate=float(np.mean(v == "marginal")),
        rig_time_median_s=float(np.median(t)),
        rig_time_p95_s=float(np.percentile(t, 95)),
        rig_time_mean_s=float(np.mean(t)),
        max_plan_s=rule.max_plan_s(),
        recordings_median=float(np.median(run.n_recordings)),
        n_nominal=int((~under).sum()),
        n_under=int(under.sum()),
    )


def evaluate_plan_by_likelihood(
    family: CurveFamily,
    plan: RigPlan,
    noise: NoiseModel,
    population: Population,
    *,
    target_false_accept: float,
    target_false_reject: float,
    n_per_group: int = 500,
    seed: int = 0,
    rig: RigTimes = RigTimes(),
) -> SequentialRates:
    """A fixed plan judged by the sequential rule's likelihood and final call: every recording
    of ``plan`` taken, then :func:`engine.sequential.final_call` (the rule whose maximum plan
    is ``plan``, never stopping early). Against :func:`evaluate_sequential` with the same
    targets and seed (the same bearings' factors), the difference is the stopping alone.

    Returns
    -------
    SequentialRates
        Its rig time is the plan's for every bearing (:meth:`RigPlan.rig_time_s`).
    """
    rule = sequential_rule_of(plan, population, target_false_accept=target_false_accept,
                              target_false_reject=target_false_reject, rig=rig)  # fmt: skip
    under, measure = _draw_lot(family, rule, noise, population, n_per_group, seed)
    every = np.arange(under.size)
    log_rms = np.full((under.size, rule.max_mounts, len(rule.speeds_rpm)), np.nan)
    for m in range(rule.max_mounts):
        for j in range(len(rule.speeds_rpm)):
            at = np.full(every.size, j, dtype=np.intp)
            log_rms[:, m, j] = np.log(measure(every, at, np.full_like(at, m)))
    criterion = rig_plan_criterion(family, population, rule.speeds_rpm)
    v, _ = final_call(SequentialModel.of(family, noise, criterion, rule), log_rms)
    t = plan.rig_time_s(rig)
    return SequentialRates(
        rule=rule,
        false_accept_rate=float(np.mean(v[under] == "pass")),
        false_reject_rate=float(np.mean(v[~under] == "fail")),
        marginal_rate=float(np.mean(v == "marginal")),
        rig_time_median_s=t,
        rig_time_p95_s=t,
        rig_time_mean_s=t,
        max_plan_s=t,
        recordings_median=float(rule.max_mounts * len(rule.speeds_rpm)),
        n_nominal=int((~under).sum()),
        n_under=int(under.sum()),
    )


MIN_SAVING = 0.01
"""The least share of mean rig time that calibrated thresholds must save over the given ones, or
of bearings they must decide that the given ones call marginal, to be taken
(:func:`calibrate_sequential`)."""


@dataclass(frozen=True)
class Calibration:
    """The rule calibrated by simulation (:func:`calibrate_sequential`).

    Attributes
    ----------
    rule : engine.sequential.SequentialRule
        The rule with the calibrated ``fail_scale`` and ``pass_scale``.
    steps : tuple of (fail_scale, pass_scale, false_accept_rate, false_reject_rate)
        Every simulated try, in order.
    """

    rule: SequentialRule
    steps: tuple[tuple[float, float, float, float], ...]


def calibrate_sequential(
    family: CurveFamily,
    rule: SequentialRule,
    noise: NoiseModel,
    population: Population,
    *,
    n_per_group: int = 400,
    seed: int = 0,
    iterations: int = 8,
    scale_range: tuple[float, float] = (0.05, 2.0),
) -> Calibration:
    """Loosen (or tighten) the rule's stopping thresholds until its simulated class rates meet
    the targets: ``fail_scale`` for the false-reject rate, ``pass_scale`` for the false-accept
    rate, each bisected in ln(scale) over ``scale_range``, both in one simulation per try.

    Wald's bounds hold each bearing's own error below the targets wherever it stops
    (docs/MODEL.md section 8), so the class rates come out well below them and the rule records
    more than it needs to; a false accept falls as ``pass_scale`` grows, a false reject as
    ``fail_scale`` grows (each bearing's evidence against the other class must then be
    stronger). Each scale ends at the loosest value seen that met its target (the upper end of
    ``scale_range`` if none did). Unless that saves at least :data:`MIN_SAVING` of the mean rig
    time of ``rule`` as given, or calls that share fewer bearings marginal (on the same
    bearings), ``rule`` is returned as it is. The rates
    of the result are to be measured on other bearings (another ``seed``): these are fitted
    to these.

    Returns
    -------
    Calibration
    """
    lo_f, hi_f = (math.log(x) for x in scale_range)
    lo_p, hi_p = lo_f, hi_f
    steps: list[tuple[float, float, float, float]] = []
    for _ in range(iterations):
        k_f, k_p = math.exp(0.5 * (lo_f + hi_f)), math.exp(0.5 * (lo_p + hi_p))
        tried = replace(rule, fail_scale=k_f, pass_scale=k_p)
        rates = evaluate_sequential(family, tried, noise, population, n_per_group=n_per_group, seed=seed)  # fmt: skip
        steps.append((k_f, k_p, rates.false_accept_rate, rates.false_reject_rate))
        # met: the scale may loosen further (the upper end moves down), else it must tighten
        if rates.false_reject_rate <= rule.false_reject_rate:
            hi_f = math.log(k_f)
        else:
            lo_f = math.log(k_f)
        if rates.false_accept_rate <= rule.false_accept_rate:
            hi_p = math.log(k_p)
        else:
            lo_p = math.log(k_p)
    calibrated = replace(rule, fail_scale=math.exp(hi_f), pass_scale=math.exp(hi_p))
    # Looser thresholds are worth their weaker evidence only where they save rig time or
    # decide more bearings: on a lot whose bearings all stop at once with a verdict under
    # the given thresholds (a clear lot) every try meets the targets and the bisection runs
    # to the loosest scale for nothing.
    given, loose = (
        evaluate_sequential(family, r, noise, population, n_per_group=n_per_group, seed=seed)
        for r in (rule, calibrated)
    )
    saves = loose.rig_time_mean_s < (1 - MIN_SAVING) * given.rig_time_mean_s
    decides = loose.marginal_rate < given.marginal_rate - MIN_SAVING
    if not (saves or decides):
        calibrated = rule
    return Calibration(calibrated, tuple(steps))
