"""Verdicts: R with its paired interval, the stiffness factor from the whole curve, and which
rules, per bearing (docs/MODEL.md sections 6-7).

The rules and their sources are the package docstring's (:mod:`engine.screening`) and
docs/MODEL.md section 7.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from engine._json import finite_json
from engine.screening._bearing import (
    BearingData,
    bearing_log_ratios,
    bearing_tables,
    ratio_outcome,
    which_rules,
)
from engine.screening._combined import combined_verdict
from engine.screening._criterion import UNDER_LUBRICATION_FACTOR, Criterion
from engine.screening._family import CurveFamily, family_from_references
from engine.screening._measurements import (
    BoxStats,
    Measurement,
    band_text,
    group_box_stats,
    rounded_speed,
    speed_key,
)
from engine.screening._ratio import PooledVariance
from engine.screening._roc import Roc, roc_curve
from engine.screening._stiffness import (
    DEFAULT_COVERAGE,
    FineCurves,
    StiffnessFit,
    StiffnessThreshold,
    factor_verdict,
    fit_stiffness,
    repeat_log_factors,
    stiffness_threshold,
    widen_by_repeats,
)

__all__ = ["MARGINAL_K", "VERDICTS", "BearingResult", "ScreeningResult", "screen"]

VERDICTS = ("pass", "fail", "marginal", "incomplete")
MARGINAL_K = 2.0
"""Kept for callers of the old rule |R - threshold| < k u_R; the marginal call is now the
interval at ``coverage`` (:func:`screen`), about k = 2 for many repeats."""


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
        u_R, R's standard uncertainty from its paired repeats (docs/MODEL.md section 7);
        None when neither the bearing nor the lot has two repeats.
    verdict : str
        ``pass``, ``fail``, ``marginal`` or ``incomplete``: the one that rules
        (``verdict_basis``).
    rms_by_speed_rpm : dict of float -> float
        Median rms of the repeats per speed [m/s^2].
    repeats_by_speed_rpm : dict of float -> int
    note : str or None
        Why R is incomplete, when it is.
    ratio_interval : (float, float) or None
        R's confidence interval at the screening's coverage.
    ratio_verdict : str or None
        R's own verdict (pass / fail / marginal / incomplete), the paper's feature.
    stiffness_factor : float or None
        k / k_b from the whole rms-speed curve (None without a valid fit).
    stiffness_factor_interval : (float, float) or None
        Its confidence interval at the screening's coverage.
    stiffness_verdict : str or None
        The factor's own verdict (pass / fail / marginal), None without a valid fit.
    verdict_basis : str
        ``"stiffness_factor: ..."`` or ``"ratio: ..."``: which verdict rules and why.
    stiffness_fit : StiffnessFit or None
        The fit's facts (speeds, repeats, degrees of freedom, residual).
    error_probability : float or None
        The chance that ``verdict`` is wrong, where the rule that made it says one (the
        sequential rule, :mod:`engine.sequential`); None for the fixed plan's verdicts.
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
    ratio_interval: tuple[float, float] | None = None
    ratio_verdict: str | None = None
    stiffness_factor: float | None = None
    stiffness_factor_interval: tuple[float, float] | None = None
    stiffness_verdict: str | None = None
    verdict_basis: str = "ratio"
    stiffness_fit: StiffnessFit | None = field(default=None, compare=False)
    error_probability: float | None = None

    def to_json(self) -> dict[str, object]:
        """One entry of ``bearings`` in ``bearing-screen screen --json`` (``error_probability``
        only where the verdict has one: the fixed plan's entries are as they were)."""
        out = finite_json(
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
                "ratio_interval": _pair(self.ratio_interval),
                "ratio_verdict": self.ratio_verdict,
                "stiffness_factor": self.stiffness_factor,
                "stiffness_factor_interval": _pair(self.stiffness_factor_interval),
                "stiffness_verdict": self.stiffness_verdict,
                "verdict_basis": self.verdict_basis,
            }
        )
        if self.error_probability is not None:
            out["error_probability"] = finite_json(float(self.error_probability))
        # JSON-safe as it comes (its to_json says so): not walked a second time.
        out["stiffness_fit"] = None if self.stiffness_fit is None else self.stiffness_fit.to_json()
        return out


