"""Impact-test identification of the test fixture (docs/MODEL.md section 5; paper section 5).

A hammer tap on the fixture (bearings and rotor mounted) gives a free decay
that is treated as one degree of freedom:

- natural frequency f_n: the peak of the zero-padded FFT magnitude of the decay,
  refined by a parabola through the three bins around the maximum on the log
  magnitude, then corrected from the damped frequency f_d = f_n sqrt(1 - zeta^2)
  to f_n (SDOF theory, e.g. Inman, "Engineering Vibration", sec. 1.6);
- damping ratio zeta by the logarithmic decrement of the band-passed decay's
  positive peaks, delta = ln(x_i / x_{i+1}) per cycle, zeta = delta / sqrt(4 pi^2 + delta^2)
  (Inman sec. 1.6), fitted by least squares over every peak above the noise;
- cross-check: zeta by the half-power bandwidth of the same spectrum,
  zeta = (f_2 - f_1) / (2 f_n) (Inman sec. 2.2).

With the fixture's modal mass m_h, the housing stiffness k_h is the one that
puts the model's linearised in-phase y mode at f_n, and c_h = 2 zeta sqrt(k_h m_h)
(:func:`engine.dynamics.housing_from_modal`); the rigid-assembly estimate
k_h = (m_h + 2 m_b) (2 pi f_n)^2 is reported beside it.

Pure functions on arrays; the sample rate is always a parameter; SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from engine.design import BearingDesign
from engine.dynamics import ModelParams, housing_from_modal, in_phase_mode_frequency_hz
from engine.signals import bandpass

__all__ = [
    "ImpactResult",
    "ModalEstimate",
    "analyse_impact",
    "damping_half_power",
    "damping_log_decrement",
    "decay_onset",
    "housing_from_impact",
    "identify_modal",
    "peak_frequency",
    "rigid_housing_stiffness",
]

_ZERO_PAD = 16
"""Zero-padding factor of the FFT (bin spacing fs / (16 N))."""


@dataclass(frozen=True)
class ModalEstimate:
    """Single-degree-of-freedom parameters of a tap recording.

    Attributes
    ----------
    natural_frequency_hz : float
        f_n [Hz] (undamped), from the refined FFT peak.
    peak_frequency_hz : float
        The refined FFT magnitude peak f_pk [Hz] before the correction to f_n.
    damping_ratio : float
        zeta by logarithmic decrement (the value used downstream).
    damping_ratio_half_power : float or None
        zeta by half-power bandwidth (cross-check); None when a half-power
        point lies outside the spectrum.
    damping_relative_difference : float or None
        (zeta_hp - zeta_ld) / zeta_ld.
    log_decrement : float
        delta per cycle.
    peaks_used : int
        Number of decay peaks in the log-decrement fit.
    sample_rate_hz : float
        Sample rate of the recording [Hz].
    """

    natural_frequency_hz: float
    peak_frequency_hz: float
    damping_ratio: float
    damping_ratio_half_power: float | None
    damping_relative_difference: float | None
    log_decrement: float
    peaks_used: int
    sample_rate_hz: float

    def to_json(self) -> dict[str, float | int | None]:
        """A JSON-safe dict of every attribute."""
        return {
            "natural_frequency_hz": self.natural_frequency_hz,
            "peak_frequency_hz": self.peak_frequency_hz,
            "damping_ratio": self.damping_ratio,
            "damping_ratio_half_power": self.damping_ratio_half_power,
            "damping_relative_difference": self.damping_relative_difference,
            "log_decrement": self.log_decrement,
            "peaks_used": self.peaks_used,
            "sample_rate_hz": self.sample_rate_hz,
        }


@dataclass(frozen=True)
class ImpactResult:
    """The fixture identified from an impact test (docs/MODEL.md section 5).

    Attributes
    ----------
    modal : ModalEstimate
        f_n and zeta of the tap.
    mass : float
        Fixture modal mass m_h [kg] (given by the user).
    stiffness : float
        k_h [N/m] that puts the model's linearised in-phase y mode at f_n.
    damping : float
        c_h = 2 zeta sqrt(k_h m_h) [N s/m].
    rigid_stiffness : float
        (m_h + 2 m_b) (2 pi f_n)^2 [N/m], the rigid-assembly estimate.
    rigid_relative_difference : float
        (rigid_stiffness - stiffness) / stiffness.
    model_frequency_hz : float
        The model's in-phase mode with the identified housing [Hz] (check: ~ f_n).
    """

    modal: ModalEstimate
    mass: float
    stiffness: float
    damping: float
    rigid_stiffness: float
    rigid_relative_difference: float
    model_frequency_hz: float

    def to_json(self) -> dict[str, object]:
        """A JSON-safe dict: the modal estimate plus the housing in SI units."""
        return {
            **self.modal.to_json(),
            "mass_kg": self.mass,
            "stiffness_n_per_m": self.stiffness,
            "damping_n_s_per_m": self.damping,
            "rigid_stiffness_n_per_m": self.rigid_stiffness,
            "rigid_relative_difference": self.rigid_relative_difference,
            "model_frequency_hz": self.model_frequency_hz,
        }


def _as_record(samples: NDArray[np.float64], sample_rate_hz: float) -> NDArray[np.float64]:
    """Check a tap recording: a finite 1-D array of at least 64 samples and fs > 0."""
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim != 1 or x.size < 64:
        raise ValueError(f"an impact recording must be 1-D with >= 64 samples, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("the impact recording contains NaN or infinite samples")
    if not sample_rate_hz > 0:
        raise ValueError(f"sample_rate_hz must be > 0, got {sample_rate_hz}")
    centred: NDArray[np.float64] = x - x.mean()
    return centred


def decay_onset(samples: NDArray[np.float64]) -> int:
    """Index of the tap: the largest absolute sample (the free decay starts there).

    Parameters
    ----------
    samples : ndarray
        The tap recording (any unit).

    Returns
    -------
    int
        Sample index of max |x|.
    """
    return int(np.argmax(np.abs(samples)))


def _parabola_vertex(y0: float, y1: float, y2: float) -> float:
    """Offset in (-1, 1) bins of the vertex of the parabola through (-1, y0), (0, y1), (1, y2)."""
    denom = y0 - 2.0 * y1 + y2
    return 0.0 if denom == 0 else 0.5 * (y0 - y2) / denom


def _spectrum(
    decay: NDArray[np.float64], sample_rate_hz: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Zero-padded one-sided FFT magnitude of the decay (no window: the decay is its own)."""
    n_fft = 1 << int(math.ceil(math.log2(decay.size * _ZERO_PAD)))
    mag = np.abs(np.fft.rfft(decay, n_fft))
    freq = np.asarray(np.fft.rfftfreq(n_fft, 1.0 / sample_rate_hz), dtype=np.float64)
    return freq, mag


