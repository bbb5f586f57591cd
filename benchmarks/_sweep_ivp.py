"""(a) of the sweep benchmark: scipy's solve_ivp (RK45) one scenario at a time.

The right-hand side is docs/MODEL.md section 3 written out in plain Python floats
(:func:`scalar_rhs`), checked against ``engine.dynamics.accelerations``
(:func:`rhs_difference`); :func:`engine_rhs` wraps the engine's own accelerations
for the comparison of the two as solve_ivp's rhs.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from engine.dynamics import BatchModel, accelerations, static_equilibrium

# solve_ivp tolerances: the loosest tried that keep its rms within 1 % of ours on the
# subset (checked and reported every run). Positions are ~6e-7 m, the vibration of
# the housing at 2160 rpm ~1e-11 m, so the absolute tolerance must be far below that;
# velocities scale with a 3 kHz reference frequency.
IVP_RTOL = 1e-5
IVP_ATOL_POSITION = 1e-13  # [m]
IVP_ATOL_VELOCITY = IVP_ATOL_POSITION * 2 * math.pi * 3e3  # [m/s]


def scalar_rhs(model: BatchModel, b: int):
    """f(t, y) of docs/MODEL.md section 3 for scenario b, real state of 12 values.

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


def rhs_max_difference(model: BatchModel, eq: np.ndarray, picks: list[int]) -> float:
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
            acc = accelerations(one, z[:, None], dz[:, None], np.exp(1j * one.cage_speed * t))[:, 0]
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
        acc = accelerations(one, z, v, np.array([np.exp(1j * wc * t)]))[:, 0]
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


def solve_scenario_ivp(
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


def solver_variants(
    model: BatchModel, b: int, n_settle: int, n_rec: int, dt: float
) -> dict[str, tuple[float, int, float]]:
    """(a') on scenario ``b``: the engine's accelerations as rhs, and a 10x looser atol.

    Returns
    -------
    dict
        "engine_rhs" and "loose": (rms [m/s^2], rhs calls, CPU seconds) each.
    """
    alt = {}
    for label, kwargs in (("engine_rhs", {"use_engine": True}), ("loose", {"atol_scale": 10.0})):
        c0 = time.process_time()
        rms_b, nfev_b = solve_scenario_ivp(model, b, n_settle, n_rec, dt, **kwargs)
        alt[label] = (rms_b, nfev_b, time.process_time() - c0)
    return alt


def rhs_call_costs(model: BatchModel, b: int, eq: np.ndarray) -> dict[str, float]:
    """CPU seconds per call of the scalar rhs ("scalar") and the engine's ("engine")."""
    y_probe = real_state(eq[:, b])
    return {
        name: rhs_call_cost(fn(model, b), y_probe)
        for name, fn in (("scalar", scalar_rhs), ("engine", engine_rhs))
    }
