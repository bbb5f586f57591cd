"""Screening a lot: the criterion, the fault feature R, verdicts and lot statistics.

MODEL.md section 6 and the paper's method: the rms of a nominal bearing peaks at
the reference speed s_ref, that of an under-lubricated (stiffer) bearing at the
higher fault speed s_fault; the feature R = rms(s_ref) / rms(s_fault) is > 1 for a
nominal bearing and < 1 for an under-lubricated one.

Groups: a reference bearing belongs to the group of its grease fraction (label
``"1"``, ``"0.5"``, ``"0.25"`` ...; nominal is >= 1, under-lubricated < 1); every
bearing to screen to the group ``"unknown"``.

The criterion (:class:`Criterion`) is given by hand, derived from measured
references (:func:`criterion_from_references`), or from the model
(:func:`criterion_from_model`, the paper's three-step method). Its two speeds are
always set points at which the lot was measured; the refined (parabola) peak
speeds are reported beside them for the charts.

Verdicts (:func:`screen`): pass (R > threshold), fail (R <= threshold), marginal
(R within k = 2 of its own uncertainty u_R of the threshold), incomplete (a
needed speed is missing). u_R comes from the scatter of the repeats: at each of
the two speeds the relative standard error of the median of n repeats is
u = sqrt(pi/2) s / (sqrt(n) median) with s their sample standard deviation
(the large-sample standard error of a median of normal data, sqrt(pi/2) sigma /
sqrt(n); Kendall & Stuart), and u_R = R sqrt(u_ref^2 + u_fault^2) (first-order
propagation for a ratio, GUM eq. 12). A speed with a single repeat has no
scatter, so such a bearing is never marginal.

The measurement band: the model's rms is band-passed when its params set
``band_hz`` (MODEL.md section 4), "the same filter the measurement pipeline
applies, so that simulated and measured rms compare like with like". So the
measured rms of a lot screened with a criterion from the model are taken in that
band too (:func:`measurement_rms`), whoever computes them (``bearing-screen screen``
from the zip, the service from the stored raw files); a criterion by hand or from
the references compares measured rms with measured rms and takes them plain
(mean removed, whole bandwidth). Each :class:`Measurement` and :class:`Criterion`
carries its ``band_hz``; :func:`criterion_from_model` and :func:`screen` refuse
measurements taken in another band than the criterion's.

Pure numerics on plain data; no I/O.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np

from engine._json import finite_json
from engine.calibrate import calibrate
from engine.design import BearingDesign
from engine.dynamics import ModelParams
from engine.sweep import refine_peak, sweep

__all__ = [
    "CRITERION_SOURCES",
    "MARGINAL_K",
    "NOMINAL_GROUP",
    "UNDER_LUBRICATION_FACTOR",
    "UNKNOWN_GROUP",
    "VERDICTS",
    "BearingResult",
    "BoxStats",
    "Criterion",
    "CriterionError",
    "Measurement",
    "Roc",
    "ScreeningResult",
    "box_stats",
    "check_band",
    "criterion_from_model",
    "criterion_from_references",
    "group_box_stats",
    "group_medians",
    "group_of",
    "manual_criterion",
    "measurement_rms",
    "roc_curve",
    "screen",
    "speed_key",
]

UNKNOWN_GROUP = "unknown"
NOMINAL_GROUP = "1"
CRITERION_SOURCES = ("manual", "references", "model")
VERDICTS = ("pass", "fail", "marginal", "incomplete")
MARGINAL_K = 2.0
"""Coverage factor k of the marginal band |R - threshold| < k u_R."""
UNDER_LUBRICATION_FACTOR = 1.5
"""k_b multiplier of an under-lubricated bearing (MODEL.md section 6; Stachowiak & Batchelor)."""
_SQRT_HALF_PI = math.sqrt(math.pi / 2.0)  # standard error of a median = sqrt(pi/2) sigma / sqrt(n)


class CriterionError(ValueError):
    """A criterion that cannot be derived from this lot; the message says what is missing."""


# --- Measurements and groups ---------------------------------------------------------------
def _speed(x: float) -> float:
    """A speed set point as a dict key: rounded to 1e-6 rpm so that 3815 and 3815.0000000001 meet."""
    return round(float(x), 6)


def speed_key(speed_rpm: float) -> str:
    """The JSON key of a speed: ``"3815"`` when whole, else the shortest repr (``"3815.5"``)."""
    s = _speed(speed_rpm)
    return str(int(s)) if s == int(s) else repr(s)


@dataclass(frozen=True)
class Measurement:
    """One recording's rms of one bearing at one speed.

    Attributes
    ----------
    serial : str
        Bearing serial (unique in its lot).
    role : str
        ``"reference"`` (known grease fraction) or ``"unknown"`` (to screen).
    grease_fraction : float or None
        1.0 nominal, < 1 under-lubricated; required for references, ignored otherwise.
    speed_rpm : float
        Shaft speed set point [rpm].
    repeat : int
        Repeat number at that speed (any distinct integers).
    rms_m_s2 : float
        rms of the recording [m/s^2] (:func:`measurement_rms`).
    band_hz : (float, float) or None
        The band the rms was taken in [Hz] (None: plain, the whole bandwidth).
    """

    serial: str
    role: str
    grease_fraction: float | None
    speed_rpm: float
    repeat: int
    rms_m_s2: float
    band_hz: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "band_hz", _band(self.band_hz))
        if not self.serial:
            raise ValueError("a measurement needs a serial")
        if self.role not in ("reference", "unknown"):
            raise ValueError(
                f"{self.serial}: role must be 'reference' or 'unknown', got {self.role!r}"
            )
        if self.role == "reference":
            gf = self.grease_fraction
            if gf is None or not math.isfinite(gf) or gf < 0:
                raise ValueError(
                    f"{self.serial}: a reference bearing needs grease_fraction >= 0 (1.0 nominal), got {gf!r}"
                )
        if not (math.isfinite(self.speed_rpm) and self.speed_rpm > 0):
            raise ValueError(f"{self.serial}: speed_rpm must be > 0, got {self.speed_rpm!r}")
        if not (math.isfinite(self.rms_m_s2) and self.rms_m_s2 >= 0):
            raise ValueError(f"{self.serial}: rms must be finite and >= 0, got {self.rms_m_s2!r}")


def _band(band_hz: object) -> tuple[float, float] | None:
    """A band as a (lo, hi) tuple of floats, or None."""
    if band_hz is None:
        return None
    lo, hi = band_hz  # type: ignore[misc]
    return (float(lo), float(hi))


def _band_text(band_hz: tuple[float, float] | None) -> str:
    return "plain (no band)" if band_hz is None else f"in {band_hz[0]:g}-{band_hz[1]:g} Hz"


def measurement_rms(
    samples_m_s2: np.ndarray, sample_rate_hz: float, band_hz: tuple[float, float] | None = None
) -> float:
    """The rms of a measured recording as the screening takes it [m/s^2].

    Mean removed; with ``band_hz`` band-passed first (:func:`engine.signals.rms`, the
    filter the model applies to its own rms). The one function behind the measured rms
    of ``bearing-screen screen`` and of the service, so both screen the same numbers.

    Raises
    ------
    ValueError
        The band's upper edge is not below the recording's Nyquist frequency (the
        message names the band and the rate), or the recording is unusable.
    """
    from engine.signals import rms

    band = _band(band_hz)
    check_band(sample_rate_hz, band)
    return float(rms(samples_m_s2, sample_rate_hz, band))


def check_band(sample_rate_hz: float, band_hz: tuple[float, float] | None) -> None:
    """ValueError (naming the band and the rate) when a recording at ``sample_rate_hz``
    cannot be measured in ``band_hz``: its upper edge must be below Nyquist."""
    band = _band(band_hz)
    if band is not None and band[1] >= 0.5 * float(sample_rate_hz):
        raise ValueError(
            f"the measurement band {band[0]:g}-{band[1]:g} Hz needs a sample rate above "
            f"{2 * band[1]:g} Hz, the recording has {float(sample_rate_hz):g} Hz"
        )


def _measured_band(ms: Sequence[Measurement]) -> tuple[float, float] | None:
    """The one band all measurements were taken in (ValueError when they differ)."""
    bands = {m.band_hz for m in ms}
    if len(bands) > 1:
        raise ValueError(
            "the measurements were taken in different bands ("
            + ", ".join(sorted(_band_text(b) for b in bands))
            + "); take every rms of a lot the same way"
        )
    return next(iter(bands), None)


def group_of(m: Measurement) -> str:
    """Group label: ``"unknown"``, or the reference's grease fraction formatted ``"1"``, ``"0.5"``."""
    if m.role != "reference" or m.grease_fraction is None:
        return UNKNOWN_GROUP
    return f"{float(m.grease_fraction):g}"


