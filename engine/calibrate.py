"""Contact-stiffness calibration against measured rms (docs/MODEL.md section 5; paper Figs. 8-9).

For each bearing group (e.g. the grease fraction of reference bearings) and each
measured speed, find the stiffness factor s (k_b -> s k_b) whose simulated rms
equals the group's measured (median) rms.

Method
------
1. One batched :func:`engine.dynamics.simulate` over every measured speed x a grid
   of factors (default 0.5 .. 2.5 in steps of 0.05).
2. Per group, an overall factor s*: the grid minimum of
   J(s) = mean over speeds of (ln rms_sim(s) - ln rms_meas)^2, refined by a
   parabola through the three grid points around it (:func:`engine.sweep.refine_peak`
   on -J). Matching all speeds at once pins s down where single speeds cannot.
3. Per group and speed, the residual r(s) = ln rms_sim(s) - ln rms_meas on the grid.
   rms against s is not monotonic (a resonance passes through the speed as s grows),
   so r can change sign more than once: every grid interval with a sign change is
   a candidate, and the candidate whose linear-interpolated root is nearest to s*
   (in ln s) is chosen - the most plausible one, the one consistent with the
   group's other speeds. When r never changes sign, the measured rms is out of the
   model's reach at that speed: the closest approach is taken (the vertex of a
   parabola through the grid minimum of |r| and its neighbours) and the speed is
   flagged ``bracketed = False``.
4. Refinement: ``refine_steps`` further small batches (one scenario per bracketed
   group and speed) evaluate the current estimates; the bracket is narrowed to
   the side that keeps the sign change and the root re-interpolated (regula falsi).
   The reported factor is the last evaluated point, its residual the one simulated
   there. The overall factor is refined in the same batches: J at s* and s* +- h
   (h half the grid step) gives a parabola whose vertex s** is evaluated once more
   for the reported overall residual.

Pure numerics; no I/O. The targets are plain mappings so that any caller (the
screening, the service, a notebook) can build them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engine._json import finite_json, finite_or_none
from engine._progress import sub_progress
from engine.design import BearingDesign
from engine.dynamics import ModelParams, simulate
from engine.sweep import refine_peak

__all__ = [
    "DEFAULT_FACTOR_GRID",
    "CalibrationResult",
    "GroupCalibration",
    "calibrate",
]

DEFAULT_FACTOR_GRID = np.round(np.arange(0.5, 2.5 + 1e-9, 0.05), 10)
"""Stiffness factors scanned by default (docs/MODEL.md section 5: 'scan a grid of s')."""


@dataclass(frozen=True)
class GroupCalibration:
    """The calibrated stiffness factors of one bearing group.

    Attributes
    ----------
    group : str
        Group label (e.g. ``"1"`` for nominal references, ``"0.5"``, ``"unknown"``).
    speeds_rpm : ndarray, (S,)
        Speeds the group was measured at [rpm], ascending.
    measured_rms : ndarray, (S,)
        The group's measured (median) rms [m/s^2].
    factor : ndarray, (S,)
        Calibrated s per speed.
    simulated_rms : ndarray, (S,)
        The model's rms at that factor [m/s^2].
    residual : ndarray, (S,)
        rms_sim / rms_meas - 1 at that factor.
    bracketed : ndarray of bool, (S,)
        A sign change of the residual was found (False: closest approach only).
    overall_factor : float
        s** fitting all speeds at once (least squares in ln rms, refined).
    overall_residual : float
        rms over speeds of ln(rms_sim(s**) / rms_meas).
    ratio_to_nominal : ndarray or None, (S,)
        factor / the nominal group's factor at the same speed (NaN where the
        nominal group lacks the speed); None without a nominal group.
    overall_ratio_to_nominal : float or None
        overall_factor / the nominal group's overall factor.
    """

    group: str
    speeds_rpm: NDArray[np.float64]
    measured_rms: NDArray[np.float64]
    factor: NDArray[np.float64]
    simulated_rms: NDArray[np.float64]
    residual: NDArray[np.float64]
    bracketed: NDArray[np.bool_]
    overall_factor: float
    overall_residual: float
    ratio_to_nominal: NDArray[np.float64] | None = None
    overall_ratio_to_nominal: float | None = None

    def to_json(self) -> dict[str, object]:
        """JSON-safe dict (NaN -> null); units in the key names."""
        return {
            "group": self.group,
            "speeds_rpm": _floats(self.speeds_rpm),
            "measured_rms_m_s2": _floats(self.measured_rms),
            "factor": _floats(self.factor),
            "simulated_rms_m_s2": _floats(self.simulated_rms),
            "residual": _floats(self.residual),
            "bracketed": [bool(b) for b in self.bracketed],
            "overall_factor": finite_or_none(self.overall_factor),
            "overall_residual": finite_or_none(self.overall_residual),
            "ratio_to_nominal": None
            if self.ratio_to_nominal is None
            else _floats(self.ratio_to_nominal),
            "overall_ratio_to_nominal": finite_or_none(self.overall_ratio_to_nominal),
        }


@dataclass(frozen=True)
class CalibrationResult:
    """Calibration of every group (docs/MODEL.md section 5).

    Attributes
    ----------
    groups : dict of str -> GroupCalibration
    nominal_group : str or None
        The group the ratios refer to.
    speeds_rpm : ndarray, (S,)
        Union of the groups' speeds [rpm].
    factor_grid : ndarray, (G,)
        The scanned factors.
    grid_rms : ndarray, (S, G)
        Simulated rms on the grid [m/s^2] (for plots of rms against s).
    contact_stiffness : float
        Nominal k_b [N/m^1.5].
    """

    groups: dict[str, GroupCalibration]
    nominal_group: str | None
    speeds_rpm: NDArray[np.float64]
    factor_grid: NDArray[np.float64]
    grid_rms: NDArray[np.float64]
    contact_stiffness: float

    def to_json(self) -> dict[str, object]:
        """JSON-safe dict of the whole calibration."""
        return {
            "nominal_group": self.nominal_group,
            "contact_stiffness_n_per_m1_5": self.contact_stiffness,
            "speeds_rpm": _floats(self.speeds_rpm),
            "factor_grid": _floats(self.factor_grid),
            "grid_rms_m_s2": _floats(self.grid_rms),
            "groups": {k: g.to_json() for k, g in self.groups.items()},
        }


def _floats(a: ArrayLike) -> list[Any]:
    """An array as (nested) lists of finite floats, NaN/inf as None."""
    return finite_json(np.asarray(a, dtype=float))


def _check_targets(targets: Mapping[str, Mapping[float, float]]) -> dict[str, dict[float, float]]:
    """Targets as {group: {speed: rms}} with positive finite values, else ValueError."""
    out: dict[str, dict[float, float]] = {}
    if not targets:
        raise ValueError("calibration needs at least one group with measured rms")
    for group, by_speed in targets.items():
        clean: dict[float, float] = {}
        for speed, value in by_speed.items():
            speed, value = float(speed), float(value)
            if not (math.isfinite(speed) and speed > 0):
                raise ValueError(f"group {group!r}: speed {speed!r} rpm must be > 0")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"group {group!r} at {speed:g} rpm: measured rms {value!r} must be > 0 and finite"
                )
            clean[speed] = value
        if not clean:
            raise ValueError(f"group {group!r} has no measured speed")
        out[str(group)] = dict(sorted(clean.items()))
    return out


def _overall_factor(grid: NDArray[np.float64], residuals: NDArray[np.float64]) -> float:
    """s* minimising mean_v r_v(s)^2 on the grid, parabola-refined (step 2 of the module doc)."""
    cost = np.mean(residuals**2, axis=0)
    s, _, _ = refine_peak(grid, -cost)
    return float(np.clip(s, grid[0], grid[-1]))


def _initial_estimate(
    grid: NDArray[np.float64], r: NDArray[np.float64], prior: float
) -> tuple[float, float, float, bool]:
    """(estimate, bracket lo, bracket hi, bracketed) from residuals r on the grid (step 3).

    Bracketed: the linear-interpolated root of the sign change nearest to ``prior``
    (in ln s). Not bracketed: the vertex of the parabola through the grid minimum
    of |r| and its neighbours, bracket = that neighbourhood.
    """
    change = np.flatnonzero(np.sign(r[:-1]) * np.sign(r[1:]) <= 0)
    if change.size:
        roots = grid[change] - r[change] * (grid[change + 1] - grid[change]) / np.where(
            r[change + 1] != r[change], r[change + 1] - r[change], 1.0
        )
        best = int(np.argmin(np.abs(np.log(roots) - math.log(prior))))
        j = int(change[best])
        return float(roots[best]), float(grid[j]), float(grid[j + 1]), True
    j = int(np.argmin(np.abs(r)))
    lo, hi = max(j - 1, 0), min(j + 1, grid.size - 1)
    if 0 < j < grid.size - 1:
        s, _, _ = refine_peak(grid[lo : hi + 1], -np.abs(r[lo : hi + 1]))
        s = float(np.clip(s, grid[lo], grid[hi]))
    else:
        s = float(grid[j])
    return s, float(grid[lo]), float(grid[hi]), False


@dataclass
class _GroupState:
    """One group's calibration while it is refined (steps 3-4 of the module docstring).

    The arrays have one entry per speed the group was measured at.
    """

    rows: NDArray[np.intp]  # index of each speed in the grid batch's speeds
    measured: NDArray[np.float64]  # measured rms [m/s^2]
    factor: NDArray[np.float64]  # the current estimate of s
    lo: NDArray[np.float64]  # the bracket [lo, hi] of the root ...
    hi: NDArray[np.float64]
    r_lo: NDArray[np.float64]  # ... and the residuals at its ends
    r_hi: NDArray[np.float64]
    bracketed: NDArray[np.bool_]  # a sign change was found
    simulated: NDArray[np.float64]  # rms at the last evaluated factor [m/s^2] (NaN before)
    overall: float  # s*, then s** after the first refinement batch
    triple: NDArray[np.float64]  # s* - h, s*, s* + h, evaluated in the first batch
    overall_rms: NDArray[np.float64]  # (3, S): rms at the triple
    final_rms: NDArray[np.float64]  # rms at s**, evaluated in the second batch

    def take_rms(self, i: int, value: float, narrow_again: bool) -> None:
        """Narrow speed i's bracket with the rms at its estimate; regula falsi for the next."""
        self.simulated[i] = value
        if not self.bracketed[i]:
            return
        r0 = math.log(max(value, 1e-300)) - math.log(self.measured[i])
        s0 = self.factor[i]
        if r0 * self.r_lo[i] <= 0:  # the root lies in [lo, s0]
            self.hi[i], self.r_hi[i] = s0, r0
        else:
            self.lo[i], self.r_lo[i] = s0, r0
        if narrow_again:  # regula falsi for the next evaluation
            lo, hi, rl, rh = self.lo[i], self.hi[i], self.r_lo[i], self.r_hi[i]
            self.factor[i] = lo - rl * (hi - lo) / (rh - rl) if rh != rl else 0.5 * (lo + hi)

    def refine_overall(self) -> None:
        """s** from the parabola through J(s* - h), J(s*), J(s* + h)."""
        r3 = np.log(np.maximum(self.overall_rms, 1e-300)) - np.log(self.measured)[None, :]
        cost = np.mean(r3**2, axis=1)
        s_new, _, _ = refine_peak(self.triple, -cost)
        self.overall = float(np.clip(s_new, self.triple[0], self.triple[-1]))