def _pair(p: tuple[float, float] | None) -> list[float] | None:
    return None if p is None else [float(p[0]), float(p[1])]


RESULTS_CSV_COLUMNS = (
    "serial",
    "role",
    "grease_fraction",
    "ratio",
    "ratio_uncertainty",
    "verdict",
    "ratio_verdict",
    "stiffness_factor",
    "stiffness_factor_interval",
    "stiffness_verdict",
    "verdict_basis",
)
"""The first columns of :meth:`ScreeningResult.to_csv`; ``rms_m_s2_at_<speed>_rpm`` follow."""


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
    summary: dict[str, Any]
    roc: Roc | None = None
    box: dict[str, dict[float, BoxStats]] = field(default_factory=dict, compare=False, hash=False)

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

    def with_bearings(self, bearings: Sequence[BearingResult]) -> ScreeningResult:
        """The same screening with these bearings' results (another rule's verdicts, e.g. the
        sequential rule's): the counts, the pass rate and the per-role counts counted again,
        the rest of the summary (R's and the factor's own counts, the references' ROC and
        agreement, the box statistics) as it was.

        Parameters
        ----------
        bearings : sequence of BearingResult
            One per bearing of :attr:`bearings`, in the same order (same serials).

        Returns
        -------
        ScreeningResult
        """
        if [b.serial for b in bearings] != [b.serial for b in self.bearings]:
            raise ValueError("with_bearings takes one result per bearing, in the same order")
        counts = _counts_of(bearings)
        summary = {
            **self.summary,
            "counts": counts["counts"],
            "pass_rate": counts["pass_rate"],
            "by_role": {
                role: _counts_of([b for b in bearings if b.role == role])
                for role in self.summary.get("by_role", {})
            },
        }
        return replace(self, bearings=tuple(bearings), summary=finite_json(summary))

    def to_csv(self) -> str:
        """One row per bearing: :data:`RESULTS_CSV_COLUMNS` (the interval as ``"[lo, hi]"``),
        ``error_probability`` when a verdict has one (:class:`BearingResult`), then the rms
        per speed."""
        speeds = self.speeds_rpm
        extra = ("error_probability",) if any(b.error_probability is not None for b in self.bearings) else ()  # fmt: skip
        head = [*RESULTS_CSV_COLUMNS, *extra, *[f"rms_m_s2_at_{speed_key(v)}_rpm" for v in speeds]]
        lines = [",".join(head)]

        def cell(x: object) -> str:
            if x is None or (isinstance(x, float) and not math.isfinite(x)):
                return ""
            if isinstance(x, tuple):
                x = "[" + ", ".join(repr(float(v)) for v in x) + "]"
            text = repr(x) if isinstance(x, float) else str(x)
            return f'"{text}"' if any(c in text for c in ',"\n') else text

        for b in self.bearings:
            row = [getattr(b, name) for name in (*RESULTS_CSV_COLUMNS, *extra)]
            row += [b.rms_by_speed_rpm.get(v) for v in speeds]
            lines.append(",".join(cell(x) for x in row))
        return "\n".join(lines) + "\n"


def _counts_of(results: Sequence[BearingResult], attr: str = "verdict") -> dict[str, object]:
    """Counts per verdict and the pass rate (pass / bearings not incomplete)."""
    values = [getattr(b, attr) or "incomplete" for b in results]
    counts = {v: sum(1 for x in values if x == v) for v in VERDICTS}
    decided = len(results) - counts["incomplete"]
    return {
        "n": len(results),
        "counts": counts,
        "pass_rate": counts["pass"] / decided if decided else None,
    }


def _unmeasured_result(serial: str, role: str, grease_fraction: float | None) -> BearingResult:
    """A bearing of the lot with no usable recording: incomplete, "no recordings"."""
    return BearingResult(
        serial=serial,
        role=role,
        grease_fraction=grease_fraction if role == "reference" else None,
        ratio=None,
        ratio_uncertainty=None,
        verdict="incomplete",
        rms_by_speed_rpm={},
        repeats_by_speed_rpm={},
        note="no recordings",
        verdict_basis="no recordings: nothing to fit or to take R from",
    )


