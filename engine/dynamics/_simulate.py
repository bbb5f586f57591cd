"""Simulating a batch of scenarios: settle, record, rms (docs/MODEL.md section 4)."""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from scipy import signal as _signal

from engine.design import BearingDesign, ParameterError
from engine.dynamics._model import BatchModel, ModelParams, build_batch, static_equilibrium
from engine.dynamics._modes import linearised_modes
from engine.dynamics._rk4 import SubBatch, advance, resolve_kernel, warm_up_compiled_kernel
from engine.hertz import contact_stiffness
from engine.signals import rms as signal_rms

__all__ = [
    "SEGMENT_STEPS",
    "STATIONARITY_TOLERANCE",
    "SimulationResult",
    "decimate",
    "simulate",
]

STATIONARITY_TOLERANCE = 0.05
"""A scenario whose record halves differ in rms by more than this is flagged (docs/MODEL.md s. 4)."""
SEGMENT_STEPS = 2500
"""Steps per work unit: sets how often progress is reported and parts are exchanged."""


@dataclass(frozen=True)
class SimulationResult:
    """Steady-state response of a batch of scenarios (docs/MODEL.md section 4).

    Attributes
    ----------
    speed_rpm, stiffness_factor, damping_factor : ndarray, (B,)
        The scenarios.
    contact_stiffness : float
        The nominal k_b [N/m^1.5] (scenario b used stiffness_factor[b] times it).
    rms : ndarray, (B,)
        rms of the measured acceleration [m/s^2] over the record (mean removed,
        band-passed when the params set a band).
    rms_halves : ndarray, (B, 2)
        rms of the first and second half of the record [m/s^2].
    stationary : ndarray of bool, (B,)
        The halves agree within STATIONARITY_TOLERANCE.
    record : ndarray or None, (B, n)
        The measured acceleration [m/s^2] at ``record_rate_hz`` when asked for.
    record_rate_hz : float or None
    equilibrium : ndarray, complex, (n_body, B)
        Static-equilibrium positions z = x + i y [m] the run started from.
    """

    speed_rpm: np.ndarray
    stiffness_factor: np.ndarray
    damping_factor: np.ndarray
    contact_stiffness: float
    rms: np.ndarray
    rms_halves: np.ndarray
    stationary: np.ndarray
    record: np.ndarray | None
    record_rate_hz: float | None
    equilibrium: np.ndarray


def _split(n: int, parts: int) -> list[slice]:
    """Contiguous slices of nearly equal length covering range(n)."""
    edges = np.linspace(0, n, min(parts, n) + 1).round().astype(int)
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def simulate(
    design: BearingDesign,
    params: ModelParams,
    speed_rpm: np.ndarray | float,
    stiffness_factor: np.ndarray | float = 1.0,
    damping_factor: np.ndarray | float = 1.0,
    *,
    keep_record: bool = False,
    output_rate_hz: float | None = None,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
    n_parts: int | None = None,
    kernel: str = "auto",
) -> SimulationResult:
    """Simulate a batch of scenarios from static equilibrium and take the rms.

    Settle for ``params.settle`` s, then record ``round(params.record fs_sim)``
    samples of the measured acceleration (housing y, or bearing 1 y without a
    housing) at t_n = settle + n dt, from the first RK4 stage of step n
    (docs/MODEL.md section 4).

    Parameters
    ----------
    design : BearingDesign
    params : ModelParams
    speed_rpm, stiffness_factor, damping_factor : array_like
        Broadcast together into B scenarios.
    keep_record : bool
        Return the measured acceleration as well.
    output_rate_hz : float, optional
        Rate of the returned record; decimated from fs_sim with an anti-alias
        filter (``scipy.signal.resample_poly``), never by dropping samples.
    progress : callable, optional
        Called with the fraction of RK4 steps done.
    executor : concurrent.futures.Executor, optional
        Runs the parts of the batch (e.g. a process per core); None runs here.
    n_parts : int, optional
        How many parts to split the batch into (default: the CPU count with an
        executor, else 1).
    kernel : {"auto", "numpy", "compiled"}
        The RK4 implementation (:mod:`engine.dynamics`): "compiled" needs numba,
        "auto" uses it when it can be imported. Both give the same results to
        rounding (~1e-12 relative).

    Returns
    -------
    SimulationResult

    Raises
    ------
    ParameterError
        A record shorter than 4 samples, or an integration that diverged (the
        message names the fs_sim_hz the design needs).

    Examples
    --------
    Two speeds of the paper's bearing, a short settle and record:

    >>> from dataclasses import replace
    >>> from engine.design import BearingDesign
    >>> from engine.dynamics import DEFAULT_PARAMS
    >>> short = replace(DEFAULT_PARAMS, settle=0.01, record=0.004)
    >>> result = simulate(BearingDesign(), short, [3000.0, 3815.0], kernel="numpy")
    >>> result.rms.shape, bool((result.rms > 0).all())
    ((2,), True)
    """
    kernel = resolve_kernel(kernel)  # here, so that every part runs the same one
    model = build_batch(design, params, speed_rpm, stiffness_factor, damping_factor)
    n_settle, n_rec = _step_counts(params)
    equilibrium = static_equilibrium(model)
    state = np.stack((equilibrium, np.zeros_like(equilibrium)))
    output_body = 0 if model.housing is None else 2
    if n_parts is None:
        n_parts = (os.cpu_count() or 1) if executor is not None else 1
    dt = 1.0 / params.fs_sim
    parts = [
        SubBatch(model.take(s), np.ascontiguousarray(state[:, :, s]), 0, dt, output_body)
        for s in _split(model.size, n_parts)
    ]
    if kernel == "compiled" and executor is not None:
        # Compile (or load from the disk cache) here first, so that the workers find
        # the cache written and only load it, instead of each compiling at once.
        warm_up_compiled_kernel()
    record = _run(parts, n_settle, n_settle + n_rec, kernel, executor, progress)
    if not np.isfinite(record).all():
        raise _diverged(design, params)
    return _result(design, params, model, record, equilibrium, keep_record, output_rate_hz)