class _Slot(NamedTuple):
    """One scenario of a refinement batch: whose it is and what it evaluates."""

    group: _GroupState
    kind: str  # "speed" (the estimate at speed i), "overall" (triple[t]) or "final" (s**)
    i: int
    t: int
    factor: float


def _initial_state(
    grid: NDArray[np.float64],
    log_grid: NDArray[np.float64],
    rows: NDArray[np.intp],
    measured: NDArray[np.float64],
) -> _GroupState:
    """Steps 2-3 for one group: s* and each speed's first estimate and bracket."""
    r = log_grid[rows] - np.log(measured)[:, None]
    s_star = _overall_factor(grid, r)
    est = np.array([_initial_estimate(grid, r[i], s_star) for i in range(rows.size)])
    j = int(np.clip(np.searchsorted(grid, s_star), 1, grid.size - 1))
    h = 0.5 * (grid[j] - grid[j - 1])  # half the local grid step
    return _GroupState(
        rows=rows,
        measured=measured,
        factor=est[:, 0],
        lo=est[:, 1],
        hi=est[:, 2],
        r_lo=np.array([np.interp(est[i, 1], grid, r[i]) for i in range(rows.size)]),
        r_hi=np.array([np.interp(est[i, 2], grid, r[i]) for i in range(rows.size)]),
        bracketed=est[:, 3].astype(bool),
        simulated=np.full(rows.size, np.nan),
        overall=s_star,
        triple=np.array([max(s_star - h, 0.5 * s_star), s_star, s_star + h]),
        overall_rms=np.full((3, rows.size), np.nan),
        final_rms=np.full(rows.size, np.nan),
    )


