"""Sequential testing: after each recording, stop with a verdict or say what to measure next.

docs/MODEL.md "The sequential rule". A bearing's recordings so far are weighed by ONE
likelihood (the noise model's: a gain per mounting shared by its recordings, a recording's
own scatter, the rig's speed jitter through the curve's slope) over its stiffness factor s
on a grid, for the two hypotheses of the lot's population:

- H0, nominal: s = s_n (1 + sigma_n z), s_n the family's nominal factor;
- H1, under-lubricated: s = s_n u (1 + sigma_u z), u the family's under-lubrication factor;

z ~ N(0, 1) (the advisor's population, :class:`engine.advisor.Population`). The likelihood
ratio Lambda = p(y | H1) / p(y | H0) (each the likelihood averaged over its prior of s) is
Wald's sequential probability ratio test's statistic (Wald 1945, "Sequential tests of
statistical hypotheses", Ann. Math. Statist. 16; Wald 1947, "Sequential Analysis", ch. 3):

- fail (H1) as soon as Lambda >= A = (1 - beta) / alpha,
- pass (H0) as soon as Lambda <= B = beta / (1 - alpha),

alpha the target false-reject rate (a nominal bearing failed), beta the target false-accept
rate (an under-lubricated bearing passed); Wald's bounds hold for the averaged likelihoods
too (Lambda is a martingale under H0 however s is averaged: Ville's inequality,
P(Lambda ever >= A | H0) <= 1 / A). Otherwise the next recording is the one of the
largest expected gain in ln Lambda toward the hypothesis more likely so far per second of
rig time (Chernoff 1959, "Sequential design of experiments", Ann. Math. Statist. 30: the
experiment of the largest Kullback-Leibler information between the hypotheses), among the
set points the maximum plan still allows in the current mounting or in a new one.

At the maximum plan (no recording left), or as soon as more recordings are futile (the
bearing's factor is almost surely, P > 1 - :data:`FUTILE_MASS`, one at which the two
populations overlap so much that even its exact value would leave Lambda between B and A),
the verdict is the final call: the best call when its posterior error probability meets its
own target (pass when P(H1 | y) <= beta, fail when P(H0 | y) <= alpha, the priors
``prior_under``), else "marginal" with the smaller of the two as its error probability.

Pure numerics; no I/O, no global state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from engine._advisor_model import NoiseModel
from engine._sequential_model import (
    Posterior,
    SequentialModel,
    SequentialRule,
    log_evidence,
    logsumexp,
    posterior,
    sprt_thresholds,
)
from engine.screening import Criterion, CurveFamily, Measurement, rounded_speed

__all__ = [
    "FUTILE_MASS",
    "SequentialModel",
    "SequentialRule",
    "SequentialRun",
    "Step",
    "final_call",
    "next_step",
    "path_rig_time_s",
    "run_sequential",
    "sprt_thresholds",
]

FUTILE_MASS = 0.05
"""Below this posterior probability that the bearing's factor is one at which the hypotheses
could be told apart at all (its prior likelihood ratio beyond A or B), more recordings are
futile: the rule makes its final call at once (module docstring)."""


@dataclass(frozen=True)
class Step:
    """What the rig does next: one object (the REST answer's schema is one object).

    Attributes
    ----------
    action : str
        ``"measure"`` or ``"done"``.
    speed_rpm : float or None
        The set point to record at next [rpm] (measure).
    repeat : int or None
        The mounting to record it in, numbered as the recordings' ``repeat`` (measure).
    remount : bool or None
        True when that is a new mounting after the first (measure).
    verdict : str or None
        ``"pass"`` / ``"fail"``; ``"marginal"`` only at the maximum plan (done).
    error_probability : float or None
        The posterior probability that the verdict is wrong (done; module docstring).
    likelihood_ratio : float or None
        Lambda = p(y | under-lubricated) / p(y | nominal) so far.
    n_recordings : int
        Recordings weighed so far.
    """

    action: str
    speed_rpm: float | None = None
    repeat: int | None = None
    remount: bool | None = None
    verdict: str | None = None
    error_probability: float | None = None
    likelihood_ratio: float | None = None
    n_recordings: int = 0

    def to_json(self) -> dict[str, object]:
        """JSON-safe dict (every key, None where it does not apply)."""
        lr = self.likelihood_ratio
        return {
            "action": self.action,
            "speed_rpm": self.speed_rpm,
            "repeat": self.repeat,
            "remount": self.remount,
            "verdict": self.verdict,
            "error_probability": self.error_probability,
            "likelihood_ratio": None if lr is None or not math.isfinite(lr) else lr,
            "n_recordings": self.n_recordings,
        }


def _gauss_kl(
    m0: NDArray[np.float64],
    v0: NDArray[np.float64],
    m1: NDArray[np.float64],
    v1: NDArray[np.float64],
) -> NDArray[np.float64]:
    """KL(N(m0, v0) || N(m1, v1)) (Kullback 1959, "Information Theory and Statistics", ch. 9)."""
    out: NDArray[np.float64] = 0.5 * (v0 / v1 + (m1 - m0) ** 2 / v1 - 1.0 + np.log(v1 / v0))
    return out


def _choose(
    model: SequentialModel,
    y: NDArray[np.float64],
    post: Posterior,
    log_ev: NDArray[np.float64],
    last: NDArray[np.intp],
) -> tuple[NDArray[np.intp], NDArray[np.bool_], NDArray[np.bool_]]:
    """(set point index, in a new mounting, any recording left) of each bearing's next recording.

    For each candidate, the next ln rms' predictive under each hypothesis (moment-matched
    mixture over its posterior of s) and the expected gain in ln Lambda toward the truth,
    P(H1 | y) KL(p1 || p0) + P(H0 | y) KL(p0 || p1) (Chernoff 1959), per second of rig time.
    """
    rule = model.rule
    b_n, m_n, s_n = y.shape
    have = ~np.isnan(y)
    n_mounts = have.any(axis=2).sum(axis=1)  # mountings used (filled in order)
    cur = np.maximum(n_mounts - 1, 0)
    per_speed = have.sum(axis=1)  # (B, S)
    free_speed = per_speed < rule.per_speed
    in_cur = ~have[np.arange(b_n), cur] & free_speed & (n_mounts > 0)[:, None]  # (B, S)
    can_new = (n_mounts < min(rule.max_mounts, m_n)) & (n_mounts > 0)
    in_new = free_speed & can_new[:, None]
    # the mounting's ln gain given s: the current one's posterior, or a new one's predictive
    w_c = np.take_along_axis(post.w_sum, cur[:, None, None], axis=2)[:, :, 0]  # (B, G)
    d_c = np.take_along_axis(post.d_bar, cur[:, None, None], axis=2)[:, :, 0]
    tau_c = model.gain_var + 1.0 / np.where(w_c > 0, w_c, 1.0)
    p_rest = np.maximum(post.prec - np.where(w_c > 0, 1.0 / tau_c, 0.0), 0.0)
    mu_rest = np.where(
        p_rest > 0, (post.prec * post.mu_hat - np.where(w_c > 0, d_c / tau_c, 0.0)), 0.0
    ) / np.where(p_rest > 0, p_rest, 1.0)
    prior_prec = p_rest / (model.gain_var * p_rest + 1.0)  # 1 / (gain_var + 1 / P_rest)
    # the mounting's own recordings and the other mountings' level combined by precision
    # (the normal-normal update; Gelman et al., "Bayesian Data Analysis", 3rd ed., eq. 2.12)
    a_mean = (w_c * d_c + prior_prec * mu_rest) / np.maximum(w_c + prior_prec, 1e-300)
    a_var = 1.0 / np.maximum(w_c + prior_prec, 1e-300)
    # a new mounting's gain: the level's posterior plus a fresh g ~ N(0, gain_var)
    new_var = model.gain_var + 1.0 / np.where(post.prec > 0, post.prec, 1e-300)
    log_ev_g = post.loglik[:, None, :] + model.log_prior[None, :, :]  # (B, 2, G)
    wts = np.exp(log_ev_g - log_ev[:, :, None])  # posterior of s under each hypothesis
    p_h1 = 1.0 / (1.0 + np.exp(np.clip(log_ev[:, 0] - log_ev[:, 1], -700, 700)))  # even odds

    def gain_of(mean_a: NDArray[np.float64], var_a: NDArray[np.float64]) -> NDArray[np.float64]:
        m = model.mean[None, :, :] + mean_a[:, :, None]  # (B, G, S)
        v = model.var[None, :, :] + var_a[:, :, None]
        # a mixture's mean and variance (the law of total variance), under each hypothesis
        mh = np.einsum("bhg,bgs->bhs", wts, m)
        vh = np.einsum("bhg,bgs->bhs", wts, v + m * m) - mh * mh
        vh = np.maximum(vh, 1e-12)
        kl10 = _gauss_kl(mh[:, 1], vh[:, 1], mh[:, 0], vh[:, 0])
        kl01 = _gauss_kl(mh[:, 0], vh[:, 0], mh[:, 1], vh[:, 1])
        out: NDArray[np.float64] = p_h1[:, None] * kl10 + (1 - p_h1)[:, None] * kl01
        return out

    speed_idx = np.arange(s_n)[None, :]
    move = np.where(speed_idx == last[:, None], 0.0, rule.speed_change_s)
    cost_cur = rule.record_s + move
    cost_new = rule.record_s + rule.speed_change_s + rule.mount_s
    score_cur = np.where(in_cur, gain_of(a_mean, a_var) / cost_cur, -np.inf)
    score_new = np.where(in_new, gain_of(np.broadcast_to(post.mu_hat, a_var.shape), np.broadcast_to(new_var, a_var.shape)) / cost_new, -np.inf)  # fmt: skip
    first = n_mounts == 0
    score_cur[first, model.start] = 0.0  # the first recording sets the level only: s_ref
    scores = np.concatenate([score_cur, score_new], axis=1)
    best = np.argmax(scores, axis=1)
    left = np.isfinite(scores[np.arange(b_n), best])
    return (best % s_n).astype(np.intp), best >= s_n, left


def _futile(model: SequentialModel, post: Posterior) -> NDArray[np.bool_]:
    """Bearings whose factor is, on the evidence so far, almost surely one the hypotheses cannot
    be told apart at (module docstring).

    With s known exactly Lambda would be the priors' ratio lambda(s) = p(s | H1) / p(s | H0)
    (the recordings then say nothing more of the class), so more recordings can only decide
    where lambda(s) >= A or <= B; P(that | y) < :data:`FUTILE_MASS` is futile.
    """
    a, b = model.rule.thresholds
    log_lam = model.log_prior[1] - model.log_prior[0]  # (G,)
    decisive = (log_lam >= math.log(a)) | (log_lam <= math.log(b))
    mix = logsumexp(model.log_prior, axis=0)  # either hypothesis, even odds
    log_post = post.loglik + mix[None, :]
    log_post -= logsumexp(log_post, axis=1)[:, None]
    mass = np.exp(log_post)[:, decisive].sum(axis=1)
    futile: NDArray[np.bool_] = mass < FUTILE_MASS
    return futile


def _verdicts(
    model: SequentialModel, log_ev: NDArray[np.float64], final: NDArray[np.bool_]
) -> tuple[NDArray[np.str_], NDArray[np.float64], NDArray[np.float64]]:
    """(verdict or "", its error probability, Lambda) from the evidence; ``final``: no recording
    left (the maximum plan's call, module docstring)."""
    rule = model.rule
    a, b = rule.thresholds
    log_lr = log_ev[:, 1] - log_ev[:, 0]
    prior_logit = math.log(rule.prior_under / (1 - rule.prior_under))
    p_h1 = 1.0 / (1.0 + np.exp(-np.clip(log_lr + prior_logit, -700, 700)))  # Bayes' theorem
    verdict = np.full(log_lr.size, "", dtype="<U8")
    verdict[log_lr >= math.log(a)] = "fail"
    verdict[log_lr <= math.log(b)] = "pass"
    late = final & (verdict == "")
    verdict[late & (p_h1 <= rule.false_accept_rate)] = "pass"
    verdict[late & (1 - p_h1 <= rule.false_reject_rate)] = "fail"
    verdict[late & (verdict == "")] = "marginal"
    err = np.where(verdict == "pass", p_h1, np.where(verdict == "fail", 1 - p_h1, np.minimum(p_h1, 1 - p_h1)))  # fmt: skip
    return verdict, err, np.exp(np.clip(log_lr, -700, 700))


def _table(
    rule: SequentialRule, taken: Sequence[Measurement]
) -> tuple[NDArray[np.float64], list[int], int]:
    """(ln rms (1, M, S), the mountings' repeat numbers in order, the last set point's index)."""
    by: dict[int, dict[int, list[float]]] = {}
    last = -1
    for m in taken:
        v = rounded_speed(m.speed_rpm)
        if v not in rule.speeds_rpm:
            raise ValueError(
                f"{m.serial}: a recording at {v:g} rpm, not a set point of the plan "
                f"({', '.join(f'{s:g}' for s in rule.speeds_rpm)} rpm)"
            )
        if m.rms_m_s2 > 0:
            j = rule.speeds_rpm.index(v)
            by.setdefault(int(m.repeat), {}).setdefault(j, []).append(math.log(m.rms_m_s2))
            last = j
    mounts = sorted(by)
    y = np.full((1, max(len(mounts), rule.max_mounts), len(rule.speeds_rpm)), np.nan)
    for i, r in enumerate(mounts):
        for j, logs in by[r].items():
            y[0, i, j] = float(np.mean(logs))  # several at one set point of one mounting: pooled
    return y, mounts, last


def next_step(
    family: CurveFamily,
    noise: NoiseModel,
    criterion: Criterion,
    rule: SequentialRule,
    taken: Sequence[Measurement],
    *,
    model: SequentialModel | None = None,
) -> Step:
    """The next recording of one bearing, or its verdict (module docstring).

    Parameters
    ----------
    family : CurveFamily
        The lot's curves (the model's, :func:`engine.screening.family_from_model`).
    noise : NoiseModel
        The lot's noise model (fitted, :func:`engine.advisor.fit_noise_model`, or given).
    criterion : Criterion
        Its s_ref is the first set point recorded.
    rule : SequentialRule
    taken : sequence of Measurement
        The bearing's recordings so far, ``repeat`` numbering its mountings.
    model : SequentialModel, optional
        The tables of (family, noise, criterion, rule), computed once for a lot
        (:meth:`SequentialModel.of`); default computed here.

    Returns
    -------
    Step
        ``measure`` (``speed_rpm``, ``repeat``, ``remount``) or ``done`` (``verdict``,
        ``error_probability``).
    """
    model = model if model is not None else SequentialModel.of(family, noise, criterion, rule)
    y, mounts, last = _table(rule, taken)
    n = int(np.sum(~np.isnan(y)))
    post = posterior(model, y)
    log_ev = log_evidence(model, post)
    j, new, left = _choose(model, y, post, log_ev, np.array([last]))
    # every recording taken counts toward the plan, unusable ones (rms 0) too: none runs forever
    exhausted = len(taken) >= rule.per_speed * len(rule.speeds_rpm)
    verdict, err, lr = _verdicts(model, log_ev, ~left | _futile(model, post) | exhausted)
    if verdict[0]:
        return Step("done", verdict=str(verdict[0]), error_probability=float(err[0]),
                    likelihood_ratio=float(lr[0]), n_recordings=n)  # fmt: skip
    if not mounts:
        repeat, remount = 1, False
    elif new[0]:
        repeat, remount = max(mounts) + 1, True
    else:
        repeat, remount = mounts[-1], False
    return Step("measure", speed_rpm=float(rule.speeds_rpm[int(j[0])]), repeat=repeat,
                remount=remount, likelihood_ratio=float(lr[0]), n_recordings=n)  # fmt: skip


def final_call(
    model: SequentialModel, log_rms: NDArray[np.float64]
) -> tuple[NDArray[np.str_], NDArray[np.float64]]:
    """The rule's final call on bearings whose recordings are all taken: a fixed plan judged
    by the same likelihood and the same call as the rule at its maximum plan (module docstring).

    Parameters
    ----------
    model : SequentialModel
        Its rule's set points and mountings are the plan's.
    log_rms : ndarray, (B, mountings, set points)
        ln rms [ln(m/s^2)] of each bearing's recordings, NaN where none was taken.

    Returns
    -------
    verdict : ndarray of str, (B,)
        ``"pass"``, ``"fail"`` or ``"marginal"``.
    error_probability : ndarray, (B,)
        The posterior probability that the verdict is wrong.
    """
    y = np.asarray(log_rms, dtype=float)
    log_ev = log_evidence(model, posterior(model, y))
    verdict, err, _ = _verdicts(model, log_ev, np.ones(y.shape[0], dtype=bool))
    return verdict, err


def path_rig_time_s(rule: SequentialRule, taken: Sequence[Measurement]) -> float:
    """Rig time of a bearing's recordings in the order taken [s], as :func:`run_sequential`
    counts it: a mounting for each new ``repeat``, a set point change whenever the set point
    or the mounting changes, and each recording.

    Examples
    --------
    >>> rule = SequentialRule(0.01, 0.05, (3815.0, 3960.0), 2, 2)
    >>> ms = [Measurement("A", "unknown", None, v, r, 1.0) for r, v in ((1, 3815.0), (1, 3960.0))]
    >>> path_rig_time_s(rule, ms), rule.max_plan_s()
    (82.0, 164.0)
    """
    total, last = 0.0, None
    mounts: set[int] = set()
    for m in taken:
        new = int(m.repeat) not in mounts
        mounts.add(int(m.repeat))
        here = (int(m.repeat), rounded_speed(m.speed_rpm))
        total += rule.record_s + (rule.mount_s if new else 0.0)
        total += rule.speed_change_s if (new or last is None or here != last) else 0.0
        last = here
    return total


@dataclass(frozen=True)
class SequentialRun:
    """Bearings tested by the sequential rule (:func:`run_sequential`).

    Attributes
    ----------
    verdict : ndarray of str, (B,)
    error_probability : ndarray, (B,)
    rig_time_s : ndarray, (B,)
        Mountings, set point changes and recordings [s].
    n_recordings, n_mounts : ndarray of int, (B,)
    path : ndarray of int, (B, steps)
        Set point index of each recording in order (-1 after the stop).
    """

    verdict: NDArray[np.str_]
    error_probability: NDArray[np.float64]
    rig_time_s: NDArray[np.float64]
    n_recordings: NDArray[np.intp]
    n_mounts: NDArray[np.intp]
    path: NDArray[np.intp]


def run_sequential(
    model: SequentialModel,
    measure: Callable[[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]], NDArray[np.float64]],
    n_bearings: int,
) -> SequentialRun:
    """Play the rule on ``n_bearings`` bearings at once until every one has its verdict.

    Parameters
    ----------
    model : SequentialModel
    measure : callable
        ``measure(bearing, speed_index, mount)`` -> rms [m/s^2] of those recordings (arrays
        of the same length: which bearings, at which set point of ``model.rule``, in which
        of their mountings, 0-based): the rig, simulated or the model run for each.
    n_bearings : int

    Returns
    -------
    SequentialRun
    """
    rule = model.rule
    m_n, s_n = rule.max_mounts, len(rule.speeds_rpm)
    y = np.full((n_bearings, m_n, s_n), np.nan)
    last = np.full(n_bearings, -1, dtype=np.intp)
    time_s = np.zeros(n_bearings)
    verdict = np.full(n_bearings, "", dtype="<U8")
    err = np.full(n_bearings, np.nan)
    path = np.full((n_bearings, m_n * s_n + 1), -1, dtype=np.intp)
    n_rec = np.zeros(n_bearings, dtype=np.intp)
    active = np.arange(n_bearings)
    while active.size:
        ya = y[active]
        post = posterior(model, ya)
        log_ev = log_evidence(model, post)
        j, new, left = _choose(model, ya, post, log_ev, last[active])
        v, e, _ = _verdicts(model, log_ev, ~left | _futile(model, post))
        done = v != ""
        verdict[active[done]], err[active[done]] = v[done], e[done]
        go = active[~done]
        j, new = j[~done], new[~done]
        if not go.size:
            break
        mounts = (~np.isnan(y[go])).any(axis=2).sum(axis=1)
        slot = np.where(new | (mounts == 0), mounts, mounts - 1)
        rms = np.asarray(measure(go, j, slot), dtype=float)
        y[go, slot, j] = np.log(np.maximum(rms, 1e-300))
        time_s[go] += rule.record_s + np.where((j != last[go]) | new, rule.speed_change_s, 0.0)
        time_s[go] += np.where(new | (mounts == 0), rule.mount_s, 0.0)
        last[go] = j
        path[go, n_rec[go]] = j
        n_rec[go] += 1
        active = go
    n_mounts = (~np.isnan(y)).any(axis=2).sum(axis=1)
    return SequentialRun(verdict, err, time_s, n_rec, n_mounts.astype(np.intp), path)
