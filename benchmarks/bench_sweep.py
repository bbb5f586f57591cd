"""Benchmark of the default speed sweep against solve_ivp and a compiled RK4 (issue 2).

Run from the repository root::

    .venv/bin/python benchmarks/bench_sweep.py            # full run, writes docs/PERFORMANCE.md
    .venv/bin/python benchmarks/bench_sweep.py --quick    # smoke run, prints only

In one run, side by side:

1. ours: ``engine.sweep.sweep`` over 111 speeds (2160-4800 rpm, 24 rpm) x factors
   (1, 1.5) at the default settings, (i) in this process and (ii) with a spawn
   ``ProcessPoolExecutor`` of one process per core passed as ``executor``.
2. (a) ``scipy.integrate.solve_ivp`` (RK45), one scenario at a time, on a
   real-valued scalar right-hand side of MODEL.md section 3, from the engine's
   static equilibrium, rms of the housing y acceleration at t_n = settle + n dt
   (``t_eval``, the accelerations evaluated at those states). A subset of
   scenarios spread over the sweep is timed and scaled to the whole sweep.
3. (b) ``benchmarks/rk4_bearing.c``: the same RK4, dt, start and right-hand side
   in C, built with ``gcc -O2 ... -lm`` into benchmarks/build/, one core.

Then a profile of ours: time per RK4 step against batch size, the fixed
(per numpy call) and per-scenario costs, and a line-level timing of
``accelerations`` and the RK4 loop of ``_advance`` (instrumented from the
engine's own source, so it follows the engine as it changes).

The repeated measurements are interleaved (ours single, ours split, C,
solve_ivp subset, then again), because other jobs share the machine; the
report gives the best and the median of the repeats.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

import numba
import numpy as np
import scipy
from scipy.integrate import solve_ivp

from engine import dynamics, rk4_compiled
from engine.design import BearingDesign
from engine.dynamics import DEFAULT_PARAMS, BatchModel, build_batch, static_equilibrium
from engine.sweep import parse_speeds, sweep

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from benchmarks.perfdoc import replace_section  # noqa: E402

C_SOURCE = Path(__file__).resolve().parent / "rk4_bearing.c"
BUILD_DIR = Path(__file__).resolve().parent / "build"
DOC = ROOT / "docs" / "PERFORMANCE.md"
MARK_BEGIN, MARK_END = "<!-- bench_sweep -->", "<!-- /bench_sweep -->"

# solve_ivp tolerances: the loosest tried that keep its rms within 1 % of ours on the
# subset (checked and reported every run). Positions are ~6e-7 m, the vibration of
# the housing at 2160 rpm ~1e-11 m, so the absolute tolerance must be far below that;
# velocities scale with a 3 kHz reference frequency.
IVP_RTOL = 1e-5
IVP_ATOL_POSITION = 1e-13  # [m]
IVP_ATOL_VELOCITY = IVP_ATOL_POSITION * 2 * math.pi * 3e3  # [m/s]
LINE_RUNS = 15  # line profile: best of this many short runs per line
KERNELS = ("compiled", "numpy")  # engine.dynamics kernels measured, the default first
KERNEL_LABEL = {"compiled": "compiled kernel", "numpy": "numpy kernel"}


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# --- (a) the scalar right-hand side for solve_ivp ---------------------------------
def scalar_rhs(model: BatchModel, b: int):
    """f(t, y) of MODEL.md section 3 for scenario b, real state of 12 values.

    y = (x1, y1, x2, y2, xh, yh, vx1, vy1, vx2, vy2, vxh, vyh). Plain Python floats
    and ``math``: for 12 balls this is ~6x faster per call than numpy on tiny arrays,
    so it is the fair choice for a one-scenario-at-a-time solver.
    """
    base = np.angle(model.ball_phasors[:, :, 0])
    angles = ([float(a) for a in base[0]], [float(a) for a in base[1]])
    wc, kb, chi = float(model.cage_speed[b]), float(model.k_b[b]), float(model.chi[b])
    mb, ks, qs = model.moving_mass, model.shaft_stiffness, model.shaft_damping
    load, cr = model.load, model.clearance
    housing = model.housing
    mh, kh, ch = (
        (1.0, 0.0, 0.0) if housing is None else (housing.mass, housing.stiffness, housing.damping)
    )
    has_h = housing is not None
    cos, sin, sqrt = math.cos, math.sin, math.sqrt

    def contact(angs, wt, u, v, du, dv):
        fx = fy = 0.0
        for a in angs:
            ph = a + wt
            c, s = cos(ph), sin(ph)
            delta = u * c + v * s - cr
            if delta > 0.0:
                rate = du * c + dv * s + wc * (v * c - u * s)  # eq. 7 with d(phi)/dt = omega_c
                f = delta * sqrt(delta) * (kb + chi * rate)  # eq. 9, never tensile
                if f > 0.0:
                    fx += f * c
                    fy += f * s
        return fx, fy

    def rhs(t, y):
        x1, y1, x2, y2, xh, yh, vx1, vy1, vx2, vy2, vxh, vyh = y.tolist()
        if not has_h:
            xh = yh = vxh = vyh = 0.0
        wt = wc * t
        f1x, f1y = contact(angles[0], wt, x1 - xh, y1 - yh, vx1 - vxh, vy1 - vyh)
        f2x, f2y = contact(angles[1], wt, x2 - xh, y2 - yh, vx2 - vxh, vy2 - vyh)
        cx = ks * (x1 - x2) + qs * (vx1 - vx2)
        cy = ks * (y1 - y2) + qs * (vy1 - vy2)
        axh = (f1x + f2x - ch * vxh - kh * xh) / mh if has_h else 0.0
        ayh = (f1y + f2y - ch * vyh - kh * yh) / mh if has_h else 0.0
        return np.array(
            [
                vx1, vy1, vx2, vy2, vxh, vyh,
                (-cx - f1x) / mb, (load - cy - f1y) / mb,
                (cx - f2x) / mb, (load + cy - f2y) / mb,
                axh, ayh,
            ]
        )  # fmt: skip

    return rhs


def real_state(z: np.ndarray) -> np.ndarray:
    """Complex positions (3,) -> real (x1, y1, x2, y2, xh, yh, 0 x 6)."""
    y = np.zeros(12)
    n = z.shape[0]
    y[0 : 2 * n : 2] = z.real
    y[1 : 2 * n : 2] = z.imag
    return y


def check_rhs(model: BatchModel, eq: np.ndarray, picks: list[int]) -> float:
    """Max relative difference of engine.dynamics.accelerations and the scalar rhs."""
    rng = np.random.default_rng(1)
    worst = 0.0
    for b in picks:
        one = model.take(slice(b, b + 1))
        rhs = scalar_rhs(model, b)
        for _ in range(5):
            t = float(rng.uniform(0, 0.01))
            z = eq[:, b] * (1 + 1e-3 * rng.standard_normal(eq.shape[0]))
            dz = 1e-5 * (rng.standard_normal(eq.shape[0]) + 1j * rng.standard_normal(eq.shape[0]))
            acc = dynamics.accelerations(
                one, z[:, None], dz[:, None], np.exp(1j * one.cage_speed * t)
            )[:, 0]
            y = real_state(z)
            y[6 : 6 + 2 * z.size : 2], y[7 : 6 + 2 * z.size : 2] = dz.real, dz.imag
            ref = rhs(t, y)[6 : 6 + 2 * z.size]
            mine = np.empty_like(ref)
            mine[0::2], mine[1::2] = acc.real, acc.imag
            worst = max(worst, float(np.max(np.abs(mine - ref)) / np.max(np.abs(ref))))
    return worst


def engine_rhs(model: BatchModel, b: int):
    """f(t, y) for solve_ivp that wraps engine.dynamics.accelerations at B = 1 (for (a'))."""
    one = model.take(slice(b, b + 1))
    n = one.n_body
    wc = float(one.cage_speed[0])

    def rhs(t, y):
        z = (y[0 : 2 * n : 2] + 1j * y[1 : 2 * n : 2])[:, None]
        v = (y[6 : 6 + 2 * n : 2] + 1j * y[7 : 6 + 2 * n : 2])[:, None]
        acc = dynamics.accelerations(one, z, v, np.array([np.exp(1j * wc * t)]))[:, 0]
        out = np.zeros(12)
        out[: 2 * n : 2], out[1 : 2 * n : 2] = v[:, 0].real, v[:, 0].imag
        out[6 : 6 + 2 * n : 2], out[7 : 6 + 2 * n : 2] = acc.real, acc.imag
        return out

    return rhs


def rhs_call_cost(rhs, y: np.ndarray, n: int = 5000) -> float:
    """CPU seconds per call of a solve_ivp right-hand side (best of 3)."""
    best = math.inf
    for _ in range(3):
        t0 = time.process_time()
        for i in range(n):
            rhs(1e-6 * i, y)
        best = min(best, (time.process_time() - t0) / n)
    return best


def run_ivp(
    model: BatchModel,
    b: int,
    n_settle: int,
    n_rec: int,
    dt: float,
    atol_scale: float = 1.0,
    use_engine: bool = False,
) -> tuple[float, int]:
    """One scenario through solve_ivp (RK45) from its own static equilibrium; (rms, nfev)."""
    single = model.take(slice(b, b + 1))
    z0 = static_equilibrium(single)[:, 0]  # the same start as ours, per scenario
    rhs = engine_rhs(model, b) if use_engine else scalar_rhs(model, b)
    t_rec = (n_settle + np.arange(n_rec)) * dt
    atol = atol_scale * np.r_[np.full(6, IVP_ATOL_POSITION), np.full(6, IVP_ATOL_VELOCITY)]
    sol = solve_ivp(
        rhs, (0.0, t_rec[-1]), real_state(z0), method="RK45", t_eval=t_rec, rtol=IVP_RTOL, atol=atol
    )
    if sol.status != 0:
        raise RuntimeError(f"solve_ivp failed on scenario {b}: {sol.message}")
    out = 11 if model.housing is not None else 7
    a = np.array([rhs(t, sol.y[:, i])[out] for i, t in enumerate(t_rec)])
    return float(np.sqrt(np.mean((a - a.mean()) ** 2))), int(sol.nfev)


# --- (b) the compiled RK4 ------------------------------------------------------------
def build_c() -> tuple[Path, str]:
    """Compile rk4_bearing.c with gcc -O2; (executable, the command used)."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise RuntimeError("gcc not found")
    BUILD_DIR.mkdir(exist_ok=True)
    exe = BUILD_DIR / "rk4_bearing"
    cmd = [gcc, "-O2", "-o", str(exe), str(C_SOURCE), "-lm"]
    subprocess.run(cmd, check=True)
    version = subprocess.run([gcc, "--version"], capture_output=True, text=True).stdout
    return (
        exe,
        f"gcc -O2 -o benchmarks/build/rk4_bearing benchmarks/rk4_bearing.c -lm ({version.splitlines()[0]})",
    )


def c_input(model: BatchModel, eq: np.ndarray, n_settle: int, n_rec: int, dt: float) -> str:
    h = model.housing
    n_b = model.ball_phasors.shape[1]
    head = [
        model.size, n_b, n_settle, n_rec, dt, model.moving_mass, model.shaft_stiffness,
        model.shaft_damping, model.load, model.clearance, int(h is not None),
        h.mass if h else 1.0, h.stiffness if h else 0.0, h.damping if h else 0.0,
    ]  # fmt: skip
    lines = [" ".join(repr(float(v)) if isinstance(v, float) else str(v) for v in head)]
    lines.append(" ".join(repr(float(a)) for a in np.angle(model.ball_phasors[:, :, 0]).ravel()))
    for b in range(model.size):
        y = real_state(eq[:, b])[:6]
        vals = [model.cage_speed[b], model.k_b[b], model.chi[b], *y]
        lines.append(" ".join(repr(float(v)) for v in vals))
    return "\n".join(lines) + "\n"


def run_c(exe: Path, stdin: str) -> tuple[np.ndarray, float, float, float]:
    """(rms per scenario, integration wall s, integration CPU s, subprocess wall s)."""
    t0 = time.perf_counter()
    proc = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    rms, seconds, cpu = [], math.nan, math.nan
    for line in proc.stdout.splitlines():
        parts = line.split()
        if parts[0] == "seconds":
            seconds, cpu = float(parts[1]), float(parts[2])
        else:
            rms.append(float(parts[1]))
    return np.array(rms), seconds, cpu, wall


# --- profile of ours -----------------------------------------------------------------
def integrate_steps(
    model: BatchModel, state: np.ndarray, dt: float, n: int, kernel: str
) -> np.ndarray:
    """The engine's RK4 over n steps with the given kernel (engine.dynamics.integrate)."""
    return dynamics.integrate(model, state, dt, n, kernel=kernel)


def batch_of(model: BatchModel, eq: np.ndarray, size: int) -> tuple[BatchModel, np.ndarray]:
    idx = np.arange(size) % model.size
    sub = model.take(idx)
    z = eq[:, idx]
    return sub, np.stack((z, np.zeros_like(z)))


def time_per_step(model, eq, sizes, dt, repeats, kernel) -> dict[int, float]:
    out = {}
    for size in sizes:
        sub, state = batch_of(model, eq, size)
        if kernel == "numpy":
            n = int(max(100, min(2000, 150_000 // size)))
        else:  # ~0.2 s per run, with at least one whole segment's worth of steps
            n = int(max(dynamics.SEGMENT_STEPS, min(100_000, 500_000 // size)))
        integrate_steps(sub, state, dt, 20, kernel)  # warm
        best = math.inf
        for _ in range(repeats):
            t0 = time.process_time()  # CPU time: the other jobs on the machine do not count
            integrate_steps(sub, state, dt, n, kernel)
            best = min(best, (time.process_time() - t0) / n)
        out[size] = best
    return out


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


def proc_cpu(pid: int) -> float:
    """CPU seconds (user + system) of a process so far, from /proc (Linux)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def git_state() -> str:
    """The commit and whether engine/ has uncommitted changes (the code that was measured)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "engine"], cwd=ROOT, capture_output=True,
            text=True,
        ).stdout.strip()  # fmt: skip
    except OSError:
        return "unknown commit"
    return f"commit {head}" + (" with uncommitted changes in engine/" if dirty else "")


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


def line_profile(model: BatchModel, eq: np.ndarray, dt: float, size: int, n_steps: int):
    """Per-line time per RK4 step of the engine's numpy RK4 (``_advance`` and all it calls).

    The whole of engine/dynamics.py is re-compiled from its source with a timer
    around every statement inside a function, so this follows the engine as it
    changes; the instrumented run must reproduce the engine's state bit for bit.

    Returns (rows, instrumented seconds per step, plain seconds per step), rows as
    (function, line, source text, seconds per step, executions per step, operators
    and calls in the statement); times of lines that call other functions of the
    module are inclusive.
    """
    source = inspect.getsource(dynamics)
    src_lines = source.splitlines()
    tree = ast.parse(source)
    inst = _Instrument()
    tree.body = inst.body(tree.body)
    code = compile(ast.fix_missing_locations(tree), dynamics.__file__, "exec")
    keys = inst.keys
    acc = [0.0] * len(keys)
    ns = {"__name__": dynamics.__name__, "__file__": dynamics.__file__}
    ns.update(_bench_pc=time.perf_counter, _bench_acc=acc)
    exec(code, ns)  # noqa: S102

    sub, state = batch_of(model, eq, size)
    output_body = sub.n_body - 1
    part = ns["_Part"](sub, state, 0, dt, output_body)
    ns["_advance"](part, 20, 0, "numpy")  # warm
    # Best of many short runs per line: preemption by other jobs only ever adds time,
    # and a short run is often not preempted at a given line.
    best_lines = [math.inf] * len(keys)
    instrumented = math.inf
    for _ in range(LINE_RUNS):
        acc[:] = [0.0] * len(keys)
        t0 = time.perf_counter()
        advanced, _ = ns["_advance"](part, n_steps, 0, "numpy")
        instrumented = min(instrumented, (time.perf_counter() - t0) / n_steps)
        best_lines = [min(b, a) for b, a in zip(best_lines, acc, strict=True)]
    plain_part = dynamics._Part(sub, state, 0, dt, output_body)
    plain_t = math.inf
    for _ in range(LINE_RUNS):
        t0 = time.perf_counter()
        plain, _ = dynamics._advance(plain_part, n_steps, 0, "numpy")
        plain_t = min(plain_t, (time.perf_counter() - t0) / n_steps)
    if not np.array_equal(advanced.state, plain.state):
        raise RuntimeError("instrumented engine code does not reproduce the engine")
    times = best_lines
    ticks = _Ticks(len(keys))
    ns["_bench_acc"] = ticks
    ns["_advance"](part, 10, 0, "numpy")
    rows = []
    for k, (fname, lineno) in enumerate(keys):
        if ticks.n[k] == 0:
            continue
        text = src_lines[lineno - 1].strip()
        rows.append((fname, lineno, text, times[k] / n_steps, ticks.n[k] / 10, inst.ops[k]))
    return rows, instrumented, plain_t


def advance_share(design, params, speeds, factors) -> tuple[float, float, int]:
    """(CPU s of one compiled sweep in this process, CPU s inside dynamics._advance, calls).

    ``_advance`` is wrapped with a timer for this one sweep (simulate() looks the name up
    in engine.dynamics at each call) and restored afterwards.
    """
    plain = dynamics._advance
    spent = [0.0, 0]

    def timed(*args, **kwargs):
        c0 = time.process_time()
        try:
            return plain(*args, **kwargs)
        finally:
            spent[0] += time.process_time() - c0
            spent[1] += 1

    c0 = time.process_time()
    dynamics._advance = timed
    try:
        sweep(design, params, speeds, factors, kernel="compiled")
    finally:
        dynamics._advance = plain
    return time.process_time() - c0, spent[0], spent[1]


# --- machine ---------------------------------------------------------------------------
def machine() -> dict[str, str]:
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(
            (
                ln.split(":", 1)[1].strip()
                for ln in lscpu.splitlines()
                if ln.startswith("Model name")
            ),
            "?",
        )
    except OSError:
        model = "?"
    return {
        "nproc": str(os.cpu_count()),
        "cpu": model,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE", "not set"),
        "os": platform.platform(),
    }


def _warm(_: int) -> int:
    import engine.dynamics  # noqa: F401  (imports numpy, scipy and the engine in the worker)
    from engine import rk4_compiled

    rk4_compiled.warm_up()  # loads the compiled kernel from the disk cache
    time.sleep(0.2)
    return os.getpid()


_FIRST_USE = """
import json, time
import numpy
t0, c0 = time.perf_counter(), time.process_time()
from engine import rk4_compiled
t1, c1 = time.perf_counter(), time.process_time()
rk4_compiled.warm_up()
t2, c2 = time.perf_counter(), time.process_time()
print(json.dumps({"import": [t1 - t0, c1 - c0], "first_call": [t2 - t1, c2 - c1]}))
"""


def first_use_costs() -> dict[str, dict[str, list[float]]]:
    """Wall and CPU s of importing engine.rk4_compiled (numba) and of its first call, in
    fresh processes: "compile" with an empty cache, "cached" with that cache written,
    "in_tree" with the default cache (engine/__pycache__, as an editable install has it)."""

    def fresh(env: dict[str, str]) -> dict[str, list[float]]:
        out = subprocess.run(
            [sys.executable, "-c", _FIRST_USE], env=env, cwd=ROOT, capture_output=True,
            text=True, check=True,
        ).stdout  # fmt: skip
        return json.loads(out.strip().splitlines()[-1])

    costs = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)  # numba's first choice of cache place
        costs["compile"] = fresh(env)
        costs["cached"] = fresh(env)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    costs["in_tree"] = fresh(env)
    return costs


# --- the run -----------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: few speeds, short records")
    ap.add_argument("--repeats", type=int, default=None, help="interleaved rounds (default 3)")
    ap.add_argument("--ivp-subset", type=int, default=None, help="scenarios for solve_ivp (4)")
    ap.add_argument("--write", action=argparse.BooleanOptionalAction, default=None,
                    help="write docs/PERFORMANCE.md's section (default: yes unless --quick)")  # fmt: skip
    args = ap.parse_args(argv)
    quick = args.quick
    repeats = args.repeats or (1 if quick else 3)
    n_ivp = args.ivp_subset or (2 if quick else 4)
    write = (not quick) if args.write is None else args.write
    command = (
        ".venv/bin/python benchmarks/bench_sweep.py"
        + (" " + " ".join(argv if argv is not None else sys.argv[1:])).rstrip()
    )
    t_start = time.perf_counter()
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    load_before = os.getloadavg()

    design = BearingDesign()
    params = DEFAULT_PARAMS
    speeds = parse_speeds("2160:4800:24")
    factors = np.array([1.0, 1.5])
    if quick:
        speeds = parse_speeds("2160:4800:240")
        params = replace(params, settle=0.02, record=0.02)
    fs = params.fs_sim
    dt = 1.0 / fs
    n_settle = int(round(params.settle * fs))
    n_rec = int(round(params.record * fs))
    n_steps = n_settle + n_rec
    # The sweep's batch, in its order (factor-major), and its equilibrium for (b).
    model = build_batch(design, params, speeds[None, :], factors[:, None])
    n_scen = model.size
    scenario_steps = n_scen * n_steps
    t0 = time.perf_counter()
    eq = static_equilibrium(model)
    eq_seconds = time.perf_counter() - t0
    log(f"{n_scen} scenarios x {n_steps} steps; static equilibrium {eq_seconds:.2f} s")

    # Spread over speed and both factors: alternate factor rows at spread speeds.
    s_idx = [int(round(i)) for i in np.linspace(0, speeds.size - 1, n_ivp)]
    picks = [(k % factors.size) * speeds.size + s for k, s in enumerate(s_idx)]
    rhs_diff = check_rhs(model, eq, picks)
    log(f"engine accelerations vs scalar MODEL.md rhs: max rel diff {rhs_diff:.2e}")

    exe, gcc_cmd = build_c()
    stdin = c_input(model, eq, n_settle, n_rec, dt)
    log(f"built {exe}")

    log("first use of the compiled kernel in fresh processes (compile, then cache loads)")
    first_use = first_use_costs()
    log(f"first use: {first_use}")

    n_workers = os.cpu_count() or 1
    t0 = time.perf_counter()
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=get_context("spawn"))
    pids: set[int] = set()
    for _ in range(20):  # until every worker has started (they start on demand)
        pids |= set(pool.map(_warm, range(2 * n_workers)))
        if len(pids) >= n_workers:
            break
    pool_start = time.perf_counter() - t0
    log(f"spawn pool of {n_workers} ({len(pids)} processes) ready in {pool_start:.2f} s")
    rk4_compiled.warm_up()  # here too: the cache load is timed above, not in the rounds

    # wall and CPU seconds per round; CPU time is what an idle machine would take as wall
    # (for the split: the parent's CPU, serial, plus the busiest worker's).
    runs = [(k, mode) for k in KERNELS for mode in ("single", "split")]
    m: dict[str, list[float]] = {f"{k}_{mode}{x}": [] for k, mode in runs for x in ("", "_cpu")}
    m.update(c=[], c_cpu=[], c_proc=[], **{f"{k}_parent_cpu": [] for k in KERNELS})
    ivp_wall: dict[int, list[float]] = {b: [] for b in picks}
    ivp_cpu: dict[int, list[float]] = {b: [] for b in picks}
    ivp_rms: dict[int, float] = {}
    ivp_nfev: dict[int, int] = {}
    worker_cpu: dict[str, list[list[float]]] = {k: [] for k in KERNELS}
    loads = []
    res: dict[tuple[str, str], object] = {}
    rms_c = None
    try:
        for r in range(repeats):
            loads.append(os.getloadavg()[0])
            for k in KERNELS:
                c0, t0 = time.process_time(), time.perf_counter()
                res[k, "single"] = sweep(design, params, speeds, factors, kernel=k)
                m[f"{k}_single"].append(time.perf_counter() - t0)
                m[f"{k}_single_cpu"].append(time.process_time() - c0)
                pids = sorted(set(pids) | set(getattr(pool, "_processes", None) or ()))
                w0 = [proc_cpu(pid) for pid in pids]
                c0, t0 = time.process_time(), time.perf_counter()
                res[k, "split"] = sweep(design, params, speeds, factors, executor=pool, kernel=k)
                m[f"{k}_split"].append(time.perf_counter() - t0)
                parent = time.process_time() - c0
                workers = [proc_cpu(pid) - w for pid, w in zip(pids, w0, strict=True)]
                worker_cpu[k].append(workers)
                m[f"{k}_parent_cpu"].append(parent)
                m[f"{k}_split_cpu"].append(parent + max(workers))
            rms_c, sec, cpu, wall = run_c(exe, stdin)
            m["c"].append(sec)
            m["c_cpu"].append(cpu)
            m["c_proc"].append(wall)
            for b in picks:
                c0, t0 = time.process_time(), time.perf_counter()
                ivp_rms[b], ivp_nfev[b] = run_ivp(model, b, n_settle, n_rec, dt)
                ivp_wall[b].append(time.perf_counter() - t0)
                ivp_cpu[b].append(time.process_time() - c0)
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
                f"{sum(v[-1] for v in ivp_wall.values()):.2f} s"
            )
    finally:
        pool.shutdown()
    # (a') the same solver with the engine's own accelerations (B = 1) as its rhs, and the
    # chosen tolerance against one 10x looser, on the first (lowest-speed) subset scenario.
    alt = {}
    for label, kwargs in (("engine_rhs", {"use_engine": True}), ("loose", {"atol_scale": 10.0})):
        b = picks[0]
        c0 = time.process_time()
        rms_b, nfev_b = run_ivp(model, b, n_settle, n_rec, dt, **kwargs)
        alt[label] = (rms_b, nfev_b, time.process_time() - c0)
    log(f"solve_ivp variants on scenario {picks[0]}: {alt}")
    y_probe = real_state(eq[:, picks[0]])
    call_cost = {
        name: rhs_call_cost(fn(model, picks[0]), y_probe)
        for name, fn in (("scalar", scalar_rhs), ("engine", engine_rhs))
    }

    breakdown = advance_share(design, params, speeds, factors)
    log(f"compiled sweep: cpu, of it in _advance, calls: {breakdown}")

    ours_rms = res["compiled", "single"].rms.ravel()  # factor-major, as the batch
    numpy_rms = res["numpy", "single"].rms.ravel()
    split_same = {
        k: bool(np.array_equal(res[k, "single"].rms.ravel(), res[k, "split"].rms.ravel()))
        for k in KERNELS
    }
    kernel_diff = float(np.max(np.abs(ours_rms / numpy_rms - 1.0)))
    c_diff = np.abs(rms_c / ours_rms - 1.0)
    c_diff_numpy = np.abs(rms_c / numpy_rms - 1.0)
    ivp_diff = {b: ivp_rms[b] / ours_rms[b] - 1.0 for b in picks}

    # --- profile ---
    log("profile: time per step against batch size")
    sizes = [1, 16, 64, n_scen // n_workers, n_scen, 1000] if not quick else [1, 16, n_scen]
    sizes = sorted(set(sizes))
    per_step = {k: time_per_step(model, eq, sizes, dt, 3, k) for k in KERNELS}
    bs = np.array(sizes, float)
    fit = {}  # kernel -> (a, b) of t = a + b B
    for k in KERNELS:
        slope, intercept = np.polyfit(bs, np.array([per_step[k][s] for s in sizes]), 1)
        fit[k] = (intercept, slope)
    small_op, small_float_op, per_elem = numpy_call_costs()
    log("profile: line-level timing of the numpy kernel")
    profiles = {}
    for size in [1, n_scen] if not quick else [n_scen]:
        try:
            profiles[size] = line_profile(model, eq, dt, size, 20 if size > 1 else 60)
        except Exception as exc:  # the engine changed shape: say so, do not fail the benchmark
            profiles[size] = exc

    # --- figures ---
    best = {k: min(v) for k, v in m.items()}
    med = {k: statistics.median(v) for k, v in m.items()}
    ivp_total = statistics.mean(min(v) for v in ivp_wall.values()) * n_scen
    ivp_total_cpu = statistics.mean(min(v) for v in ivp_cpu.values()) * n_scen
    rate = {k: scenario_steps / v for k, v in best.items()}
    rate["ivp"], rate["ivp_cpu"] = scenario_steps / ivp_total, scenario_steps / ivp_total_cpu
    wall = time.perf_counter() - t_start
    mach = machine()
    engine_state = git_state()

    # --- report ---
    def f(x, d=2):
        return f"{x:.{d}f}"

    def g(x):
        return f"{x:.3g}"

    goal = {True: "met", False: "NOT met"}
    L = []
    L.append("## Sweep benchmark (`benchmarks/bench_sweep.py`)")
    L.append("")
    L.append(
        f"Written by the script; do not edit by hand. Reproduce from the repository root with:"
        f"\n\n```\n{command}\n```\n"
    )
    if quick:
        L.append("**QUICK SMOKE RUN** (12 speeds, 0.02 s settle and record): not the benchmark.\n")
    L.append(
        "Two implementations of the engine's RK4 are measured. The **compiled kernel** "
        '(`engine/rk4_compiled.py`, numba, the product\'s default: `kernel="auto"` takes it '
        "whenever numba can be imported) and the **numpy kernel** (`engine.dynamics._Kernel`, "
        'kept as the reference and the fallback; `kernel="numpy"`). DESIGN.md says `engine/` '
        "is numpy/scipy only; numba is the one exception, confined to "
        "`engine/rk4_compiled.py`, because numpy cannot reach the issue's targets (the fixed "
        "cost of ~110 small array operations per step, see *What limits ours*). Both give the "
        "same rms to rounding (below), and tests/engine/test_compiled_kernel.py holds them to "
        "1e-10.\n"
    )
    L.append(
        f"Run {started} on {engine_state}; {repeats} interleaved round(s) of [compiled one "
        f"process, compiled split, numpy one process, numpy split, C, solve_ivp subset]; best "
        f"of the rounds (median in brackets). Other jobs shared the 2 cores (load average "
        f"{load_before[0]:.2f} at the start, {', '.join(f(x) for x in loads)} at each round), "
        "so wall times are inflated and noisy; each table gives the CPU time too, which is "
        f"what an idle machine would take as wall time. Whole benchmark {wall:.0f} s wall.\n"
    )
    L.append(
        f"Machine: {mach['nproc']} cores (nproc), {mach['cpu']}; {mach['os']}; Python "
        f"{mach['python']}, numpy {mach['numpy']}, scipy {mach['scipy']}, numba "
        f"{mach['numba']}; OPENBLAS_CORETYPE {mach['OPENBLAS_CORETYPE']}; C: {gcc_cmd}.\n"
    )
    L.append(
        f"Workload: {speeds.size} speeds ({speeds[0]:.0f}-{speeds[-1]:.0f} rpm, "
        f"{speeds[1] - speeds[0]:.0f} rpm) x factors {', '.join(f'{x:g}' for x in factors)} = "
        f"{n_scen} scenarios at the default settings, settle {params.settle:g} s + record "
        f"{params.record:g} s at fs_sim {fs:g} Hz = {n_steps} RK4 steps each, "
        f"{scenario_steps:.4g} scenario-steps.\n"
    )
    L.append("### Results\n")
    L.append(
        "| solver | wall [s] | scenario-steps/s (wall) | CPU [s] | scenario-steps/s (CPU) | notes |"
    )
    L.append("|---|---|---|---|---|---|")
    for k in KERNELS:
        label = KERNEL_LABEL[k]
        kw = f', kernel="{k}"'
        L.append(
            f"| ours, {label}, one process: `sweep(...{kw})` | {f(best[f'{k}_single'])} "
            f"({f(med[f'{k}_single'])}) | {g(rate[f'{k}_single'])} | "
            f"{f(best[f'{k}_single_cpu'])} | {g(rate[f'{k}_single_cpu'])} | includes the "
            f"static equilibrium ({f(eq_seconds)} s) and the rms |"
        )
        L.append(
            f"| ours, {label}, split: `sweep(..., executor=<spawn pool of {n_workers}>{kw})` | "
            f"{f(best[f'{k}_split'])} ({f(med[f'{k}_split'])}) | {g(rate[f'{k}_split'])} "
            f"({g(rate[f'{k}_split'] / n_workers)} per core) | {f(best[f'{k}_split_cpu'])} | "
            f"{g(rate[f'{k}_split_cpu'])} ({g(rate[f'{k}_split_cpu'] / n_workers)} per core) | "
            f"pool started and warmed beforehand ({f(pool_start)} s, not included); CPU = "
            f"parent + busiest worker (parent "
            f"{', '.join(f(x) for x in m[f'{k}_parent_cpu'])} s; workers per round: "
            f"{'; '.join(', '.join(f(w) for w in ws) for ws in worker_cpu[k])} s) |"
        )
    L.append(
        f"| (a) solve_ivp RK45, one scenario at a time | {ivp_total:.0f} (scaled) | "
        f"{g(rate['ivp'])} | {ivp_total_cpu:.0f} (scaled) | {g(rate['ivp_cpu'])} | "
        f"{len(picks)} scenarios timed, {f(ivp_total / n_scen, 3)} s each on average (best of "
        f"rounds), scaled x {n_scen}; includes each scenario's static equilibrium; rtol "
        f"{IVP_RTOL:g}, atol {IVP_ATOL_POSITION:g} m, {IVP_ATOL_VELOCITY:.2g} m/s; "
        f"{statistics.mean(ivp_nfev.values()):.0f} rhs calls per scenario |"
    )
    L.append(
        f"| (b) C RK4 (`rk4_bearing.c`), one core | {f(best['c'])} ({f(med['c'])}) | "
        f"{g(rate['c'])} | {f(best['c_cpu'])} | {g(rate['c_cpu'])} | integration loop only "
        f"(subprocess wall with I/O {f(best['c_proc'])} s) |"
    )
    L.append("")
    raw = "; ".join(f"{k} {mode} " + ", ".join(f(x) for x in m[f"{k}_{mode}"]) for k, mode in runs)
    L.append(
        f"Raw rounds, wall [s]: {raw}; C "
        + ", ".join(f(x) for x in m["c"])
        + "; solve_ivp subset "
        + ", ".join(f(sum(v[r] for v in ivp_wall.values())) for r in range(repeats))
        + ".\n"
    )
    L.append(
        "Ratios. The goals are evaluated for the compiled kernel (the default); the numpy "
        "kernel's rows are for reference.\n"
    )
    L.append("| kernel | ratio | wall | CPU | goal |")
    L.append("|---|---|---|---|---|")
    for k in KERNELS:
        sg, sp = f"{k}_single", f"{k}_split"
        ratios = [
            ("one process vs (a): time of (a) / ours", ivp_total / best[sg],
             ivp_total_cpu / best[sg + "_cpu"], ">= 50x", lambda x: x >= 50),
            ("split vs (a)", ivp_total / best[sp], ivp_total_cpu / best[sp + "_cpu"],
             ">= 50x", lambda x: x >= 50),
            ("(b) / ours per core (split), scenario-steps/s", rate["c"] / (rate[sp] / n_workers),
             rate["c_cpu"] / (rate[sp + "_cpu"] / n_workers), "<= 2x", lambda x: x <= 2),
            ("(b) / ours one process, scenario-steps/s", rate["c"] / rate[sg],
             rate["c_cpu"] / rate[sg + "_cpu"], "(reference)", None),
            (f"split over all {n_workers} cores / (b) one core", rate[sp] / rate["c"],
             rate[sp + "_cpu"] / rate["c_cpu"], ">= 1x", lambda x: x >= 1),
        ]  # fmt: skip
        for name, w, c, target, ok in ratios:
            if ok is None:
                verdict = ""
            elif k == "compiled":
                verdict = f": wall {goal[ok(w)]}, CPU {goal[ok(c)]}"
            else:
                verdict = " (reference: " + ("met" if ok(c) else "not met") + " on CPU)"
            L.append(f"| {KERNEL_LABEL[k]} | {name} | {w:.2f}x | {c:.2f}x | {target}{verdict} |")
    L.append("")
    L.append(
        f"numpy kernel / compiled kernel, one process: {best['numpy_single'] / best['compiled_single']:.1f}x "
        f"wall, {best['numpy_single_cpu'] / best['compiled_single_cpu']:.1f}x CPU; split: "
        f"{best['numpy_split'] / best['compiled_split']:.1f}x wall, "
        f"{best['numpy_split_cpu'] / best['compiled_split_cpu']:.1f}x CPU.\n"
    )
    fu = first_use
    L.append("### First use of the compiled kernel\n")
    L.append(
        "numba compiles the kernel on its first call and caches it on disk (`cache=True`; "
        "`engine/__pycache__/rk4_compiled.*.nbi, *.nbc`, ignored by git, or NUMBA_CACHE_DIR). "
        "Measured in fresh processes (`import engine.rk4_compiled` then its one-step "
        "`warm_up()`), wall (CPU) s:\n"
    )
    L.append("| case | import (numba included) | first call | total |")
    L.append("|---|---|---|---|")
    for key, name in (
        ("compile", "empty cache: the first run in a fresh clone compiles"),
        ("cached", "the cache that run wrote"),
        ("in_tree", "the default in-tree cache (editable install), written earlier"),
    ):
        c = fu[key]
        L.append(
            f"| {name} | {f(c['import'][0])} ({f(c['import'][1])}) | {f(c['first_call'][0])} "
            f"({f(c['first_call'][1])}) | {f(c['import'][0] + c['first_call'][0])} |"
        )
    L.append("")
    L.append(
        "`simulate(..., executor=...)` with the compiled kernel calls `warm_up()` in the parent "
        "before it submits work, so the cache is written once and each spawned worker only "
        "loads it (once per worker process); the benchmark's pool is warmed the same way "
        f"before timing ({f(pool_start)} s for {n_workers} spawned workers, imports included). "
        "Editing engine/rk4_compiled.py invalidates the cache (numba keys it by the source "
        "file's time stamp), and the next run compiles again.\n"
    )
    L.append(
        f"About (a): its rhs is plain Python floats and `math` ({call_cost['scalar'] * 1e6:.1f} "
        f"us per call; wrapping `engine.dynamics.accelerations` at B = 1 costs "
        f"{call_cost['engine'] * 1e6:.1f} us per call), so of its "
        f"{ivp_total_cpu / n_scen:.2f} s CPU per scenario about "
        f"{statistics.mean(ivp_nfev.values()) * call_cost['scalar']:.2f} s is the rhs and the "
        f"rest scipy's RK45 machinery. With the engine's accelerations as rhs, solve_ivp took "
        f"{alt['engine_rhs'][2]:.2f} s CPU on {model.speed_rpm[picks[0]]:.0f} rpm x "
        f"{model.k_b[picks[0]] / model.k_b[0]:g} (vs {min(ivp_cpu[picks[0]]):.2f} s with the "
        f"scalar rhs); the table uses the faster, fairer scalar rhs. The tolerance is about the "
        f"loosest that holds 1 %: 10x looser atol on that scenario gives an rms off by "
        f"{100 * (alt['loose'][0] / ours_rms[picks[0]] - 1):+.2f} % with {alt['loose'][1]} rhs "
        f"calls (vs {ivp_nfev[picks[0]]}); RK45's step is bounded by stability near that count "
        f"anyway (the contact modes), so looser tolerances cannot make (a) much faster.\n"
    )
    L.append("### Agreement (same physics)\n")
    L.append(
        f"- `engine.dynamics.accelerations` vs the scalar MODEL.md right-hand side used by (a), "
        f"at 25 random states near equilibrium: max relative difference {rhs_diff:.1e}."
    )
    L.append(
        f"- compiled vs numpy kernel, all {n_scen} scenarios: max |rms ratio - 1| = "
        f"{kernel_diff:.1e}."
    )
    L.append(
        f"- (b) C vs ours, all {n_scen} scenarios (same RK4, dt, start): max |rms ratio - 1| = "
        f"{c_diff.max():.1e} for the compiled kernel, {c_diff_numpy.max():.1e} for the numpy "
        f"kernel (goal < 1e-3: {goal[max(c_diff.max(), c_diff_numpy.max()) < 1e-3]})."
    )
    L.append(
        "- split vs one process: rms "
        + ", ".join(
            f"{'bit-identical' if split_same[k] else 'DIFFERENT'} ({KERNEL_LABEL[k]})"
            for k in KERNELS
        )
        + "."
    )
    ivp_rows = ", ".join(
        f"{model.speed_rpm[b]:.0f} rpm x {model.k_b[b] / model.k_b[0]:g}: {100 * ivp_diff[b]:+.3f} %"
        for b in picks
    )
    worst_ivp = max(abs(v) for v in ivp_diff.values())
    L.append(
        f"- (a) solve_ivp vs ours (rms ratio - 1): {ivp_rows}; worst {100 * worst_ivp:.3f} % "
        f"(goal < 1 %: {goal[worst_ivp < 0.01]}). ours has dt error (MODEL.md: <= 0.37 %), "
        "solve_ivp its tolerance."
    )
    L.append(
        "- peak speeds of ours: "
        + "; ".join(
            ", ".join(f"{p:.0f} rpm" for p in res[k, "single"].peak_speed_rpm)
            + f" ({KERNEL_LABEL[k]})"
            for k in KERNELS
        )
        + f" for factors {', '.join(f'{x:g}' for x in factors)}."
    )
    L.append("")
    L.append("### What limits ours\n")
    L.append(
        "CPU time per RK4 step (4 right-hand sides + stage combination) of the engine's RK4 "
        "(`engine.dynamics.integrate(..., kernel=...)`) on B scenarios, best of 3:\n"
    )
    L.append(
        "| B | compiled: CPU per step [us] | compiled: per scenario-step [ns] | compiled: "
        "scenario-steps/s | numpy: CPU per step [us] | numpy: per scenario-step [ns] | "
        "numpy: scenario-steps/s |"
    )
    L.append("|---|---|---|---|---|---|---|")
    for s in sizes:
        cells = []
        for k in KERNELS:
            t = per_step[k][s]
            cells += [f"{t * 1e6:.1f}", f"{t / s * 1e9:.0f}", f"{s / t:.3g}"]
        L.append(f"| {s} | " + " | ".join(cells) + " |")
    L.append("")
    c_ns = 1e9 / rate["c_cpu"]
    ca, cb = fit["compiled"]
    sweep_cpu, advance_cpu, advance_calls = breakdown
    advance_ns = advance_cpu / scenario_steps * 1e9
    half_b = n_scen // n_workers
    busiest = min(max(w) for w in worker_cpu["compiled"])
    worker_ns = busiest / (half_b * n_steps) * 1e9
    L.append(
        f"Compiled kernel: a straight-line fit t(B) = a + b B gives a = {ca * 1e6:.1f} us per "
        f"step of fixed cost (none to speak of: the kernel is one call per segment of "
        f"{dynamics.SEGMENT_STEPS} steps) and b = {cb * 1e9:.0f} ns per scenario-step (the RK4 "
        f"alone, nothing recorded); the C loop spends {c_ns:.0f} ns per scenario-step, so the "
        f"compiled kernel takes {cb * 1e9 / c_ns:.2f}x C's time per scenario-step. The work is "
        f"the same (4 right-hand sides of {2 * model.ball_phasors.shape[1]} balls, 2 cos/sin "
        "pairs per scenario-step, no fastmath) in the other loop order (time steps outer, "
        "scenarios inner: one step advances every scenario, as MODEL.md section 4 says of a "
        f"batch). {'That it is faster than' if cb * 1e9 < c_ns else 'How far it is from'} "
        "the C file is not investigated further (the C is plain `gcc -O2`, untuned; the "
        "ratio varied by about 0.2 between our runs on this shared machine): what matters is "
        "that the compiled kernel runs at about C's speed, so its limit is the arithmetic of "
        "the right-hand side itself, not overhead.\n"
    )
    L.append(
        f"Where a compiled sweep's time goes (one process, timing every `_advance` call of one "
        f"more sweep after the rounds): {f(sweep_cpu)} s CPU, of which {f(advance_cpu)} s "
        f"({100 * advance_cpu / sweep_cpu:.0f} %) in {advance_calls} calls of `_advance` (the "
        f"RK4 with its recording: {advance_ns:.0f} ns per scenario-step) and "
        f"{f(sweep_cpu - advance_cpu)} s in the rest (static equilibrium {f(eq_seconds)} s, "
        f"the rms, assembling the result). Split over {n_workers} processes, the parent's "
        f"serial part is {f(min(m['compiled_parent_cpu']))} s (equilibrium, rms, sending the "
        f"parts out and the records back at {math.ceil(n_steps / dynamics.SEGMENT_STEPS)} "
        f"segment boundaries) and the busiest worker's CPU {f(busiest)} s, "
        f"{worker_ns:.0f} ns per scenario-step against {advance_ns:.0f} ns in one process; so "
        f"the split is {best['compiled_single_cpu'] / best['compiled_split_cpu']:.2f}x faster "
        f"than one process on CPU, not {n_workers}x.\n"
    )
    na, nb = fit["numpy"]
    L.append(
        f"Numpy kernel (reference): a = {na * 1e6:.0f} us per step of fixed cost (Python and "
        f"numpy call overhead, independent of B) and b = {nb * 1e9:.0f} ns per scenario-step; "
        f"even with no overhead at all it would be {nb * 1e9 / c_ns:.1f}x slower than C per "
        f"core (one pass over memory per numpy operation, complex arithmetic, temporaries). "
        f"One small numpy binary operation costs {small_op * 1e6:.2f} us (complex, engine "
        f"shapes at B = 1) or {small_float_op * 1e6:.2f} us (float), so a is about "
        f"{na / small_op:.0f}-{na / small_float_op:.0f} numpy-call overheads per step (the "
        f"source count is below); a large complex multiply costs {per_elem * 1e9:.2f} ns per "
        f"element. Fixed and per-element cost are equal at B = {na / nb:.0f}: at "
        f"B = {half_b} (each of the {n_workers} processes of the split sweep) "
        f"{100 * na / (na + nb * half_b):.0f} % of a step is overhead, at B = {n_scen} (one "
        f"process) {100 * na / (na + nb * n_scen):.0f} %. This is why the compiled kernel "
        "exists.\n"
    )
    for size, prof in profiles.items():
        if isinstance(prof, Exception):
            L.append(f"Line profile at B = {size} unavailable: {prof!r}\n")
            continue
        rows, inst, plain = prof
        funcs: dict[str, list] = {}
        for row in rows:
            funcs.setdefault(row[0], []).append(row)
        total = sum(r[3] for r in funcs.get("_advance", []))
        per_call = {name: rs[0][4] for name, rs in funcs.items()}  # first statement's count
        inclusive = {name: sum(r[3] for r in rs) for name, rs in funcs.items()}
        rhs_name = max(
            (n for n in funcs if n != "_advance" and 3.5 <= per_call[n] <= 4.5),
            key=lambda n: inclusive[n],
            default=None,
        )
        rhs_total = inclusive.get(rhs_name, 0.0)
        ops_step = sum(r[5] * r[4] for r in rows if r[4] >= 1)
        ops_rhs = sum(r[5] * r[4] for r in funcs.get(rhs_name, []))
        L.append(
            f"Numpy kernel, line-level timing at B = {size}: {inst * 1e6:.0f} us per step instrumented, "
            f"{plain * 1e6:.0f} us plain (every statement of engine/dynamics.py's functions "
            f"timed, ~0.1 us of timer each, best of {LINE_RUNS} runs of "
            f"{60 if size == 1 else 20} steps per line; the instrumented run "
            "reproduces the engine's state bit for bit).\n"
        )
        L.append(
            f"Summary: the right-hand side `{rhs_name}` {rhs_total * 1e6:.0f} us per step "
            f"({100 * rhs_total / total:.0f} %, {per_call.get(rhs_name, 0):g} calls, "
            f"{sum(r[4] for r in funcs.get(rhs_name, [])):g} statements per step); the RK4 stage "
            f"combination, calls and bookkeeping in `_advance` "
            f"{(total - rhs_total) * 1e6:.0f} us ({100 * (total - rhs_total) / total:.0f} %). "
            f"Counted from the source, a step executes {ops_step:g} operators and calls (array "
            f"operations, plus a few on Python ints), {ops_rhs:g} of them in the right-hand "
            f"side: {total * 1e6 / max(ops_step, 1):.2f} us per operation on average at this B."
        )
        others = [n for n in funcs if n not in ("_advance", rhs_name)]
        if others:
            L.append(
                "Other functions (inclusive, per step): "
                + ", ".join(f"`{n}` {inclusive[n] * 1e6:.1f} us" for n in others)
                + "."
            )
        L.append("")
        L.append("| function | line | source | ops | runs per step | us per step | share |")
        L.append("|---|---|---|---|---|---|---|")
        setup = sum(r[3] for r in funcs.get("_advance", []) if r[4] < 1)
        for fname, lineno, text, sec, calls, ops in rows:
            if fname == "_advance" and calls < 1:
                continue
            if fname not in ("_advance", rhs_name) and sec < 0.01 * total:
                continue
            text = text.replace("|", "\\|")
            if len(text) > 75:
                text = text[:72] + "..."
            L.append(
                f"| {fname} | {lineno} | `{text}` | {ops} | {calls:g} | {sec * 1e6:.1f} | "
                f"{100 * sec / total:.1f} % |"
            )
        segment = getattr(dynamics, "SEGMENT_STEPS", "?")
        L.append(
            f"| _advance | | (per-segment setup: lines run once per {segment} steps) | | | "
            f"{setup * 1e6:.1f} | {100 * setup / total:.1f} % |"
        )
        L.append("")
    section = "\n".join(L).rstrip() + "\n"
    print(section)
    if write:
        write_section(section)
        log(f"wrote {DOC.relative_to(ROOT)}")
    return 0


def write_section(section: str) -> None:
    """Replace this benchmark's section of docs/PERFORMANCE.md."""
    replace_section("bench_sweep", section)


if __name__ == "__main__":
    sys.exit(main())
