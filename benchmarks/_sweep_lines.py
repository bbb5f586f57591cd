"""Line-level timing of the engine's numpy RK4 (the reference kernel), for the sweep benchmark.

The source of the module that holds the numpy RK4 is read through its module
object, every statement inside a function is wrapped in a timer, and the result
is executed as a separate copy of that module: the engine itself is not
changed. The copy's public entry point runs the same steps as the engine's, and
must reproduce the engine's state bit for bit.
"""

from __future__ import annotations

import ast
import math
import time
from dataclasses import dataclass

import numpy as np

from benchmarks._sweep_engine import (
    NUMPY_ENTRY,
    numpy_kernel_source,
    plain_numpy_rk4,
    run_numpy_rk4,
)
from benchmarks._sweep_runs import batch_of
from engine.dynamics import BatchModel

LINE_RUNS = 15  # line profile: best of this many short runs per line
TICK_STEPS = 10  # steps of the run that counts executions per statement


class _Instrument:
    """Wrap every simple statement of every function in a timer.

    ``_bench_acc[k] += perf_counter() difference`` around statement k; compound
    statements (for, while, if, with) are not timed themselves, their bodies are.
    """

    def __init__(self) -> None:
        self.keys: list[tuple[str, int]] = []  # (function, line) per timed statement
        self.ops: list[int] = []  # operators and calls in the statement (array operations)
        self.stack: list[str] = []

    def _timed(self, stmt: ast.stmt) -> list[ast.stmt]:
        k = len(self.keys)
        self.keys.append((".".join(self.stack), stmt.lineno))
        self.ops.append(
            sum(
                isinstance(n, ast.BinOp | ast.AugAssign | ast.UnaryOp | ast.Call)
                for n in ast.walk(stmt)
            )
        )
        start = ast.parse("_bt0 = _bench_pc()").body
        stop = ast.parse(f"_bench_acc[{k}] += _bench_pc() - _bt0").body
        if isinstance(stmt, ast.Return) and stmt.value is not None:
            keep = ast.Assign(targets=[ast.Name("_bret", ast.Store())], value=stmt.value)
            ret = ast.Return(value=ast.Name("_bret", ast.Load()))
            return [*start, keep, *stop, ret]
        return [*start, stmt, *stop]

    def body(self, body: list[ast.stmt], in_class: bool = False) -> list[ast.stmt]:
        out: list[ast.stmt] = []
        for stmt in body:
            if isinstance(stmt, ast.FunctionDef | ast.ClassDef):
                self.stack.append(stmt.name)
                stmt.body = self.body(stmt.body, in_class=isinstance(stmt, ast.ClassDef))
                self.stack.pop()
                out.append(stmt)
            elif not self.stack or in_class:
                out.append(stmt)  # module or class level: runs once, not timed
            elif isinstance(stmt, ast.For | ast.While | ast.If | ast.With):
                stmt.body = self.body(stmt.body)
                if getattr(stmt, "orelse", None):
                    stmt.orelse = self.body(stmt.orelse)
                out.append(stmt)
            elif isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
                out.append(stmt)  # docstring
            else:
                out.extend(self._timed(stmt))
        return out


class _Ticks:
    """Stands in for the timer accumulator to count executions per statement."""

    def __init__(self, n: int) -> None:
        self.n = [0] * n

    def __getitem__(self, k: int) -> float:
        return 0.0

    def __setitem__(self, k: int, v: float) -> None:
        self.n[k] += 1


@dataclass(frozen=True)
class LineProfile:
    """Per-statement time of the numpy RK4, per step.

    Attributes
    ----------
    rows : list of tuple
        (function, line, source text, seconds per step, executions per step,
        operators and calls in the statement); times of lines that call other
        functions of the module are inclusive.
    instrumented, plain : float
        Seconds per step with the timers, and of the engine's own code.
    loop : str
        The function that holds the RK4 loop (statements run once per step).
    entry : str
        The public function the runs call (its lines hold all the rest).
    source_file : str
        The file whose functions were timed.
    """

    rows: list[tuple[str, int, str, float, float, int]]
    instrumented: float
    plain: float
    loop: str
    entry: str
    source_file: str


