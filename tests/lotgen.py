"""Simulated lots for tests: bearings of known grease, measured by the model.

The cost of a simulated lot is the model, so every lot here comes from ONE
batched :func:`engine.dynamics.simulate` call that is shared across bearings:
each group's stiffness factor (1.0 nominal, 1.5 under-lubricated; MODEL.md
section 6) is scattered per bearing by up to +-``scatter`` (default 3%), but the
scatter is quantised to ``levels`` values spread evenly over that range, so the
batch holds ``2 x levels x speeds`` scenarios however many bearings the lot has.
Each bearing draws one level; each recording is that level's steady-state
record (decimated to ``output_rate_hz`` with the model's anti-alias filter)
times a re-mounting gain (log-normal, ``gain_scatter`` per repeat) plus white
measurement noise of ``noise_rms_m_s2``. The simulation is cached per
(design, params, speeds, factors, rate), so a test session pays for it once.

Two outputs:

- :func:`simulate_lot` writes a zip in the lot format (``manifest.csv`` +
  recordings in every supported file format, read by
  ``app.recordings.parsers.iter_lot_zip``) and returns the truth;
- :func:`lot_measurements` gives :class:`engine.screening.Measurement` objects
  directly, with no files, for fast engine tests.

Serials do not reveal the truth of bearings to screen (``U0001`` ...).
"""

from __future__ import annotations

import csv
import functools
import io
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from app.simulation.lot import FORMATS as ALL_FORMATS
from app.simulation.lot import MANIFEST_COLUMNS, encode_recording
from engine.design import BearingDesign
from engine.dynamics import DEFAULT_PARAMS, ModelParams, simulate
from engine.screening import Measurement
from engine.signals import rms

__all__ = [
    "ALL_FORMATS",
    "FAST_PARAMS",
    "LOT_SPEEDS_RPM",
    "NOMINAL",
    "UNDER",
    "LotBearing",
    "encode_recording",
    "SimulatedLot",
    "lot_measurements",
    "plan_lot",
    "simulate_lot",
    "simulated_records",
]

NOMINAL = "nominal"
UNDER = "under-lubricated"
G = 9.80665  # standard gravity [m/s^2], for recordings written in g
LOT_SPEEDS_RPM = (3480.0, 3650.0, 3815.0, 3960.0, 4100.0, 4300.0)
"""Speeds around the default model's peaks (3815 rpm nominal, 3960 rpm at 1.5 k_b)."""
FAST_PARAMS = replace(DEFAULT_PARAMS, fs_sim=25e3, settle=0.15, record=0.1)
"""Short settle/record and fs_sim 25 kHz: ~4x cheaper; same peak speeds as the defaults
(3815 / 3961 rpm on a 24 rpm sweep), but not MODEL.md's converged values: for tests only."""


@dataclass(frozen=True)
class LotBearing:
    """One simulated bearing.

    Attributes
    ----------
    serial, role : str
    grease_fraction : float or None
        Known for references only.
    truth : str
        ``"nominal"`` or ``"under-lubricated"``.
    level : int
        Index of its stiffness factor in the batch.
    stiffness_factor : float
    """

    serial: str
    role: str
    grease_fraction: float | None
    truth: str
    level: int
    stiffness_factor: float


@dataclass(frozen=True)
class SimulatedLot:
    """A lot written to a zip, with its truth.

    Attributes
    ----------
    path : Path
    bearings : tuple of LotBearing
    truth : dict of str -> str
        serial -> ``"nominal"`` or ``"under-lubricated"``.
    speeds_rpm : tuple of float
    repeats : int
    sample_rate_hz : float
    formats : dict of str -> int
        Recordings written per file format.
    n_recordings : int
    """

    path: Path
    bearings: tuple[LotBearing, ...]
    truth: dict[str, str]
    speeds_rpm: tuple[float, ...]
    repeats: int
    sample_rate_hz: float
    formats: dict[str, int]
    n_recordings: int


def _factor_levels(base: float, scatter: float, levels: int) -> np.ndarray:
    """``levels`` factors evenly over base (1 +- scatter)."""
    if levels == 1:
        return np.array([base])
    return base * (1.0 + scatter * np.linspace(-1.0, 1.0, levels))


