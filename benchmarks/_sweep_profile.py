"""Profile of ours in the sweep benchmark: what an RK4 step costs and where a sweep's time goes.

CPU time per RK4 step against batch size for each kernel, with a straight-line
fit of fixed and per-scenario cost; the cost of small numpy operations (the
numpy kernel's overhead); and the share of a compiled sweep spent in the RK4
itself. All through public engine functions (:mod:`benchmarks._sweep_engine`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from benchmarks._sweep_engine import KERNELS, rk4_steps, segment_steps
from benchmarks._sweep_host import log
from benchmarks._sweep_lines import LineProfile, line_profile
from benchmarks._sweep_runs import Workload, batch_of
from engine.design import BearingDesign
from engine.dynamics import BatchModel, ModelParams
from engine.sweep import sweep


def cpu_per_step(
    model: BatchModel, eq: np.ndarray, sizes: list[int], dt: float, repeats: int, kernel: str
) -> dict[int, float]:
    """CPU seconds per RK4 step of ``kernel`` at each batch size, best of ``repeats``."""
    out = {}
    for size in sizes:
        sub, state = batch_of(model, eq, size)
        if kernel == "numpy":
            n = int(max(100, min(2000, 150_000 // size)))
        else:  # ~0.2 s per run, with at least one whole segment's worth of steps
            n = int(max(segment_steps(), min(100_000, 500_000 // size)))
        rk4_steps(sub, state, dt, 20, kernel)  # warm
        best = math.inf
        for _ in range(repeats):
            t0 = time.process_time()  # CPU time: the other jobs on the machine do not count
            rk4_steps(sub, state, dt, n, kernel)
            best = min(best, (time.process_time() - t0) / n)
        out[size] = best
    return out


def fixed_and_per_scenario_cost(per_step: dict[int, float]) -> tuple[float, float]:
    """(a, b) of the straight line t(B) = a + b B through CPU seconds per step against B."""
    sizes = sorted(per_step)
    slope, intercept = np.polyfit(np.array(sizes, float), np.array([per_step[s] for s in sizes]), 1)
    return float(intercept), float(slope)


def numpy_call_costs() -> tuple[float, float, float]:
    """CPU seconds of: one small complex binary op, one small float op, one complex element.

    The small ops are on the engine's shapes at B = 1 ((2, 2, 6, 1) x (2, 1, 6, 1)
    complex; (6, 1) float); the element cost is the slope of a complex multiply of
    (2, 2, 6, 2000) x (2, 1, 6, 2000).
    """

    def cost(x, y, n):
        best = math.inf
        for _ in range(5):
            t0 = time.process_time()
            for _ in range(n):
                x * y  # noqa: B018
            best = min(best, (time.process_time() - t0) / n)
        return best

    small = cost(np.ones((2, 2, 6, 1), complex), np.ones((2, 1, 6, 1), complex), 20000)
    small_float = cost(np.ones((6, 1)), np.ones((6, 1)), 20000)
    big_a, big_b = np.ones((2, 2, 6, 2000), complex), np.ones((2, 1, 6, 2000), complex)
    big = cost(big_a, big_b, 200)
    return small, small_float, (big - small) / big_a.size


def rk4_share_of_sweep(
    design: BearingDesign,
    params: ModelParams,
    speeds: np.ndarray,
    factors: np.ndarray,
    model: BatchModel,
    eq: np.ndarray,
    n_steps: int,
) -> tuple[float, float]:
    """(CPU s of one compiled sweep in this process, CPU s of its RK4 alone).

    The RK4 alone is the engine's integrator with the compiled kernel on the
    sweep's own batch (``model``, from its static equilibrium ``eq``) over the same
    ``n_steps``, timed right after the sweep, nothing recorded.
    """
    c0 = time.process_time()
    sweep(design, params, speeds, factors, kernel="compiled")
    sweep_cpu = time.process_time() - c0
    state = np.stack((eq, np.zeros_like(eq)))
    c0 = time.process_time()
    rk4_steps(model, state, 1.0 / params.fs_sim, n_steps, "compiled")
    return sweep_cpu, time.process_time() - c0


@dataclass(frozen=True)
class StepProfile:
    """What an RK4 step of ours costs.

    Attributes
    ----------
    sizes : list of int
        Batch sizes B measured.
    per_step : dict
        kernel -> B -> CPU seconds per step.
    fit : dict
        kernel -> (a, b) of t(B) = a + b B [s, s per scenario].
    small_op, small_float_op, per_elem : float
        CPU seconds of one small complex and float numpy operation, and per
        element of a large complex multiply.
    lines : dict
        B -> the numpy kernel's line profile, or the exception that stopped it.
    """

    sizes: list[int]
    per_step: dict[str, dict[int, float]]
    fit: dict[str, tuple[float, float]]
    small_op: float
    small_float_op: float
    per_elem: float
    lines: dict[int, LineProfile | Exception]


def line_profiles(work: Workload, sizes: list[int]) -> dict[int, LineProfile | Exception]:
    """The numpy kernel's line profile at each batch size (60 steps at B = 1, else 20)."""
    profiles: dict[int, LineProfile | Exception] = {}
    for size in sizes:
        try:
            profiles[size] = line_profile(
                work.model, work.eq, work.dt, size, 20 if size > 1 else 60
            )
        except Exception as exc:  # the engine changed shape: say so, do not fail the benchmark
            profiles[size] = exc
    return profiles


def profile_ours(work: Workload, quick: bool, n_workers: int) -> StepProfile:
    """Time per step against batch size, numpy's call costs, and the line profiles."""
    n_scen = work.n_scen
    log("profile: time per step against batch size")
    sizes = [1, 16, 64, n_scen // n_workers, n_scen, 1000] if not quick else [1, 16, n_scen]
    sizes = sorted(set(sizes))
    per_step = {k: cpu_per_step(work.model, work.eq, sizes, work.dt, 3, k) for k in KERNELS}
    fit = {k: fixed_and_per_scenario_cost(per_step[k]) for k in KERNELS}
    small_op, small_float_op, per_elem = numpy_call_costs()
    log("profile: line-level timing of the numpy kernel")
    lines = line_profiles(work, [1, n_scen] if not quick else [n_scen])
    return StepProfile(sizes, per_step, fit, small_op, small_float_op, per_elem, lines)