def _is_nominal(m: Measurement) -> bool:
    """A nominal reference: grease fraction >= 1."""
    return m.role == "reference" and m.grease_fraction is not None and m.grease_fraction >= 1.0


def _is_under(m: Measurement) -> bool:
    """An under-lubricated reference: grease fraction < 1."""
    return m.role == "reference" and m.grease_fraction is not None and m.grease_fraction < 1.0


@dataclass(frozen=True)
class BoxStats:
    """Box-plot statistics of a set of rms values [m/s^2].

    Quartiles by linear interpolation (numpy's default, Hyndman & Fan type 7);
    whiskers at the most extreme data within 1.5 IQR of the quartiles (Tukey).

    Attributes
    ----------
    median, q1, q3, whisker_low, whisker_high : float
    n : int
    outliers : tuple of float
        Values beyond the whiskers.
    """

    median: float
    q1: float
    q3: float
    whisker_low: float
    whisker_high: float
    n: int
    outliers: tuple[float, ...] = ()

    def to_json(self) -> dict[str, object]:
        """JSON dict of the statistics."""
        return {
            "median": self.median,
            "q1": self.q1,
            "q3": self.q3,
            "whisker_low": self.whisker_low,
            "whisker_high": self.whisker_high,
            "n": self.n,
            "outliers": list(self.outliers),
        }