def peak_frequency(
    samples: NDArray[np.float64], sample_rate_hz: float, band_hz: tuple[float, float] | None = None
) -> float:
    """The refined FFT magnitude peak of a free decay [Hz].

    The decay from the tap onward is zero-padded 16x; the peak bin is refined by a
    parabola on log magnitude through it and its two neighbours (Gaussian
    interpolation; Gasior & Gonzalez, CERN AB-Note-2004-021).

    Parameters
    ----------
    samples : ndarray
        The tap recording.
    sample_rate_hz : float
        Sample rate [Hz].
    band_hz : (float, float), optional
        Search the peak only in this band [Hz] (default: 1 Hz to Nyquist).

    Returns
    -------
    float
        f_pk [Hz].
    """
    x = _as_record(samples, sample_rate_hz)
    freq, mag = _spectrum(x[decay_onset(x) :], sample_rate_hz)
    return _refined_peak(freq, mag, band_hz)[0]


def _refined_peak(
    freq: NDArray[np.float64], mag: NDArray[np.float64], band_hz: tuple[float, float] | None
) -> tuple[float, int]:
    """(refined peak frequency, peak bin) of a magnitude spectrum within a band."""
    lo, hi = band_hz if band_hz is not None else (1.0, freq[-1])
    inside = np.flatnonzero((freq >= lo) & (freq <= hi))
    if inside.size < 3:
        raise ValueError(f"the search band {lo}-{hi} Hz holds fewer than 3 spectral bins")
    i = int(inside[np.argmax(mag[inside])])
    i = min(max(i, 1), mag.size - 2)
    logs = np.log(np.maximum(mag[i - 1 : i + 2], np.finfo(float).tiny))
    df = freq[1] - freq[0]
    return float(freq[i] + _parabola_vertex(*logs) * df), i


