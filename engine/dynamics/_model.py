"""The model of engine.dynamics: parameters, the batch, accelerations, static equilibrium.

docs/MODEL.md sections 3 and 4 (the paper's eqs. 3-9). SI throughout. The complex
notation is the package docstring's (:mod:`engine.dynamics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from engine.design import BearingDesign
from engine.hertz import contact_stiffness

__all__ = [
    "DEFAULT_HOUSING",
    "DEFAULT_PARAMS",
    "FS_SIM_HZ",
    "RECORD_S",
    "SETTLE_S",
    "BatchModel",
    "Housing",
    "ModelParams",
    "accelerations",
    "build_batch",
    "static_equilibrium",
]

# --- Numerical defaults, in one place, each with its reason ------------------
FS_SIM_HZ = 50e3
"""RK4 rate: halving dt (100 kHz) changes rms by < 0.5 % over 2160-4800 rpm (docs/MODEL.md
section 4; tests/engine/test_sweep.py::test_halving_dt_changes_rms_by_less_than_half_a_percent); 25 kHz is off by several percent."""
SETTLE_S = 0.3
"""Settling time before the record: the housing mode (zeta = 0.02 at ~550 Hz) builds up to
within 0.3 % of steady state by 0.2 s; a longer settle changes rms < 0.5 % (tested)."""
RECORD_S = 0.25
"""Record length: > 30 periods of the lowest ball-pass line at 2160 rpm, and the two
halves used for the stationarity check each hold > 15 of them."""


@dataclass(frozen=True)
class Housing:
    """The test fixture as a single-degree-of-freedom mass (docs/MODEL.md section 3).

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


# docs/MODEL.md section 3: m_h = 10 g, k_h puts the in-phase mode at 4 x BPFO(3815 rpm),
# c_h = 2 zeta sqrt(k_h m_h) with zeta = 0.02.
DEFAULT_HOUSING = Housing(mass=10e-3, stiffness=3.9613e6, damping=7.96)


@dataclass(frozen=True)
class ModelParams:
    """Parameters of the dynamic model other than the bearing design (docs/MODEL.md section 3).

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
        """theta_2 [rad]: the given value, or pi / n_b (docs/MODEL.md section 1)."""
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

    speed_rpm: NDArray[np.float64]
    cage_speed: NDArray[np.float64]  # omega_c [rad/s], (B,)
    k_b: NDArray[np.float64]  # [N/m^1.5], (B,)
    chi: NDArray[np.float64]  # [N s/m^2.5], (B,)
    ball_phasors: NDArray[np.complex128]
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

    def take(self, index: slice | NDArray[np.intp]) -> BatchModel:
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
    speed_rpm: ArrayLike,
    stiffness_factor: ArrayLike = 1.0,
    damping_factor: ArrayLike = 1.0,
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

    Examples
    --------
    Two speeds x two stiffness factors, broadcast into four scenarios:

    >>> from engine.design import BearingDesign
    >>> model = build_batch(BearingDesign(), DEFAULT_PARAMS, [[3000.0, 3815.0]], [[1.0], [1.5]])
    >>> model.size, model.n_body, model.speed_rpm.tolist()
    (4, 3, [3000.0, 3815.0, 3000.0, 3815.0])
    """
    speed, kfac, dfac = np.broadcast_arrays(
        np.atleast_1d(np.asarray(speed_rpm, dtype=float)),
        np.atleast_1d(np.asarray(stiffness_factor, dtype=float)),
        np.atleast_1d(np.asarray(damping_factor, dtype=float)),
    )
    speed, kfac, dfac = (np.ascontiguousarray(a.ravel()) for a in (speed, kfac, dfac))
    omega_s = 2.0 * math.pi * speed / 60.0  # f_s = N/60 (docs/MODEL.md section 1)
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
    model: BatchModel,
    positions: NDArray[np.complex128],
    velocities: NDArray[np.complex128],
    rotation: NDArray[np.complex128],
) -> NDArray[np.complex128]:
    """Accelerations of every body, eqs. 3-6 and the housing equations (docs/MODEL.md section 3).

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

    Examples
    --------
    At static equilibrium every body is at rest:

    >>> from engine.design import BearingDesign
    >>> model = build_batch(BearingDesign(), DEFAULT_PARAMS, 3815.0)
    >>> z0 = static_equilibrium(model)
    >>> acc = accelerations(model, z0, np.zeros_like(z0), np.ones(1, dtype=complex))
    >>> bool(np.abs(acc).max() < 1e-9 * model.load / model.moving_mass)
    True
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


def static_residual(model: BatchModel, real_positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """Accelerations at t = 0 with zero velocities, as real (B, 2 n_body): zero at equilibrium.

    Shared with :mod:`engine.dynamics._modes` (the linearised modes probe it); not part of
    :mod:`engine.dynamics`' public face.
    """
    z = real_positions[:, 0::2] + 1j * real_positions[:, 1::2]  # (B, n_body)
    z = z.T.copy()
    acc = accelerations(model, z, np.zeros_like(z), np.ones(model.size, dtype=complex))
    out = np.empty_like(real_positions)
    out[:, 0::2] = acc.real.T
    out[:, 1::2] = acc.imag.T
    return out


def static_equilibrium(model: BatchModel, tol: float = 1e-13) -> NDArray[np.complex128]:
    """Positions at which every acceleration is zero at t = 0, velocities zero (docs/MODEL.md s. 3).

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

    Examples
    --------
    Both bearings sit ~0.59 um below the centre at 3000 rpm, the housing ~0.35 um:

    >>> from engine.design import BearingDesign
    >>> model = build_batch(BearingDesign(), DEFAULT_PARAMS, [3000.0, 3815.0], [1.0, 1.5])
    >>> z = static_equilibrium(model)
    >>> (z.imag * 1e6).round(3)
    array([[0.589, 0.532],
           [0.594, 0.536],
           [0.348, 0.348]])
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

    def residual(x: NDArray[np.float64], batch: BatchModel) -> NDArray[np.float64]:
        return static_residual(batch, x) / acc_unit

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

        def f(
            y: NDArray[np.float64], single: BatchModel = single, s: float = scale[b, 0]
        ) -> NDArray[np.float64]:
            return residual((y * s)[None, :], single)[0, :]

        x[b] = optimize.root(f, guess[b] / scale[b, 0], method="hybr", tol=tol).x
    solution: NDArray[np.float64] = x * scale
    z: NDArray[np.complex128] = solution[:, 0::2] + 1j * solution[:, 1::2]
    return np.ascontiguousarray(z.T)