def _batch_slots(states: Mapping[str, _GroupState], step: int, n_fit: int) -> list[_Slot]:
    """The scenarios of refinement batch ``step`` (step 4 of the module docstring).

    Per speed: every estimate in batch 0, then the bracketed ones, for ``n_fit``
    batches. Overall: batch 0 evaluates s* and s* +- h, batch 1 evaluates s**.
    """
    slots: list[_Slot] = []
    for st in states.values():
        if step < n_fit:
            todo = np.arange(st.factor.size) if step == 0 else np.flatnonzero(st.bracketed)
            slots += [_Slot(st, "speed", int(i), 0, st.factor[i]) for i in todo]
        for i in range(st.factor.size):
            if step == 0:
                slots += [_Slot(st, "overall", i, t, s_t) for t, s_t in enumerate(st.triple)]
            elif step == 1:
                slots.append(_Slot(st, "final", i, 0, st.overall))
    return slots


def _refine(
    design: BearingDesign,
    params: ModelParams,
    speeds: NDArray[np.float64],
    states: Mapping[str, _GroupState],
    refine_steps: int,
    progress: Callable[[float], None] | None,
    done: float,
    executor: Executor | None,
    n_parts: int | None = None,
) -> None:
    """Step 4: the refinement batches, each one :func:`engine.dynamics.simulate` call.

    ``progress`` is the whole calibration's, of which the share ``done`` is done.
    """
    n_fit = max(refine_steps, 1)
    n_batches = max(n_fit, 2)
    for step in range(n_batches):
        slots = _batch_slots(states, step, n_fit)
        if not slots:
            break
        res = simulate(
            design,
            params,
            np.array([speeds[slot.group.rows[slot.i]] for slot in slots]),
            np.array([slot.factor for slot in slots]),
            progress=sub_progress(
                progress,
                done + (1 - done) * step / n_batches,
                done + (1 - done) * (step + 1) / n_batches,
            ),
            executor=executor,
            n_parts=n_parts,
        )
        for slot, value in zip(slots, res.rms, strict=True):
            if slot.kind == "overall":
                slot.group.overall_rms[slot.t, slot.i] = value
            elif slot.kind == "final":
                slot.group.final_rms[slot.i] = value
            else:
                slot.group.take_rms(slot.i, value, narrow_again=step < n_fit - 1)
        if step == 0:
            for st in states.values():
                st.refine_overall()