def damping_half_power(
    freq: NDArray[np.float64], mag: NDArray[np.float64], peak_bin: int, natural_frequency_hz: float
) -> float | None:
    """zeta = (f_2 - f_1) / (2 f_n) at the half-power points |X| = |X|_max / sqrt(2).

    Parameters
    ----------
    freq, mag : ndarray
        A finely sampled (zero-padded) magnitude spectrum.
    peak_bin : int
        Index of its maximum.
    natural_frequency_hz : float
        f_n [Hz].

    Returns
    -------
    float or None
        zeta, or None when a half-power point is outside the spectrum.
    """
    level = mag[peak_bin] / math.sqrt(2.0)  # half power: amplitude / sqrt(2)
    left = np.flatnonzero(mag[:peak_bin] < level)
    right = np.flatnonzero(mag[peak_bin:] < level)
    if left.size == 0 or right.size == 0:
        return None
    i1 = int(left[-1])  # mag[i1] < level <= mag[i1 + 1]
    i2 = peak_bin + int(right[0])  # mag[i2 - 1] >= level > mag[i2]
    f1 = np.interp(level, [mag[i1], mag[i1 + 1]], [freq[i1], freq[i1 + 1]])
    f2 = np.interp(level, [mag[i2], mag[i2 - 1]], [freq[i2], freq[i2 - 1]])
    return float((f2 - f1) / (2.0 * natural_frequency_hz))


