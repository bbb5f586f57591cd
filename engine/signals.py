"""Signal features of acceleration records: rms, band-pass, spectra, envelope (docs/MODEL.md, Signals).

Pure functions on arrays; the sample rate is always a parameter. The same
band-pass serves the model's rms and the measurement pipeline, so simulated
and measured rms compare like with like.

Units: samples are acceleration [m/s^2] unless a function says otherwise;
frequencies are Hz. The envelope-spectrum method and its scoring follow the
shared data README (``shared/data/README.md``), so that the verdicts on the
CWRU recordings can be checked against it:

1. mean removed; 2. 4th-order zero-phase Butterworth band-pass; 3. Hilbert
magnitude, mean removed; 4. Hann-windowed FFT of the whole record. A line's
prominence is its height in dB over the median of the spectrum in
[0.75 f, 1.25 f]; a kinematic line is looked for within +-3 % of its
expected frequency (rolling elements slip), shaft harmonics within +-2 %.

The velocity bands and the amplitude spectrum live in ``engine/_spectra.py``, the
lines of a spectrum in ``engine/_spectral_lines.py``; both are re-exported here.

Like ``scipy.signal``, the features of a record (:func:`rms`, :func:`peak`,
:func:`crest_factor`, :func:`kurtosis`, :func:`band_velocity_rms`,
:func:`amplitude_spectrum`, :func:`bandpass`) take ``axis`` (default -1): an
array of records gives one value per record, each the value of that record alone.
A 1-D record gives a Python float where it always did. The kurtogram, the
envelope spectrum and the ingest features take one 1-D record.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal as _signal

from engine._records import as_record, as_records, float_or_array
from engine._spectra import (
    ISO_VELOCITY_BANDS_HZ,
    amplitude_spectrum,
    band_velocity_rms,
    band_velocity_rms_centred,
)
from engine._spectral_lines import (
    FAULT_LINES,
    characteristic_amplitudes,
    envelope_peaks,
    fault_line_verdict,
    pick_line,
)

__all__ = [
    "BANDPASS_ORDER",
    "FAULT_LINES",
    "ISO_VELOCITY_BANDS_HZ",
    "amplitude_spectrum",
    "band_velocity_rms",
    "bandpass",
    "characteristic_amplitudes",
    "crest_factor",
    "envelope_peaks",
    "envelope_spectrum",
    "fault_line_verdict",
    "kurtosis",
    "kurtosis_band",
    "peak",
    "pick_line",
    "recording_features",
    "rms",
]

BANDPASS_ORDER = 4
"""Butterworth order of every band-pass here (as the shared data README's method)."""


def bandpass(
    x: NDArray[np.float64], sample_rate_hz: float, band_hz: tuple[float, float], axis: int = -1
) -> NDArray[np.float64]:
    """Zero-phase Butterworth band-pass (``butter(..., output='sos')`` + ``sosfiltfilt``).

    Parameters
    ----------
    x : ndarray
        Samples; filtered along ``axis``.
    sample_rate_hz : float
        Sample rate [Hz].
    band_hz : (float, float)
        Pass band [lo, hi] in Hz, 0 < lo < hi < sample_rate_hz / 2.
    axis : int
        The axis of the samples (default -1).

    Returns
    -------
    ndarray
        The filtered samples, same shape as ``x``.

    Examples
    --------
    A 50 Hz and a 1 kHz tone; the 200-2000 Hz band keeps the second only:

    >>> t = np.arange(10_000) / 10_000.0
    >>> x = np.sin(2 * np.pi * 50 * t) + np.sin(2 * np.pi * 1000 * t)
    >>> y = bandpass(x, 10_000.0, (200.0, 2000.0))
    >>> round(float(rms(y[1000:-1000])), 3)
    0.707
    """
    lo, hi = (float(b) for b in band_hz)
    nyquist = 0.5 * sample_rate_hz
    if not 0.0 < lo < hi < nyquist:
        raise ValueError(f"band {lo}-{hi} Hz must satisfy 0 < lo < hi < Nyquist ({nyquist} Hz)")
    sos = _signal.butter(
        BANDPASS_ORDER, [lo, hi], btype="bandpass", fs=sample_rate_hz, output="sos"
    )
    filtered: NDArray[np.float64] = _signal.sosfiltfilt(sos, x, axis=axis)
    return filtered


def rms(
    x: NDArray[np.float64],
    sample_rate_hz: float | None = None,
    band_hz: tuple[float, float] | None = None,
    axis: int = -1,
) -> float | NDArray[np.float64]:
    """rms = sqrt(mean((a - mean(a))^2)) with 1/N (docs/MODEL.md section 4).

    With ``band_hz`` the mean-removed signal is band-passed first (:func:`bandpass`).

    Parameters
    ----------
    x : ndarray
        Samples along ``axis`` (e.g. acceleration [m/s^2]).
    sample_rate_hz : float, optional
        Needed only with ``band_hz``.
    band_hz : (float, float), optional
        Measurement band [Hz].
    axis : int
        The axis of the samples (default -1).

    Returns
    -------
    ndarray or numpy float
        rms in the unit of ``x``, reduced along ``axis``.

    Examples
    --------
    A sine of amplitude 1 on an offset of 3, and twice it, as one array of two records:

    >>> t = np.arange(1000) / 1000.0
    >>> x = 3.0 + np.sin(2 * np.pi * 50 * t)
    >>> round(float(rms(x)), 6)
    0.707107
    >>> rms(np.stack((x, 2 * x))).round(6)
    array([0.707107, 1.414214])
    >>> rms(np.stack((x, 2 * x), axis=1), axis=0).round(6)
    array([0.707107, 1.414214])
    """
    x = np.asarray(x, dtype=np.float64)
    centred = x - x.mean(axis=axis, keepdims=True)
    if band_hz is not None:
        if sample_rate_hz is None:
            raise ValueError("a band needs the sample rate")
        centred = bandpass(centred, sample_rate_hz, band_hz, axis=axis)
    root: float | NDArray[np.float64] = np.sqrt(_mean_square(centred, axis))  # a float for 1-D
    return root


def _mean_square(centred: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
    """mean(c^2) along ``axis``: the one summation :func:`rms` and ingest both use.

    A sum of products (einsum: no temporary, and no BLAS call, which is slow on a
    busy machine; see :func:`recording_features`), so that an rms stored at ingest
    and one computed offline from the same samples are equal to the last bit.
    """
    moved = np.moveaxis(centred, axis, -1)
    mean_square: NDArray[np.float64] = np.einsum("...i,...i->...", moved, moved) / moved.shape[-1]
    return mean_square


# --- time-domain shape features ---------------------------------------------


def peak(x: NDArray[np.float64], axis: int = -1) -> float | NDArray[np.float64]:
    """Peak value max |a - mean(a)|, in the unit of ``x``.

    The mean is removed first, as for :func:`rms`, so that a sensor offset
    changes neither and the crest factor stays a pure shape number.

    Parameters
    ----------
    x : ndarray
        Records along ``axis`` (e.g. acceleration [m/s^2]).
    axis : int
        The axis of the samples (default -1).

    Returns
    -------
    float or ndarray
        Peak of the mean-removed record [unit of ``x``]: a float for a 1-D
        record, else one per record.

    Examples
    --------
    >>> peak(np.array([1.0, 3.0, 2.0]))
    1.0
    >>> peak(np.array([[1.0, 3.0, 2.0], [0.0, 0.0, 6.0]]))
    array([1., 4.])
    """
    r = as_records(x, axis)
    return float_or_array(np.max(np.abs(r - r.mean(axis=-1, keepdims=True)), axis=-1))


def crest_factor(x: NDArray[np.float64], axis: int = -1) -> float | NDArray[np.float64]:
    """Crest factor = peak / rms of the mean-removed record (dimensionless).

    A sine gives sqrt(2); impacts from a local defect raise it.

    Parameters
    ----------
    x : ndarray
        Records along ``axis``.
    axis : int
        The axis of the samples (default -1).

    Returns
    -------
    float or ndarray
        peak / rms; ``nan`` for a constant record (rms 0).

    Examples
    --------
    >>> t = np.arange(1000) / 1000.0
    >>> round(crest_factor(np.sin(2 * np.pi * 50 * t)), 6)
    1.414214
    >>> crest_factor(np.ones(4))
    nan
    """
    r = as_records(x, axis)
    rm = rms(r)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float_or_array(np.where(rm > 0, peak(r) / rm, math.nan))


def kurtosis(x: NDArray[np.float64], axis: int = -1) -> float | NDArray[np.float64]:
    """Excess kurtosis m4 / m2^2 - 3 with 1/N moments (dimensionless).

    The biased (population) estimator, as ``scipy.stats.kurtosis(x)`` with its
    defaults and as the shared data README's table: 0 for Gaussian noise,
    -1.5 for a sine, large for impulsive signals.

    Parameters
    ----------
    x : ndarray
        Records along ``axis``.
    axis : int
        The axis of the samples (default -1).

    Returns
    -------
    float or ndarray
        Excess kurtosis; ``nan`` for a constant record.

    Examples
    --------
    >>> t = np.arange(1000) / 1000.0
    >>> round(kurtosis(np.sin(2 * np.pi * 50 * t)), 6)
    -1.5
    """
    r = as_records(x, axis)
    c = r - r.mean(axis=-1, keepdims=True)
    c2 = c * c
    m2 = np.mean(c2, axis=-1)
    m4 = np.mean(c2 * c2, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float_or_array(np.where(m2 > 0, m4 / (m2 * m2) - 3.0, math.nan))  # m4 / m2^2 - 3


# --- spectra -----------------------------------------------------------------


def _kurtosis_bands(
    fs: float, widths_hz: Sequence[float], f_min: float, f_max: float
) -> list[tuple[float, float]]:
    """The crude kurtogram's grid: each width, stepped by half a width from f_min to f_max."""
    bands = []
    for width in widths_hz:
        lo = float(f_min)
        while lo + width <= f_max + 1e-9:
            bands.append((lo, lo + float(width)))
            lo += 0.5 * float(width)  # 50 % overlap, as the README's bands (e.g. 9500-10500 Hz)
    return bands


def kurtosis_band(
    x: NDArray[np.float64],
    fs: float,
    widths_hz: Sequence[float] = (1000.0, 2000.0, 4000.0),
    f_min: float = 1000.0,
    f_max: float | None = None,
) -> tuple[float, float]:
    """The band whose band-passed signal has the largest kurtosis (a crude kurtogram).

    Bands of each width start at ``f_min`` and step by half a width while the
    upper edge stays at or below ``f_max``; each is filtered by
    :func:`bandpass` and scored by :func:`kurtosis` (shared data README).

    Parameters
    ----------
    x : ndarray
        One record.
    fs : float
        Sample rate [Hz].
    widths_hz : sequence of float
        Band widths tried [Hz].
    f_min : float
        Lowest lower edge [Hz].
    f_max : float, optional
        Highest upper edge [Hz]; default min(0.45 fs, 20000).

    Returns
    -------
    (lo, hi) : (float, float)
        The selected band [Hz].

    Examples
    --------
    Impacts ringing at 6 kHz in white noise: the kurtogram picks a band around 6 kHz.

    >>> fs = 20_000.0
    >>> rng = np.random.default_rng(0)
    >>> t = np.arange(20_000) / fs
    >>> ring = np.exp(-t[:200] * 2000) * np.sin(2 * np.pi * 6000 * t[:200])
    >>> x = 0.1 * rng.normal(size=t.size)
    >>> for start in range(0, t.size - 200, 1000):
    ...     x[start : start + 200] += ring
    >>> lo, hi = kurtosis_band(x, fs)
    >>> bool(lo <= 6000 <= hi)
    True
    """
    x = as_record(x)
    if f_max is None:
        f_max = min(0.45 * fs, 20000.0)
    bands = _kurtosis_bands(fs, widths_hz, f_min, f_max)
    if not bands:
        raise ValueError(
            f"no band of widths {list(widths_hz)} Hz fits between {f_min} and {f_max} Hz "
            f"at a sample rate of {fs} Hz"
        )
    centred = x - x.mean()
    scores = [float(kurtosis(bandpass(centred, fs, band))) for band in bands]
    return bands[int(np.nanargmax(scores))]


def envelope_spectrum(
    x: NDArray[np.float64], fs: float, band_hz: tuple[float, float] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[float, float]]:
    """Envelope (demodulation) spectrum by the shared data README's method.

    Mean removed; 4th-order zero-phase Butterworth band-pass (:func:`bandpass`)
    around the resonance the impacts excite; Hilbert magnitude |x + i H(x)|,
    mean removed; Hann-windowed amplitude spectrum of the whole record.

    Parameters
    ----------
    x : ndarray
        One record (unit u, e.g. m/s^2).
    fs : float
        Sample rate [Hz].
    band_hz : (float, float), optional
        Demodulation band [Hz]; None: :func:`kurtosis_band`.

    Returns
    -------
    freq_hz : ndarray
        Envelope-spectrum frequencies [Hz], resolution fs / N.
    amplitude : ndarray
        Envelope amplitude per bin [u].
    band_hz : (float, float)
        The band used [Hz].

    Examples
    --------
    A 3 kHz carrier modulated at 97 Hz: the envelope spectrum shows 97 Hz.

    >>> fs = 20_000.0
    >>> t = np.arange(20_000) / fs
    >>> x = (1 + 0.5 * np.cos(2 * np.pi * 97 * t)) * np.sin(2 * np.pi * 3000 * t)
    >>> freq, amp, band = envelope_spectrum(x, fs, (2000.0, 4000.0))
    >>> float(freq[np.argmax(amp)]), round(float(amp.max()), 2), band
    (97.0, 0.5, (2000.0, 4000.0))
    """
    x = as_record(x)
    band = kurtosis_band(x, fs) if band_hz is None else (float(band_hz[0]), float(band_hz[1]))
    filtered = bandpass(x - x.mean(), fs, band)
    # No padding: the envelope spectrum is of the whole record, resolution fs / N,
    # as the README's method (pocketfft handles any N, prime lengths included).
    envelope = np.abs(_signal.hilbert(filtered))
    freq, amplitude = amplitude_spectrum(envelope, fs, window="hann")  # removes the mean
    return freq, amplitude, band


# --- ingest ---------------------------------------------------------------------


def recording_features(samples_m_s2: NDArray[np.float64], sample_rate_hz: float) -> dict[str, Any]:
    """The features the service stores with every recording at ingest.

    Parameters
    ----------
    samples_m_s2 : ndarray
        One acceleration record [m/s^2].
    sample_rate_hz : float
        Sample rate [Hz].

    Returns
    -------
    dict
        ``rms_m_s2``, ``peak_m_s2`` (mean removed), ``crest_factor``,
        ``kurtosis`` (excess), ``band_velocity_rms_mm_s`` ({"low", "medium",
        "high"} [mm/s], None where a band is above Nyquist). Plain floats.

    Examples
    --------
    >>> t = np.arange(51_200) / 51_200.0
    >>> f = recording_features(9.81 + 2.0 * np.sin(2 * np.pi * 1000 * t), 51_200.0)
    >>> round(f["rms_m_s2"], 4), round(f["crest_factor"], 4), round(f["kurtosis"], 4)
    (1.4142, 1.4142, -1.5)
    >>> {k: round(v, 4) for k, v in f["band_velocity_rms_mm_s"].items()}
    {'low': 0.0, 'medium': 0.2251, 'high': 0.0}
    """
    a = as_record(samples_m_s2)
    n = a.size
    # Ingest is hot: one centred copy serves every feature and the FFT, the moments
    # are sums of products (einsum: no temporaries, and no BLAS call: a threaded
    # OpenBLAS ddot of 2^18 samples takes 5-10 ms instead of 0.1 ms when the
    # other cores are busy, as they are under upload load), the peak is max/min.
    c = a - a.mean()
    m2 = float(_mean_square(c))
    r = math.sqrt(m2)
    pk = max(float(c.max()), -float(c.min()))  # = max |c|
    c2 = c * c
    m4 = float(np.einsum("i,i->", c2, c2)) / n
    del c2
    return {
        "rms_m_s2": r,
        "peak_m_s2": pk,
        "crest_factor": pk / r if r > 0 else math.nan,
        "kurtosis": m4 / (m2 * m2) - 3.0 if m2 > 0 else math.nan,
        "band_velocity_rms_mm_s": band_velocity_rms_centred(c, sample_rate_hz),
    }
