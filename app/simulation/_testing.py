"""Lots for the tests and the benchmarks: :func:`simulate_lot` with a test lot's settings.

Every lot here shares ONE cached batch per (design, params, speeds, rate): each
group's stiffness factor (1.0 nominal, 1.5 under-lubricated; docs/MODEL.md section 6)
is scattered by up to +-3 % in 3 levels, with no damping or per-bearing gain
scatter (:data:`TEST_SCATTER`), so the batch holds ``2 x 3 x speeds`` scenarios
however many bearings the lot has and a test session pays for it once. Each
recording is that level's steady-state record (decimated to 10 kHz with the
model's anti-alias filter) times a re-mounting gain (log-normal, 0.05) plus
white noise of 3e-4 m/s^2.

Serials do not reveal the truth of bearings to screen (``U0001`` ...).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from app.simulation._lot import Scatter, SerialNames, SimulatedLot, simulate_lot
from app.simulation._zip import FORMATS, recording_formats, write_lot_zip
from engine.design import BearingDesign
from engine.dynamics import DEFAULT_PARAMS, ModelParams
from engine.screening import Measurement

__all__ = [
    "FAST_PARAMS",
    "LOT_SPEEDS_RPM",
    "TEST_SCATTER",
    "TEST_SERIALS",
    "LotZip",
    "lot_measurements",
    "make_test_lot",
    "write_test_lot",
]

LOT_SPEEDS_RPM = (3480.0, 3650.0, 3815.0, 3960.0, 4100.0, 4300.0)
"""Speeds around the default model's peaks (3815 rpm nominal, 3960 rpm at 1.5 k_b)."""
FAST_PARAMS = replace(DEFAULT_PARAMS, fs_sim=25e3, settle=0.15, record=0.1)
"""Short settle/record and fs_sim 25 kHz: ~4x cheaper; same peak speeds as the defaults
(3815 / 3961 rpm on a 24 rpm sweep), but not docs/MODEL.md's converged values: for tests only."""
TEST_SCATTER = Scatter(stiffness=0.015, damping=0.0, levels=3, gain=0.0, repeat=0.05)
"""Stiffness levels over +-3 % (2 sigma = 0.03), a re-mounting gain of 0.05 per recording."""
TEST_SERIALS = SerialNames(
    nominal_reference="RN{:03d}", under_reference="RF{:03d}", unknown="U{:04d}"
)
"""``RN001`` nominal references, ``RF001`` under-lubricated ones, ``U0001`` bearings to screen."""


@dataclass(frozen=True)
class LotZip:
    """A simulated lot written to a zip.

    Attributes
    ----------
    lot : SimulatedLot
        The lot, with its truth.
    path : Path
    formats : dict of str -> int
        Recordings written per file format.
    """

    lot: SimulatedLot
    path: Path
    formats: dict[str, int]

    @property
    def truth(self) -> dict[str, str]:
        """serial -> ``"nominal"`` or ``"under-lubricated"``."""
        return self.lot.truth

    @property
    def speeds_rpm(self) -> tuple[float, ...]:
        """The speeds measured [rpm]."""
        return tuple(self.lot.speeds_rpm)

    @property
    def repeats(self) -> int:
        """Recordings per bearing and speed."""
        return self.lot.repeats

    @property
    def sample_rate_hz(self) -> float:
        """Sample rate of every recording [Hz]."""
        return self.lot.sample_rate_hz

    @property
    def n_recordings(self) -> int:
        """Recordings in the zip."""
        return len(self.lot.recordings)


def make_test_lot(
    n_nominal_ref: int,
    n_fault_ref: int,
    n_unknown_nominal: int,
    n_unknown_fault: int,
    speeds_rpm: tuple[float, ...] = LOT_SPEEDS_RPM,
    repeats: int = 2,
    *,
    seed: int = 0,
    design: BearingDesign | None = None,
    params: ModelParams = FAST_PARAMS,
    output_rate_hz: float | None = 10_000.0,
) -> SimulatedLot:
    """A test lot (module docstring), from the cached batch.

    Parameters
    ----------
    n_nominal_ref, n_fault_ref : int
        Reference bearings, grease 1.0 and < 1 (alternately 0.5 and 0.25).
    n_unknown_nominal, n_unknown_fault : int
        Bearings to screen, by truth.
    speeds_rpm : tuple of float
    repeats : int
    seed : int
    design, params, output_rate_hz
        The simulation (default: Table 1, :data:`FAST_PARAMS`, 10 kHz).

    Returns
    -------
    SimulatedLot
    """
    n_unknown = n_unknown_nominal + n_unknown_fault
    return simulate_lot(
        design or BearingDesign(),
        params,
        speeds_rpm=speeds_rpm,
        n_nominal_refs=n_nominal_ref,
        n_under_refs=n_fault_ref,
        n_unknown=n_unknown,
        under_share_unknown=n_unknown_fault / n_unknown if n_unknown else 0.0,
        repeats=repeats,
        under_grease_fractions=(0.5, 0.25),
        scatter=TEST_SCATTER,
        output_rate_hz=output_rate_hz,
        serials=TEST_SERIALS,
        seed=seed,
        cache=True,
    )


def lot_measurements(
    n_nominal_ref: int,
    n_fault_ref: int,
    n_unknown_nominal: int,
    n_unknown_fault: int,
    speeds_rpm: tuple[float, ...] = LOT_SPEEDS_RPM,
    repeats: int = 3,
    *,
    seed: int = 0,
) -> tuple[list[Measurement], dict[str, str]]:
    """Measurements of a :func:`make_test_lot` (Table 1, :data:`FAST_PARAMS`) without files.

    For fast engine tests: rms by :func:`engine.signals.rms` of the samples.

    Returns
    -------
    (measurements, truth)
        truth: serial -> ``"nominal"`` / ``"under-lubricated"``.
    """
    lot = make_test_lot(
        n_nominal_ref, n_fault_ref, n_unknown_nominal, n_unknown_fault, speeds_rpm, repeats,
        seed=seed,
    )  # fmt: skip
    return lot.measurements(), lot.truth


def write_test_lot(
    path: str | Path,
    n_nominal_ref: int,
    n_fault_ref: int,
    n_unknown_nominal: int,
    n_unknown_fault: int,
    speeds_rpm: tuple[float, ...] = LOT_SPEEDS_RPM,
    repeats: int = 2,
    formats: tuple[str, ...] = FORMATS,
    seed: int = 0,
    *,
    design: BearingDesign | None = None,
    params: ModelParams = FAST_PARAMS,
    g_every: int = 7,
    compress: bool = False,
) -> LotZip:
    """A :func:`make_test_lot` written as a zip in every file format in turn.

    Recording k is written in ``formats[k % len(formats)]``; every ``g_every``-th
    one in g instead of m/s^2 (0: never); half of the CSV files carry a time
    column. The manifest has every column (:data:`app.simulation.MANIFEST_COLUMNS`).

    Returns
    -------
    LotZip
    """
    lot = make_test_lot(
        n_nominal_ref, n_fault_ref, n_unknown_nominal, n_unknown_fault, speeds_rpm, repeats,
        seed=seed, design=design, params=params,
    )  # fmt: skip
    written = write_lot_zip(
        lot, path, fmt=formats, g_every=g_every, csv_time=True, compress=compress
    )
    return LotZip(lot, written, recording_formats(len(lot.recordings), formats))