def _group_calibrations(
    states: Mapping[str, _GroupState], speeds: NDArray[np.float64], nominal: str | None
) -> dict[str, GroupCalibration]:
    """The result per group, with ratios to the nominal group when there is one."""
    groups: dict[str, GroupCalibration] = {}
    for g, st in states.items():
        ov_r = np.log(st.final_rms / st.measured)
        groups[g] = GroupCalibration(
            group=g,
            speeds_rpm=speeds[st.rows],
            measured_rms=st.measured,
            factor=st.factor.copy(),
            simulated_rms=st.simulated,
            residual=st.simulated / st.measured - 1.0,
            bracketed=st.bracketed.copy(),
            overall_factor=st.overall,
            overall_residual=float(np.sqrt(np.mean(ov_r**2))),
        )
    if nominal is None:
        return groups
    ref = groups[nominal]
    ref_by_speed = dict(zip(ref.speeds_rpm.tolist(), ref.factor.tolist(), strict=True))
    for g, gc in groups.items():
        ratio = np.array(
            [s / ref_by_speed.get(v, np.nan) for v, s in zip(gc.speeds_rpm, gc.factor, strict=True)]
        )
        groups[g] = replace(
            gc,
            ratio_to_nominal=ratio,
            overall_ratio_to_nominal=gc.overall_factor / ref.overall_factor,
        )
    return groups