def _step_counts(params: ModelParams) -> tuple[int, int]:
    """(settling steps, recorded steps) at fs_sim: round(settle fs), round(record fs)."""
    n_settle = int(round(params.settle * params.fs_sim))
    n_rec = int(round(params.record * params.fs_sim))
    if n_rec < 4:
        raise ParameterError("record_s", "the record must hold at least 4 samples at fs_sim_hz")
    return n_settle, n_rec


def _run(
    parts: list[SubBatch],
    n_settle: int,
    n_total: int,
    kernel: str,
    executor: Executor | None,
    progress: Callable[[float], None] | None,
) -> np.ndarray:
    """Advance every part by ``n_total`` steps in segments of :data:`SEGMENT_STEPS`.

    Returns the record of the whole batch from step ``n_settle`` on, (B, n_total - n_settle).
    """
    records: list[list[np.ndarray]] = [[] for _ in parts]
    done = 0
    while done < n_total:
        n = min(SEGMENT_STEPS, n_total - done)
        if executor is None:
            results = [advance(p, n, n_settle, kernel) for p in parts]
        else:
            futures = [executor.submit(advance, p, n, n_settle, kernel) for p in parts]
            results = [f.result() for f in futures]
        parts = [p for p, _ in results]
        for chunks, (_, rec) in zip(records, results, strict=True):
            chunks.append(rec)
        done += n
        if progress is not None:
            progress(done / n_total)
    return np.concatenate([np.concatenate(c, axis=1) for c in records], axis=0)


def _diverged(design: BearingDesign, params: ModelParams) -> ParameterError:
    """The error of a run whose record is not finite: fs_sim too low for the design."""
    # Explicit RK4 is stable only for omega dt < 2.8; the contact modes sit at kHz.
    fastest = float(linearised_modes(design, params)[0].max())
    return ParameterError(
        "fs_sim_hz",
        f"the integration diverged at {params.fs_sim:g} Hz; the fastest mode of this "
        f"design is near {fastest:.0f} Hz, so use fs_sim_hz of at least {10 * fastest:.0f}",
    )


def _result(
    design: BearingDesign,
    params: ModelParams,
    model: BatchModel,
    record: np.ndarray,
    equilibrium: np.ndarray,
    keep_record: bool,
    output_rate_hz: float | None,
) -> SimulationResult:
    """rms, rms of the record's halves and stationarity of a finished run (docs/MODEL.md s. 4)."""
    fs = params.fs_sim
    half = record.shape[1] // 2
    rms = signal_rms(record, fs, params.band)
    halves = np.stack(
        (
            signal_rms(record[:, :half], fs, params.band),
            signal_rms(record[:, half:], fs, params.band),
        ),
        axis=1,
    )
    spread = np.abs(halves[:, 0] - halves[:, 1]) / np.maximum(halves.max(axis=1), 1e-300)
    out_record, out_rate = None, None
    if keep_record:
        out_record, out_rate = record, fs
        if output_rate_hz is not None and output_rate_hz != fs:
            out_record, out_rate = decimate(record, fs, output_rate_hz)
    return SimulationResult(
        speed_rpm=model.speed_rpm,
        stiffness_factor=model.k_b / contact_stiffness(design),
        damping_factor=model.chi / params.contact_damping_factor
        if params.contact_damping_factor
        else np.ones(model.size),
        contact_stiffness=contact_stiffness(design),
        rms=rms,
        rms_halves=halves,
        stationary=spread <= STATIONARITY_TOLERANCE,
        record=out_record,
        record_rate_hz=out_rate,
        equilibrium=equilibrium,
    )


def decimate(x: np.ndarray, rate_hz: float, output_rate_hz: float) -> tuple[np.ndarray, float]:
    """Resample along the last axis with an anti-alias FIR (``scipy.signal.resample_poly``).

    Returns
    -------
    (ndarray, float)
        The resampled signal and its exact rate [Hz] (the ratio is rounded to a
        fraction with denominator <= 1000).

    Examples
    --------
    >>> y, rate = decimate(np.zeros((2, 5000)), 50e3, 20e3)
    >>> y.shape, rate
    ((2, 2000), 20000.0)
    """
    ratio = Fraction(output_rate_hz / rate_hz).limit_denominator(1000)
    if ratio <= 0:
        raise ValueError("output rate must be > 0")
    y = _signal.resample_poly(x, ratio.numerator, ratio.denominator, axis=-1)
    return y, rate_hz * ratio.numerator / ratio.denominator
