"""Contact-stiffness calibration against measured rms (MODEL.md section 5; paper Figs. 8-9).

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
from dataclasses import dataclass

import numpy as np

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
"""Stiffness factors scanned by default (MODEL.md section 5: 'scan a grid of s')."""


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
    speeds_rpm: np.ndarray
    measured_rms: np.ndarray
    factor: np.ndarray
    simulated_rms: np.ndarray
    residual: np.ndarray
    bracketed: np.ndarray
    overall_factor: float
    overall_residual: float
    ratio_to_nominal: np.ndarray | None = None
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
            "overall_factor": _float(self.overall_factor),
            "overall_residual": _float(self.overall_residual),
            "ratio_to_nominal": None
            if self.ratio_to_nominal is None
            else _floats(self.ratio_to_nominal),
            "overall_ratio_to_nominal": _float(self.overall_ratio_to_nominal),
        }


@dataclass(frozen=True)
class CalibrationResult:
    """Calibration of every group (MODEL.md section 5).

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
    speeds_rpm: np.ndarray
    factor_grid: np.ndarray
    grid_rms: np.ndarray
    contact_stiffness: float

    def to_json(self) -> dict[str, object]:
        """JSON-safe dict of the whole calibration."""
        return {
            "nominal_group": self.nominal_group,
            "contact_stiffness_n_per_m1_5": self.contact_stiffness,
            "speeds_rpm": _floats(self.speeds_rpm),
            "factor_grid": _floats(self.factor_grid),
            "grid_rms_m_s2": [_floats(row) for row in self.grid_rms],
            "groups": {k: g.to_json() for k, g in self.groups.items()},
        }


def _float(x: float | None) -> float | None:
    """A finite float or None."""
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _floats(a: np.ndarray) -> list[float | None]:
    """A list of finite floats, NaN/inf as None."""
    return [_float(v) for v in np.asarray(a, dtype=float).ravel()]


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


def _overall_factor(grid: np.ndarray, residuals: np.ndarray) -> float:
    """s* minimising mean_v r_v(s)^2 on the grid, parabola-refined (step 2 of the module doc)."""
    cost = np.mean(residuals**2, axis=0)
    s, _, _ = refine_peak(grid, -cost)
    return float(np.clip(s, grid[0], grid[-1]))