def box_stats(values: Iterable[float]) -> BoxStats:
    """Median, quartiles, whiskers (1.5 IQR, clipped to the data) and n of some values.

    Parameters
    ----------
    values : iterable of float
        At least one value.

    Returns
    -------
    BoxStats
    """
    x = np.sort(np.asarray(list(values), dtype=float))
    if x.size == 0:
        raise ValueError("box statistics need at least one value")
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    iqr = q3 - q1
    inside = x[(x >= q1 - 1.5 * iqr) & (x <= q3 + 1.5 * iqr)]  # Tukey fences
    lo, hi = float(inside.min()), float(inside.max())
    out = tuple(float(v) for v in x[(x < lo) | (x > hi)])
    return BoxStats(float(med), float(q1), float(q3), lo, hi, int(x.size), out)


def group_box_stats(measurements: Iterable[Measurement]) -> dict[str, dict[float, BoxStats]]:
    """Box statistics of rms per group and speed, over bearings and repeats.

    Returns
    -------
    dict
        ``{group: {speed_rpm: BoxStats}}``, speeds ascending; groups nominal first, then
        decreasing grease fraction, ``unknown`` last.
    """
    pools: dict[str, dict[float, list[float]]] = {}
    for m in measurements:
        pools.setdefault(group_of(m), {}).setdefault(_speed(m.speed_rpm), []).append(m.rms_m_s2)
    return {
        g: {v: box_stats(vals) for v, vals in sorted(by.items())}
        for g, by in sorted(pools.items(), key=_group_order)
    }


def _group_order(item: tuple[str, object]) -> tuple[int, float]:
    """Nominal first, then decreasing grease fraction, ``unknown`` last."""
    g = item[0]
    return (1, 0.0) if g == UNKNOWN_GROUP else (0, -float(g))


def group_medians(
    measurements: Iterable[Measurement], select: Callable[[Measurement], bool] | None = None
) -> dict[float, float]:
    """Median rms per speed over the selected bearings and their repeats.

    Parameters
    ----------
    measurements : iterable of Measurement
    select : callable, optional
        Which measurements to pool (default: all).

    Returns
    -------
    dict
        ``{speed_rpm: median rms [m/s^2]}``, speeds ascending.
    """
    pools: dict[float, list[float]] = {}
    for m in measurements:
        if select is None or select(m):
            pools.setdefault(_speed(m.speed_rpm), []).append(m.rms_m_s2)
    return {v: float(np.median(vals)) for v, vals in sorted(pools.items())}


# --- The criterion --------------------------------------------------------------------------
@dataclass(frozen=True)
class Criterion:
    """The speeds and threshold of the screening (MODEL.md section 6).

    Attributes
    ----------
    reference_speed_rpm : float
        s_ref, a measured set point [rpm].
    fault_speed_rpm : float
        s_fault, a measured set point [rpm].
    threshold : float
        R above it passes (default 1.0).
    source : str
        ``"manual"``, ``"references"`` or ``"model"``.
    reference_peak_rpm, fault_peak_rpm : float or None
        The refined peak speeds behind s_ref and s_fault [rpm] (for charts).
    details : dict
        JSON-safe facts of the derivation (groups, medians, calibration ...).
    band_hz : (float, float) or None
        The band the measured rms are taken in to screen with it [Hz]: the model's
        measurement band for a criterion from the model, else None (plain rms).
    """

    reference_speed_rpm: float
    fault_speed_rpm: float
    threshold: float = 1.0
    source: str = "manual"
    reference_peak_rpm: float | None = None
    fault_peak_rpm: float | None = None
    details: dict = field(default_factory=dict, compare=False, hash=False)
    band_hz: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "band_hz", _band(self.band_hz))
        for name in ("reference_speed_rpm", "fault_speed_rpm", "threshold"):
            v = getattr(self, name)
            try:
                object.__setattr__(self, name, float(v))  # numpy scalars -> float
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a number, got {v!r}") from None
        for name in ("reference_speed_rpm", "fault_speed_rpm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a speed > 0 rpm, got {v!r}")
        if _speed(self.reference_speed_rpm) == _speed(self.fault_speed_rpm):
            raise ValueError(
                f"reference and fault speed are both {self.reference_speed_rpm:g} rpm: R would be 1 "
                "for every bearing; the two speeds must differ"
            )
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"threshold must be > 0, got {self.threshold!r}")
        if self.source not in CRITERION_SOURCES:
            raise ValueError(f"source must be one of {CRITERION_SOURCES}, got {self.source!r}")

    def describe(self) -> str:
        """One line for people: the speeds, threshold and where they came from."""
        where = {
            "manual": "given by hand",
            "references": "from the lot's reference bearings",
            "model": "from the model: calibrate, x under-lubrication factor, sweep",
        }[self.source]
        band = "" if self.band_hz is None else f", rms {_band_text(self.band_hz)}"
        return (
            f"s_ref {speed_key(self.reference_speed_rpm)} rpm, s_fault {speed_key(self.fault_speed_rpm)} rpm, "
            f"threshold {self.threshold:g} ({where}){band}"
        )

    def to_json(self) -> dict[str, object]:
        """The ``criterion`` object of ``bearing-screen screen --json``."""
        return finite_json(
            {
                "reference_speed_rpm": self.reference_speed_rpm,
                "fault_speed_rpm": self.fault_speed_rpm,
                "threshold": self.threshold,
                "source": self.source,
                "reference_peak_rpm": self.reference_peak_rpm,
                "fault_peak_rpm": self.fault_peak_rpm,
                "description": self.describe(),
                "details": self.details,
                "band_hz": None if self.band_hz is None else list(self.band_hz),
            }
        )