def calibrate(
    design: BearingDesign,
    params: ModelParams,
    targets: Mapping[str, Mapping[float, float]],
    *,
    factors: ArrayLike | None = None,
    nominal_group: str | None = "1",
    refine_steps: int = 2,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
    n_parts: int | None = None,
) -> CalibrationResult:
    """Stiffness factor per speed and group whose simulated rms matches the measured rms.

    See the module docstring for the method (grid batch, bracket choice, refinement).

    Parameters
    ----------
    design : BearingDesign
    params : ModelParams
        The model (housing, band, fs_sim, settle, record) to match.
    targets : mapping of str -> mapping of float -> float
        ``{group: {speed_rpm: measured rms [m/s^2]}}``, e.g. each group's median rms.
    factors : array_like, optional
        The factor grid, ascending, > 0 (default :data:`DEFAULT_FACTOR_GRID`).
    nominal_group : str or None
        The group the ratios refer to (absent from ``targets``: no ratios).
    refine_steps : int
        Refinement batches after the grid (0: grid interpolation only).
    progress : callable, optional
        Called with the fraction done (0-1).
    executor : concurrent.futures.Executor, optional
        Passed to :func:`engine.dynamics.simulate`.
    n_parts : int, optional
        How many parts each batch is split into for ``executor`` (e.g. a cluster's
        worker threads; default as :func:`engine.dynamics.simulate`). The result is
        the same however the batches are split.

    Returns
    -------
    CalibrationResult

    Examples
    --------
    The model's own rms at 3815 rpm and k_b x 1.2 is found again (short records):

    >>> from dataclasses import replace
    >>> from engine.design import BearingDesign
    >>> from engine.dynamics import DEFAULT_PARAMS
    >>> design, short = BearingDesign(), replace(DEFAULT_PARAMS, settle=0.01, record=0.004)
    >>> target = float(simulate(design, short, 3815.0, 1.2).rms[0])
    >>> result = calibrate(design, short, {"1": {3815.0: target}}, factors=[0.9, 1.1, 1.3, 1.5])
    >>> round(float(result.groups["1"].factor[0]), 2)
    1.2
    """
    tgt = _check_targets(targets)
    grid = np.asarray(DEFAULT_FACTOR_GRID if factors is None else factors, dtype=float).ravel()
    if grid.size < 3 or np.any(grid <= 0) or np.any(np.diff(grid) <= 0):
        raise ValueError("the factor grid needs >= 3 ascending factors, each > 0")
    speeds = np.array(sorted({v for by in tgt.values() for v in by}))
    index = {v: i for i, v in enumerate(speeds)}
    # Progress: the grid is most of the work; each refinement batch a small share.
    grid_share = grid.size / (grid.size + len(tgt) * (4 + max(refine_steps, 1)))
    # 1. The grid batch: every speed x every factor.
    first = simulate(
        design,
        params,
        speeds[:, None],
        grid[None, :],
        progress=sub_progress(progress, 0.0, grid_share),
        executor=executor,
        n_parts=n_parts,
    )
    grid_rms = first.rms.reshape(speeds.size, grid.size)
    log_grid = np.log(np.maximum(grid_rms, 1e-300))
    # 2.-3. Overall factor and per-speed initial estimates.
    states = {
        g: _initial_state(
            grid, log_grid, np.array([index[v] for v in by]), np.array(list(by.values()))
        )
        for g, by in tgt.items()
    }
    # 4. Refinement batches.
    _refine(design, params, speeds, states, refine_steps, progress, grid_share, executor, n_parts)
    nominal = nominal_group if nominal_group in tgt else None
    if progress is not None:
        progress(1.0)
    return CalibrationResult(
        groups=_group_calibrations(states, speeds, nominal),
        nominal_group=nominal,
        speeds_rpm=speeds,
        factor_grid=grid,
        grid_rms=grid_rms,
        contact_stiffness=first.contact_stiffness,
    )
