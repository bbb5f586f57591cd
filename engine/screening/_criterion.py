"""The screening criterion: by hand, from the lot's references, or from the model (docs/MODEL.md s. 6).

Its two speeds are always set points at which the lot was measured; the refined
(parabola) peak speeds are reported beside them for the charts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engine._json import finite_json
from engine._progress import sub_progress
from engine.calibrate import GroupCalibration, calibrate
from engine.design import BearingDesign
from engine.dynamics import ModelParams
from engine.screening._measurements import (
    Measurement,
    as_band,
    band_text,
    group_medians,
    is_nominal_reference,
    is_under_reference,
    measured_band,
    rounded_speed,
    speed_key,
)
from engine.sweep import SweepResult, refine_peak, sweep

__all__ = [
    "CRITERION_SOURCES",
    "UNDER_LUBRICATION_FACTOR",
    "Criterion",
    "CriterionError",
    "criterion_from_model",
    "criterion_from_references",
    "manual_criterion",
]

CRITERION_SOURCES = ("manual", "references", "model")
UNDER_LUBRICATION_FACTOR = 1.5
"""k_b multiplier of an under-lubricated bearing (docs/MODEL.md section 6; Stachowiak & Batchelor)."""


class CriterionError(ValueError):
    """A criterion that cannot be derived from this lot; the message says what is missing."""


@dataclass(frozen=True)
class Criterion:
    """The speeds and threshold of the screening (docs/MODEL.md section 6).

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
    details: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    band_hz: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "band_hz", as_band(self.band_hz))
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
        if rounded_speed(self.reference_speed_rpm) == rounded_speed(self.fault_speed_rpm):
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
        band = "" if self.band_hz is None else f", rms {band_text(self.band_hz)}"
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
    """A criterion given by hand (source ``"manual"``).

    Examples
    --------
    >>> manual_criterion(3815, 3960).describe()
    's_ref 3815 rpm, s_fault 3960 rpm, threshold 1 (given by hand)'
    """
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
    """s_ref and s_fault from the lot's reference bearings (docs/MODEL.md section 6).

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

    Examples
    --------
    A nominal reference peaks at 3815 rpm, an under-lubricated one at 3960 rpm:

    >>> rms = {"N1": (1.0, [0.8, 1.2, 0.9]), "U1": (0.5, [0.7, 0.9, 1.3])}
    >>> ms = [
    ...     Measurement(serial, "reference", gf, speed, 1, value)
    ...     for serial, (gf, values) in rms.items()
    ...     for speed, value in zip((3600.0, 3815.0, 3960.0), values, strict=True)
    ... ]
    >>> criterion = criterion_from_references(ms)
    >>> criterion.reference_speed_rpm, criterion.fault_speed_rpm, criterion.source
    (3815.0, 3960.0, 'references')
    """
    ms = list(measurements)
    n_nom, n_under = _counts(ms, is_nominal_reference), _counts(ms, is_under_reference)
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
    nom = group_medians(ms, is_nominal_reference)
    under = group_medians(ms, is_under_reference)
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
        band_hz=measured_band(ms),
    )


def criterion_from_model(
    measurements: Iterable[Measurement],
    design: BearingDesign,
    params: ModelParams,
    *,
    threshold: float = 1.0,
    under_lubrication_factor: float = UNDER_LUBRICATION_FACTOR,
    factors: ArrayLike | None = None,
    sweep_step_rpm: float = 24.0,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
    n_parts: int | None = None,
) -> Criterion:
    """s_fault from the model: the paper's three-step method (docs/MODEL.md section 6).

    1. Calibrate k_b (:func:`engine.calibrate.calibrate`) on the nominal references'
       median rms per speed; when the lot has no nominal references, on all bearings
       pooled (most of a production lot is nominal; ``details["calibrated_on"]``
       says which). The overall factor s* (all speeds at once) is used.
    2. Multiply it by the under-lubrication factor (default 1.5).
    3. Sweep the measured speed range on a grid no coarser than ``sweep_step_rpm``
       (docs/MODEL.md section 6: 24 rpm) at s* and at factor x s*; the refined global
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
    n_parts : int, optional
        How many parts of each batch run side by side on ``executor``
        (:func:`engine.dynamics.simulate`).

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
    band = _model_band(ms, params)
    medians, calibrated_on = _calibration_medians(ms)
    if not under_lubrication_factor > 0:
        raise CriterionError(
            f"the under-lubrication factor must be > 0, got {under_lubrication_factor!r}"
        )
    calib = calibrate(
        design,
        params,
        {"calibration": medians},
        factors=factors,
        nominal_group=None,
        progress=sub_progress(progress, 0.0, 0.6),
        executor=executor,
        n_parts=n_parts,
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
        progress=sub_progress(progress, 0.6, 1.0),
        executor=executor,
        n_parts=n_parts,
    )
    p_fault = float(sw.peak_speed_rpm[1])
    s_ref, p_ref, edge_ref = _peak(medians)
    s_fault = float(speeds[int(np.argmin(np.abs(speeds - p_fault)))])
    if s_fault == s_ref:
        raise CriterionError(
            f"the model's under-lubricated peak ({p_fault:.0f} rpm) is nearest the reference speed "
            f"{s_ref:g} rpm, so R cannot separate the bearings: measure a speed near {p_fault:.0f} rpm"
        )
    details = {
        "calibrated_on": calibrated_on,
        **_model_details(gc, under_lubrication_factor, sw, grid),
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


def _model_band(ms: Sequence[Measurement], params: ModelParams) -> tuple[float, float] | None:
    """The model's measurement band, which every measured rms must have been taken in."""
    if not ms:
        raise CriterionError("a criterion from the model needs measured bearings to calibrate on")
    band = as_band(params.band)
    off = {m.band_hz for m in ms} - {band}
    if off:
        raise CriterionError(
            f"the model's rms is {band_text(band)} (params band_hz), but measured rms "
            f"{', '.join(sorted(band_text(b) for b in off))} were given: take the measured rms "
            "in the model's band (engine.screening.measurement_rms) so they compare like with like"
        )
    return band


def _calibration_medians(ms: Sequence[Measurement]) -> tuple[dict[float, float], str]:
    """(median rms per speed of the group calibrated on, which group that is): step 1."""
    if _counts(ms, is_nominal_reference):
        select, calibrated_on = is_nominal_reference, "nominal reference bearings"
    else:
        select = None
        calibrated_on = "all bearings (the lot has no nominal reference bearings)"
    medians = group_medians(ms, select)
    if len(medians) < 3:
        raise CriterionError(
            f"a criterion from the model needs at least 3 measured speeds, the lot has {len(medians)}"
        )
    return medians, calibrated_on


def _model_details(
    gc: GroupCalibration,
    under_lubrication_factor: float,
    sw: SweepResult,
    grid: NDArray[np.float64],
) -> dict[str, object]:
    """The calibration and sweep facts of a criterion from the model (``details``)."""
    p_nominal, p_fault = (float(p) for p in sw.peak_speed_rpm)
    return {
        "calibration_factor": gc.overall_factor,
        "calibration_residual": gc.overall_residual,
        "calibration_factor_by_speed_rpm": {
            speed_key(v): s for v, s in zip(gc.speeds_rpm, gc.factor, strict=True)
        },
        "under_lubrication_factor": under_lubrication_factor,
        "model_nominal_peak_rpm": p_nominal,
        "model_fault_peak_rpm": p_fault,
        "model_peak_at_edge": [bool(e) for e in sw.peak_at_edge],
        "sweep_speeds_rpm": [float(grid[0]), float(grid[-1]), int(grid.size)],
    }