def manual_criterion(
    reference_speed_rpm: float, fault_speed_rpm: float, threshold: float = 1.0
) -> Criterion:
    """A criterion given by hand (source ``"manual"``)."""
    return Criterion(float(reference_speed_rpm), float(fault_speed_rpm), float(threshold), "manual")


def _peak(medians: dict[float, float]) -> tuple[float, float, bool]:
    """(measured speed of the maximum, refined peak speed, refined peak at the grid edge)."""
    speeds = np.array(list(medians))
    values = np.array(list(medians.values()))
    measured = float(speeds[int(np.argmax(values))])
    refined, _, at_edge = refine_peak(speeds, values)
    return measured, float(refined), bool(at_edge)


def _counts(measurements: Sequence[Measurement], select: Callable[[Measurement], bool]) -> int:
    """Number of distinct bearings selected."""
    return len({m.serial for m in measurements if select(m)})


def criterion_from_references(
    measurements: Iterable[Measurement], threshold: float = 1.0
) -> Criterion:
    """s_ref and s_fault from the lot's reference bearings (MODEL.md section 6).

    s_ref is the measured set point where the nominal references' median rms (over
    bearings and repeats) is highest, s_fault the same for the under-lubricated
    references (grease fraction < 1, all fractions pooled). The parabola-refined
    peak speeds (:func:`engine.sweep.refine_peak`) are reported beside them.

    Parameters
    ----------
    measurements : iterable of Measurement
    threshold : float
        R threshold (default 1.0).

    Returns
    -------
    Criterion
        ``source = "references"``.

    Raises
    ------
    CriterionError
        No nominal or no under-lubricated references, or both peak at the same set point.
    """
    ms = list(measurements)
    n_nom, n_under = _counts(ms, _is_nominal), _counts(ms, _is_under)
    missing = []
    if n_nom == 0:
        missing.append("nominal reference bearings (role reference, grease_fraction 1.0)")
    if n_under == 0:
        missing.append(
            "under-lubricated reference bearings (role reference, grease_fraction < 1, e.g. 0.5)"
        )
    if missing:
        raise CriterionError(
            "a criterion from references needs " + " and ".join(missing) + "; the lot has "
            f"{n_nom} nominal and {n_under} under-lubricated references. Give the speeds by hand "
            "(--reference-speed/--fault-speed) or derive them from the model (--criterion model)"
        )
    nom = group_medians(ms, _is_nominal)
    under = group_medians(ms, _is_under)
    s_ref, p_ref, edge_ref = _peak(nom)
    s_fault, p_fault, edge_fault = _peak(under)
    if s_ref == s_fault:
        raise CriterionError(
            f"nominal and under-lubricated references both peak at {s_ref:g} rpm, so R cannot separate "
            f"them (refined peaks {p_ref:.0f} and {p_fault:.0f} rpm): measure more speeds near the peaks"
        )
    details = {
        "nominal_references": n_nom,
        "under_lubricated_references": n_under,
        "nominal_median_rms_by_speed_rpm": {speed_key(v): r for v, r in nom.items()},
        "under_lubricated_median_rms_by_speed_rpm": {speed_key(v): r for v, r in under.items()},
        "reference_peak_at_edge": edge_ref,
        "fault_peak_at_edge": edge_fault,
    }
    return Criterion(
        s_ref,
        s_fault,
        float(threshold),
        "references",
        p_ref,
        p_fault,
        finite_json(details),
        band_hz=_measured_band(ms),
    )


