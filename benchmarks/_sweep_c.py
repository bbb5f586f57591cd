"""(b) of the sweep benchmark: the same RK4 in C (benchmarks/rk4_bearing.c), one core.

Built with ``gcc -O2 ... -lm`` into benchmarks/build/; the batch, its static
equilibrium and the step go in on stdin, the rms per scenario and the
integration loop's wall and CPU seconds come back on stdout.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

from benchmarks._sweep_ivp import real_state
from engine.dynamics import BatchModel

C_SOURCE = Path(__file__).resolve().parent / "rk4_bearing.c"
BUILD_DIR = Path(__file__).resolve().parent / "build"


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
    """The C program's stdin: the batch's constants, ball angles, and per scenario k_b, chi, start."""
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


def time_c_rk4(exe: Path, stdin: str) -> tuple[np.ndarray, float, float, float]:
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
