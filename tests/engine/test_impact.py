"""Impact-test identification (engine/impact.py; docs/MODEL.md section 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.design import BearingDesign
from engine.dynamics import DEFAULT_PARAMS
from engine.impact import analyse_impact, identify_modal, rigid_housing_stiffness

FS = 20_000.0


def tap(
    f_n: float, zeta: float, *, noise: float = 0.01, seed: int = 0, pre_s: float = 0.05
) -> np.ndarray:
    """A synthetic tap: 1 s of a unit free decay of known f_n and zeta, white noise, pre-trigger."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(FS)) / FS - pre_s
    w_n = 2 * math.pi * f_n
    w_d = w_n * math.sqrt(1 - zeta**2)
    decay = np.where(t >= 0, np.exp(-zeta * w_n * t) * np.sin(w_d * t + 0.3), 0.0)
    return decay + noise * rng.standard_normal(t.size)


@pytest.mark.parametrize("f_n", [120.0, 546.3, 1234.0, 3000.0])
@pytest.mark.parametrize("zeta", [0.01, 0.02, 0.035, 0.05])
def test_recovers_natural_frequency_and_damping(f_n: float, zeta: float) -> None:
    m = identify_modal(tap(f_n, zeta, seed=int(f_n + 1000 * zeta)), FS)
    assert m.natural_frequency_hz == pytest.approx(f_n, rel=0.005)
    assert m.damping_ratio == pytest.approx(zeta, rel=0.10)
    # The cross-check agrees too on a clean decay.
    assert m.damping_ratio_half_power == pytest.approx(zeta, rel=0.10)
    assert m.damping_relative_difference == pytest.approx(
        (m.damping_ratio_half_power - m.damping_ratio) / m.damping_ratio
    )
    assert m.peaks_used >= 5


def test_band_selects_the_requested_mode() -> None:
    two = tap(546.3, 0.02, seed=3) + 0.8 * tap(2000.0, 0.01, noise=0.0)
    m = identify_modal(two, FS, band_hz=(1500.0, 2500.0))
    assert m.natural_frequency_hz == pytest.approx(2000.0, rel=0.005)
    m = identify_modal(two, FS, band_hz=(300.0, 800.0))
    assert m.natural_frequency_hz == pytest.approx(546.3, rel=0.005)


def test_noise_only_is_refused_with_a_reason() -> None:
    rng = np.random.default_rng(5)
    with pytest.raises(ValueError, match="decay peaks above the noise"):
        identify_modal(rng.standard_normal(2000) * 1e-3 + 0.0, FS, band_hz=(500.0, 600.0))


@pytest.mark.parametrize("bad", [np.zeros(10), np.full(100, np.nan), np.zeros((2, 100))])
def test_bad_recordings_are_refused(bad: np.ndarray) -> None:
    with pytest.raises(ValueError):
        identify_modal(bad, FS)


def test_rigid_estimate_is_total_mass_times_omega_squared() -> None:
    d = BearingDesign()
    k = rigid_housing_stiffness(d, 0.010, 546.3)
    assert k == pytest.approx((0.010 + 2 * d.moving_mass) * (2 * math.pi * 546.3) ** 2)


def test_housing_from_a_tap_at_the_default_mode_is_the_default_housing() -> None:
    """docs/MODEL.md section 3: m_h = 10 g, k_h = 3.9613e6 N/m, c_h = 7.96 N s/m puts the mode at 546.3 Hz."""

    d = BearingDesign()
    r = analyse_impact(tap(546.3, 0.02, seed=11), FS, d, DEFAULT_PARAMS, 0.010)
    assert r.stiffness == pytest.approx(3.9613e6, rel=0.01)
    assert r.damping == pytest.approx(7.96, rel=0.10)
    assert r.model_frequency_hz == pytest.approx(r.modal.natural_frequency_hz, rel=1e-6)
    # The rigid estimate ignores the contacts' compliance, so it needs a softer housing.
    assert r.rigid_stiffness == pytest.approx(
        (0.010 + 2 * d.moving_mass) * (2 * math.pi * r.modal.natural_frequency_hz) ** 2
    )
    assert r.rigid_relative_difference == pytest.approx(
        (r.rigid_stiffness - r.stiffness) / r.stiffness
    )
    assert set(r.to_json()) >= {"natural_frequency_hz", "damping_ratio", "stiffness_n_per_m"}


def test_zero_fixture_mass_is_refused() -> None:

    with pytest.raises(ValueError, match="mass"):
        analyse_impact(tap(546.3, 0.02), FS, BearingDesign(), DEFAULT_PARAMS, 0.0)


@pytest.mark.parametrize("f_n", [120.0, 546.3, 1234.0])
def test_noisier_taps_still_within_limits(f_n: float) -> None:
    """3% noise (of the tap's peak): the weighted log-decrement fit keeps zeta within 10%."""
    for zeta in (0.01, 0.05):
        for seed in range(3):
            m = identify_modal(tap(f_n, zeta, noise=0.03, seed=100 + seed), FS)
            assert m.natural_frequency_hz == pytest.approx(f_n, rel=0.005)
            assert m.damping_ratio == pytest.approx(zeta, rel=0.10)
