"""The timed runs of the sweep benchmark: the workload, the pool, the interleaved rounds.

One round is: for each kernel, ours in one process then split over a spawn pool;
then (b) the C RK4; then (a) solve_ivp on the subset. The rounds are interleaved
because other jobs share the machine; wall and CPU seconds are kept for each.
"""

from __future__ import annotations

import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from benchmarks._sweep_c import time_c_rk4
from benchmarks._sweep_engine import KERNELS, warm_up_compiled_kernel
from benchmarks._sweep_host import log, proc_cpu
from benchmarks._sweep_ivp import solve_scenario_ivp
from engine.design import BearingDesign
from engine.dynamics import DEFAULT_PARAMS, BatchModel, ModelParams, build_batch, static_equilibrium
from engine.sweep import SweepResult, parse_speeds, sweep


@dataclass(frozen=True)
class Workload:
    """The default sweep (or the quick one) as the benchmark runs it, and its batch.

    ``model`` is the sweep's batch in its order (factor-major), ``eq`` its static
    equilibrium (for (b) and the profile), ``picks`` the scenarios solve_ivp runs:
    spread over speed, alternating factor.
    """

    design: BearingDesign
    params: ModelParams
    speeds: np.ndarray
    factors: np.ndarray
    model: BatchModel
    eq: np.ndarray
    eq_seconds: float
    picks: list[int]

    @property
    def fs(self) -> float:
        return self.params.fs_sim

    @property
    def dt(self) -> float:
        return 1.0 / self.params.fs_sim

    @property
    def n_settle(self) -> int:
        return int(round(self.params.settle * self.fs))

    @property
    def n_rec(self) -> int:
        return int(round(self.params.record * self.fs))

    @property
    def n_steps(self) -> int:
        return self.n_settle + self.n_rec

    @property
    def n_scen(self) -> int:
        return self.model.size

    @property
    def scenario_steps(self) -> int:
        return self.n_scen * self.n_steps


def sweep_workload(quick: bool, n_ivp: int) -> Workload:
    """The benchmark's sweep: 111 speeds x factors (1, 1.5); quick: 12 speeds, 0.02 s records."""
    params = DEFAULT_PARAMS
    speeds = parse_speeds("2160:4800:24")
    factors = np.array([1.0, 1.5])
    if quick:
        speeds = parse_speeds("2160:4800:240")
        params = replace(params, settle=0.02, record=0.02)
    design = BearingDesign()
    model = build_batch(design, params, speeds[None, :], factors[:, None])
    t0 = time.perf_counter()
    eq = static_equilibrium(model)
    eq_seconds = time.perf_counter() - t0
    s_idx = [int(round(i)) for i in np.linspace(0, speeds.size - 1, n_ivp)]
    picks = [(k % factors.size) * speeds.size + s for k, s in enumerate(s_idx)]
    return Workload(design, params, speeds, factors, model, eq, eq_seconds, picks)


def batch_of(model: BatchModel, eq: np.ndarray, size: int) -> tuple[BatchModel, np.ndarray]:
    """A batch of ``size`` scenarios cycled from ``model``, at rest at its equilibrium ``eq``."""
    idx = np.arange(size) % model.size
    sub = model.take(idx)
    z = eq[:, idx]
    return sub, np.stack((z, np.zeros_like(z)))


def _warm(_: int) -> int:
    """In a pool worker: import the engine and load the compiled kernel; the worker's pid."""
    warm_up_compiled_kernel()  # loads the compiled kernel from the disk cache
    time.sleep(0.2)
    return os.getpid()


def start_warm_pool(n_workers: int) -> tuple[ProcessPoolExecutor, set[int], float]:
    """A spawn pool of ``n_workers`` with every worker started and warmed.

    Returns (the pool, the workers' pids, wall seconds it took).
    """
    t0 = time.perf_counter()
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=get_context("spawn"))
    pids: set[int] = set()
    for _ in range(20):  # until every worker has started (they start on demand)
        pids |= set(pool.map(_warm, range(2 * n_workers)))
        if len(pids) >= n_workers:
            break
    return pool, pids, time.perf_counter() - t0


@dataclass
class Rounds:
    """Wall and CPU seconds of every run of every round, and the last results.

    ``m`` holds, per run name, one value per round: ``{kernel}_single``,
    ``{kernel}_split`` (wall), with ``_cpu`` (for the split: the parent's CPU,
    serial, plus the busiest worker's), ``{kernel}_parent_cpu``, ``c``, ``c_cpu``
    (the C loop) and ``c_proc`` (the C subprocess's wall).
    """

    m: dict[str, list[float]]
    ivp_wall: dict[int, list[float]]
    ivp_cpu: dict[int, list[float]]
    worker_cpu: dict[str, list[list[float]]] = field(default_factory=dict)
    ivp_rms: dict[int, float] = field(default_factory=dict)
    ivp_nfev: dict[int, int] = field(default_factory=dict)
    loads: list[float] = field(default_factory=list)
    res: dict[tuple[str, str], SweepResult] = field(default_factory=dict)
    rms_c: np.ndarray | None = None

    @classmethod
    def empty(cls, picks: list[int]) -> Rounds:
        runs = [(k, mode) for k in KERNELS for mode in ("single", "split")]
        m: dict[str, list[float]] = {f"{k}_{mode}{x}": [] for k, mode in runs for x in ("", "_cpu")}
        m.update(c=[], c_cpu=[], c_proc=[], **{f"{k}_parent_cpu": [] for k in KERNELS})
        return cls(
            m,
            {b: [] for b in picks},
            {b: [] for b in picks},
            worker_cpu={k: [] for k in KERNELS},
        )

    def best(self) -> dict[str, float]:
        return {k: min(v) for k, v in self.m.items()}

    def median(self) -> dict[str, float]:
        return {k: statistics.median(v) for k, v in self.m.items()}


