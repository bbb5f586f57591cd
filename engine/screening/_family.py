"""The family of rms-speed curves over contact-stiffness factors (docs/MODEL.md section 7).

A bearing's stiffness factor s = k / k_b is read off its whole rms-speed curve by
fitting it to a family of curves log rms(s, v), one per factor s on a grid, at the
lot's set points v. The family comes from the model (one batched sweep of the
lot's design over every factor x every speed: :func:`family_from_model`, or an
existing sweep: :func:`family_from_sweep`) or, without a design, from the lot's
reference bearings (:func:`family_from_references`): the nominal group's measured
shape is factor 1, the under-lubricated group's the under-lubrication factor u, and
between them (and a little beyond) each shape is moved along speed to where its peak
would be (the resonance follows the stiffness: v_peak ~ s^beta, beta from the two
groups' peaks) and the two blended linearly in log s. That family's factor is on the
references' scale (nominal = 1, under-lubricated references = u by definition).

Only the curve's shape matters to the fit (the gain of each mounting is profiled
out, :mod:`engine.screening._stiffness`), so a family is kept as log rms.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from engine.design import BearingDesign
from engine.dynamics import ModelParams
from engine.screening._measurements import (
    Measurement,
    is_nominal_reference,
    is_under_reference,
    rounded_speed,
)
from engine.sweep import SweepResult, refine_peak, sweep

__all__ = [
    "DEFAULT_FAMILY_FACTORS",
    "FAMILY_SOURCES",
    "CurveFamily",
    "family_from_model",
    "family_from_references",
    "family_from_sweep",
]

DEFAULT_FAMILY_FACTORS = np.round(np.exp(np.linspace(math.log(0.7), math.log(2.2), 58)), 6)
"""Factors of the model family: 0.7 .. 2.2 evenly in log s (2 % steps), 58 curves.