def plan_lot(
    n_nominal_ref: int,
    n_fault_ref: int,
    n_unknown_nominal: int,
    n_unknown_fault: int,
    *,
    seed: int = 0,
    levels: int = 3,
    scatter: float = 0.03,
    under_factor: float = 1.5,
    fault_grease_fractions: tuple[float, ...] = (0.5, 0.25),
) -> tuple[tuple[LotBearing, ...], np.ndarray]:
    """The bearings of a lot and the stiffness factors of the shared batch.

    Returns
    -------
    (bearings, factors)
        ``factors`` (2 levels,): the nominal levels then the under-lubricated ones;
        ``bearing.level`` indexes it. Unknown bearings are shuffled.
    """
    rng = np.random.default_rng(seed)
    factors = np.concatenate(
        [_factor_levels(1.0, scatter, levels), _factor_levels(under_factor, scatter, levels)]
    )
    out: list[LotBearing] = []

    def add(serial: str, role: str, gf: float | None, under: bool) -> None:
        level = int(rng.integers(levels)) + (levels if under else 0)
        out.append(
            LotBearing(serial, role, gf, UNDER if under else NOMINAL, level, float(factors[level]))
        )

    for i in range(n_nominal_ref):
        add(f"RN{i + 1:03d}", "reference", 1.0, False)
    for i in range(n_fault_ref):
        gf = fault_grease_fractions[i % len(fault_grease_fractions)]
        add(f"RF{i + 1:03d}", "reference", gf, True)
    unknown = [False] * n_unknown_nominal + [True] * n_unknown_fault
    rng.shuffle(unknown)
    for i, under in enumerate(unknown):
        add(f"U{i + 1:04d}", "unknown", None, under)
    return tuple(out), factors


@functools.lru_cache(maxsize=8)
def _records_cached(
    design: BearingDesign,
    params: ModelParams,
    speeds: tuple[float, ...],
    factors: tuple[float, ...],
    output_rate_hz: float | None,
) -> tuple[np.ndarray, float]:
    sim = simulate(
        design,
        params,
        np.array(speeds)[None, :],
        np.array(factors)[:, None],
        keep_record=True,
        output_rate_hz=output_rate_hz,
    )
    assert sim.record is not None and sim.record_rate_hz is not None
    rec = sim.record.reshape(len(factors), len(speeds), -1)
    rec.setflags(write=False)
    return rec, float(sim.record_rate_hz)


def simulated_records(
    design: BearingDesign,
    params: ModelParams,
    speeds_rpm: tuple[float, ...],
    factors: np.ndarray,
    output_rate_hz: float | None = 10_000.0,
) -> tuple[np.ndarray, float]:
    """Steady-state records of every (factor, speed) in one batch (cached).

    Returns
    -------
    (records, rate_hz)
        records (F, S, n) [m/s^2] at rate_hz.
    """
    return _records_cached(
        design,
        params,
        tuple(float(v) for v in speeds_rpm),
        tuple(float(f) for f in factors),
        None if output_rate_hz is None else float(output_rate_hz),
    )


def _recordings(
    bearings: tuple[LotBearing, ...],
    records: np.ndarray,
    speeds: tuple[float, ...],
    repeats: int,
    rng: np.random.Generator,
    noise_rms_m_s2: float,
    gain_scatter: float,
):
    """Yield (bearing, speed, repeat, samples [m/s^2]) with per-recording gain and noise."""
    for b in bearings:
        for j, speed in enumerate(speeds):
            clean = records[b.level, j]
            for r in range(1, repeats + 1):
                gain = float(np.exp(gain_scatter * rng.standard_normal()))
                noisy = gain * clean + noise_rms_m_s2 * rng.standard_normal(clean.size)
                yield b, speed, r, noisy


def lot_measurements(
    n_nominal_ref: int,
    n_fault_ref: int,
    n_unknown_nominal: int,
    n_unknown_fault: int,
    speeds_rpm: tuple[float, ...] = LOT_SPEEDS_RPM,
    repeats: int = 3,
    *,
    seed: int = 0,
    design: BearingDesign | None = None,
    params: ModelParams = FAST_PARAMS,
    levels: int = 3,
    scatter: float = 0.03,
    under_factor: float = 1.5,
    noise_rms_m_s2: float = 3e-4,
    gain_scatter: float = 0.05,
    output_rate_hz: float | None = 10_000.0,
) -> tuple[list[Measurement], dict[str, str]]:
    """Measurements of a simulated lot without files (rms by :func:`engine.signals.rms`).

    Returns
    -------
    (measurements, truth)
        truth: serial -> ``"nominal"`` / ``"under-lubricated"``.
    """
    design = design or BearingDesign()
    bearings, factors = plan_lot(
        n_nominal_ref, n_fault_ref, n_unknown_nominal, n_unknown_fault,
        seed=seed, levels=levels, scatter=scatter, under_factor=under_factor,
    )  # fmt: skip
    speeds = tuple(float(v) for v in speeds_rpm)
    records, _ = simulated_records(design, params, speeds, factors, output_rate_hz)
    rng = np.random.default_rng(seed + 1)
    out = [
        Measurement(b.serial, b.role, b.grease_fraction, speed, r, float(rms(x)))
        for b, speed, r, x in _recordings(
            bearings, records, speeds, repeats, rng, noise_rms_m_s2, gain_scatter
        )
    ]
    return out, {b.serial: b.truth for b in bearings}