def criterion_from_model(
    measurements: Iterable[Measurement],
    design: BearingDesign,
    params: ModelParams,
    *,
    threshold: float = 1.0,
    under_lubrication_factor: float = UNDER_LUBRICATION_FACTOR,
    factors: np.ndarray | None = None,
    sweep_step_rpm: float = 24.0,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
) -> Criterion:
    """s_fault from the model: the paper's three-step method (MODEL.md section 6).

    1. Calibrate k_b (:func:`engine.calibrate.calibrate`) on the nominal references'
       median rms per speed; when the lot has no nominal references, on all bearings
       pooled (most of a production lot is nominal; ``details["calibrated_on"]``
       says which). The overall factor s* (all speeds at once) is used.
    2. Multiply it by the under-lubrication factor (default 1.5).
    3. Sweep the measured speed range on a grid no coarser than ``sweep_step_rpm``
       (MODEL.md section 6: 24 rpm) at s* and at factor x s*; the refined global
       maxima are the model's peak speeds.

    s_ref is the measured set point where the calibration group's median rms is
    highest; s_fault the measured set point nearest the model's under-lubricated peak.

    Parameters
    ----------
    measurements : iterable of Measurement
    design : BearingDesign
    params : engine.dynamics.ModelParams
    threshold : float
    under_lubrication_factor : float
        k_b multiplier of an under-lubricated bearing.
    factors : array_like, optional
        Calibration factor grid (default :data:`engine.calibrate.DEFAULT_FACTOR_GRID`).
    sweep_step_rpm : float
        Largest sweep grid step [rpm].
    progress : callable, optional
        Fraction done, 0-1 (calibration 0-0.6, sweep 0.6-1).
    executor : concurrent.futures.Executor, optional

    Returns
    -------
    Criterion
        ``source = "model"``.

    Raises
    ------
    CriterionError
        No measurements, fewer than 3 speeds, or the model's fault speed is nearest the reference speed.
    """
    ms = list(measurements)
    if not ms:
        raise CriterionError("a criterion from the model needs measured bearings to calibrate on")
    band = _band(params.band)
    off = {m.band_hz for m in ms} - {band}
    if off:
        raise CriterionError(
            f"the model's rms is {_band_text(band)} (params band_hz), but measured rms "
            f"{', '.join(sorted(_band_text(b) for b in off))} were given: take the measured rms "
            "in the model's band (engine.screening.measurement_rms) so they compare like with like"
        )
    if _counts(ms, _is_nominal):
        select, calibrated_on = _is_nominal, "nominal reference bearings"
    else:
        select = None
        calibrated_on = "all bearings (the lot has no nominal reference bearings)"
    medians = group_medians(ms, select)
    if len(medians) < 3:
        raise CriterionError(
            f"a criterion from the model needs at least 3 measured speeds, the lot has {len(medians)}"
        )
    if not under_lubrication_factor > 0:
        raise CriterionError(
            f"the under-lubrication factor must be > 0, got {under_lubrication_factor!r}"
        )

    def sub(lo: float, hi: float) -> Callable[[float], None] | None:
        return None if progress is None else (lambda f: progress(lo + (hi - lo) * f))

    calib = calibrate(
        design,
        params,
        {"calibration": medians},
        factors=factors,
        nominal_group=None,
        progress=sub(0.0, 0.6),
        executor=executor,
    )
    gc = calib.groups["calibration"]
    s_nominal = gc.overall_factor
    speeds = np.array(list(medians))
    n = int(math.ceil((speeds[-1] - speeds[0]) / sweep_step_rpm)) + 1
    grid = np.linspace(speeds[0], speeds[-1], max(n, 3))
    sw = sweep(
        design,
        params,
        grid,
        [s_nominal, s_nominal * under_lubrication_factor],
        progress=sub(0.6, 1.0),
        executor=executor,
    )
    p_nominal, p_fault = (float(p) for p in sw.peak_speed_rpm)
    s_ref, p_ref, edge_ref = _peak(medians)
    s_fault = float(speeds[int(np.argmin(np.abs(speeds - p_fault)))])
    if s_fault == s_ref:
        raise CriterionError(
            f"the model's under-lubricated peak ({p_fault:.0f} rpm) is nearest the reference speed "
            f"{s_ref:g} rpm, so R cannot separate the bearings: measure a speed near {p_fault:.0f} rpm"
        )
    details = {
        "calibrated_on": calibrated_on,
        "calibration_factor": s_nominal,
        "calibration_residual": gc.overall_residual,
        "calibration_factor_by_speed_rpm": {
            speed_key(v): s for v, s in zip(gc.speeds_rpm, gc.factor, strict=True)
        },
        "under_lubrication_factor": under_lubrication_factor,
        "model_nominal_peak_rpm": p_nominal,
        "model_fault_peak_rpm": p_fault,
        "model_peak_at_edge": [bool(e) for e in sw.peak_at_edge],
        "sweep_speeds_rpm": [float(grid[0]), float(grid[-1]), int(grid.size)],
        "measured_median_rms_by_speed_rpm": {speed_key(v): r for v, r in medians.items()},
        "reference_peak_at_edge": edge_ref,
        "contact_stiffness_n_per_m1_5": sw.contact_stiffness,
    }
    if progress is not None:
        progress(1.0)
    return Criterion(
        s_ref,
        s_fault,
        float(threshold),
        "model",
        p_ref,
        p_fault,
        finite_json(details),
        band_hz=band,
    )