The nominal (1) and under-lubricated (1.3-1.6) bearings and their scatter lie well
inside. The step sets the fit's floor: with 4 % steps the cubic interpolation's error
(about 0.2 % in s) was as large as a clean fit's interval and its coverage fell to 90 %;
with 2 % steps (error / 16) it is negligible (docs/MODEL.md section 7)."""
FAMILY_SOURCES = ("model", "references")
_FINE_PER_STEP = 40  # fine-grid points per family step (cubic in log s): 0.1 % steps
_REFERENCE_SPAN = (-1.0, 2.0)  # references' family: log s from -1 to 2 x log(under factor)


@dataclass(frozen=True)
class CurveFamily:
    """log rms against speed for a grid of stiffness factors.

    Attributes
    ----------
    factors : ndarray, (F,)
        Stiffness factors s = k / k_b, ascending, > 0.
    speeds_rpm : ndarray, (S,)
        Set points [rpm], ascending.
    log_rms : ndarray, (F, S)
        ln rms [ln(m/s^2)]; only differences across speeds matter to the fit.
    source : str
        ``"model"`` or ``"references"``.
    nominal_factor : float
        The factor of a nominal bearing on this family's scale (1 for the model at
        the design's k_b and for the references' family).
    under_lubrication_factor : float
        The factor of an under-lubricated bearing (docs/MODEL.md section 6: 1.5).
    details : dict
        JSON-safe facts of how it was made (counts of references, sweep size ...).
    """

    factors: NDArray[np.float64]
    speeds_rpm: NDArray[np.float64]
    log_rms: NDArray[np.float64]
    source: str = "model"
    nominal_factor: float = 1.0
    under_lubrication_factor: float = 1.5
    details: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        f = np.asarray(self.factors, dtype=float).ravel()
        v = np.asarray(self.speeds_rpm, dtype=float).ravel()
        y = np.asarray(self.log_rms, dtype=float).reshape(f.size, v.size)
        if f.size < 2 or np.any(f <= 0) or np.any(np.diff(f) <= 0):
            raise ValueError("a curve family needs >= 2 ascending stiffness factors, each > 0")
        if v.size < 1 or np.any(np.diff(v) <= 0):
            raise ValueError("a curve family needs ascending, distinct speeds")
        if not np.isfinite(y).all():
            raise ValueError("a curve family's log rms must be finite (rms > 0 everywhere)")
        if self.source not in FAMILY_SOURCES:
            raise ValueError(f"source must be one of {FAMILY_SOURCES}, got {self.source!r}")
        object.__setattr__(self, "factors", f)
        object.__setattr__(self, "speeds_rpm", v)
        object.__setattr__(self, "log_rms", y)

    def fine_factors(self) -> NDArray[np.float64]:
        """The fine grid the fit scans: :data:`_FINE_PER_STEP` points per family step, in log s."""
        n = (self.factors.size - 1) * _FINE_PER_STEP + 1
        return np.exp(np.linspace(math.log(self.factors[0]), math.log(self.factors[-1]), n))

    def log_rms_at(
        self, speeds_rpm: ArrayLike, factors: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """ln rms at some speeds for some factors: cubic in log s, linear in speed.

        Parameters
        ----------
        speeds_rpm : array_like of float
            Inside the family's speed range [rpm] (outside: the end value, np.interp).
        factors : array_like, optional
            Default: :meth:`fine_factors`.

        Returns
        -------
        ndarray, (len(factors), len(speeds_rpm))
        """
        s = self.fine_factors() if factors is None else np.asarray(factors, dtype=float)
        at = np.asarray(speeds_rpm, dtype=float)
        by_speed = np.stack([np.interp(at, self.speeds_rpm, row) for row in self.log_rms])
        if self.factors.size < 4:  # too few for a spline: linear in log s
            return np.stack(
                [np.interp(np.log(s), np.log(self.factors), col) for col in by_speed.T], axis=1
            )
        spline = CubicSpline(np.log(self.factors), by_speed, axis=0)  # not-a-knot ends
        log_rms: NDArray[np.float64] = spline(np.log(np.clip(s, self.factors[0], self.factors[-1])))
        return log_rms

    def covers(self, speed_rpm: float) -> bool:
        """The speed is within the family's range (it can be interpolated, not extrapolated)."""
        return bool(self.speeds_rpm[0] - 1e-6 <= speed_rpm <= self.speeds_rpm[-1] + 1e-6)

    def to_json(self) -> dict[str, object]:
        """A short JSON summary (not the curves): source, ranges, sizes, details."""
        return {
            "source": self.source,
            "factor_range": [float(self.factors[0]), float(self.factors[-1])],
            "n_factors": int(self.factors.size),
            "speed_range_rpm": [float(self.speeds_rpm[0]), float(self.speeds_rpm[-1])],
            "n_speeds": int(self.speeds_rpm.size),
            "nominal_factor": self.nominal_factor,
            "under_lubrication_factor": self.under_lubrication_factor,
            "details": self.details,
        }


def family_from_sweep(
    result: SweepResult, *, under_lubrication_factor: float = 1.5, nominal_factor: float = 1.0
) -> CurveFamily:
    """The model's family from a sweep over factors x speeds (:func:`engine.sweep.sweep`).

    Parameters
    ----------
    result : SweepResult
        At least 2 factors (ascending after sorting) and the lot's set points.
    under_lubrication_factor, nominal_factor : float
        As :class:`CurveFamily`.

    Returns
    -------
    CurveFamily
        ``source = "model"``.

    Examples
    --------
    >>> from engine.sweep import SweepResult
    >>> r = SweepResult(np.array([3800.0, 3900.0]), np.array([1.0, 1.5]), np.array([[2.0, 1.0], [1.0, 2.0]]),
    ...                 None, None, None, None, None, 4.2e9, {})
    >>> family_from_sweep(r).log_rms_at([3800.0], np.array([1.0, 1.5])).round(3).ravel().tolist()
    [0.693, 0.0]
    """
    order = np.argsort(result.factors)
    rms = np.asarray(result.rms, dtype=float)[order]
    return CurveFamily(
        factors=np.asarray(result.factors, dtype=float)[order],
        speeds_rpm=np.asarray(result.speeds_rpm, dtype=float),
        log_rms=np.log(np.maximum(rms, 1e-300)),
        source="model",
        nominal_factor=float(nominal_factor),
        under_lubrication_factor=float(under_lubrication_factor),
        details={"contact_stiffness_n_per_m1_5": float(result.contact_stiffness)},
    )


