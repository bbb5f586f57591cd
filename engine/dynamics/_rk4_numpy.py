"""The numpy RK4 of engine.dynamics: the reference kernel (docs/MODEL.md section 4).

In numpy only, as docs/ARCHITECTURE.md asks of ``engine/``; the compiled kernel
(``engine.dynamics._rk4_numba``) is tested equal to it
(tests/engine/test_compiled_kernel.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from engine.dynamics._model import BatchModel

__all__ = ["NumpyKernel", "advance_numpy"]


class NumpyKernel:
    """The right-hand side of :func:`engine.dynamics.accelerations`, rearranged for speed (same equations).

    State S of shape (2 n_body, B): positions then velocities. The linear part
    (shaft coupling, housing spring and damper, loads) is one small matrix
    product; the contacts use conj(E) so that no conjugate of the (2, n_b, B)
    arrays is needed: Re(conj(a) E) = Re(a conj(E)) and sum f E = conj(sum f conj(E)).
    tests/engine/test_dynamics.py checks it against :func:`engine.dynamics.accelerations`.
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
        self.ball_bar: NDArray[np.complex128] = model.ball_phasors.conj()

    def balls(self, rotation_bar: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """conj(E_kj), shape (2, n_b, B), at the cage turn exp(-i omega_c t) = ``rotation_bar``."""
        return self.ball_bar * rotation_bar

    def __call__(
        self, state: NDArray[np.complex128], ball_bar: NDArray[np.complex128]
    ) -> NDArray[np.complex128]:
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


def advance_numpy(
    model: BatchModel,
    state: NDArray[np.complex128],
    first: int,
    n_steps: int,
    record_from: int,
    dt: float,
    output_body: int,
) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
    """Advance a batch by ``n_steps`` classical RK4 steps with :class:`NumpyKernel`.

    The paper's ode4: stages at t, t + dt/2, t + dt with t = (first + i) dt
    (docs/MODEL.md section 4). The measured acceleration (y of ``output_body``) is
    taken from the first stage of each step whose index is >= ``record_from``.

    Parameters
    ----------
    model : BatchModel
    state : ndarray, complex, (2, n_body, B)
        Positions and velocities z, dz/dt at step ``first``; not changed.
    first, n_steps, record_from : int
        Index of the first step, steps to take, first step recorded.
    dt : float
        Step [s].
    output_body : int
        0, 1: bearing 1, 2; 2: the housing.

    Returns
    -------
    (state, record)
        The advanced state (complex, (2, n_body, B)) and the recorded samples,
        shape (B, n_recorded) [m/s^2].

    Examples
    --------
    >>> from engine.design import BearingDesign
    >>> from engine.dynamics import DEFAULT_PARAMS, build_batch, static_equilibrium
    >>> model = build_batch(BearingDesign(), DEFAULT_PARAMS, [3000.0, 3815.0])
    >>> z0 = static_equilibrium(model)
    >>> state, record = advance_numpy(model, np.stack((z0, 0 * z0)), 0, 10, 6, 2e-5, 2)
    >>> state.shape, record.shape
    ((2, 3, 2), (2, 4))
    """
    kernel = NumpyKernel(model)
    n = model.n_body
    state = state.reshape(2 * n, -1).copy()
    # exp(-i omega_c t) at every stage time t0 + k dt/2 of this segment, in one operation.
    half_steps = np.arange(2 * n_steps + 1)
    t_half = (first + 0.5 * half_steps)[:, None] * dt
    rotation_bar = np.exp(-1j * model.cage_speed[None, :] * t_half)
    n_rec = max(0, first + n_steps - max(first, record_from))
    record = np.empty((model.size, n_rec))
    r = 0
    h2, h6 = 0.5 * dt, dt / 6.0
    out_row = n + output_body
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
    return state.reshape(2, n, -1), record