# --- Verdicts --------------------------------------------------------------------------------
@dataclass(frozen=True)
class BearingResult:
    """The screening of one bearing.

    Attributes
    ----------
    serial, role : str
    grease_fraction : float or None
    ratio : float or None
        R = median rms at s_ref / median rms at s_fault (None when incomplete).
    ratio_uncertainty : float or None
        u_R (module docstring); None with a single repeat at either speed.
    verdict : str
        ``pass``, ``fail``, ``marginal`` or ``incomplete``.
    rms_by_speed_rpm : dict of float -> float
        Median rms of the repeats per speed [m/s^2].
    repeats_by_speed_rpm : dict of float -> int
    note : str or None
        Why incomplete, when it is.
    """

    serial: str
    role: str
    grease_fraction: float | None
    ratio: float | None
    ratio_uncertainty: float | None
    verdict: str
    rms_by_speed_rpm: dict[float, float]
    repeats_by_speed_rpm: dict[float, int]
    note: str | None = None

    def to_json(self) -> dict[str, object]:
        """One entry of ``bearings`` in ``bearing-screen screen --json``."""
        return finite_json(
            {
                "serial": self.serial,
                "role": self.role,
                "grease_fraction": self.grease_fraction,
                "ratio": self.ratio,
                "verdict": self.verdict,
                "ratio_uncertainty": self.ratio_uncertainty,
                "rms_by_speed_rpm": {speed_key(v): r for v, r in self.rms_by_speed_rpm.items()},
                "repeats_by_speed_rpm": {
                    speed_key(v): n for v, n in self.repeats_by_speed_rpm.items()
                },
                "note": self.note,
            }
        )


@dataclass(frozen=True)
class Roc:
    """ROC of R on the reference bearings; positive = under-lubricated, "fail" = R < t.

    Attributes
    ----------
    thresholds, fpr, tpr : tuple of float
        The curve, thresholds ascending (geometric midpoints between sorted R values,
        plus one below and one above all), from (0, 0) to (1, 1).
    auc : float
        Area under the curve (trapezoids).
    best_threshold : float
        Maximum Youden's J = TPR - FPR (ties: the one nearest the default threshold).
    best_j : float
    best_false_positive_rate, best_true_positive_rate : float
        The curve's point at the best threshold.
    default_threshold : float
    default_tpr, default_fpr : float
        TPR and FPR at the default threshold.
    n_nominal, n_under_lubricated : int
    """

    thresholds: tuple[float, ...]
    fpr: tuple[float, ...]
    tpr: tuple[float, ...]
    auc: float
    best_threshold: float
    best_j: float
    best_false_positive_rate: float
    best_true_positive_rate: float
    default_threshold: float
    default_tpr: float
    default_fpr: float
    n_nominal: int
    n_under_lubricated: int

    def to_json(self) -> dict[str, object]:
        """JSON dict of the curve and its best threshold."""
        return finite_json(
            {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}
        )


def roc_curve(
    nominal_r: Sequence[float], under_r: Sequence[float], default_threshold: float = 1.0
) -> Roc:
    """ROC curve and Youden's best threshold for R (a bearing fails when R < t).

    Parameters
    ----------
    nominal_r : sequence of float
        R of nominal references (negatives).
    under_r : sequence of float
        R of under-lubricated references (positives).
    default_threshold : float
        The threshold in force, reported with its TPR and FPR.

    Returns
    -------
    Roc
    """
    neg = np.asarray(nominal_r, dtype=float)
    pos = np.asarray(under_r, dtype=float)
    if neg.size == 0 or pos.size == 0:
        raise ValueError("a ROC curve needs R of both nominal and under-lubricated references")
    values = np.unique(np.concatenate([neg, pos]))
    values = values[values > 0]
    mids = np.sqrt(values[:-1] * values[1:])  # geometric midpoints: R is a ratio
    t = np.concatenate([[values[0] / 1.1], mids, [values[-1] * 1.1]])
    tpr = np.array([np.mean(pos < x) for x in t])  # Youden 1950: J = sensitivity + specificity - 1
    fpr = np.array([np.mean(neg < x) for x in t])
    j = tpr - fpr
    ties = np.flatnonzero(j == j.max())
    best = int(ties[np.argmin(np.abs(np.log(t[ties] / default_threshold)))])
    auc = float(np.sum(np.diff(fpr) * 0.5 * (tpr[1:] + tpr[:-1])))
    return Roc(
        thresholds=tuple(float(x) for x in t),
        fpr=tuple(float(x) for x in fpr),
        tpr=tuple(float(x) for x in tpr),
        auc=auc,
        best_threshold=float(t[best]),
        best_j=float(j[best]),
        best_false_positive_rate=float(fpr[best]),
        best_true_positive_rate=float(tpr[best]),
        default_threshold=float(default_threshold),
        default_tpr=float(np.mean(pos < default_threshold)),
        default_fpr=float(np.mean(neg < default_threshold)),
        n_nominal=int(neg.size),
        n_under_lubricated=int(pos.size),
    )