def lot_family_scale(family: CurveFamily, criterion: Criterion) -> CurveFamily:
    """The model's family with a nominal bearing's factor on its scale: the calibration's s*
    when the criterion is from the model (docs/MODEL.md section 6, step 1), else as given."""
    s_star = criterion.details.get("calibration_factor") if criterion.source == "model" else None
    if family.source == "model" and s_star:
        return replace(family, nominal_factor=float(s_star))
    return family


def _lot_family(
    ms: Sequence[Measurement], family: CurveFamily | None, under_factor: float, crit: Criterion
) -> tuple[CurveFamily | None, str]:
    """The curve family the factors are fitted to: the one given (the model's, for the lot's
    design), else the references' measured curves; (None, why) when neither is possible.

    With a criterion from the model, a nominal bearing's factor on the model's scale is the
    calibration's s* (docs/MODEL.md section 6, step 1): the midpoint threshold starts there."""
    if family is not None:
        return lot_family_scale(family, crit), ""
    try:
        return family_from_references(ms, under_lubrication_factor=under_factor), ""
    except ValueError as exc:
        return None, f"no curve family: no design's model given and {exc}"


def _fits(
    tables: dict[str, BearingData], fam: CurveFamily | None, coverage: float
) -> tuple[dict[str, StiffnessFit | None], FineCurves | None]:
    """Every bearing's fit, its interval widened by the scatter of its repeats' own fits
    (moderated toward the lot's other bearings', docs/MODEL.md section 7), and the lot's
    fine curves."""
    if fam is None:
        return dict.fromkeys(tables), None
    curves = FineCurves.of(fam, [v for d in tables.values() for v in d.by_speed])  # once a lot
    fits = {
        s: fit_stiffness(d.rms_by_repeat(), fam, coverage=coverage, curves=curves)
        for s, d in tables.items()
    }
    logs = {s: repeat_log_factors(f) for s, f in fits.items()}
    pool = PooledVariance.of(list(logs.values()))
    widened: dict[str, StiffnessFit | None] = {
        s: widen_by_repeats(f, pool.without(logs[s]), coverage=coverage) for s, f in fits.items()
    }
    return widened, curves


def _threshold(
    tables: dict[str, BearingData],
    fits: dict[str, StiffnessFit | None],
    family: CurveFamily,
    given: float | None,
) -> StiffnessThreshold:
    """The factor threshold: given, else from the references' valid fits, else the midpoint."""
    if given is not None:
        return StiffnessThreshold(float(given), "manual")
    nominal: list[float] = []
    under: list[float] = []
    for serial, data in tables.items():
        fit = fits.get(serial)
        if data.role != "reference" or data.grease_fraction is None:
            continue
        if fit is None or not fit.valid or fit.factor is None:  # a valid fit has its factor
            continue
        (nominal if data.grease_fraction >= 1.0 else under).append(fit.factor)
    return stiffness_threshold(
        nominal,
        under,
        nominal_factor=family.nominal_factor,
        under_lubrication_factor=family.nominal_factor * family.under_lubrication_factor,
    )


def _bearing_result(
    serial: str,
    data: BearingData,
    crit: Criterion,
    others: PooledVariance,
    fit: StiffnessFit | None,
    threshold: StiffnessThreshold | None,
    coverage: float,
    no_fit_why: str,
    curves: FineCurves | None = None,
) -> BearingResult:
    """R and its verdict, the factor and its verdict, and the one that rules (``_bearing``):
    the factor and R together when both have an interval (``_combined``)."""
    s_ref, s_fault = rounded_speed(crit.reference_speed_rpm), rounded_speed(crit.fault_speed_rpm)
    r = ratio_outcome(data, s_ref, s_fault, crit.threshold, others, coverage)
    f_verdict = None if fit is None or threshold is None else factor_verdict(fit, threshold.value)
    both = None
    if fit is not None and threshold is not None and curves is not None and f_verdict is not None:
        both = combined_verdict(fit, r.ratio, r.interval, threshold.value, curves,
                                list(data.by_speed), s_ref, s_fault, coverage)  # fmt: skip
    verdict, basis = which_rules(r, fit, f_verdict, no_fit_why, both)
    valid = fit if fit is not None and fit.valid else None
    return BearingResult(
        serial=serial,
        role=data.role,
        grease_fraction=data.grease_fraction,
        ratio=r.ratio,
        ratio_uncertainty=None if r.interval is None else r.interval.u,
        verdict=verdict,
        rms_by_speed_rpm=data.medians(),
        repeats_by_speed_rpm=data.counts(),
        note=r.note,
        ratio_interval=None if r.interval is None else (r.interval.lo, r.interval.hi),
        ratio_verdict=r.verdict,
        stiffness_factor=None if valid is None else valid.factor,
        stiffness_factor_interval=None if valid is None else valid.interval,
        stiffness_verdict=f_verdict,
        verdict_basis=basis,
        stiffness_fit=fit,
    )