def instrumented_copy() -> tuple[dict, _Instrument, list[str], str]:
    """The numpy RK4's module executed from its source with a timer on every statement.

    Returns (the copy's namespace, the instrumentation, the source lines, the file).
    ``namespace["_bench_acc"]`` holds the seconds per timed statement.
    """
    source, filename, name, package = numpy_kernel_source()
    tree = ast.parse(source)
    inst = _Instrument()
    tree.body = inst.body(tree.body)
    code = compile(ast.fix_missing_locations(tree), filename, "exec")
    ns = {"__name__": name, "__file__": filename, "__package__": package}
    ns.update(_bench_pc=time.perf_counter, _bench_acc=[0.0] * len(inst.keys))
    exec(code, ns)  # noqa: S102
    return ns, inst, source.splitlines(), filename


def best_seconds_per_line(
    ns: dict, n_lines: int, sub: BatchModel, state: np.ndarray, dt: float, n_steps: int
) -> tuple[list[float], float, np.ndarray]:
    """Best of :data:`LINE_RUNS` runs of the copy, per statement; (times, s per step, state).

    Best of many short runs per line: preemption by other jobs only ever adds time,
    and a short run is often not preempted at a given line.
    """
    best_lines = [math.inf] * n_lines
    instrumented = math.inf
    for _ in range(LINE_RUNS):
        acc = [0.0] * n_lines
        ns["_bench_acc"] = acc
        t0 = time.perf_counter()
        advanced = run_numpy_rk4(ns, sub, state, dt, n_steps)
        instrumented = min(instrumented, (time.perf_counter() - t0) / n_steps)
        best_lines = [min(b, a) for b, a in zip(best_lines, acc, strict=True)]
    return best_lines, instrumented, advanced


def plain_seconds_per_step(
    sub: BatchModel, state: np.ndarray, dt: float, n_steps: int
) -> tuple[float, np.ndarray]:
    """Best of :data:`LINE_RUNS` runs of the engine's own numpy RK4; (s per step, state)."""
    plain_t = math.inf
    for _ in range(LINE_RUNS):
        t0 = time.perf_counter()
        plain = plain_numpy_rk4(sub, state, dt, n_steps)
        plain_t = min(plain_t, (time.perf_counter() - t0) / n_steps)
    return plain_t, plain


def executions_per_step(
    ns: dict, n_lines: int, sub: BatchModel, state: np.ndarray, dt: float
) -> list[float]:
    """How often each statement runs per RK4 step (a run of :data:`TICK_STEPS` steps)."""
    ticks = _Ticks(n_lines)
    ns["_bench_acc"] = ticks
    run_numpy_rk4(ns, sub, state, dt, TICK_STEPS)
    return [n / TICK_STEPS for n in ticks.n]


def loop_function(rows: list[tuple[str, int, str, float, float, int]]) -> str:
    """The function whose statements run once per step (the RK4 loop), by time."""
    once = {}
    for fname, _, _, sec, calls, _ in rows:
        if calls == 1:
            once[fname] = once.get(fname, 0.0) + sec
    return max(once, key=once.get, default=NUMPY_ENTRY)


def line_profile(
    model: BatchModel, eq: np.ndarray, dt: float, size: int, n_steps: int
) -> LineProfile:
    """Per-line time per RK4 step of the engine's numpy RK4 (its loop and all it calls).

    Runs ``n_steps`` steps of ``size`` scenarios of ``model`` from rest at ``eq``,
    step ``dt`` [s].
    """
    ns, inst, src_lines, filename = instrumented_copy()
    n_lines = len(inst.keys)
    sub, state = batch_of(model, eq, size)
    run_numpy_rk4(ns, sub, state, dt, 20)  # warm
    times, instrumented, advanced = best_seconds_per_line(ns, n_lines, sub, state, dt, n_steps)
    plain_t, plain = plain_seconds_per_step(sub, state, dt, n_steps)
    if not np.array_equal(advanced, plain):
        raise RuntimeError("instrumented engine code does not reproduce the engine")
    calls = executions_per_step(ns, n_lines, sub, state, dt)
    rows = [
        (fname, lineno, src_lines[lineno - 1].strip(), times[k] / n_steps, calls[k], inst.ops[k])
        for k, (fname, lineno) in enumerate(inst.keys)
        if calls[k] > 0
    ]
    return LineProfile(rows, instrumented, plain_t, loop_function(rows), NUMPY_ENTRY, filename)