@dataclass(frozen=True)
class ScreeningResult:
    """Verdicts of a lot and its summary (``bearing-screen screen --json``).

    Attributes
    ----------
    criterion : Criterion
    bearings : tuple of BearingResult
        In the order the bearings first appear in the measurements.
    summary : dict
        JSON-safe: counts, pass rate, per role, the marginal rule, box statistics, ROC.
    roc : Roc or None
        When the lot has screened references of both kinds.
    box : dict
        ``{group: {speed_rpm: BoxStats}}``.
    """

    criterion: Criterion
    bearings: tuple[BearingResult, ...]
    summary: dict
    roc: Roc | None = None
    box: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def speeds_rpm(self) -> list[float]:
        """Every measured speed of the lot [rpm], ascending."""
        return sorted({v for b in self.bearings for v in b.rms_by_speed_rpm})

    def to_json(self) -> dict[str, object]:
        """``{"criterion", "bearings", "summary"}``, JSON-safe (NaN as null)."""
        return {
            "criterion": self.criterion.to_json(),
            "bearings": [b.to_json() for b in self.bearings],
            "summary": self.summary,
        }

    def to_csv(self) -> str:
        """One row per bearing: serial, role, grease fraction, R, u_R, verdict, rms per speed."""
        speeds = self.speeds_rpm
        head = ["serial", "role", "grease_fraction", "ratio", "ratio_uncertainty", "verdict"]
        head += [f"rms_m_s2_at_{speed_key(v)}_rpm" for v in speeds]
        lines = [",".join(head)]

        def cell(x: object) -> str:
            if x is None or (isinstance(x, float) and not math.isfinite(x)):
                return ""
            text = repr(x) if isinstance(x, float) else str(x)
            return f'"{text}"' if any(c in text for c in ',"\n') else text

        for b in self.bearings:
            row = [b.serial, b.role, b.grease_fraction, b.ratio, b.ratio_uncertainty, b.verdict]
            row += [b.rms_by_speed_rpm.get(v) for v in speeds]
            lines.append(",".join(cell(x) for x in row))
        return "\n".join(lines) + "\n"


def _relative_se_of_median(values: Sequence[float]) -> float | None:
    """sqrt(pi/2) s / (sqrt(n) median), or None with fewer than 2 values (module docstring)."""
    if len(values) < 2:
        return None
    med = statistics.median(values)  # pure Python: far faster than numpy on a few repeats
    if med <= 0:
        return None
    n = len(values)
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))  # sample standard deviation
    return _SQRT_HALF_PI * sd / (math.sqrt(n) * med)


def _bearing_tables(
    measurements: Iterable[Measurement],
) -> dict[str, tuple[str, float | None, dict[float, list[float]]]]:
    """{serial: (role, grease_fraction, {speed: [rms of repeats]})} in first-appearance order."""
    out: dict[str, tuple[str, float | None, dict[float, list[float]]]] = {}
    for m in measurements:
        gf = m.grease_fraction if m.role == "reference" else None
        if m.serial not in out:
            out[m.serial] = (m.role, gf, {})
        role, g0, table = out[m.serial]
        if (role, g0) != (m.role, gf):
            raise ValueError(
                f"bearing {m.serial} is listed both as role {role!r} (grease_fraction {g0!r}) and as "
                f"role {m.role!r} (grease_fraction {gf!r}); one bearing has one role"
            )
        table.setdefault(_speed(m.speed_rpm), []).append(m.rms_m_s2)
    return out


