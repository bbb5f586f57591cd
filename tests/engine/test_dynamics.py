"""The equations of motion and the RK4 solver against physics (docs/MODEL.md sections 3-5)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from engine.design import BearingDesign, ParameterError
from engine.dynamics import (
    BLOCK_SCENARIOS,
    DEFAULT_HOUSING,
    DEFAULT_PARAMS,
    Housing,
    NumpyKernel,
    accelerations,
    build_batch,
    decimate,
    housing_from_modal,
    in_phase_mode_frequency_hz,
    integrate,
    params_from_json,
    params_to_json,
    simulate,
    static_equilibrium,
)
from engine.hertz import contact_stiffness
from engine.signals import rms

DESIGN = BearingDesign()
SHORT = replace(DEFAULT_PARAMS, settle=0.02, record=0.01)


def _contact_forces(model, z):
    """f_k = sum_j f_kj E_kj at t = 0, zero velocity, written out with cos/sin (eq. 7, 9)."""
    forces = []
    rel = z[:2] - z[2] if model.housing is not None else z[:2]
    for k in range(2):
        phi = np.angle(model.ball_phasors[k, :, 0])
        u, v = rel[k].real, rel[k].imag
        fx = fy = 0.0
        for j, p in enumerate(phi):
            delta = u * np.cos(p) + v * np.sin(p) - model.clearance
            ddelta = model.cage_speed * (-u * np.sin(p) + v * np.cos(p))
            f = np.where(
                delta > 0,
                np.maximum(
                    0,
                    model.k_b * np.clip(delta, 0, None) ** 1.5
                    + model.chi * np.clip(delta, 0, None) ** 1.5 * ddelta,
                ),
                0,
            )
            fx, fy = fx + f * np.cos(p), fy + f * np.sin(p)
            del j
        forces.append(fx + 1j * fy)
    return forces


@pytest.mark.parametrize("housing", [DEFAULT_HOUSING, None])
def test_static_equilibrium_balances_the_load(housing):
    params = replace(DEFAULT_PARAMS, housing=housing)
    model = build_batch(DESIGN, params, [2160.0, 3815.0, 4800.0], [1.0, 1.5, 1.0])
    z = static_equilibrium(model)
    acc = accelerations(model, z, np.zeros_like(z), np.ones(model.size, complex))
    assert np.abs(acc).max() < 1e-9  # m/s^2, against l/m_b ~ 6 m/s^2
    f1, f2 = _contact_forces(model, z)
    # Each bearing's contacts carry its load l in +y (the shaft couples them only weakly).
    np.testing.assert_allclose((f1 + f2).imag, 2 * DESIGN.load, rtol=1e-9)
    np.testing.assert_allclose(np.abs((f1 + f2).real), 0, atol=1e-9)
    assert np.all(z[:2].imag > 0)  # the shaft sinks toward +y into the load zone
    if housing is not None:
        # the housing spring carries the whole load: k_h y_h = 2 l
        np.testing.assert_allclose(z[2].imag * housing.stiffness, 2 * DESIGN.load, rtol=1e-9)


def test_complex_force_matches_the_written_out_equations():
    model = build_batch(DESIGN, DEFAULT_PARAMS, [3000.0], [1.2])
    rng = np.random.default_rng(1)
    z = (rng.normal(size=3) + 1j * rng.normal(size=3))[:, None] * 3e-7
    z[:2] += 6e-7j
    acc = accelerations(model, z, np.zeros_like(z), np.ones(1, complex))
    f1, f2 = _contact_forces(model, z)
    h = model.housing
    ks = model.shaft_stiffness
    expected_h = (f1 + f2 - h.stiffness * z[2]) / h.mass
    expected_1 = (1j * DESIGN.load - ks * (z[0] - z[1]) - f1) / DESIGN.moving_mass
    np.testing.assert_allclose(acc[2], expected_h, rtol=1e-10)
    np.testing.assert_allclose(acc[0], expected_1, rtol=1e-10)


def _energy(model, state):
    """Kinetic + shaft spring + Hertz potential (2/5 k_b delta^2.5) - work of the loads."""
    z, v = state[0], state[1]
    kinetic = 0.5 * model.moving_mass * (np.abs(v[0]) ** 2 + np.abs(v[1]) ** 2)
    spring = 0.5 * model.shaft_stiffness * np.abs(z[0] - z[1]) ** 2
    delta = ((z[:2].conj()[:, None, :]) * model.ball_phasors).real - model.clearance
    hertz = 0.4 * model.k_b * (np.clip(delta, 0, None) ** 2.5).sum(axis=(0, 1))
    return kinetic + spring + hertz - model.load * (z[0].imag + z[1].imag)


def test_rk4_conserves_energy_to_fourth_order():
    # chi = 0, no housing, no shaft damping, still shaft: a conservative system.
    params = replace(DEFAULT_PARAMS, contact_damping_factor=0.0, shaft_damping=0.0, housing=None)
    model = build_batch(DESIGN, params, 0.0)
    z0 = static_equilibrium(model)
    state = np.stack((z0, np.zeros_like(z0)))
    # A vertical kick, opposite on the two bearings: m/s. (A kick that moves balls in and
    # out of the load zone meets the non-smooth delta^1.5 at delta = 0, where no fixed-step
    # method keeps its order; this one keeps the set of loaded balls.)
    state[1, 0] += 1e-4j
    state[1, 1] -= 1e-4j
    e0 = _energy(model, state)
    errors = []
    for fs in (20e3, 40e3):
        end = integrate(model, state, 1 / fs, int(round(0.02 * fs)))
        errors.append(abs(float((_energy(model, end) - e0)[0])))
    scale = float(0.5 * model.moving_mass * (abs(state[1, 0, 0]) ** 2 + abs(state[1, 1, 0]) ** 2))
    assert errors[1] < 1e-3 * scale
    # RK4: global error ~ dt^4 or better; halving dt divides it by >= 16 (seen: ~32), not 2 or 4.
    assert errors[0] / errors[1] > 14


def test_batch_equals_scenarios_run_one_by_one():
    speeds = np.array([2400.0, 3815.0, 4600.0])
    factors = np.array([1.0, 1.5, 0.8])
    batch = simulate(DESIGN, SHORT, speeds, factors, keep_record=True)
    for i in range(3):
        one = simulate(DESIGN, SHORT, speeds[i], factors[i], keep_record=True)
        np.testing.assert_allclose(batch.rms[i], one.rms[0], rtol=1e-9)
        np.testing.assert_allclose(batch.record[i], one.record[0], rtol=1e-9, atol=1e-12)


def test_batch_split_across_parts_is_the_same():
    from concurrent.futures import ThreadPoolExecutor

    speeds = np.linspace(2160, 4800, 7)
    whole = simulate(DESIGN, SHORT, speeds)
    with ThreadPoolExecutor(3) as pool:
        split = simulate(DESIGN, SHORT, speeds, executor=pool, n_parts=3)
    np.testing.assert_allclose(split.rms, whole.rms, rtol=1e-12)


def test_segments_parts_and_progress_change_no_number():
    """Progress in segments, parts run in turn here, or in a pool: the same bits."""
    from concurrent.futures import ThreadPoolExecutor

    speeds = np.linspace(2160, 4800, 7)
    whole = simulate(DESIGN, SHORT, speeds, keep_record=True)  # 1500 steps in one call
    seen: list[float] = []
    segmented = simulate(DESIGN, SHORT, speeds, keep_record=True, progress=seen.append, n_parts=3)
    with ThreadPoolExecutor(2) as pool:
        pooled = simulate(DESIGN, SHORT, speeds, keep_record=True, executor=pool, n_parts=2)
    for other in (segmented, pooled):
        np.testing.assert_array_equal(other.rms, whole.rms)
        np.testing.assert_array_equal(other.rms_halves, whole.rms_halves)
        np.testing.assert_array_equal(other.record, whole.record)
    # 1500 steps = one segment per part here: a report after each of the 3 parts.
    assert seen == sorted(seen) and len(seen) == 3 and seen[-1] == 1.0


def test_a_part_larger_than_a_block_goes_in_blocks_with_the_same_bits():
    speeds = np.linspace(2000.0, 6000.0, BLOCK_SCENARIOS + 100)
    seen: list[float] = []
    blocks = simulate(DESIGN, SHORT, speeds, 1.5, progress=seen.append)  # two blocks
    whole = simulate(DESIGN, SHORT, speeds, 1.5, block_scenarios=speeds.size)  # one block
    np.testing.assert_array_equal(blocks.rms, whole.rms)
    np.testing.assert_array_equal(blocks.rms_halves, whole.rms_halves)
    assert seen == sorted(seen) and len(seen) == 2 and seen[-1] == 1.0


def test_the_numpy_kernel_takes_a_part_as_one_block_and_one_task():
    """Its cost per step is mostly fixed: blocks and more tasks would multiply it."""
    from concurrent.futures import ThreadPoolExecutor

    speeds = np.linspace(2000.0, 6000.0, BLOCK_SCENARIOS + 100)
    here: list[float] = []
    simulate(DESIGN, SHORT, speeds, progress=here.append, kernel="numpy")
    assert here == [1.0]  # one block, one segment of 1500 steps
    pooled: list[float] = []
    with ThreadPoolExecutor(2) as pool:
        simulate(DESIGN, SHORT, speeds[:40], progress=pooled.append, executor=pool,
                 n_parts=2, kernel="numpy")  # fmt: skip
    assert len(pooled) == 2 and pooled[-1] == 1.0  # one task per part


def test_record_and_rms_follow_model_md_section_4():
    params = replace(DEFAULT_PARAMS, settle=0.004, record=0.002)
    res = simulate(DESIGN, params, 3815.0, keep_record=True)
    n_settle, n_rec = 200, 100  # round(settle fs), round(record fs) at 50 kHz
    assert res.record.shape == (1, n_rec)
    # sample 0 is the housing's y acceleration at t = settle, from the state after n_settle steps
    model = build_batch(DESIGN, params, 3815.0)
    z0 = static_equilibrium(model)
    state = integrate(model, np.stack((z0, np.zeros_like(z0))), 1 / 50e3, n_settle)
    rot = np.exp(1j * model.cage_speed * n_settle / 50e3)
    acc = accelerations(model, state[0], state[1], rot)
    assert res.record[0, 0] == pytest.approx(acc[2, 0].imag, rel=1e-9)
    a = res.record[0]
    assert res.rms[0] == pytest.approx(np.sqrt(np.mean((a - a.mean()) ** 2)), rel=1e-12)
    assert res.rms_halves[0, 0] == pytest.approx(rms(a[:50]), rel=1e-12)


def test_band_limited_rms_uses_the_measurement_filter():
    band = (300.0, 2000.0)
    params = replace(SHORT, band=band)
    res = simulate(DESIGN, params, 3815.0, keep_record=True)
    assert res.rms[0] == pytest.approx(float(rms(res.record[0], 50e3, band)), rel=1e-12)


def test_decimation_filters_before_dropping_rate():
    fs = 50e3
    t = np.arange(5000) / fs
    tone_in, tone_out = np.sin(2 * np.pi * 1000 * t), np.sin(2 * np.pi * 15000 * t)
    y, rate = decimate((tone_in + tone_out)[None, :], fs, 20e3)
    assert rate == 20e3
    # 15 kHz lies above the new Nyquist (10 kHz): removed, not aliased to 5 kHz
    assert float(rms(y[0, 200:-200])) == pytest.approx(1 / math.sqrt(2), rel=0.02)


def test_default_housing_puts_the_in_phase_mode_at_4_bpfo():
    # docs/MODEL.md section 3: 4 x BPFO(3815 rpm) = 546.3 Hz
    assert in_phase_mode_frequency_hz(DESIGN, DEFAULT_PARAMS) == pytest.approx(546.3, abs=0.5)


def test_housing_from_modal_inverts_the_mode_frequency():
    h = housing_from_modal(DESIGN, DEFAULT_PARAMS, 10e-3, 546.27, 0.02)
    assert h.stiffness == pytest.approx(DEFAULT_HOUSING.stiffness, rel=2e-3)
    assert h.damping == pytest.approx(2 * 0.02 * math.sqrt(h.stiffness * 10e-3))
    trial = replace(DEFAULT_PARAMS, housing=Housing(10e-3, h.stiffness, 0))
    assert in_phase_mode_frequency_hz(DESIGN, trial) == pytest.approx(546.27, rel=1e-6)
    with pytest.raises(ParameterError, match="natural_frequency_hz"):
        housing_from_modal(DESIGN, DEFAULT_PARAMS, 10e-3, 1e5, 0.02)


def test_params_json_round_trip_and_refusals():
    p = params_from_json(
        {"housing": {"mass_g": 10, "natural_frequency_hz": 546.27, "damping_ratio": 0.02}}, DESIGN
    )
    assert p.housing.stiffness == pytest.approx(3.9613e6, rel=2e-3)
    again = params_from_json(params_to_json(p), DESIGN)
    assert again == p
    assert params_from_json({"housing": None}, DESIGN).housing is None
    assert params_from_json({}, DESIGN) == DEFAULT_PARAMS
    for bad, key in (
        ({"fs_sim": 1}, "fs_sim"),
        ({"settle_s": -1}, "settle_s"),
        ({"band_hz": [10]}, "band_hz"),
        ({"band_hz": [100, 30000]}, "band_hz"),
        ({"housing": {"mass_g": 10}}, "housing"),
        (
            {"housing": {"mass_g": 10, "stiffness_n_per_m": -1, "damping_n_s_per_m": 1}},
            "housing.stiffness_n_per_m",
        ),
        ({"contact_damping_factor": "big"}, "contact_damping_factor"),
    ):
        with pytest.raises(ParameterError) as info:
            params_from_json(bad, DESIGN)
        assert key in str(info.value)


def test_stiffer_contacts_raise_the_in_phase_mode():
    stiff = DESIGN.with_contact_stiffness(1.5 * contact_stiffness(DESIGN))
    assert (
        in_phase_mode_frequency_hz(stiff, DEFAULT_PARAMS)
        > in_phase_mode_frequency_hz(DESIGN, DEFAULT_PARAMS) * 1.02
    )


@pytest.mark.parametrize("housing", [DEFAULT_HOUSING, None])
def test_fast_kernel_equals_the_reference_equations(housing):
    params = replace(DEFAULT_PARAMS, housing=housing)
    design = replace(DESIGN, radial_clearance=2e-8)
    model = build_batch(design, params, [2500.0, 3815.0, 4700.0], [1.0, 1.5, 0.7], [1.0, 2.0, 0.5])
    rng = np.random.default_rng(7)
    n = model.n_body
    z = (rng.normal(size=(n, 3)) + 1j * rng.normal(size=(n, 3))) * 3e-7 + 6e-7j
    v = (rng.normal(size=(n, 3)) + 1j * rng.normal(size=(n, 3))) * 1e-4
    rot = np.exp(1j * np.array([0.3, 1.7, -2.0]))
    reference = accelerations(model, z, v, rot)
    kernel = NumpyKernel(model)
    fast = kernel(np.concatenate((z, v)), kernel.balls(rot.conj()))
    np.testing.assert_allclose(fast[:n], v)
    np.testing.assert_allclose(
        fast[n:], reference, rtol=1e-10, atol=1e-12 * np.abs(reference).max()
    )


def test_a_step_too_coarse_for_the_contact_modes_is_refused_by_name():
    coarse = replace(DEFAULT_PARAMS, fs_sim=4e3, settle=0.05, record=0.02)
    with pytest.raises(ParameterError, match="fs_sim_hz: the integration diverged"):
        simulate(DESIGN, coarse, 3815.0, 1.5)