def _initial_estimate(
    grid: np.ndarray, r: np.ndarray, prior: float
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


def calibrate(
    design: BearingDesign,
    params: ModelParams,
    targets: Mapping[str, Mapping[float, float]],
    *,
    factors: np.ndarray | None = None,
    nominal_group: str | None = "1",
    refine_steps: int = 2,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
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

    Returns
    -------
    CalibrationResult
    """
    tgt = _check_targets(targets)
    grid = np.asarray(DEFAULT_FACTOR_GRID if factors is None else factors, dtype=float).ravel()
    if grid.size < 3 or np.any(grid <= 0) or np.any(np.diff(grid) <= 0):
        raise ValueError("the factor grid needs >= 3 ascending factors, each > 0")
    speeds = np.array(sorted({v for by in tgt.values() for v in by}))
    index = {v: i for i, v in enumerate(speeds)}

    # Progress: the grid is most of the work; each refinement batch a small share.
    grid_share = grid.size / (grid.size + len(tgt) * (4 + max(refine_steps, 1)))

    def _sub(lo: float, hi: float) -> Callable[[float], None] | None:
        if progress is None:
            return None
        return lambda f: progress(lo + (hi - lo) * f)

    # 1. The grid batch: every speed x every factor.
    first = simulate(
        design,
        params,
        speeds[:, None],
        grid[None, :],
        progress=_sub(0.0, grid_share),
        executor=executor,
    )
    grid_rms = first.rms.reshape(speeds.size, grid.size)
    log_grid = np.log(np.maximum(grid_rms, 1e-300))

    # 2.-3. Overall factor and per-speed initial estimates.
    state: dict[str, dict[str, np.ndarray]] = {}
    overall: dict[str, float] = {}
    for g, by in tgt.items():
        rows = np.array([index[v] for v in by])
        meas = np.array(list(by.values()))
        r = log_grid[rows] - np.log(meas)[:, None]
        s_star = _overall_factor(grid, r)
        overall[g] = s_star
        est = np.array([_initial_estimate(grid, r[i], s_star) for i in range(rows.size)])
        state[g] = {
            "rows": rows,
            "meas": meas,
            "s": est[:, 0],
            "lo": est[:, 1],
            "hi": est[:, 2],
            "bracketed": est[:, 3].astype(bool),
            "r_lo": np.array([np.interp(est[i, 1], grid, r[i]) for i in range(rows.size)]),
            "r_hi": np.array([np.interp(est[i, 2], grid, r[i]) for i in range(rows.size)]),
            "sim": np.full(rows.size, np.nan),
        }

    # 4. Refinement batches. Per speed: evaluate the estimate, narrow the bracket,
    # re-interpolate (regula falsi) for up to max(refine_steps, 1) evaluations. Overall:
    # batch 0 evaluates s* and s* +- h (h = half the local grid step), a parabola through
    # the three J values gives s**, batch 1 evaluates s** for its residual.
    n_fit = max(refine_steps, 1)
    n_batches = max(n_fit, 2)
    triple: dict[str, np.ndarray] = {}
    for g in state:
        j = int(np.clip(np.searchsorted(grid, overall[g]), 1, grid.size - 1))
        h = 0.5 * (grid[j] - grid[j - 1])
        triple[g] = np.array([max(overall[g] - h, 0.5 * overall[g]), overall[g], overall[g] + h])
    overall_eval: dict[str, np.ndarray] = {
        g: np.full((3, st["s"].size), np.nan) for g, st in state.items()
    }
    overall_final: dict[str, np.ndarray] = {}
    for step in range(n_batches):
        speed_list, factor_list, slots = [], [], []
        for g, st in state.items():
            if step < n_fit:
                todo = np.arange(st["s"].size) if step == 0 else np.flatnonzero(st["bracketed"])
                for i in todo:
                    speed_list.append(speeds[st["rows"][i]])
                    factor_list.append(st["s"][i])
                    slots.append((g, "speed", int(i)))
            for i in range(st["s"].size):
                for t, s_t in enumerate(
                    triple[g] if step == 0 else [overall[g]] if step == 1 else []
                ):
                    speed_list.append(speeds[st["rows"][i]])
                    factor_list.append(s_t)
                    slots.append((g, f"overall{t}" if step == 0 else "final", int(i)))
        if not slots:
            break
        res = simulate(
            design,
            params,
            np.array(speed_list),
            np.array(factor_list),
            progress=_sub(
                grid_share + (1 - grid_share) * step / n_batches,
                grid_share + (1 - grid_share) * (step + 1) / n_batches,
            ),
            executor=executor,
        )
        for (g, kind, i), value in zip(slots, res.rms, strict=True):
            st = state[g]
            if kind.startswith("overall"):
                overall_eval[g][int(kind[-1]), i] = value
                continue
            if kind == "final":
                overall_final.setdefault(g, np.full(st["s"].size, np.nan))[i] = value
                continue
            st["sim"][i] = value
            if not st["bracketed"][i]:
                continue
            r0 = math.log(max(value, 1e-300)) - math.log(st["meas"][i])
            s0 = st["s"][i]
            if r0 * st["r_lo"][i] <= 0:  # the root lies in [lo, s0]
                st["hi"][i], st["r_hi"][i] = s0, r0
            else:
                st["lo"][i], st["r_lo"][i] = s0, r0
            if step < n_fit - 1:  # regula falsi for the next evaluation
                lo, hi, rl, rh = st["lo"][i], st["hi"][i], st["r_lo"][i], st["r_hi"][i]
                st["s"][i] = lo - rl * (hi - lo) / (rh - rl) if rh != rl else 0.5 * (lo + hi)
        if step == 0:  # s** from the parabola through J(s* - h), J(s*), J(s* + h)
            for g, st in state.items():
                r3 = np.log(np.maximum(overall_eval[g], 1e-300)) - np.log(st["meas"])[None, :]
                cost = np.mean(r3**2, axis=1)
                s_new, _, _ = refine_peak(triple[g], -cost)
                overall[g] = float(np.clip(s_new, triple[g][0], triple[g][-1]))

    # Assemble, with ratios to the nominal group.
    groups: dict[str, GroupCalibration] = {}
    nominal = nominal_group if nominal_group in tgt else None
    for g, st in state.items():
        sim = st["sim"]
        ov_r = np.log(overall_final[g] / st["meas"])
        groups[g] = GroupCalibration(
            group=g,
            speeds_rpm=speeds[st["rows"]],
            measured_rms=st["meas"],
            factor=st["s"].copy(),
            simulated_rms=sim,
            residual=sim / st["meas"] - 1.0,
            bracketed=st["bracketed"].copy(),
            overall_factor=overall[g],
            overall_residual=float(np.sqrt(np.mean(ov_r**2))),
        )
    if nominal is not None:
        ref = groups[nominal]
        ref_by_speed = dict(zip(ref.speeds_rpm.tolist(), ref.factor.tolist(), strict=True))
        for g, gc in groups.items():
            ratio = np.array(
                [
                    s / ref_by_speed.get(v, np.nan)
                    for v, s in zip(gc.speeds_rpm, gc.factor, strict=True)
                ]
            )
            groups[g] = GroupCalibration(
                **{
                    **gc.__dict__,
                    "ratio_to_nominal": ratio,
                    "overall_ratio_to_nominal": gc.overall_factor / ref.overall_factor,
                }
            )
    if progress is not None:
        progress(1.0)
    return CalibrationResult(
        groups=groups,
        nominal_group=nominal,
        speeds_rpm=speeds,
        factor_grid=grid,
        grid_rms=grid_rms,
        contact_stiffness=first.contact_stiffness,
    )