def family_from_model(
    design: BearingDesign,
    params: ModelParams,
    speeds_rpm: Iterable[float],
    *,
    factors: ArrayLike = DEFAULT_FAMILY_FACTORS,
    band_hz: tuple[float, float] | Literal["params"] | None = "params",
    under_lubrication_factor: float = 1.5,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
    n_parts: int | None = None,
    kernel: str = "auto",
) -> CurveFamily:
    """The model's family for a design: ONE batched sweep of every factor x every speed.

    Compute it once per design and set of speeds and keep it (the caller caches);
    it serves every bearing of a lot.

    Parameters
    ----------
    design, params
        The lot's design and its model parameters.
    speeds_rpm : iterable of float
        The lot's set points [rpm].
    factors : array_like
        Stiffness factors (default :data:`DEFAULT_FAMILY_FACTORS`).
    band_hz : (float, float) or None or "params"
        The band the measured rms were taken in: the family's rms is taken in the same
        band so that the shapes compare like with like ("params": the params' own band).
    under_lubrication_factor : float
    progress, executor, n_parts, kernel
        As :func:`engine.sweep.sweep`.

    Returns
    -------
    CurveFamily
        ``source = "model"``.
    """
    run_params = params if band_hz == "params" else replace(params, band=band_hz)
    speeds = np.array(sorted({rounded_speed(v) for v in speeds_rpm}), dtype=float)
    if speeds.size < 1:
        raise ValueError("a family from the model needs the lot's speeds")
    result = sweep(
        design,
        run_params,
        speeds,
        np.sort(np.asarray(factors, dtype=float)),
        progress=progress,
        executor=executor,
        n_parts=n_parts,
        kernel=kernel,
    )
    fam = family_from_sweep(result, under_lubrication_factor=under_lubrication_factor)
    details = {**fam.details, "sweep_scenarios": int(result.rms.size)}
    return replace(fam, details=details)


def _group_shape(
    ms: Sequence[Measurement], speeds: NDArray[np.float64]
) -> tuple[NDArray[np.float64], int]:
    """(the group's median centred ln rms at each speed, repeats used): each repeat's ln rms
    minus its mean over the speeds (its gain), pooled by speed, median over (bearing, repeat).
    Only repeats measured at every speed are used, so that every centring is over the same speeds."""
    curves: dict[tuple[str, int], dict[float, list[float]]] = {}
    for m in ms:
        if m.rms_m_s2 > 0:
            curves.setdefault((m.serial, m.repeat), {}).setdefault(
                rounded_speed(m.speed_rpm), []
            ).append(math.log(m.rms_m_s2))
    complete = [
        np.array([np.mean(c[v]) for v in speeds]) for c in curves.values() if set(c) >= set(speeds)
    ]
    if not complete:
        return np.full(speeds.size, np.nan), 0
    centred = np.stack([c - c.mean() for c in complete])
    return np.median(centred, axis=0), len(complete)