def _rules_text(coverage: float) -> dict[str, str]:
    """The summary's statements of the rules (docs/MODEL.md section 7)."""
    pct = f"{100 * coverage:g} %"
    return {
        "marginal_rule": (
            f"marginal when the {pct} confidence interval straddles the threshold: R's from "
            "ln R per repeat (paired, one mounting per repeat), its variance moderated toward "
            "the lot's pooled one (Student-t); the stiffness factor's from the profile of the "
            "curve fit (F test, Bates & Watts 1988)"
        ),
        "verdict_rule": (
            "the stiffness factor's verdict rules when its curve fit is valid (>= 4 speeds, "
            ">= 2 residual degrees of freedom): it uses every speed and repeat, R only two "
            "medians; R's paired interval joins it as evidence on the same factor (one "
            "likelihood of both: a bearing the two decide together is not marginal); "
            "otherwise R's verdict rules. verdict_basis says which, per bearing"
        ),
    }


def _reference_agreement(results: Sequence[BearingResult]) -> float | None:
    """Fraction of decided references whose verdict matches their grease."""
    agree = [
        (b.verdict == "pass") == (b.grease_fraction is not None and b.grease_fraction >= 1)
        for b in results
        if b.role == "reference" and b.verdict in ("pass", "fail")
    ]
    return sum(agree) / len(agree) if agree else None


def _ratio_roc(results: Sequence[BearingResult], threshold: float) -> Roc | None:
    """ROC of R on the references with an R, when there are both kinds."""
    refs = [(b.ratio, b.grease_fraction) for b in results if b.role == "reference"]
    nom_r = [r for r, gf in refs if r is not None and gf is not None and gf >= 1]
    under_r = [r for r, gf in refs if r is not None and gf is not None and gf < 1]
    return roc_curve(nom_r, under_r, threshold) if nom_r and under_r else None


def _check_bands(ms: Sequence[Measurement], criterion: Criterion) -> None:
    off = {m.band_hz for m in ms} - {criterion.band_hz}
    if off:
        raise ValueError(
            f"the criterion takes the measured rms {band_text(criterion.band_hz)}, but rms "
            f"{', '.join(sorted(band_text(b) for b in off))} were given; take them as the "
            "criterion says (engine.screening.measurement_rms with its band_hz)"
        )


