"""The default sweep reproduces the paper; its numerical defaults are converged (docs/MODEL.md s. 3-4, 6)."""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from engine.design import BearingDesign, ParameterError
from engine.dynamics import DEFAULT_PARAMS
from engine.sweep import check_speeds, parse_factors, parse_speeds, refine_peak, sweep

DESIGN = BearingDesign()
SPEEDS = np.arange(2160.0, 4800.0 + 1, 24.0)  # the default grid, 111 speeds


@pytest.fixture(scope="module")
def pool():
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as ex:
        yield ex


@pytest.fixture(scope="module")
def default_sweep(pool):
    return sweep(DESIGN, DEFAULT_PARAMS, SPEEDS, [1.0, 1.5], executor=pool)


def test_default_sweep_peaks_where_the_paper_measured(default_sweep):
    # Paper: 3815 rpm nominal, 3960 rpm at 1.5 k_b; docs/MODEL.md's independent implementation
    # puts them at 3815 and 3961 rpm on this 24 rpm grid.
    nominal, greaseless = default_sweep.peak_speed_rpm
    assert nominal == pytest.approx(3815, abs=5)
    assert greaseless == pytest.approx(3961, abs=5)
    assert not default_sweep.peak_at_edge.any()
    assert default_sweep.stationary.all()
    # The peak is a resonance: well above the sweep's median level.
    assert np.all(default_sweep.rms.max(axis=1) > 3 * np.median(default_sweep.rms, axis=1))


def test_halving_dt_changes_rms_by_less_than_half_a_percent(default_sweep, pool):
    fine = sweep(DESIGN, replace(DEFAULT_PARAMS, fs_sim=100e3), SPEEDS, [1.0, 1.5], executor=pool)
    change = np.abs(fine.rms / default_sweep.rms - 1)
    assert change.max() < 0.005, f"max change {change.max():.4%}"


def test_longer_settling_changes_rms_by_less_than_half_a_percent(default_sweep, pool):
    # Twice the default settle. (What remains, ~0.4 %, is mostly the record window's phase
    # against the ball-pass period, not an undecayed transient: a 0.45 s settle moves one
    # off-resonance speed by 0.86 % and 0.6 s moves it back.)
    longer = sweep(DESIGN, replace(DEFAULT_PARAMS, settle=0.6), SPEEDS, [1.0, 1.5], executor=pool)
    change = np.abs(longer.rms / default_sweep.rms - 1)
    assert change.max() < 0.005, f"max change {change.max():.4%}"


def test_refine_peak_finds_the_vertex_of_a_parabola():
    x = np.arange(0.0, 10.0)
    y = -((x - 4.3) ** 2) + 7
    xp, yp, edge = refine_peak(x, y)
    assert xp == pytest.approx(4.3) and yp == pytest.approx(7.0) and not edge
    xp, _, edge = refine_peak(x, x)  # rising: the maximum is the last point
    assert xp == 9.0 and edge


def test_parse_speeds():
    np.testing.assert_array_equal(parse_speeds("2160:4800:24"), SPEEDS)
    np.testing.assert_array_equal(parse_speeds("100:150:20"), [100, 120, 140])
    np.testing.assert_array_equal(parse_speeds("3815, 3960"), [3815, 3960])
    for bad in ("fast", "0,100", "1:2", "10:5:1", "-5:10:1"):
        with pytest.raises(ParameterError):
            parse_speeds(bad)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("3000:inf:10", "'inf' is not a finite number"),  # was an OverflowError
        ("nan", "'nan' is not a finite number"),
        ("3800,-inf", "'-inf' is not a finite number"),
        ("1:100000000:1", "100000000 speeds, more than 20000"),  # refused before it is built
        ("0,3800", "every speed must be > 0 rpm"),
        ("4800:2160:24", "stop >= start"),
    ],
)
def test_speed_grids_are_refused_by_name(text, words):
    with pytest.raises(ParameterError, match="speeds") as info:
        parse_speeds(text)
    assert words in str(info.value)


def test_checked_speeds_and_factors():
    assert parse_speeds("2160:4800:24").size == 111 and parse_speeds("3960,3815")[0] == 3815
    np.testing.assert_array_equal(check_speeds([3960.0, 3815.0]), [3815.0, 3960.0])
    for bad in ([], [float("nan")], [-5.0], [1.0] * 20_001):
        with pytest.raises(ParameterError, match="speeds"):
            check_speeds(bad)
    with pytest.raises(ParameterError, match="factors: 'inf' is not a finite number"):
        parse_factors("1,inf")
