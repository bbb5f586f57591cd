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

from engine import dynamics, rk4_compiled
from engine.dynamics import BatchModel

KERNELS = ("compiled", "numpy")  # engine.dynamics kernels measured, the default first
KERNEL_LABEL = {"compiled": "compiled kernel", "numpy": "numpy kernel"}
COMPILED_SOURCE = "engine/rk4_compiled.py"  # the compiled kernel's file, as the report names it
COMPILED_MODULE = "engine.rk4_compiled"  # the module FIRST_USE_SCRIPT imports
RK4_FUNCTION = "engine.dynamics.integrate"  # what rk4_steps calls, as the report names it
NUMPY_KERNEL_NAME = "engine.dynamics._Kernel"  # the numpy right-hand side, as the report names it
NUMPY_ENTRY = "integrate"  # the public function of the numpy module the line profile runs

# A fresh process's first use of the compiled kernel: its import (numba included), then
# its first call; prints the wall and CPU seconds of each as JSON.
FIRST_USE_SCRIPT = """
import json, time
import numpy
t0, c0 = time.perf_counter(), time.process_time()
from engine import rk4_compiled
t1, c1 = time.perf_counter(), time.process_time()
rk4_compiled.warm_up()
t2, c2 = time.perf_counter(), time.process_time()
print(json.dumps({"import": [t1 - t0, c1 - c0], "first_call": [t2 - t1, c2 - c1]}))
"""


def segment_steps() -> int:
    """RK4 steps ``engine.dynamics.simulate`` advances between two hand-overs of its parts."""
    return dynamics.SEGMENT_STEPS


def warm_up_compiled_kernel() -> None:
    """Compile the compiled kernel, or load it from numba's disk cache (a one-step call)."""
    rk4_compiled.warm_up()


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
    """The public module whose source holds the numpy RK4 loop and its right-hand side."""
    return dynamics


def numpy_kernel_source() -> tuple[str, str, str, str | None]:
    """(source, file name, module name, package) of :func:`numpy_kernel_module`."""
    module = numpy_kernel_module()
    return inspect.getsource(module), module.__file__ or "", module.__name__, module.__package__


def run_numpy_rk4(
    namespace: dict, model: BatchModel, state: np.ndarray, dt: float, n_steps: int
) -> np.ndarray:
    """The numpy RK4 of a namespace executed from :func:`numpy_kernel_source`; the state.

    ``namespace`` is the module's own dict or an instrumented copy of it, so that
    the line profile and the plain run call the same entry point.
    """
    return namespace[NUMPY_ENTRY](model, state, dt, n_steps, kernel="numpy")
