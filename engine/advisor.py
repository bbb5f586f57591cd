"""Rig-plan advisor: which speeds, how many repeats, how long each recording, at what error rates.

A rig plan (:class:`RigPlan`: how a bearing is tested on the rig, not the ISO 2859-1
inspection plan of :mod:`engine.sampling`) is a set of speed set points, a number of
repeats (one mounting each, run through the speeds) and a recording length. For each
rig plan the advisor estimates, by simulation from the model's family of rms-speed curves
(:class:`engine.screening.CurveFamily` from :func:`advisor_family`: ONE batched
sweep over a grid of stiffness factors and a grid of speeds), the two error rates
of the screening's verdict (:func:`engine.screening.screen` given that family: the
curve fit's verdict when its fit is valid, i.e. with
:data:`engine.screening.MIN_FIT_SPEEDS` speeds or more, R's otherwise; R's own verdict
is reported beside it):

- false accept: an under-lubricated bearing passed;
- false reject: a nominal bearing failed;

and the share called marginal (neither: a re-test), beside the time the rig plan
costs on the rig (:class:`RigTimes`).

How a bearing is drawn (docs/VALIDITY.md, "the advisor"):

- its stiffness factor k/k_b: 1 (1 + sigma_n z) when nominal, F_u (1 + sigma_u z)
  when under-lubricated (:class:`Population`; F_u = 1.5 by default, docs/MODEL.md
  section 6), z ~ N(0, 1), clipped to the family's factor range;
- its rms at a set point v: the family's curve at its factor and at the speed the
  rig actually runs, v + N(0, jitter) (:meth:`engine.screening.CurveFamily.log_rms_at`,
  the same interpolation the fit uses);
- times the gain of its mounting (one per repeat, shared by the speeds of that
  repeat: log-normal, ``gain_scatter``) and a recording's own scatter (log-normal,
  ``rms_noise`` at the noise model's ``record_s``, scaled by sqrt(record_s / T):
  the standard error of a mean square over a record of length T falls as
  1 / sqrt(T), Bendat & Piersol, "Random Data", eq. 8.103).

The noise model (:class:`NoiseModel`) is given, or fitted from a screened lot's
measurements (:func:`fit_noise_model`: a two-way analysis of each bearing's log rms
by repeat and speed).

Pure numerics; no I/O, no global state.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engine._advisor_model import (
    NoiseModel,
    Population,
    RigPlan,
    RigTimes,
    advisor_family,
    family_from_sweep_json,
    family_peak_speed_rpm,
    family_rms,
    fit_noise_model,
    noise_model_from_json,
    population_from_json,
    rig_plan_criterion,
)
from engine._advisor_sequential import (
    Calibration,
    SequentialRates,
    calibrate_sequential,
    evaluate_plan_by_likelihood,
    evaluate_sequential,
    sequential_rule_of,
)
from engine._json import finite_json
from engine.screening import CurveFamily, Measurement, screen

__all__ = [
    "Advice",
    "Calibration",
    "NoiseModel",
    "RigPlan",
    "RigPlanRates",
    "Population",
    "RigTimes",
    "SequentialRates",
    "advise",
    "advisor_family",
    "calibrate_sequential",
    "candidate_plans",
    "family_from_sweep_json",
    "family_peak_speed_rpm",
    "family_rms",
    "draw_bearings",
    "evaluate_plan",
    "evaluate_plan_by_likelihood",
    "evaluate_sequential",
    "fit_noise_model",
    "noise_model_from_json",
    "rig_plan_criterion",
    "rig_plan_measurements",
    "rig_plan_speeds",
    "population_from_json",
    "sequential_rule_of",
]


@dataclass(frozen=True)
class RigPlanRates:
    """A rig plan's error rates by simulation: the screening's verdict, and R's own beside it.

    Attributes
    ----------
    plan : RigPlan
    rule : str
        What rules the screening's verdict: ``"stiffness_factor"`` (the curve fit's, when
        valid) or ``"ratio"`` (R's).
    false_accept_rate : float
        Under-lubricated bearings passed / under-lubricated bearings.
    false_reject_rate : float
        Nominal bearings failed / nominal bearings.
    marginal_rate : float
        Bearings called marginal / all bearings (neither accepted nor rejected: a re-test).
    ratio_rates : (float, float, float)
        R's own verdict's false-accept, false-reject and marginal rates.
    n_nominal, n_under : int
        Simulated bearings of each kind.
    rig_time_s : float
        Rig time per bearing [s] (:meth:`RigPlan.rig_time_s`).
    reference_speed_rpm, fault_speed_rpm : float
        The criterion's two set points (:func:`rig_plan_criterion`).
    """

    plan: RigPlan
    rule: str
    false_accept_rate: float
    false_reject_rate: float
    marginal_rate: float
    ratio_rates: tuple[float, float, float]
    n_nominal: int
    n_under: int
    rig_time_s: float
    reference_speed_rpm: float
    fault_speed_rpm: float

    def to_json(self) -> dict[str, object]:
        """One row of the advice's ``plans``."""
        fa, fr, marginal = self.ratio_rates
        return finite_json(
            {
                **self.plan.to_json(),
                "n_speeds": len(self.plan.speeds_rpm),
                "rule": self.rule,
                "false_accept_rate": self.false_accept_rate,
                "false_reject_rate": self.false_reject_rate,
                "marginal_rate": self.marginal_rate,
                "ratio_false_accept_rate": fa,
                "ratio_false_reject_rate": fr,
                "ratio_marginal_rate": marginal,
                "n_nominal": self.n_nominal,
                "n_under": self.n_under,
                "rig_time_s": self.rig_time_s,
                "reference_speed_rpm": self.reference_speed_rpm,
                "fault_speed_rpm": self.fault_speed_rpm,
            }
        )


def draw_bearings(
    family: CurveFamily,
    population: Population,
    noise: NoiseModel,
    plan: RigPlan,
    n_nominal: int,
    n_under: int,
    rng: np.random.Generator,
) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
    """Simulated bearings measured by a rig plan (module docstring).

    Returns
    -------
    (under, factor, rms)
        ``under`` (N,) bool, the truth (nominal first); ``factor`` (N,) the true k/k_b;
        ``rms`` (N, repeats, speeds) [m/s^2].
    """
    under = np.r_[np.zeros(n_nominal, bool), np.ones(n_under, bool)]
    z = rng.standard_normal(under.size)
    factor = np.where(
        under,
        population.under_factor * (1 + population.under_scatter * z),
        1 + population.nominal_scatter * z,
    )
    speeds = np.asarray(plan.speeds_rpm, dtype=float)
    shape = (under.size, plan.repeats, speeds.size)
    actual = speeds + noise.speed_jitter_rpm * rng.standard_normal(shape)
    clean = family_rms(family, factor, actual)
    gain = np.exp(noise.gain_scatter * rng.standard_normal(shape[:2]))[:, :, None]
    scatter = np.exp(noise.rms_noise_at(plan.record_s) * rng.standard_normal(shape))
    return under, factor, clean * gain * scatter


def rig_plan_measurements(
    rms: NDArray[np.float64], speeds_rpm: Sequence[float]
) -> list[Measurement]:
    """The Measurements of simulated bearings ``rms`` (N, repeats, speeds): serials ``P00000`` ..."""
    return [
        Measurement(f"P{i:05d}", "unknown", None, float(v), r + 1, float(rms[i, r, j]))
        for i in range(rms.shape[0])
        for r in range(rms.shape[1])
        for j, v in enumerate(speeds_rpm)
    ]


def evaluate_plan(
    family: CurveFamily,
    plan: RigPlan,
    noise: NoiseModel,
    population: Population,
    *,
    n_per_group: int = 500,
    seed: int = 0,
    rig: RigTimes = RigTimes(),
) -> RigPlanRates:
    """A rig plan's false-accept, false-reject and marginal rates by simulation (module docstring).

    ``n_per_group`` nominal and as many under-lubricated bearings are drawn
    (:func:`draw_bearings`, ``default_rng(seed)``: every plan sees the same factors'
    random numbers) and screened by :func:`engine.screening.screen` with
    :func:`rig_plan_criterion`.

    Returns
    -------
    RigPlanRates
    """
    rng = np.random.default_rng(seed)
    under, _factor, rms = draw_bearings(
        family, population, noise, plan, n_per_group, n_per_group, rng
    )
    criterion = rig_plan_criterion(family, population, plan.speeds_rpm)
    result = screen(
        rig_plan_measurements(rms, plan.speeds_rpm),
        criterion,
        family=family,
        under_lubrication_factor=population.under_factor,
    )
    ruling = np.array([b.verdict for b in result.bearings])
    ratio = np.array([b.ratio_verdict or b.verdict for b in result.bearings])
    rule = "stiffness_factor" if any(b.stiffness_verdict for b in result.bearings) else "ratio"
    return RigPlanRates(
        plan=plan,
        rule=rule,
        false_accept_rate=float(np.mean(ruling[under] == "pass")),
        false_reject_rate=float(np.mean(ruling[~under] == "fail")),
        marginal_rate=float(np.mean(ruling == "marginal")),
        ratio_rates=(
            float(np.mean(ratio[under] == "pass")),
            float(np.mean(ratio[~under] == "fail")),
            float(np.mean(ratio == "marginal")),
        ),
        n_nominal=int((~under).sum()),
        n_under=int(under.sum()),
        rig_time_s=plan.rig_time_s(rig),
        reference_speed_rpm=criterion.reference_speed_rpm,
        fault_speed_rpm=criterion.fault_speed_rpm,
    )


def _round_to(x: ArrayLike, step: float) -> NDArray[np.float64]:
    """``x`` to the nearest multiple of ``step``."""
    rounded: NDArray[np.float64] = np.round(np.asarray(x, dtype=np.float64) / step) * step
    return rounded


def rig_plan_speeds(
    family: CurveFamily, population: Population, n_speeds: int
) -> tuple[float, ...]:
    """``n_speeds`` set points (5 rpm grid): the two peaks, then evenly around and between them.

    The nominal peak and the under-lubricated one (:func:`family_peak_speed_rpm`)
    always; more speeds spread evenly over the two peaks' span widened by that span on
    each side (at least 100 rpm), within the family's speeds.
    """
    s_ref = float(_round_to(family_peak_speed_rpm(family, 1.0), 5.0))
    s_fault = float(_round_to(family_peak_speed_rpm(family, population.under_factor), 5.0))
    if n_speeds <= 2 or s_ref == s_fault:
        return tuple(sorted({s_ref, s_fault}))
    d = max(abs(s_fault - s_ref), 100.0)
    lo = max(min(s_ref, s_fault) - d, family.speeds_rpm[0])
    hi = min(max(s_ref, s_fault) + d, family.speeds_rpm[-1])
    grid = _round_to(np.linspace(lo, hi, n_speeds), 5.0)
    free = list(range(grid.size))
    for peak in (s_ref, s_fault):  # the nearest point still free becomes the peak itself
        i = min(free, key=lambda j: abs(grid[j] - peak))
        grid[i] = peak
        free.remove(i)
    return tuple(float(v) for v in sorted(set(grid.tolist())))


def candidate_plans(
    family: CurveFamily,
    population: Population,
    *,
    speed_counts: Sequence[int] = (2, 4, 6, 8, 12),
    repeats: Sequence[int] = (1, 2, 3),
    record_s: Sequence[float] = (1.0, 4.0),
) -> list[RigPlan]:
    """The rig plans the advisor compares: every speed count x repeats x recording length.

    Speeds from :func:`rig_plan_speeds`; fewest speeds first, then fewest repeats, shortest records.

    Examples
    --------
    >>> speeds = np.arange(3500.0, 4301.0, 20.0)
    >>> peaks = {1.0: 3815.0, 2.0: 4100.0}
    >>> log_rms = [np.log(np.exp(-((speeds - peaks[f]) / 100.0) ** 2) + 0.1) for f in (1.0, 2.0)]
    >>> family = CurveFamily([1.0, 2.0], speeds, log_rms)
    >>> candidate_plans(family, Population(under_factor=2.0), speed_counts=(2,), repeats=(2,),
    ...                 record_s=(1.0,))
    [RigPlan(speeds_rpm=(3815.0, 4100.0), repeats=2, record_s=1.0)]
    """
    out = []
    for k in sorted(speed_counts):
        speeds = rig_plan_speeds(family, population, k)
        for r in sorted(repeats):
            for t in sorted(record_s):
                out.append(RigPlan(speeds, int(r), float(t)))
    return list(dict.fromkeys(out))  # a speed count the span cannot hold twice is listed once


@dataclass(frozen=True)
class Advice:
    """The advisor's answer: every rig plan's rates and the cheapest that meets the targets.

    Attributes
    ----------
    rates : tuple of RigPlanRates
        Fewest speeds first, then fewest repeats, shortest records.
    recommended : int or None
        Index in ``rates`` of the plan of least rig time whose false-accept and
        false-reject rates are both at most the targets (None when none is).
    noise, population, rig
        What the rates were simulated with.
    target_false_accept, target_false_reject : float
    n_per_group, seed : int
    notes : tuple of str
    sequential : SequentialRates or None
        The sequential rule (:mod:`engine.sequential`) with the same targets, the longest
        plan (most speeds, most repeats, shortest records) as its maximum plan.
    """

    rates: tuple[RigPlanRates, ...]
    recommended: int | None
    noise: NoiseModel
    population: Population
    rig: RigTimes
    target_false_accept: float
    target_false_reject: float
    n_per_group: int
    seed: int
    notes: tuple[str, ...] = field(default=())
    sequential: SequentialRates | None = None

    def to_json(self) -> dict[str, object]:
        """``bearing-screen plan --json`` and the design page's API answer."""
        return finite_json(
            {
                "plans": [r.to_json() for r in self.rates],
                "recommended": self.recommended,
                "noise": self.noise.to_json(),
                "population": self.population.to_json(),
                "rig": {"mount_s": self.rig.mount_s, "speed_change_s": self.rig.speed_change_s},
                "target_false_accept": self.target_false_accept,
                "target_false_reject": self.target_false_reject,
                "n_per_group": self.n_per_group,
                "seed": self.seed,
                "notes": list(self.notes),
                "sequential": None if self.sequential is None else self.sequential.to_json(),
            }
        )


def advise(
    family: CurveFamily,
    noise: NoiseModel,
    population: Population = Population(),
    *,
    plans: Sequence[RigPlan] | None = None,
    rig: RigTimes = RigTimes(),
    n_per_group: int = 500,
    seed: int = 0,
    target_false_accept: float = 0.01,
    target_false_reject: float = 0.01,
    progress: Callable[[float], None] | None = None,
    sequential: bool = True,
) -> Advice:
    """Every rig plan's error rates (:func:`evaluate_plan`) and the cheapest that meets the targets.

    Parameters
    ----------
    family : CurveFamily
        The design's curves (:func:`advisor_family`).
    noise : NoiseModel
    population : Population
    plans : sequence of RigPlan, optional
        Default :func:`candidate_plans`.
    rig : RigTimes
    n_per_group : int
        Simulated bearings of each kind per plan (the rates' resolution is 1 / n_per_group).
    seed : int
    target_false_accept, target_false_reject : float
        The rates a recommended plan must not exceed.
    progress : callable, optional
        Fraction of the plans done.
    sequential : bool
        Also simulate the sequential rule (:func:`evaluate_sequential`, the same bearings'
        population and seed) with the longest plan as its maximum plan.

    Returns
    -------
    Advice
    """
    if n_per_group < 1:
        raise ValueError(f"n_per_group must be at least 1, got {n_per_group}")
    todo = list(plans) if plans is not None else candidate_plans(family, population)
    todo.sort(key=lambda p: (len(p.speeds_rpm), p.repeats, p.record_s))
    rates = []
    for i, plan in enumerate(todo):
        rates.append(
            evaluate_plan(
                family, plan, noise, population, n_per_group=n_per_group, seed=seed, rig=rig
            )
        )
        if progress is not None:
            progress((i + 1) / len(todo))
    meets = [
        i for i, r in enumerate(rates)
        if r.false_accept_rate <= target_false_accept and r.false_reject_rate <= target_false_reject
    ]  # fmt: skip
    best = min(meets, key=lambda i: (rates[i].rig_time_s, i)) if meets else None
    notes = []
    lo, hi = family.factors[0], family.factors[-1]
    if (
        1 - 3 * population.nominal_scatter < lo
        or population.under_factor * (1 + 3 * population.under_scatter) > hi
    ):
        notes.append(
            f"some drawn factors lie outside the family's {lo:g}-{hi:g} and were clipped to it"
        )
    seq = None
    targets_ok = all(0 < t < 0.5 for t in (target_false_accept, target_false_reject))
    if sequential and todo and not targets_ok:
        notes.append("no sequential rule: its target rates must lie between 0 and 0.5")
    if sequential and todo and targets_ok:
        longest = max(todo, key=lambda p: (len(p.speeds_rpm), p.repeats, -p.record_s))
        rule = sequential_rule_of(longest, population, target_false_accept=target_false_accept,
                                  target_false_reject=target_false_reject, rig=rig)  # fmt: skip
        seq = evaluate_sequential(
            family, rule, noise, population, n_per_group=n_per_group, seed=seed
        )
    return Advice(tuple(rates), best, noise, population, rig, float(target_false_accept),
                  float(target_false_reject), int(n_per_group), int(seed), tuple(notes),
                  seq)  # fmt: skip