def time_ours(
    work: Workload, kernel: str, pool: ProcessPoolExecutor, pids: set[int], rounds: Rounds
) -> set[int]:
    """One sweep in this process, then one split over ``pool``; wall and CPU into ``rounds``."""
    d, p, s, f, m = work.design, work.params, work.speeds, work.factors, rounds.m
    c0, t0 = time.process_time(), time.perf_counter()
    rounds.res[kernel, "single"] = sweep(d, p, s, f, kernel=kernel)
    m[f"{kernel}_single"].append(time.perf_counter() - t0)
    m[f"{kernel}_single_cpu"].append(time.process_time() - c0)
    pids = set(pids) | set(getattr(pool, "_processes", None) or ())
    ordered = sorted(pids)
    w0 = [proc_cpu(pid) for pid in ordered]
    c0, t0 = time.process_time(), time.perf_counter()
    rounds.res[kernel, "split"] = sweep(d, p, s, f, executor=pool, kernel=kernel)
    m[f"{kernel}_split"].append(time.perf_counter() - t0)
    parent = time.process_time() - c0
    workers = [proc_cpu(pid) - w for pid, w in zip(ordered, w0, strict=True)]
    rounds.worker_cpu[kernel].append(workers)
    m[f"{kernel}_parent_cpu"].append(parent)
    m[f"{kernel}_split_cpu"].append(parent + max(workers))
    return pids


def time_c(exe: Path, stdin: str, rounds: Rounds) -> None:
    """One run of the C RK4; its rms and times into ``rounds``."""
    rounds.rms_c, sec, cpu, wall = time_c_rk4(exe, stdin)
    rounds.m["c"].append(sec)
    rounds.m["c_cpu"].append(cpu)
    rounds.m["c_proc"].append(wall)


def time_ivp_subset(work: Workload, rounds: Rounds) -> None:
    """solve_ivp on each scenario of the subset; rms, rhs calls and times into ``rounds``."""
    for b in work.picks:
        c0, t0 = time.process_time(), time.perf_counter()
        rounds.ivp_rms[b], rounds.ivp_nfev[b] = solve_scenario_ivp(
            work.model, b, work.n_settle, work.n_rec, work.dt
        )
        rounds.ivp_wall[b].append(time.perf_counter() - t0)
        rounds.ivp_cpu[b].append(time.process_time() - c0)


def log_round(r: int, repeats: int, rounds: Rounds) -> None:
    """One line on stderr with the times of round ``r``."""
    m, worker_cpu = rounds.m, rounds.worker_cpu
    log(
        f"round {r + 1}/{repeats}: "
        + "; ".join(
            f"{k} single {m[f'{k}_single'][-1]:.2f} s (cpu "
            f"{m[f'{k}_single_cpu'][-1]:.2f}), split {m[f'{k}_split'][-1]:.2f} s "
            f"(cpu parent {m[f'{k}_parent_cpu'][-1]:.2f} + workers "
            f"{', '.join(f'{w:.2f}' for w in worker_cpu[k][-1])})"
            for k in KERNELS
        )
        + f"; C {m['c'][-1]:.2f} s (cpu {m['c_cpu'][-1]:.2f}), solve_ivp subset "
        f"{sum(v[-1] for v in rounds.ivp_wall.values()):.2f} s"
    )


def interleaved_rounds(
    work: Workload,
    pool: ProcessPoolExecutor,
    pids: set[int],
    exe: Path,
    stdin: str,
    repeats: int,
) -> Rounds:
    """``repeats`` rounds of [ours per kernel (one process, split), C, solve_ivp subset]."""
    rounds = Rounds.empty(work.picks)
    for r in range(repeats):
        rounds.loads.append(os.getloadavg()[0])
        for k in KERNELS:
            pids = time_ours(work, k, pool, pids, rounds)
        time_c(exe, stdin, rounds)
        time_ivp_subset(work, rounds)
        log_round(r, repeats, rounds)
    return rounds


@dataclass(frozen=True)
class Agreement:
    """How far the solvers' rms are apart (same physics), from the last round.

    ``kernel_diff``: max |rms ratio - 1| compiled vs numpy; ``c_diff`` and
    ``c_diff_numpy``: per scenario, C vs each kernel; ``split_same``: per kernel,
    whether the split sweep's rms equals the one-process one bit for bit;
    ``ivp_diff``: per subset scenario, solve_ivp's rms ratio - 1 against ours.
    """

    ours_rms: np.ndarray
    kernel_diff: float
    c_diff: np.ndarray
    c_diff_numpy: np.ndarray
    split_same: dict[str, bool]
    ivp_diff: dict[int, float]


def compare_results(work: Workload, rounds: Rounds) -> Agreement:
    """The :class:`Agreement` of the last round's results."""
    res = rounds.res
    ours_rms = res["compiled", "single"].rms.ravel()  # factor-major, as the batch
    numpy_rms = res["numpy", "single"].rms.ravel()
    split_same = {
        k: bool(np.array_equal(res[k, "single"].rms.ravel(), res[k, "split"].rms.ravel()))
        for k in KERNELS
    }
    return Agreement(
        ours_rms=ours_rms,
        kernel_diff=float(np.max(np.abs(ours_rms / numpy_rms - 1.0))),
        c_diff=np.abs(rounds.rms_c / ours_rms - 1.0),
        c_diff_numpy=np.abs(rounds.rms_c / numpy_rms - 1.0),
        split_same=split_same,
        ivp_diff={b: rounds.ivp_rms[b] / ours_rms[b] - 1.0 for b in work.picks},
    )