def _verdict(
    serial: str,
    role: str,
    gf: float | None,
    table: dict[float, list[float]],
    crit: Criterion,
    k: float,
) -> BearingResult:
    """R, u_R and the verdict of one bearing (module docstring)."""
    medians = {v: float(statistics.median(vals)) for v, vals in sorted(table.items())}
    counts = {v: len(vals) for v, vals in sorted(table.items())}
    s_ref, s_fault = _speed(crit.reference_speed_rpm), _speed(crit.fault_speed_rpm)
    missing = [speed_key(v) for v in (s_ref, s_fault) if v not in table]
    base = {
        "role": role,
        "grease_fraction": gf,
        "rms_by_speed_rpm": medians,
        "repeats_by_speed_rpm": counts,
    }
    if missing:
        return BearingResult(
            ratio=None,
            ratio_uncertainty=None,
            verdict="incomplete",
            note=f"no usable recording at {' and '.join(missing)} rpm",
            serial=serial,
            **base,
        )
    if medians[s_fault] <= 0:
        return BearingResult(
            ratio=None,
            ratio_uncertainty=None,
            verdict="incomplete",
            note=f"rms at the fault speed {speed_key(s_fault)} rpm is 0",
            serial=serial,
            **base,
        )
    ratio = medians[s_ref] / medians[s_fault]
    u1, u2 = _relative_se_of_median(table[s_ref]), _relative_se_of_median(table[s_fault])
    u_r = None if u1 is None or u2 is None else ratio * math.hypot(u1, u2)  # GUM eq. 12 for a ratio
    if u_r is not None and abs(ratio - crit.threshold) < k * u_r:
        verdict = "marginal"
    else:
        verdict = "pass" if ratio > crit.threshold else "fail"
    return BearingResult(
        ratio=ratio, ratio_uncertainty=u_r, verdict=verdict, note=None, serial=serial, **base
    )


def _counts_of(results: Sequence[BearingResult]) -> dict[str, object]:
    """Counts per verdict and the pass rate (pass / bearings not incomplete)."""
    counts = {v: sum(1 for b in results if b.verdict == v) for v in VERDICTS}
    decided = len(results) - counts["incomplete"]
    return {
        "n": len(results),
        "counts": counts,
        "pass_rate": counts["pass"] / decided if decided else None,
    }


def screen(
    measurements: Iterable[Measurement], criterion: Criterion, *, k: float = MARGINAL_K
) -> ScreeningResult:
    """Verdict per bearing and the lot summary (MODEL.md section 6).

    Parameters
    ----------
    measurements : iterable of Measurement
        Every bearing's rms at every speed and repeat (references included).
    criterion : Criterion
    k : float
        Coverage factor of the marginal band (default 2).

    Returns
    -------
    ScreeningResult
        The summary: ``n_bearings``, ``counts`` (per verdict), ``pass_rate`` =
        pass / (bearings whose verdict is not incomplete; marginal bearings count
        in the denominator), ``by_role`` (the same per role), ``reference_agreement``
        (fraction of decided references whose verdict matches their grease),
        ``marginal_rule``, ``criterion`` (one line), ``groups`` (box statistics)
        and ``roc`` (or null).
    """
    ms = list(measurements)
    if not ms:
        raise ValueError("nothing to screen: no measurements")
    off = {m.band_hz for m in ms} - {criterion.band_hz}
    if off:
        raise ValueError(
            f"the criterion takes the measured rms {_band_text(criterion.band_hz)}, but rms "
            f"{', '.join(sorted(_band_text(b) for b in off))} were given; take them as the "
            "criterion says (engine.screening.measurement_rms with its band_hz)"
        )
    results: list[BearingResult] = []
    for serial, (role, gf, table) in _bearing_tables(ms).items():
        results.append(_verdict(serial, role, gf, table, criterion, k))

    refs = [b for b in results if b.role == "reference" and b.ratio is not None]
    nom_r = [b.ratio for b in refs if b.grease_fraction is not None and b.grease_fraction >= 1]
    under_r = [b.ratio for b in refs if b.grease_fraction is not None and b.grease_fraction < 1]
    roc = roc_curve(nom_r, under_r, criterion.threshold) if nom_r and under_r else None
    decided_refs = [b for b in refs if b.verdict in ("pass", "fail")]
    agree = [
        (b.verdict == "pass") == (b.grease_fraction is not None and b.grease_fraction >= 1)
        for b in decided_refs
    ]
    box = group_box_stats(ms)
    all_counts = _counts_of(results)
    summary = {
        "n_bearings": all_counts["n"],
        "counts": all_counts["counts"],
        "pass_rate": all_counts["pass_rate"],
        "pass_rate_basis": "pass / bearings with a verdict other than incomplete (marginal included)",
        "by_role": {
            role: _counts_of([b for b in results if b.role == role])
            for role in ("unknown", "reference")
            if any(b.role == role for b in results)
        },
        "reference_agreement": sum(agree) / len(agree) if agree else None,
        "marginal_rule": (
            f"|R - threshold| < {k:g} u_R, u_R = R sqrt(u_ref^2 + u_fault^2), "
            "u = sqrt(pi/2) s / (sqrt(n) median) of the repeats at each speed; "
            "a single repeat gives no u_R (never marginal)"
        ),
        "criterion": criterion.describe(),
        "speeds_rpm": [v for v in sorted({_speed(m.speed_rpm) for m in ms})],
        "groups": {g: {speed_key(v): s.to_json() for v, s in by.items()} for g, by in box.items()},
        "roc": None if roc is None else roc.to_json(),
    }
    return ScreeningResult(criterion, tuple(results), finite_json(summary), roc, box)


# --- JSON ---------------------------------------------------------------------------------
