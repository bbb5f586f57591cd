"""Simulated lots for the stiffness-factor tests: an analytic family of resonance curves.

The model's rms-speed curve near its peak is a resonance that moves up with the contact
stiffness (docs/MODEL.md section 3: 3815 rpm at k_b, 3961 rpm at 1.5 k_b, so the peak
speed goes as s^0.093), about 150 rpm wide at half power (2 % damping). The tests draw
bearings from that curve at their true factor (not from the family's grid, so the
interpolation is tested too), with each bearing's own width (its damping), a gain per
repeat (mounting), a speed offset per recording and noise per recording; fast enough
for hundreds of bearings with no simulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.screening import DEFAULT_FAMILY_FACTORS, CurveFamily, Measurement

SPEEDS_RPM = np.round(np.linspace(3450.0, 4350.0, 12), 6)
PEAK_RPM, PEAK_EXPONENT, HALF_WIDTH_RPM = 3815.0, 0.093, 75.0


def log_curve(s: np.ndarray | float, v: np.ndarray | float, width: float = HALF_WIDTH_RPM):
    """ln rms of a bearing of factor s at speed v: a resonance peak at 3815 s^0.093 rpm."""
    peak = PEAK_RPM * np.asarray(s, dtype=float) ** PEAK_EXPONENT
    return -0.5 * np.log1p(((np.asarray(v, dtype=float) - peak) / width) ** 2)


def family(speeds: np.ndarray = SPEEDS_RPM) -> CurveFamily:
    """The family on the default factor grid (as :func:`engine.screening.family_from_model`)."""
    f = DEFAULT_FAMILY_FACTORS
    return CurveFamily(f, speeds, log_curve(f[:, None], speeds[None, :]))


@dataclass(frozen=True)
class Noise:
    """How recordings differ: ln-rms noise, speed jitter [rpm], gain scatter (ln) per repeat
    and per bearing, and each bearing's width scatter (its damping; relative)."""

    sigma: float = 0.03
    jitter_rpm: float = 10.0
    repeat_gain: float = 0.2
    width: float = 0.05


def bearing_rms(
    rng: np.random.Generator, s: float, repeats: int, noise: Noise, speeds: np.ndarray = SPEEDS_RPM
) -> dict[int, dict[float, float]]:
    """{repeat: {speed: rms}} of one bearing of factor s."""
    width = HALF_WIDTH_RPM * (1.0 + noise.width * rng.standard_normal())
    out: dict[int, dict[float, float]] = {}
    for r in range(1, repeats + 1):
        gain = noise.repeat_gain * rng.standard_normal()
        v = speeds + noise.jitter_rpm * rng.standard_normal(speeds.size)
        y = gain + log_curve(s, v, width) + noise.sigma * rng.standard_normal(speeds.size)
        out[r] = {float(sp): float(np.exp(val)) for sp, val in zip(speeds, y, strict=True)}
    return out


def lot(
    rng: np.random.Generator,
    noise: Noise,
    *,
    n_refs: int = 6,
    n_unknown: int = 24,
    repeats: int = 2,
    scatter: float = 0.08,
    under: float = 1.45,
    under_scatter: float = 0.10,
) -> tuple[list[Measurement], dict[str, float], dict[str, bool]]:
    """The hard lot: (measurements, true factor, truly under-lubricated).

    By default: nominal factors 1 scattering 8 % (sd), under-lubricated 1.45 x scattering
    10 %, each at least 0.75; 6 + 6 references and 24 bearings to screen (each
    under-lubricated with probability 0.3), 2 repeats.
    """
    factors, labels, ms = {}, {}, []
    plan = [(f"RN{i}", "reference", 1.0, False) for i in range(n_refs)]
    plan += [(f"RU{i}", "reference", 0.5, True) for i in range(n_refs)]
    plan += [(f"B{i:03d}", "unknown", None, bool(rng.random() < 0.3)) for i in range(n_unknown)]
    for serial, role, grease, is_under in plan:
        base, sd = (under, under_scatter) if is_under else (1.0, scatter)
        s = float(max(0.75, base * (1.0 + sd * rng.standard_normal())))
        factors[serial], labels[serial] = s, is_under
        for r, by_speed in bearing_rms(rng, s, repeats, noise).items():
            ms += [Measurement(serial, role, grease, v, r, x) for v, x in by_speed.items()]
    return ms, factors, labels