def screen(
    measurements: Iterable[Measurement],
    criterion: Criterion,
    *,
    family: CurveFamily | None = None,
    coverage: float = DEFAULT_COVERAGE,
    factor_threshold: float | None = None,
    under_lubrication_factor: float = UNDER_LUBRICATION_FACTOR,
    unmeasured: Iterable[tuple[str, str, float | None]] = (),
) -> ScreeningResult:
    """Verdict per bearing and the lot summary (docs/MODEL.md sections 6-7).

    Parameters
    ----------
    measurements : iterable of Measurement
        Every bearing's rms at every speed and repeat (references included).
    criterion : Criterion
    family : CurveFamily, optional
        The curves to fit each bearing's stiffness factor to: the model's for the lot's
        design (:func:`engine.screening.family_from_model`, computed once and kept by the
        caller). None: the references' measured curves when the lot has both kinds, else
        no factor (R rules).
    coverage : float
        Of the confidence intervals behind "marginal" (default 0.95).
    factor_threshold : float, optional
        The factor threshold by hand (default: from the references, else the midpoint).
    under_lubrication_factor : float
        The factor of an under-lubricated bearing (the references' family and the midpoint).
    unmeasured : iterable of (serial, role, grease_fraction)
        Bearings of the lot with no usable recording: listed (after the measured ones)
        as incomplete with the note "no recordings", and counted; a serial that has
        measurements is ignored here.

    Returns
    -------
    ScreeningResult
        The summary: ``n_bearings``, ``counts`` (per verdict), ``pass_rate`` =
        pass / (bearings whose verdict is not incomplete; marginal bearings count
        in the denominator), ``by_role`` (the same per role), ``ratio_counts`` and
        ``stiffness_counts`` (per R's and the factor's own verdicts),
        ``reference_agreement`` (fraction of decided references whose verdict matches
        their grease), ``marginal_rule``, ``verdict_rule``, ``coverage``, ``stiffness``
        (family, threshold, its ROC), ``criterion`` (one line), ``groups`` (box
        statistics) and ``roc`` (of R, or null).

    Examples
    --------
    Two references and one bearing to screen, one repeat at two speeds (no curve: R rules):

    >>> from engine.screening import Measurement, manual_criterion
    >>> rms = {"N1": (1.0, [1.2, 0.9]), "U1": (0.5, [0.9, 1.3]), "X": (None, [1.0, 0.7])}
    >>> ms = [
    ...     Measurement(serial, "unknown" if gf is None else "reference", gf, speed, 1, value)
    ...     for serial, (gf, values) in rms.items()
    ...     for speed, value in zip((3815.0, 3960.0), values, strict=True)
    ... ]
    >>> result = screen(ms, manual_criterion(3815, 3960))
    >>> [(b.serial, round(b.ratio, 3), b.verdict) for b in result.bearings]
    [('N1', 1.333, 'pass'), ('U1', 0.692, 'fail'), ('X', 1.429, 'pass')]
    >>> result.summary["counts"]
    {'pass': 2, 'fail': 1, 'marginal': 0, 'incomplete': 0}
    >>> result.bearings[2].verdict_basis[:6]
    'ratio:'
    """
    ms = list(measurements)
    if not ms:
        raise ValueError("nothing to screen: no measurements")
    if not 0 < coverage < 1:
        raise ValueError(f"coverage must be between 0 and 1, got {coverage!r}")
    _check_bands(ms, criterion)
    tables = bearing_tables(ms)
    fam, no_fit_why = _lot_family(ms, family, under_lubrication_factor, criterion)
    fits, curves = _fits(tables, fam, coverage)
    thr = None if fam is None else _threshold(tables, fits, fam, factor_threshold)
    s_ref, s_fault = (
        rounded_speed(criterion.reference_speed_rpm),
        rounded_speed(criterion.fault_speed_rpm),
    )
    logs = {s: bearing_log_ratios(d, s_ref, s_fault) for s, d in tables.items()}
    pool = PooledVariance.of(list(logs.values()))
    results = [
        _bearing_result(
            s, d, criterion, pool.without(logs[s]), fits[s], thr, coverage, no_fit_why, curves
        )  # fmt: skip
        for s, d in tables.items()
    ]
    results += [_unmeasured_result(*b) for b in unmeasured if b[0] not in tables]
    return _result(ms, criterion, results, fam, thr, coverage)


def _result(
    ms: Sequence[Measurement],
    criterion: Criterion,
    results: list[BearingResult],
    fam: CurveFamily | None,
    thr: StiffnessThreshold | None,
    coverage: float,
) -> ScreeningResult:
    """The lot summary around the bearings' results (:func:`screen`'s Returns)."""
    roc = _ratio_roc(results, criterion.threshold)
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
        "ratio_counts": _counts_of(results, "ratio_verdict")["counts"],
        "stiffness_counts": _counts_of(results, "stiffness_verdict")["counts"],
        "reference_agreement": _reference_agreement(results),
        **_rules_text(coverage),
        "coverage": coverage,
        "stiffness": {
            "family": None if fam is None else fam.to_json(),
            "threshold": None if thr is None else thr.to_json(),
        },
        "criterion": criterion.describe(),
        "speeds_rpm": [v for v in sorted({rounded_speed(m.speed_rpm) for m in ms})],
        "groups": {g: {speed_key(v): s.to_json() for v, s in by.items()} for g, by in box.items()},
        "roc": None if roc is None else roc.to_json(),
    }
    return ScreeningResult(criterion, tuple(results), finite_json(summary), roc, box)