def simulate_lot(
    path: str | Path,
    n_nominal_ref: int,
    n_fault_ref: int,
    n_unknown_nominal: int,
    n_unknown_fault: int,
    speeds_rpm: tuple[float, ...] = LOT_SPEEDS_RPM,
    repeats: int = 2,
    formats: tuple[str, ...] = ALL_FORMATS,
    seed: int = 0,
    *,
    design: BearingDesign | None = None,
    params: ModelParams = FAST_PARAMS,
    levels: int = 3,
    scatter: float = 0.03,
    under_factor: float = 1.5,
    noise_rms_m_s2: float = 3e-4,
    gain_scatter: float = 0.05,
    output_rate_hz: float | None = 10_000.0,
    g_every: int = 7,
    compress: bool = False,
) -> SimulatedLot:
    """Write a simulated lot as a zip in the lot format; return it with its truth.

    Recording k is written in ``formats[k % len(formats)]``; every ``g_every``-th
    one in g instead of m/s^2 (``units`` column ``g``; 0: never); half of the CSV
    files carry a time column. The manifest has every column: serial, speed_rpm,
    file, sample_rate_hz, units, repeat, role, grease_fraction.

    Parameters
    ----------
    path : str or Path
        The zip to write (parents created).
    n_nominal_ref, n_fault_ref : int
        Reference bearings, grease 1.0 and < 1 (alternately 0.5 and 0.25).
    n_unknown_nominal, n_unknown_fault : int
        Bearings to screen, by truth.
    speeds_rpm : tuple of float
    repeats : int
    formats : tuple of str
    seed : int
    design, params, levels, scatter, under_factor, noise_rms_m_s2, gain_scatter, output_rate_hz
        The simulation (module docstring).
    g_every : int
    compress : bool
        Deflate the members (default: stored, as rigs' zips of float data mostly are).

    Returns
    -------
    SimulatedLot
    """
    design = design or BearingDesign()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    bad = set(formats) - set(ALL_FORMATS)
    if bad or not formats:
        raise ValueError(f"unknown formats {sorted(bad)}; expected some of {ALL_FORMATS}")
    bearings, factors = plan_lot(
        n_nominal_ref, n_fault_ref, n_unknown_nominal, n_unknown_fault,
        seed=seed, levels=levels, scatter=scatter, under_factor=under_factor,
    )  # fmt: skip
    speeds = tuple(float(v) for v in speeds_rpm)
    records, rate = simulated_records(design, params, speeds, factors, output_rate_hz)
    rng = np.random.default_rng(seed + 1)
    manifest = io.StringIO()
    writer = csv.writer(manifest, lineterminator="\n")
    writer.writerow(MANIFEST_COLUMNS)
    counts = dict.fromkeys(formats, 0)
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    k = 0
    with zipfile.ZipFile(path, "w", compression=method) as zf:
        for b, speed, r, x in _recordings(
            bearings, records, speeds, repeats, rng, noise_rms_m_s2, gain_scatter
        ):
            fmt = formats[k % len(formats)]
            in_g = g_every > 0 and k % g_every == g_every - 1
            name = f"recordings/{b.serial}/{b.serial}_{speed:g}rpm_r{r}.{fmt}"
            data = encode_recording(
                x / G if in_g else x, rate, fmt, with_time=(k // len(formats)) % 2 == 1
            )
            zf.writestr(name, data)
            writer.writerow(
                [
                    b.serial,
                    f"{speed:g}",
                    name,
                    f"{rate:g}",
                    "g" if in_g else "m/s^2",
                    r,
                    b.role,
                    "" if b.grease_fraction is None else f"{b.grease_fraction:g}",
                ]
            )
            counts[fmt] += 1
            k += 1
        zf.writestr("manifest.csv", manifest.getvalue())
    return SimulatedLot(
        path=path,
        bearings=bearings,
        truth={b.serial: b.truth for b in bearings},
        speeds_rpm=speeds,
        repeats=repeats,
        sample_rate_hz=rate,
        formats=counts,
        n_recordings=k,
    )
