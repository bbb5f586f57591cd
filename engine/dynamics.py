"""Equations of motion of two ball bearings on a shaft, and a batched RK4 solver.

MODEL.md sections 3 and 4 (the paper's eqs. 3-9). SI throughout.

Complex notation, used for speed and brevity: a planar position is
z = x + i y, and ball j of bearing k sits at angle phi_kj with
E_kj = exp(i phi_kj). Then the contact deformation (eq. 7)

    delta_kj = u cos phi + v sin phi = Re(conj(z_rel) E_kj)

and its rate, with the rotation term of d(phi)/dt = omega_c,

    ddelta_kj = Re(conj(dz_rel - i omega_c z_rel) E_kj)   (dE/dt = i omega_c E),

and the bearing's contact force is f_kx + i f_ky = sum_j f_kj E_kj. A batch of
B scenarios (speeds x stiffness factors x damping factors) is one array of
shape (2, n_body, B): positions and velocities of the bodies (bearing 1,
bearing 2 and, when present, the housing); one RK4 step advances all of them
with array operations.

Two implementations of the RK4 loop (``kernel``): "numpy" is :class:`_Kernel`
below, the reference, in numpy only as DESIGN.md asks of ``engine/``;
"compiled" is :mod:`engine.rk4_compiled`, the same equations compiled with
numba, several times faster (docs/PERFORMANCE.md, sweep section). numba is the
one exception to DESIGN.md's numpy/scipy rule, confined to that module; "auto"
(the default) takes the compiled kernel when numba can be imported and the
numpy one otherwise.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from fractions import Fraction
from typing import Any

import numpy as np
from scipy import linalg, optimize
from scipy import signal as _signal

from engine.design import BearingDesign, ParameterError, _number
from engine.hertz import contact_stiffness
from engine.signals import rms as signal_rms

__all__ = [
    "Housing",
    "ModelParams",
    "DEFAULT_HOUSING",
    "DEFAULT_PARAMS",
    "FS_SIM_HZ",
    "SETTLE_S",
    "RECORD_S",
    "STATIONARITY_TOLERANCE",
    "BatchModel",
    "SimulationResult",
    "build_batch",
    "accelerations",
    "static_equilibrium",
    "linearised_modes",
    "in_phase_mode_frequency_hz",
    "housing_from_modal",
    "simulate",
    "integrate",
    "decimate",
    "params_from_json",
    "params_to_json",
    "KERNELS",
    "compiled_kernel_available",
    "resolve_kernel",
    "default_process_count",
]

# --- Numerical defaults, in one place, each with its reason ------------------
FS_SIM_HZ = 50e3
"""RK4 rate: halving dt (100 kHz) changes rms by < 0.5 % over 2160-4800 rpm (MODEL.md
section 3; tests/engine/test_convergence.py); 25 kHz is off by several percent."""
SETTLE_S = 0.3
"""Settling time before the record: the housing mode (zeta = 0.02 at ~550 Hz) builds up to
within 0.3 % of steady state by 0.2 s; a longer settle changes rms < 0.5 % (tested)."""
RECORD_S = 0.25
"""Record length: > 30 periods of the lowest ball-pass line at 2160 rpm, and the two
halves used for the stationarity check each hold > 15 of them."""
STATIONARITY_TOLERANCE = 0.05
"""A scenario whose record halves differ in rms by more than this is flagged (MODEL.md s. 4)."""
SEGMENT_STEPS = 2500
"""Steps per work unit: sets how often progress is reported and parts are exchanged."""
KERNELS = ("auto", "numpy", "compiled")
"""Implementations of the RK4 loop: see the module docstring."""


@dataclass(frozen=True)
class Housing:
    """The test fixture as a single-degree-of-freedom mass (MODEL.md section 3).

    Attributes
    ----------
    mass : float
        m_h [kg].
    stiffness : float
        k_h [N/m].
    damping : float
        c_h [N s/m].
    """

    mass: float
    stiffness: float
    damping: float


# MODEL.md section 3: m_h = 10 g, k_h puts the in-phase mode at 4 x BPFO(3815 rpm),
# c_h = 2 zeta sqrt(k_h m_h) with zeta = 0.02.
DEFAULT_HOUSING = Housing(mass=10e-3, stiffness=3.9613e6, damping=7.96)


@dataclass(frozen=True)
class ModelParams:
    """Parameters of the dynamic model other than the bearing design (MODEL.md section 3).

    Attributes
    ----------
    contact_damping_factor : float
        chi of the Hunt-Crossley contact force [N s/m^2.5].
    shaft_stiffness, shaft_damping : float
        k_s [N/m] and q_s [N s/m] coupling the two bearings.
    second_bearing_phase : float or None
        theta_2 [rad]; None means pi / n_b.
    housing : Housing or None
        The fixture; None fixes the outer races (the paper's model).
    fs_sim : float
        RK4 rate 1/dt [Hz].
    settle, record : float
        Settling and recording times [s].
    band : (float, float) or None
        Measurement band [Hz] applied before the rms.
    """

    contact_damping_factor: float = 2.92e11
    shaft_stiffness: float = 3e5
    shaft_damping: float = 1.0
    second_bearing_phase: float | None = None
    housing: Housing | None = DEFAULT_HOUSING
    fs_sim: float = FS_SIM_HZ
    settle: float = SETTLE_S
    record: float = RECORD_S
    band: tuple[float, float] | None = None

    def phase_of_second_bearing(self, design: BearingDesign) -> float:
        """theta_2 [rad]: the given value, or pi / n_b (MODEL.md section 1)."""
        if self.second_bearing_phase is None:
            return math.pi / design.ball_count
        return self.second_bearing_phase


DEFAULT_PARAMS = ModelParams()


# --- The batch -----------------------------------------------------------------
@dataclass(frozen=True)
class BatchModel:
    """Everything the right-hand side needs for a batch of B scenarios (SI).

    Built by :func:`build_batch`. Arrays of shape (B,) vary per scenario;
    ``ball_phasors`` is exp(i (theta_k + 2 pi (j-1)/n_b)), shape (2, n_b, 1).
    """

    speed_rpm: np.ndarray
    cage_speed: np.ndarray  # omega_c [rad/s], (B,)
    k_b: np.ndarray  # [N/m^1.5], (B,)
    chi: np.ndarray  # [N s/m^2.5], (B,)
    ball_phasors: np.ndarray
    moving_mass: float
    shaft_stiffness: float
    shaft_damping: float
    load: float
    clearance: float
    housing: Housing | None

    @property
    def size(self) -> int:
        """Number of scenarios B."""
        return int(self.speed_rpm.shape[0])

    @property
    def n_body(self) -> int:
        """Bodies with a planar position: 2 bearings, plus the housing when present."""
        return 2 if self.housing is None else 3

    def take(self, index: slice | np.ndarray) -> BatchModel:
        """The sub-batch of the scenarios ``index``."""
        return replace(
            self,
            speed_rpm=self.speed_rpm[index],
            cage_speed=self.cage_speed[index],
            k_b=self.k_b[index],
            chi=self.chi[index],
        )


def build_batch(
    design: BearingDesign,
    params: ModelParams,
    speed_rpm: np.ndarray | float,
    stiffness_factor: np.ndarray | float = 1.0,
    damping_factor: np.ndarray | float = 1.0,
) -> BatchModel:
    """Broadcast speeds and factors into one batch of scenarios.

    Parameters
    ----------
    design : BearingDesign
    params : ModelParams
    speed_rpm : array_like
        Shaft speed per scenario [rpm] (0 allowed here: a still shaft).
    stiffness_factor : array_like
        k_b multiplier per scenario (1.5 models missing grease).
    damping_factor : array_like
        chi multiplier per scenario.

    Returns
    -------
    BatchModel
    """
    speed, kfac, dfac = np.broadcast_arrays(
        np.atleast_1d(np.asarray(speed_rpm, dtype=float)),
        np.atleast_1d(np.asarray(stiffness_factor, dtype=float)),
        np.atleast_1d(np.asarray(damping_factor, dtype=float)),
    )
    speed, kfac, dfac = (np.ascontiguousarray(a.ravel()) for a in (speed, kfac, dfac))
    omega_s = 2.0 * math.pi * speed / 60.0  # f_s = N/60 (MODEL.md section 1)
    n_b = design.ball_count
    theta = np.array([0.0, params.phase_of_second_bearing(design)])
    base = theta[:, None] + 2.0 * math.pi * np.arange(n_b)[None, :] / n_b  # eq. 8 at t = 0
    return BatchModel(
        speed_rpm=speed,
        cage_speed=(1.0 - design.gamma) * omega_s / 2.0,  # omega_c (eq. 8)
        k_b=kfac * contact_stiffness(design),
        chi=dfac * params.contact_damping_factor,
        ball_phasors=np.exp(1j * base)[:, :, None],
        moving_mass=design.moving_mass,
        shaft_stiffness=params.shaft_stiffness,
        shaft_damping=params.shaft_damping,
        load=design.load,
        clearance=design.radial_clearance,
        housing=params.housing,
    )


def accelerations(
    model: BatchModel, positions: np.ndarray, velocities: np.ndarray, rotation: np.ndarray
) -> np.ndarray:
    """Accelerations of every body, eqs. 3-6 and the housing equations (MODEL.md section 3).

    Parameters
    ----------
    model : BatchModel
    positions, velocities : ndarray, complex, shape (n_body, B)
        z = x + i y [m] and dz/dt [m/s] of bearing 1, bearing 2 (and housing).
    rotation : ndarray, complex, shape (B,)
        exp(i omega_c t): the cage's turn since t = 0.

    Returns
    -------
    ndarray, complex, shape (n_body, B)
        d^2 z / dt^2 [m/s^2].
    """
    ball = model.ball_phasors * rotation  # E_kj = exp(i phi_kj(t)), (2, n_b, B)
    if model.housing is None:
        rel, rel_rate = positions, velocities  # outer races fixed
    else:
        rel = positions[:2] - positions[2]  # u_k + i v_k = z_k - z_h
        rel_rate = velocities[:2] - velocities[2]
    # Both Re(conj(.) E) products in one operation: [deformation, its rate] (eq. 7).
    pair = np.stack((rel, rel_rate - 1j * model.cage_speed * rel)).conj()
    products = (pair[:, :, None, :] * ball).real  # (2, 2, n_b, B)
    deformation = products[0]
    if model.clearance:
        deformation = deformation - model.clearance
    deformation = np.maximum(deformation, 0.0)  # only the load zone carries load
    # Hunt-Crossley contact force, never tensile (eq. 9): delta^1.5 (k_b + chi ddelta).
    force = deformation * np.sqrt(deformation)
    force *= model.k_b + model.chi * products[1]
    np.maximum(force, 0.0, out=force)
    contact = (force * ball).sum(axis=1)  # f_kx + i f_ky, (2, B)

    # Shaft coupling k_s (z1 - z2) + q_s (z1' - z2') (eqs. 3-6).
    coupling = model.shaft_stiffness * (positions[0] - positions[1]) + model.shaft_damping * (
        velocities[0] - velocities[1]
    )
    out = np.empty_like(positions)
    load = 1j * model.load  # l in +y on each bearing
    inv_m = 1.0 / model.moving_mass
    out[0] = (load - coupling - contact[0]) * inv_m
    out[1] = (load + coupling - contact[1]) * inv_m
    if model.housing is not None:
        h = model.housing  # m_h zh'' + c_h zh' + k_h zh = f_1 + f_2
        out[2] = (
            contact[0] + contact[1] - h.damping * velocities[2] - h.stiffness * positions[2]
        ) / h.mass
    return out


def _residual(model: BatchModel, real_positions: np.ndarray) -> np.ndarray:
    """Accelerations at t = 0 with zero velocities, as real (B, 2 n_body)."""
    z = real_positions[:, 0::2] + 1j * real_positions[:, 1::2]  # (B, n_body)
    z = z.T.copy()
    acc = accelerations(model, z, np.zeros_like(z), np.ones(model.size, dtype=complex))
    out = np.empty_like(real_positions)
    out[:, 0::2] = acc.real.T
    out[:, 1::2] = acc.imag.T
    return out


def static_equilibrium(model: BatchModel, tol: float = 1e-13) -> np.ndarray:
    """Positions at which every acceleration is zero at t = 0, velocities zero (MODEL.md s. 3).

    The residual is the full right-hand side at t = 0, the rotation term of
    d(delta)/dt included. All scenarios are solved together by a damped Newton
    iteration (forward-difference Jacobians of every scenario from one batched
    residual call, ``numpy.linalg.solve`` on the stack of small systems),
    started from the Stribeck estimate of the deflection; a scenario that does
    not converge is handed to ``scipy.optimize.root`` (hybrid Powell).

    Parameters
    ----------
    model : BatchModel
    tol : float
        Convergence on the step, in units of the Stribeck deflection.

    Returns
    -------
    ndarray, complex, shape (n_body, B)
        Equilibrium positions z [m].
    """
    n = 2 * model.n_body
    size = model.size
    # Stribeck: Q_max ~ 5 l / n_b, deflection (Q_max / k_b)^(2/3) (Harris ch. 6).
    n_b = model.ball_phasors.shape[1]
    deflection = (5.0 * model.load / (n_b * model.k_b)) ** (2.0 / 3.0) + model.clearance
    guess = np.zeros((size, n))
    housing_y = 0.0 if model.housing is None else 2.0 * model.load / model.housing.stiffness
    guess[:, 1] = deflection + housing_y
    guess[:, 3] = deflection + housing_y
    if model.housing is not None:
        guess[:, 5] = housing_y
    scale = np.maximum(deflection, 1e-12)[:, None]  # solve in units of the deflection
    acc_unit = max(model.load, 1e-12) / model.moving_mass  # residual in units of l / m_b

    def residual(x: np.ndarray, batch: BatchModel) -> np.ndarray:
        return _residual(batch, x) / acc_unit

    x = guess / scale
    probes_model = model.take(np.repeat(np.arange(size), n))
    h = 1e-7
    norm = np.linalg.norm
    r = residual(x * scale, model)
    converged = np.zeros(size, dtype=bool)
    for _ in range(50):
        probes = np.repeat(x[:, None, :], n, axis=1) + h * np.eye(n)[None]
        rp = residual((probes * scale[:, None, :]).reshape(size * n, n), probes_model)
        jac = (rp.reshape(size, n, n) - r[:, None, :]).transpose(0, 2, 1) / h
        try:
            dx = np.linalg.solve(jac, -r[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        step = np.ones(size)
        for _halving in range(20):  # damping: accept the step once the residual shrinks
            trial = x + step[:, None] * dx
            r_trial = residual(trial * scale, model)
            worse = norm(r_trial, axis=1) > norm(r, axis=1) * (1 - 1e-4 * step)
            worse &= norm(r, axis=1) > 1e-14
            if not worse.any():
                break
            step[worse] *= 0.5
        x, r = trial, r_trial
        converged = np.abs(step[:, None] * dx).max(axis=1) < tol
        if converged.all():
            break
    for b in np.flatnonzero(~converged):  # rare: fall back to hybrid Powell
        single = model.take(slice(b, b + 1))

        def f(y: np.ndarray, single: BatchModel = single, s: float = scale[b, 0]) -> np.ndarray:
            return residual((y * s)[None, :], single)[0]

        x[b] = optimize.root(f, guess[b] / scale[b, 0], method="hybr", tol=tol).x
    solution = x * scale
    z = solution[:, 0::2] + 1j * solution[:, 1::2]
    return np.ascontiguousarray(z.T)


# --- Integration ---------------------------------------------------------------
@dataclass(frozen=True)
class _Part:
    """A sub-batch in flight: its model, state and step counter (picklable)."""

    model: BatchModel
    state: np.ndarray  # (2, n_body, B) complex: positions, velocities
    step: int
    dt: float
    output_body: int


class _Kernel:
    """The right-hand side of :func:`accelerations`, rearranged for speed (same equations).

    State S of shape (2 n_body, B): positions then velocities. The linear part
    (shaft coupling, housing spring and damper, loads) is one small matrix
    product; the contacts use conj(E) so that no conjugate of the (2, n_b, B)
    arrays is needed: Re(conj(a) E) = Re(a conj(E)) and sum f E = conj(sum f conj(E)).
    tests/engine/test_dynamics.py checks it against :func:`accelerations`.
    """

    def __init__(self, model: BatchModel) -> None:
        n = model.n_body
        self.n = n
        self.model = model
        relative = np.zeros((4, 2 * n))  # [u1, u2, du1, du2] from [z..., v...]
        for k in range(2):
            relative[k, k] = relative[2 + k, n + k] = 1.0
            if model.housing is not None:
                relative[k, 2] = relative[2 + k, n + 2] = -1.0
        self.relative = relative.astype(complex)
        m_b, ks, qs = model.moving_mass, model.shaft_stiffness, model.shaft_damping
        linear = np.zeros((n, 2 * n + 2))  # acts on [z..., v..., f_1, f_2]
        linear[0, [0, 1, n, n + 1]] = [-ks / m_b, ks / m_b, -qs / m_b, qs / m_b]  # eq. 3, 5
        linear[1, [0, 1, n, n + 1]] = [ks / m_b, -ks / m_b, qs / m_b, -qs / m_b]  # eq. 4, 6
        linear[0, 2 * n], linear[1, 2 * n + 1] = -1.0 / m_b, -1.0 / m_b
        if model.housing is not None:
            h = model.housing  # m_h zh'' + c_h zh' + k_h zh = f_1 + f_2
            linear[2, [2, n + 2, 2 * n, 2 * n + 1]] = [
                -h.stiffness / h.mass,
                -h.damping / h.mass,
                1.0 / h.mass,
                1.0 / h.mass,
            ]
        self.linear = linear.astype(complex)
        self.load = np.zeros((n, 1), dtype=complex)
        self.load[:2] = 1j * model.load / m_b  # l in +y on each bearing
        self.rotation_term = (-1j * model.cage_speed)[None, :]  # d(delta)/dt's -i omega_c
        self.ball_bar = model.ball_phasors.conj()

    def balls(self, rotation_bar: np.ndarray) -> np.ndarray:
        """conj(E_kj), shape (2, n_b, B), at the cage turn exp(-i omega_c t) = ``rotation_bar``."""
        return self.ball_bar * rotation_bar

    def __call__(self, state: np.ndarray, ball_bar: np.ndarray) -> np.ndarray:
        """dS/dt for state S (2 n_body, B) with the balls at conj(E) = ``ball_bar``."""
        model, n = self.model, self.n
        pair = (self.relative @ state).reshape(2, 2, -1)  # [u, du]
        pair[1] += self.rotation_term * pair[0]  # du - i omega_c u (eq. 7's rate)
        products = (pair[:, :, None, :] * ball_bar).real  # [delta, ddelta], (2, 2, n_b, B)
        deformation = products[0] - model.clearance if model.clearance else products[0]
        deformation = np.maximum(deformation, 0.0)
        force = deformation * np.sqrt(deformation)  # delta^1.5
        force *= model.k_b + model.chi * products[1]  # Hunt-Crossley (eq. 9)
        np.maximum(force, 0.0, out=force)
        contact = (force * ball_bar).sum(axis=1).conj()  # f_kx + i f_ky
        acc = self.linear @ np.concatenate((state, contact)) + self.load
        return np.concatenate((state[n:], acc))


def _compiled_module() -> Any:
    """:mod:`engine.rk4_compiled`, or None when numba cannot be imported.

    Imported on first use, not with this module: importing numba takes ~0.3 s.
    """
    try:
        from engine import rk4_compiled
    except ImportError:
        return None
    return rk4_compiled


def compiled_kernel_available() -> bool:
    """Whether the compiled RK4 kernel (numba) can run here."""
    return _compiled_module() is not None


def resolve_kernel(kernel: str) -> str:
    """The kernel that runs for ``kernel`` in :data:`KERNELS`: "numpy" or "compiled".

    Raises
    ------
    ParameterError
        An unknown name, or "compiled" when numba cannot be imported.
    """
    if kernel not in KERNELS:
        raise ParameterError("kernel", f"expected one of {', '.join(KERNELS)}, got {kernel!r}")
    if kernel == "numpy":
        return kernel
    if compiled_kernel_available():
        return "compiled"
    if kernel == "compiled":
        raise ParameterError(
            "kernel",
            "the compiled kernel needs numba, which cannot be imported here "
            "(pip install 'numba>=0.60'); kernel='numpy' runs without it",
        )
    return "numpy"


def default_process_count(kernel: str = "auto") -> int:
    """How many processes a sweep should be split over when the user does not say.

    One with the compiled kernel: the default sweep takes it ~2.5 s CPU, less than
    starting a spawn pool whose workers import numpy, scipy and numba (3-8 s measured
    here), so a pool pays off only for much larger batches. Every core with the numpy
    kernel (~12 s CPU for the same sweep). docs/PERFORMANCE.md has both figures.
    """
    return 1 if resolve_kernel(kernel) == "compiled" else (os.cpu_count() or 1)


def _advance(
    part: _Part, n_steps: int, record_from: int, kernel: str = "auto"
) -> tuple[_Part, np.ndarray]:
    """Advance a sub-batch by ``n_steps`` classical RK4 steps (MODEL.md section 4).

    The paper's ode4: stages at t, t + dt/2, t + dt. The measured acceleration
    (y of ``output_body``) is taken from the first stage of each step whose
    index is >= ``record_from``. ``kernel`` (:data:`KERNELS`) picks the
    implementation: :func:`engine.rk4_compiled.advance`, or the numpy
    :class:`_Kernel` loop below (the reference).

    Returns
    -------
    (part, record)
        The advanced part and the recorded samples, shape (B, n_recorded).
    """
    if resolve_kernel(kernel) == "compiled":
        state, record = _compiled_module().advance(
            part.model, part.state, part.step, n_steps, record_from, part.dt, part.output_body
        )
        return replace(part, state=state, step=part.step + n_steps), record
    model, dt = part.model, part.dt
    kernel = _Kernel(model)
    n = model.n_body
    state = part.state.reshape(2 * n, -1).copy()
    first = part.step
    # exp(-i omega_c t) at every stage time t0 + k dt/2 of this segment, in one operation.
    half_steps = np.arange(2 * n_steps + 1)
    t_half = (first + 0.5 * half_steps)[:, None] * dt
    rotation_bar = np.exp(-1j * model.cage_speed[None, :] * t_half)
    n_rec = max(0, first + n_steps - max(first, record_from))
    record = np.empty((model.size, n_rec))
    r = 0
    h2, h6 = 0.5 * dt, dt / 6.0
    out_row = n + part.output_body
    balls_end = kernel.balls(rotation_bar[0])
    # A run that diverges (dt too coarse) overflows quietly; simulate() checks the record.
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(n_steps):
            # Stages 2 and 3 share t + dt/2; stage 4's t + dt is the next step's stage 1.
            balls_start, balls_half = balls_end, kernel.balls(rotation_bar[2 * i + 1])
            balls_end = kernel.balls(rotation_bar[2 * i + 2])
            k1 = kernel(state, balls_start)
            if first + i >= record_from:
                record[:, r] = k1[out_row].imag
                r += 1
            k2 = kernel(state + h2 * k1, balls_half)
            k3 = kernel(state + h2 * k2, balls_half)
            k4 = kernel(state + dt * k3, balls_end)
            k2 += k3
            k2 *= 2.0
            k1 += k2
            k1 += k4
            k1 *= h6
            state += k1
    return replace(part, state=state.reshape(2, n, -1), step=first + n_steps), record


def integrate(
    model: BatchModel, state: np.ndarray, dt: float, n_steps: int, kernel: str = "auto"
) -> np.ndarray:
    """Advance a batch by ``n_steps`` classical RK4 steps of size ``dt`` from t = 0.

    Parameters
    ----------
    model : BatchModel
    state : ndarray, complex, (2, n_body, B)
        Positions and velocities at t = 0.
    kernel : {"auto", "numpy", "compiled"}
        As :func:`simulate`.

    Returns
    -------
    ndarray, complex, (2, n_body, B)
        The state at t = n_steps dt.
    """
    part = _Part(model, np.asarray(state, dtype=complex), 0, dt, 0)
    advanced, _ = _advance(part, n_steps, record_from=n_steps, kernel=kernel)
    return advanced.state


@dataclass(frozen=True)
class SimulationResult:
    """Steady-state response of a batch of scenarios (MODEL.md section 4).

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
    (MODEL.md section 4).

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
        The RK4 implementation (module docstring): "compiled" needs numba,
        "auto" uses it when it can be imported. Both give the same results to
        rounding (~1e-12 relative).

    Returns
    -------
    SimulationResult
    """
    kernel = resolve_kernel(kernel)  # here, so that every part runs the same one
    model = build_batch(design, params, speed_rpm, stiffness_factor, damping_factor)
    dt = 1.0 / params.fs_sim
    n_settle = int(round(params.settle * params.fs_sim))
    n_rec = int(round(params.record * params.fs_sim))
    if n_rec < 4:
        raise ParameterError("record_s", "the record must hold at least 4 samples at fs_sim_hz")
    n_total = n_settle + n_rec
    equilibrium = static_equilibrium(model)
    state = np.stack((equilibrium, np.zeros_like(equilibrium)))
    output_body = 0 if model.housing is None else 2
    if n_parts is None:
        n_parts = (os.cpu_count() or 1) if executor is not None else 1
    parts = [
        _Part(model.take(s), np.ascontiguousarray(state[:, :, s]), 0, dt, output_body)
        for s in _split(model.size, n_parts)
    ]
    if kernel == "compiled" and executor is not None:
        # Compile (or load from the disk cache) here first, so that the workers find
        # the cache written and only load it, instead of each compiling at once.
        _compiled_module().warm_up()
    records: list[list[np.ndarray]] = [[] for _ in parts]
    done = 0
    while done < n_total:
        n = min(SEGMENT_STEPS, n_total - done)
        if executor is None:
            results = [_advance(p, n, n_settle, kernel) for p in parts]
        else:
            futures = [executor.submit(_advance, p, n, n_settle, kernel) for p in parts]
            results = [f.result() for f in futures]
        parts = [p for p, _ in results]
        for chunks, (_, rec) in zip(records, results, strict=True):
            chunks.append(rec)
        done += n
        if progress is not None:
            progress(done / n_total)
    record = np.concatenate([np.concatenate(c, axis=1) for c in records], axis=0)
    if not np.isfinite(record).all():
        # Explicit RK4 is stable only for omega dt < 2.8; the contact modes sit at kHz.
        fastest = float(linearised_modes(design, params)[0].max())
        raise ParameterError(
            "fs_sim_hz",
            f"the integration diverged at {params.fs_sim:g} Hz; the fastest mode of this "
            f"design is near {fastest:.0f} Hz, so use fs_sim_hz of at least {10 * fastest:.0f}",
        )

    fs = params.fs_sim
    half = n_rec // 2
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
    """
    ratio = Fraction(output_rate_hz / rate_hz).limit_denominator(1000)
    if ratio <= 0:
        raise ValueError("output rate must be > 0")
    y = _signal.resample_poly(x, ratio.numerator, ratio.denominator, axis=-1)
    return y, rate_hz * ratio.numerator / ratio.denominator


# --- Linearised modes (MODEL.md section 5) --------------------------------------
def linearised_modes(
    design: BearingDesign, params: ModelParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undamped modes of the system linearised at static equilibrium (nominal k_b).

    The stiffness matrix is the Jacobian of the elastic forces (chi = 0, so the
    contact forces are conservative and the matrix symmetric) at the static
    equilibrium, by central differences; masses m_b, m_b (, m_h).

    Returns
    -------
    frequencies_hz : ndarray, (n,)
        Natural frequencies, ascending [Hz].
    shapes : ndarray, (n, n)
        Mode shapes as columns, dofs ordered x1, y1, x2, y2 (, xh, yh).
    effective_mass_y : ndarray, (n,)
        Effective modal mass in y [kg]: (phi^T M r_y)^2 / (phi^T M phi).
    """
    elastic = replace(params, contact_damping_factor=0.0)
    model = build_batch(design, elastic, 0.0)
    z0 = static_equilibrium(model)[:, 0]
    x0 = np.empty(2 * model.n_body)
    x0[0::2], x0[1::2] = z0.real, z0.imag
    masses = np.repeat([model.moving_mass] * 2 + ([model.housing.mass] if model.housing else []), 2)
    n = x0.size
    h = 1e-4 * max(float(np.abs(z0).max()), 1e-9)
    probes = np.repeat(x0[None, :], 2 * n, axis=0)
    probes[np.arange(n), np.arange(n)] += h
    probes[n + np.arange(n), np.arange(n)] -= h
    batch = model.take(np.zeros(2 * n, dtype=int))
    acc = _residual(batch, probes)
    jac = (acc[:n] - acc[n:]).T / (2 * h)  # d acc_i / d x_j
    stiffness = -(masses[:, None] * jac)
    stiffness = 0.5 * (stiffness + stiffness.T)
    mass = np.diag(masses)
    eigvals, shapes = linalg.eigh(stiffness, mass)
    freqs = np.sqrt(np.maximum(eigvals, 0.0)) / (2 * math.pi)
    r_y = np.zeros(n)
    r_y[1::2] = 1.0
    participation = shapes.T @ (mass @ r_y)
    modal_mass = np.einsum("ij,ij->j", shapes, mass @ shapes)
    return freqs, shapes, participation**2 / modal_mass


def in_phase_mode_frequency_hz(design: BearingDesign, params: ModelParams) -> float:
    """Frequency of the in-phase y mode: the mode with the largest effective mass in y [Hz].

    This is the mode an impact on the fixture excites most (MODEL.md section 5).
    """
    freqs, _, eff = linearised_modes(design, params)
    return float(freqs[int(np.argmax(eff))])


def housing_from_modal(
    design: BearingDesign,
    params: ModelParams,
    mass: float,
    natural_frequency_hz: float,
    damping_ratio: float,
) -> Housing:
    """The housing whose in-phase y mode lies at the measured f_n (MODEL.md section 5).

    k_h by a one-dimensional root find (brentq) on the linearised modes at the
    nominal k_b; c_h = 2 zeta sqrt(k_h m_h).

    Parameters
    ----------
    mass : float
        Fixture mass m_h [kg].
    natural_frequency_hz : float
        f_n from the impact test [Hz].
    damping_ratio : float
        zeta from the impact test.

    Raises
    ------
    ParameterError
        When no k_h puts the mode at f_n (f_n above what the contacts allow).
    """
    if mass <= 0:
        raise ParameterError("housing.mass_g", "must be > 0")
    if natural_frequency_hz <= 0:
        raise ParameterError("housing.natural_frequency_hz", "must be > 0")
    if not 0 <= damping_ratio < 1:
        raise ParameterError("housing.damping_ratio", "must be in [0, 1)")
    omega = 2 * math.pi * natural_frequency_hz
    rigid = (mass + 2 * design.moving_mass) * omega**2  # everything moving as one body

    def mismatch(log_k: float) -> float:
        trial = replace(params, housing=Housing(mass, math.exp(log_k), 0.0))
        return in_phase_mode_frequency_hz(design, trial) - natural_frequency_hz

    lo, hi = math.log(rigid * 1e-3), math.log(rigid * 1e3)
    if mismatch(lo) > 0 or mismatch(hi) < 0:
        raise ParameterError(
            "housing.natural_frequency_hz",
            f"no housing stiffness puts the in-phase mode at {natural_frequency_hz:g} Hz "
            "for this design (check the frequency and the masses)",
        )
    k_h = math.exp(optimize.brentq(mismatch, lo, hi, xtol=1e-10))
    return Housing(mass=mass, stiffness=k_h, damping=2 * damping_ratio * math.sqrt(k_h * mass))


# --- JSON boundary ---------------------------------------------------------------
_PARAM_FIELDS: dict[str, tuple[str, float]] = {
    "contact_damping_factor": ("contact_damping_factor", 1.0),
    "shaft_stiffness_n_per_m": ("shaft_stiffness", 1.0),
    "shaft_damping_n_s_per_m": ("shaft_damping", 1.0),
    "second_bearing_phase_rad": ("second_bearing_phase", 1.0),
    "fs_sim_hz": ("fs_sim", 1.0),
    "settle_s": ("settle", 1.0),
    "record_s": ("record", 1.0),
}
PARAMS_JSON_KEYS: tuple[str, ...] = (*_PARAM_FIELDS, "housing", "band_hz")


def _housing_from_json(data: Any, design: BearingDesign, params: ModelParams) -> Housing | None:
    """The three housing forms of the params JSON (issue 2)."""
    if data is None:
        return None
    if not isinstance(data, dict):
        raise ParameterError("housing", "expected an object or null")
    keys = set(data)
    modal = {"mass_g", "natural_frequency_hz", "damping_ratio"}
    direct = {"mass_g", "stiffness_n_per_m", "damping_n_s_per_m"}
    for key in keys - modal - direct:
        raise ParameterError(
            f"housing.{key}",
            "unknown key; give mass_g with either "
            "natural_frequency_hz and damping_ratio, or stiffness_n_per_m and damping_n_s_per_m",
        )
    values = {k: _number(f"housing.{k}", v, "float") for k, v in data.items()}
    if keys == modal:
        return housing_from_modal(
            design,
            params,
            values["mass_g"] * 1e-3,
            values["natural_frequency_hz"],
            values["damping_ratio"],
        )
    if keys == direct:
        for key in direct:
            if values[key] < 0 or (key != "damping_n_s_per_m" and values[key] == 0):
                raise ParameterError(
                    f"housing.{key}",
                    "must be > 0" if key != "damping_n_s_per_m" else "must be >= 0",
                )
        return Housing(
            values["mass_g"] * 1e-3, values["stiffness_n_per_m"], values["damping_n_s_per_m"]
        )
    raise ParameterError(
        "housing",
        "give mass_g with either natural_frequency_hz and damping_ratio, "
        "or stiffness_n_per_m and damping_n_s_per_m",
    )


def params_from_json(data: dict[str, Any] | None, design: BearingDesign) -> ModelParams:
    """Build model parameters from their JSON form; missing keys take the defaults.

    ``housing`` may be ``{"mass_g", "natural_frequency_hz", "damping_ratio"}``
    (k_h found as MODEL.md section 5 says, for ``design``),
    ``{"mass_g", "stiffness_n_per_m", "damping_n_s_per_m"}``, or null (fixed
    outer races); missing, it is MODEL.md's default housing.

    Raises
    ------
    ParameterError
        Unknown key, wrong type or impossible value; the message names the key.
    """
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ParameterError("params", "expected a JSON object")
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key in ("housing", "band_hz"):
            continue
        if key not in _PARAM_FIELDS:
            raise ParameterError(key, f"unknown key; known keys: {', '.join(PARAMS_JSON_KEYS)}")
        attr, _unit = _PARAM_FIELDS[key]
        values[attr] = _number(
            key, value, "float?" if key == "second_bearing_phase_rad" else "float"
        )
    for key, ok, message in (
        ("contact_damping_factor", values.get("contact_damping_factor", 0) >= 0, "must be >= 0"),
        ("shaft_stiffness_n_per_m", values.get("shaft_stiffness", 0) >= 0, "must be >= 0"),
        ("shaft_damping_n_s_per_m", values.get("shaft_damping", 0) >= 0, "must be >= 0"),
        ("fs_sim_hz", values.get("fs_sim", 1) > 0, "must be > 0"),
        ("settle_s", values.get("settle", 0) >= 0, "must be >= 0"),
        ("record_s", values.get("record", 1) > 0, "must be > 0"),
    ):
        if not ok:
            raise ParameterError(key, message)
    if "band_hz" in data:
        band = data["band_hz"]
        if band is not None:
            if not isinstance(band, list | tuple) or len(band) != 2:
                raise ParameterError("band_hz", "expected [lo, hi] in Hz, or null")
            lo, hi = (_number("band_hz", b, "float") for b in band)
            fs = values.get("fs_sim", FS_SIM_HZ)
            if not 0 < lo < hi < fs / 2:
                raise ParameterError("band_hz", f"needs 0 < lo < hi < fs_sim_hz / 2 = {fs / 2:g}")
            band = (lo, hi)
        values["band"] = band
    params = ModelParams(**values)
    if "housing" in data:
        params = replace(params, housing=_housing_from_json(data["housing"], design, params))
    return params


def params_to_json(params: ModelParams) -> dict[str, Any]:
    """The JSON form of the parameters actually used (housing as mass/stiffness/damping)."""
    out: dict[str, Any] = {key: getattr(params, attr) for key, (attr, _) in _PARAM_FIELDS.items()}
    h = params.housing
    out["housing"] = (
        None
        if h is None
        else {
            "mass_g": h.mass * 1e3,
            "stiffness_n_per_m": h.stiffness,
            "damping_n_s_per_m": h.damping,
        }
    )
    out["band_hz"] = None if params.band is None else list(params.band)
    return out