def _peak_heights(y: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positive local maxima of y, refined by a parabola: (fractional indices, heights)."""
    mid = y[1:-1]
    idx = np.flatnonzero((mid > y[:-2]) & (mid >= y[2:]) & (mid > 0)) + 1
    y0, y1, y2 = y[idx - 1], y[idx], y[idx + 1]
    denom = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(denom != 0, 0.5 * (y0 - y2) / denom, 0.0)
    heights = y1 - 0.25 * (y0 - y2) * off  # parabola vertex value
    return idx.astype(np.float64) + off, heights


@dataclass(frozen=True)
class _Decay:
    """What the log-decrement fit found (internal)."""

    zeta: float
    delta: float
    sigma: float  # decay rate [1/s]
    n_peaks: int
    first_peak: float  # height of the first kept peak
    noise: float  # band-passed noise rms


def _fit_decay(
    x: NDArray[np.float64],
    sample_rate_hz: float,
    frequency_hz: float,
    skip_cycles: int,
    noise_factor: float,
    min_fraction: float,
) -> _Decay:
    """The log-decrement fit of :func:`damping_log_decrement` (x already checked and centred)."""
    nyq = 0.5 * sample_rate_hz
    band = (0.6 * frequency_hz, min(1.4 * frequency_hz, 0.95 * nyq))
    y = bandpass(x, sample_rate_hz, band)
    onset = decay_onset(x)
    tail = y[-max(x.size // 10, 16) :]
    noise = float(np.sqrt(np.mean(tail**2)))
    pre = y[: max(onset - int(2 * sample_rate_hz / frequency_hz), 0)]
    if pre.size >= 32:
        noise = min(noise, float(np.sqrt(np.mean(pre**2))))
    pos, heights = _peak_heights(y[onset:])
    pos, heights = pos[skip_cycles:], heights[skip_cycles:]
    if heights.size:
        limit = max(noise_factor * noise, min_fraction * heights[0])
        below = np.flatnonzero(heights < limit)
        stop = int(below[0]) if below.size else heights.size
        pos, heights = pos[:stop], heights[:stop]
    if heights.size < 3:
        raise ValueError(
            f"only {heights.size} decay peaks above the noise near {frequency_hz:.1f} Hz; "
            "a longer or cleaner tap recording is needed"
        )
    t = pos / sample_rate_hz
    # ln x = c - sigma t, weighted by 1/std(ln x) ~ x / noise (weighted least squares)
    sigma = float(-np.polyfit(t, np.log(heights), 1, w=heights)[0])
    period = float(np.mean(np.diff(t)))
    delta = sigma * period  # log decrement per cycle
    zeta = delta / math.sqrt(4.0 * math.pi**2 + delta**2)  # Inman sec. 1.6
    return _Decay(zeta, delta, sigma, int(heights.size), float(heights[0]), noise)


def damping_log_decrement(
    samples: NDArray[np.float64],
    sample_rate_hz: float,
    frequency_hz: float,
    *,
    skip_cycles: int = 2,
    noise_factor: float = 5.0,
    min_fraction: float = 0.02,
) -> tuple[float, float, int]:
    """Damping ratio by logarithmic decrement of the band-passed free decay.

    The recording is band-passed to [0.6, 1.4] f (a 4th-order zero-phase
    Butterworth, :func:`engine.signals.bandpass`), the positive peaks after the
    tap are refined by parabolas, the first ``skip_cycles`` peaks are dropped
    (hammer contact and filter edge), and the peaks are kept while they stay above
    ``noise_factor`` times the band-passed noise rms (estimated from the last 10%
    of the record and the pre-trigger part, the smaller) and above ``min_fraction``
    of the first kept peak. ln(peak) against peak time is fitted by a straight line
    of slope -sigma, by least squares weighted by the peak height (std(ln x) ~ noise / x);
    delta = sigma T_d with T_d the mean peak spacing, and
    zeta = delta / sqrt(4 pi^2 + delta^2) (Inman, "Engineering Vibration", sec. 1.6).

    Parameters
    ----------
    samples : ndarray
        The tap recording.
    sample_rate_hz : float
        Sample rate [Hz].
    frequency_hz : float
        The mode's frequency [Hz] (centre of the band-pass).
    skip_cycles : int
        Peaks dropped after the tap.
    noise_factor, min_fraction : float
        Peak acceptance limits (see above).

    Returns
    -------
    (zeta, delta, n_peaks) : (float, float, int)

    Raises
    ------
    ValueError
        Fewer than 3 usable peaks (a decay too short or too noisy).
    """
    x = _as_record(samples, sample_rate_hz)
    d = _fit_decay(x, sample_rate_hz, frequency_hz, skip_cycles, noise_factor, min_fraction)
    return d.zeta, d.delta, d.n_peaks


def identify_modal(
    samples: NDArray[np.float64], sample_rate_hz: float, band_hz: tuple[float, float] | None = None
) -> ModalEstimate:
    """f_n and zeta of a tap recording as one degree of freedom (docs/MODEL.md section 5).

    Steps: (1) a rough peak f_0 from the spectrum of the whole decay; (2) zeta and
    the decay rate sigma by :func:`damping_log_decrement` around f_0; (3) the
    spectrum again, of the decay only until its envelope reaches the noise (or
    0.1% of its start), so that the noise after the decay does not blur the peak;
    its refined peak gives f_n and its half-power bandwidth the cross-check.

    Parameters
    ----------
    samples : ndarray
        Acceleration of the fixture after a hammer tap (any unit; pre-trigger allowed).
    sample_rate_hz : float
        Sample rate [Hz].
    band_hz : (float, float), optional
        Look for the mode only in this band [Hz] (when the tap excites several).

    Returns
    -------
    ModalEstimate

    Examples
    --------
    A synthetic free decay at 500 Hz with zeta = 0.02:

    >>> fs, f_n, zeta = 10_000.0, 500.0, 0.02
    >>> t = np.arange(4096) / fs
    >>> w = 2 * np.pi * f_n
    >>> x = np.exp(-zeta * w * t) * np.sin(w * np.sqrt(1 - zeta**2) * t)
    >>> modal = identify_modal(x, fs)
    >>> round(modal.natural_frequency_hz, 1), round(modal.damping_ratio, 4)
    (500.1, 0.02)
    """
    x = _as_record(samples, sample_rate_hz)
    onset = decay_onset(x)
    freq, mag = _spectrum(x[onset:], sample_rate_hz)
    f_0, _ = _refined_peak(freq, mag, band_hz)
    decay = _fit_decay(x, sample_rate_hz, f_0, 2, 5.0, 0.02)
    # Envelope h0 exp(-sigma t) reaches max(noise, 1e-3 h0) after ln(h0 / floor) / sigma.
    floor = max(decay.noise, 1e-3 * decay.first_peak)
    span = math.log(max(decay.first_peak / floor, math.e)) / max(decay.sigma, 1e-12)
    n_seg = int(min(x.size - onset, max(span * sample_rate_hz, 64)))
    freq, mag = _spectrum(x[onset : onset + n_seg], sample_rate_hz)
    f_pk, i_pk = _refined_peak(freq, mag, band_hz)
    zeta = decay.zeta
    # The decay's magnitude spectrum peaks at the damped frequency f_n sqrt(1 - zeta^2)
    # (the image term at -f_d neglected; Inman sec. 1.6).
    f_n = f_pk / math.sqrt(1.0 - zeta**2)
    zeta_hp = damping_half_power(freq, mag, i_pk, f_n)
    diff = None if zeta_hp is None or zeta == 0 else (zeta_hp - zeta) / zeta
    return ModalEstimate(
        natural_frequency_hz=f_n,
        peak_frequency_hz=f_pk,
        damping_ratio=zeta,
        damping_ratio_half_power=zeta_hp,
        damping_relative_difference=diff,
        log_decrement=decay.delta,
        peaks_used=decay.n_peaks,
        sample_rate_hz=float(sample_rate_hz),
    )


def rigid_housing_stiffness(
    design: BearingDesign, mass: float, natural_frequency_hz: float
) -> float:
    """k_h = (m_h + 2 m_b) (2 pi f_n)^2 [N/m]: housing, bearings and rotor as one rigid mass (docs/MODEL.md section 5).

    Parameters
    ----------
    design : BearingDesign
        Gives m_b (:attr:`BearingDesign.moving_mass`).
    mass : float
        m_h [kg].
    natural_frequency_hz : float
        f_n [Hz].

    Examples
    --------
    >>> from engine.design import BearingDesign
    >>> round(rigid_housing_stiffness(BearingDesign(), 10e-3, 546.27) / 1e6, 3)
    2.766
    """
    return (mass + 2.0 * design.moving_mass) * (2.0 * math.pi * natural_frequency_hz) ** 2


def housing_from_impact(
    design: BearingDesign, params: ModelParams, modal: ModalEstimate, mass: float
) -> ImpactResult:
    """k_h and c_h of the fixture from its modal estimate and mass (docs/MODEL.md section 5).

    Parameters
    ----------
    design : BearingDesign
    params : engine.dynamics.ModelParams
        The model whose linearised in-phase y mode is matched to f_n.
    modal : ModalEstimate
        From :func:`identify_modal`.
    mass : float
        Fixture modal mass m_h [kg], > 0.

    Returns
    -------
    ImpactResult
    """
    if not mass > 0:
        raise ValueError(f"the fixture mass must be > 0 kg, got {mass}")
    housing = housing_from_modal(
        design, params, mass, modal.natural_frequency_hz, modal.damping_ratio
    )
    rigid = rigid_housing_stiffness(design, mass, modal.natural_frequency_hz)
    check = in_phase_mode_frequency_hz(design, replace(params, housing=housing))
    return ImpactResult(
        modal=modal,
        mass=float(mass),
        stiffness=float(housing.stiffness),
        damping=float(housing.damping),
        rigid_stiffness=float(rigid),
        rigid_relative_difference=float((rigid - housing.stiffness) / housing.stiffness),
        model_frequency_hz=float(check),
    )


def analyse_impact(
    samples: NDArray[np.float64],
    sample_rate_hz: float,
    design: BearingDesign,
    params: ModelParams,
    mass: float,
    band_hz: tuple[float, float] | None = None,
) -> ImpactResult:
    """The whole impact test: :func:`identify_modal` then :func:`housing_from_impact`.

    Parameters
    ----------
    samples : ndarray
        Tap recording (acceleration).
    sample_rate_hz : float
        Sample rate [Hz].
    design : BearingDesign
    params : engine.dynamics.ModelParams
    mass : float
        Fixture modal mass m_h [kg].
    band_hz : (float, float), optional
        Band in which to look for the mode [Hz].

    Returns
    -------
    ImpactResult

    Examples
    --------
    The housing of the same 500 Hz decay as :func:`identify_modal`'s example, for a 10 g fixture:

    >>> from engine.design import BearingDesign
    >>> from engine.dynamics import DEFAULT_PARAMS
    >>> fs, w = 10_000.0, 2 * np.pi * 500.0
    >>> t = np.arange(4096) / fs
    >>> x = np.exp(-0.02 * w * t) * np.sin(w * np.sqrt(1 - 0.02**2) * t)
    >>> result = analyse_impact(x, fs, BearingDesign(), DEFAULT_PARAMS, 10e-3)
    >>> round(result.model_frequency_hz, 1), round(result.stiffness / 1e6, 2)
    (500.1, 3.1)
    """
    return housing_from_impact(
        design, params, identify_modal(samples, sample_rate_hz, band_hz), mass
    )