def family_from_references(
    measurements: Iterable[Measurement], *, under_lubrication_factor: float = 1.5
) -> CurveFamily:
    """The family from the lot's references: nominal shape at s = 1, under-lubricated at s = u.

    Each group's shape is the median, over its bearings and repeats, of each repeat's
    ln rms minus that repeat's mean over the speeds (the mounting's gain). With beta =
    ln(v_u / v_1) / ln u from the groups' refined peak speeds (the peak moves as s^beta)
    and t = ln s / ln u from -1 to 2,
    ln rms(s, v) = (1 - w) L_1(v s^-beta) + w L_u(v (s/u)^-beta),  w = clip(t, 0, 1):
    each shape moved along speed to where its peak would be at s, then blended (a plain
    blend of the two shapes would fade one peak into the other instead of moving it, and
    its factors were far less precise). The speeds are those at which both groups have
    a complete repeat; outside them a shape keeps its end value.

    Parameters
    ----------
    measurements : iterable of Measurement
        The lot (only the references are used).
    under_lubrication_factor : float
        u, the factor given to the under-lubricated group (> 1; default 1.5).

    Returns
    -------
    CurveFamily
        ``source = "references"``.

    Raises
    ------
    ValueError
        No nominal or no under-lubricated references, or fewer than 3 speeds at which
        both groups have complete repeats.
    """
    u = float(under_lubrication_factor)
    if not u > 1:
        raise ValueError(f"the under-lubrication factor must be > 1, got {u!r}")
    ms = list(measurements)
    nom = [m for m in ms if is_nominal_reference(m)]
    under = [m for m in ms if is_under_reference(m)]
    if not nom or not under:
        raise ValueError("a family from references needs nominal and under-lubricated references")
    speeds = _common_speeds(nom, under)
    if speeds.size < 3:
        raise ValueError(
            f"the references share {speeds.size} speeds measured in every repeat; a family "
            "from references needs at least 3"
        )
    l_nom, n_nom = _group_shape(nom, speeds)
    l_under, n_under = _group_shape(under, speeds)
    beta = _peak_exponent(speeds, l_nom, l_under, u)
    t = np.linspace(*_REFERENCE_SPAN, 61)  # t = ln s / ln u, 2 % steps in s for u = 1.5
    log_rms = np.stack([_moved_shape(speeds, l_nom, l_under, u, beta, tk) for tk in t])
    return CurveFamily(
        factors=np.exp(t * math.log(u)),
        speeds_rpm=speeds,
        log_rms=log_rms,
        source="references",
        nominal_factor=1.0,
        under_lubrication_factor=u,
        details={
            "nominal_repeats": n_nom,
            "under_lubricated_repeats": n_under,
            "peak_speed_exponent": beta,
        },
    )


def _peak_exponent(
    speeds: NDArray[np.float64], l_nom: NDArray[np.float64], l_under: NDArray[np.float64], u: float
) -> float:
    """beta in v_peak(s) = v_peak(1) s^beta, from the two groups' refined peaks (0 when the
    under-lubricated group does not peak higher: no shift to follow)."""
    p_nom, _, _ = refine_peak(speeds, l_nom)
    p_under, _, _ = refine_peak(speeds, l_under)
    return max(math.log(p_under / p_nom) / math.log(u), 0.0) if p_nom > 0 and p_under > 0 else 0.0


def _moved_shape(
    speeds: NDArray[np.float64],
    l_nom: NDArray[np.float64],
    l_under: NDArray[np.float64],
    u: float,
    beta: float,
    t: float,
) -> NDArray[np.float64]:
    """ln rms at s = u^t: each group's shape moved along speed to where its peak would be at s
    (v -> v s^-beta, the resonance following the stiffness), blended by w = clip(t, 0, 1)."""
    s = u**t
    from_nom = np.interp(speeds * s**-beta, speeds, l_nom)
    from_under = np.interp(speeds * (s / u) ** -beta, speeds, l_under)
    w = min(max(t, 0.0), 1.0)
    moved: NDArray[np.float64] = (1.0 - w) * from_nom + w * from_under
    return moved


def _common_speeds(nom: Sequence[Measurement], under: Sequence[Measurement]) -> NDArray[np.float64]:
    """The speeds measured in at least half the repeats of each group, ascending."""

    def frequent(ms: Sequence[Measurement]) -> set[float]:
        by_speed: dict[float, set[tuple[str, int]]] = {}
        for m in ms:
            by_speed.setdefault(rounded_speed(m.speed_rpm), set()).add((m.serial, m.repeat))
        n = len({(m.serial, m.repeat) for m in ms})
        return {v for v, who in by_speed.items() if len(who) >= 0.5 * n}

    return np.array(sorted(frequent(nom) & frequent(under)), dtype=float)
