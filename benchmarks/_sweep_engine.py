"""Where the sweep benchmark reaches into the engine's RK4: one small function per use.

Everything else of the benchmark calls the engine's documented public functions
(``engine.sweep.sweep``, ``engine.dynamics.build_batch``, ``static_equilibrium``,
``accelerations``); what depends on how the RK4 kernels are laid out (which module
holds the numpy reference loop, how the compiled kernel is loaded) is here, so that
a change of the engine's layout is adapted in this file alone.
"""

from __future__ import annotations

import inspect
from types import ModuleType

import numpy as np

from engine import dynamics
from engine.dynamics import BatchModel

KERNELS = ("compiled", "numpy")  # engine.dynamics kernels measured, the default first
KERNEL_LABEL = {"compiled": "compiled kernel", "numpy": "numpy kernel"}
COMPILED_SOURCE = "engine/dynamics/_rk4_numba.py"  # the compiled kernel's file, for the report
NUMPY_KERNEL_NAME = "engine.dynamics.NumpyKernel"  # the numpy right-hand side, for the report
RK4_FUNCTION = "engine.dynamics.integrate"  # what rk4_steps calls, for the report
NUMPY_ENTRY = "advance_numpy"  # the public function of the numpy module the line profile runs
# How FIRST_USE_SCRIPT loads and first calls the compiled kernel, for the report.
FIRST_USE_STEPS = (
    "`engine.dynamics.compiled_kernel_available()`, which imports the kernel's module, then "
    "`engine.dynamics.warm_up_compiled_kernel()`, a one-step call"
)

# A fresh process's first use of the compiled kernel: its import (numba included), then
# its first call; prints the wall and CPU seconds of each as JSON. engine.dynamics itself
# is imported before the clock starts (it does not import numba).
FIRST_USE_SCRIPT = """
import json, time
import numpy
from engine import dynamics
t0, c0 = time.perf_counter(), time.process_time()
assert dynamics.compiled_kernel_available()
t1, c1 = time.perf_counter(), time.process_time()
dynamics.warm_up_compiled_kernel()
t2, c2 = time.perf_counter(), time.process_time()
print(json.dumps({"import": [t1 - t0, c1 - c0], "first_call": [t2 - t1, c2 - c1]}))
"""


def tasks_per_part() -> int:
    """Tasks ``engine.dynamics.simulate`` sends each part of a split batch out as."""
    return dynamics.TASKS_PER_PART


def segment_steps() -> int:
    """RK4 steps ``engine.dynamics.simulate`` advances between two hand-overs of its parts."""
    return dynamics.SEGMENT_STEPS


def warm_up_compiled_kernel() -> None:
    """Compile the compiled kernel, or load it from numba's disk cache (a one-step call)."""
    dynamics.warm_up_compiled_kernel()


def rk4_steps(
    model: BatchModel, state: np.ndarray, dt: float, n_steps: int, kernel: str
) -> np.ndarray:
    """The engine's RK4 over ``n_steps`` of ``dt`` [s] with ``kernel``, nothing recorded.

    Parameters
    ----------
    model : BatchModel
    state : ndarray, complex, (2, n_body, B)
        Positions [m] and velocities [m/s] at t = 0.
    dt : float
        Step [s].
    n_steps : int
    kernel : {"compiled", "numpy"}

    Returns
    -------
    ndarray, complex, (2, n_body, B)
        The state after ``n_steps``.
    """
    return dynamics.integrate(model, state, dt, n_steps, kernel=kernel)


def numpy_kernel_module() -> ModuleType:
    """The module that defines the numpy RK4 loop and its right-hand side.

    Found from the public function (``engine.dynamics.advance_numpy``), whichever
    module of the package holds it.
    """
    module = inspect.getmodule(getattr(dynamics, NUMPY_ENTRY))
    if module is None:
        raise RuntimeError(f"no module found for engine.dynamics.{NUMPY_ENTRY}")
    return module


def numpy_kernel_source() -> tuple[str, str, str, str | None]:
    """(source, file name, module name, package) of :func:`numpy_kernel_module`."""
    module = numpy_kernel_module()
    return inspect.getsource(module), module.__file__ or "", module.__name__, module.__package__


def run_numpy_rk4(
    namespace: dict, model: BatchModel, state: np.ndarray, dt: float, n_steps: int
) -> np.ndarray:
    """The numpy RK4 of a namespace executed from :func:`numpy_kernel_source`; the state.

    ``n_steps`` from step 0, every step recorded (the y acceleration of the last
    body), as ``engine.dynamics.simulate`` records. ``namespace`` is an instrumented
    copy of the module's dict (see :func:`plain_numpy_rk4` for the engine's own).
    """
    state, _ = namespace[NUMPY_ENTRY](model, state, 0, n_steps, 0, dt, model.n_body - 1)
    return state


def plain_numpy_rk4(model: BatchModel, state: np.ndarray, dt: float, n_steps: int) -> np.ndarray:
    """The engine's own numpy RK4, as :func:`run_numpy_rk4` runs the copy; the state."""
    state, _ = dynamics.advance_numpy(model, state, 0, n_steps, 0, dt, model.n_body - 1)
    return state
