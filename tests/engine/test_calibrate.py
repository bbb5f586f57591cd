"""Stiffness calibration (engine/calibrate.py; docs/MODEL.md section 5, paper Figs. 8-9)."""

from __future__ import annotations

import numpy as np
import pytest

from app.simulation import FAST_PARAMS
from engine.calibrate import calibrate
from engine.design import BearingDesign
from engine.dynamics import simulate

SPEEDS = np.array([3480.0, 3815.0, 3960.0, 4300.0])
TRUE = {"1": 1.07, "0.5": 1.53}  # off the factor grid on purpose
GRID = np.round(np.arange(0.5, 2.5 + 1e-9, 0.1), 10)


@pytest.fixture(scope="module")
def calibration():
    """Calibrate against rms that the model itself produced at known factors."""
    design = BearingDesign()
    truth = simulate(
        design, FAST_PARAMS, np.tile(SPEEDS, 2), np.repeat(list(TRUE.values()), SPEEDS.size)
    )
    targets = {
        g: dict(
            zip(SPEEDS.tolist(), truth.rms[i * SPEEDS.size : (i + 1) * SPEEDS.size], strict=True)
        )
        for i, g in enumerate(TRUE)
    }
    return calibrate(design, FAST_PARAMS, targets, factors=GRID, nominal_group="1")


def test_factors_are_recovered_within_two_percent(calibration) -> None:
    for group, factor in TRUE.items():
        gc = calibration.groups[group]
        np.testing.assert_allclose(gc.factor, factor, rtol=0.02)
        assert gc.overall_factor == pytest.approx(factor, rel=0.02)
        assert gc.bracketed.all()
        # The residual is the one simulated at the reported factor.
        np.testing.assert_allclose(gc.residual, gc.simulated_rms / gc.measured_rms - 1)
        assert np.abs(gc.residual).max() < 0.05


def test_ratios_to_the_nominal_group(calibration) -> None:
    under = calibration.groups["0.5"]
    np.testing.assert_allclose(under.ratio_to_nominal, TRUE["0.5"] / TRUE["1"], rtol=0.02)
    assert under.overall_ratio_to_nominal == pytest.approx(TRUE["0.5"] / TRUE["1"], rel=0.02)
    np.testing.assert_allclose(calibration.groups["1"].ratio_to_nominal, 1.0)
    assert calibration.grid_rms.shape == (SPEEDS.size, GRID.size)
    js = calibration.to_json()
    assert js["groups"]["0.5"]["overall_ratio_to_nominal"] == pytest.approx(1.53 / 1.07, rel=0.02)


def test_unreachable_rms_is_flagged_not_bracketed() -> None:
    """An rms 100x above anything the model gives: closest approach, flagged."""
    d = BearingDesign()
    grid = np.array([0.8, 1.0, 1.2, 1.4])
    c = calibrate(d, FAST_PARAMS, {"x": {3815.0: 1.0, 3960.0: 1.0}}, factors=grid, refine_steps=0)
    gc = c.groups["x"]
    assert not gc.bracketed.any()
    assert (gc.residual < -0.5).all()
    assert c.nominal_group is None and gc.ratio_to_nominal is None


@pytest.mark.parametrize(
    "targets, match",
    [
        ({}, "at least one group"),
        ({"1": {}}, "no measured speed"),
        ({"1": {3815.0: 0.0}}, "must be > 0"),
        ({"1": {-5.0: 0.01}}, "must be > 0"),
    ],
)
def test_bad_targets_are_refused(targets, match) -> None:
    with pytest.raises(ValueError, match=match):
        calibrate(BearingDesign(), FAST_PARAMS, targets, factors=GRID)
