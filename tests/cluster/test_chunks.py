"""A sweep and a calibration grid split over the cluster give one process's numbers exactly."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from app.jobs import cluster
from app.simulation import FAST_PARAMS
from engine.calibrate import calibrate
from engine.design import BearingDesign
from engine.dynamics import TASKS_PER_PART, simulate
from engine.sweep import sweep

DESIGN = BearingDesign()
SHORT = replace(FAST_PARAMS, settle=0.12, record=0.02)  # 3500 steps: two segments


@pytest.fixture
def executor(dask_client: Any) -> Any:
    ex = cluster.ClusterExecutor(dask_client)
    yield ex
    ex.shutdown()


def test_chunked_sweep_equals_one_process(executor: Any, dask_client: Any) -> None:
    speeds = np.arange(3000.0, 4600.0, 40.0)
    local = sweep(DESIGN, SHORT, speeds, [1.0, 1.5])
    seen: list[float] = []
    split = sweep(
        DESIGN, SHORT, speeds, [1.0, 1.5], progress=seen.append, executor=executor, n_parts=5
    )
    # The same floating-point operations per scenario: equal to the last bit.
    np.testing.assert_array_equal(split.rms, local.rms)
    np.testing.assert_array_equal(split.rms_halves, local.rms_halves)
    np.testing.assert_array_equal(split.peak_speed_rpm, local.peak_speed_rpm)
    # Progress as each task finishes: 5 parts x TASKS_PER_PART tasks of 4 scenarios.
    assert len(seen) == 5 * TASKS_PER_PART and seen == sorted(seen) and seen[-1] == 1.0
    # Each part ran once and was released: the scheduler keeps nothing to recompute.
    assert _scheduler_forgets_every_task(dask_client)


def _scheduler_forgets_every_task(client: Any, timeout_s: float = 10.0) -> bool:
    """Whether the scheduler holds no task within ``timeout_s`` (a release is a message)."""
    deadline = time.monotonic() + timeout_s
    while client.run_on_scheduler(_task_keys):
        if time.monotonic() > deadline:
            print("still held:", client.run_on_scheduler(_task_keys))
            return False
        time.sleep(0.1)
    return True


def _task_keys(dask_scheduler: Any) -> list[str]:
    return [str(k) for k in dask_scheduler.tasks]


def test_chunked_calibration_equals_one_process(executor: Any) -> None:
    truth = simulate(DESIGN, SHORT, [3650.0, 3815.0, 3960.0], 1.2).rms
    targets = {"1": dict(zip([3650.0, 3815.0, 3960.0], truth.tolist(), strict=True))}
    grid = np.round(np.arange(0.8, 1.61, 0.1), 10)
    local = calibrate(DESIGN, SHORT, targets, factors=grid)
    split = calibrate(
        DESIGN, SHORT, targets, factors=grid, executor=executor, n_parts=executor.total_threads()
    )
    assert split.to_json() == local.to_json()
    assert local.groups["1"].overall_factor == pytest.approx(1.2, abs=0.01)


def test_total_threads_is_the_clusters_size(executor: Any) -> None:
    assert executor.total_threads() == 2


def test_a_task_error_is_the_tasks_own(executor: Any) -> None:
    """A task that raises is that error (not a lost worker), and nothing is retried."""
    calls = executor.submit(_count_calls_then_fail)
    with pytest.raises(ZeroDivisionError):
        calls.result(timeout=30)
    assert not cluster.is_worker_lost(calls.exception())


def _count_calls_then_fail() -> None:
    raise ZeroDivisionError("on purpose")
