"""Signal features of acceleration records: rms, band-pass, spectra, envelope (MODEL.md section 4).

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
expected frequency (rolling elements slip), shaft harmonics within +-2 %
(``engine/_spectral_lines.py``, re-exported here).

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
from scipy import fft as _fft
from scipy import signal as _signal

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

ISO_VELOCITY_BANDS_HZ: dict[str, tuple[float, float]] = {
    "low": (50.0, 300.0),
    "medium": (300.0, 1800.0),
    "high": (1800.0, 10000.0),
}
"""ISO 15242-1 style velocity bands [Hz]: Low, Medium, High."""


def bandpass(
    x: np.ndarray, sample_rate_hz: float, band_hz: tuple[float, float], axis: int = -1
) -> np.ndarray:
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
    return _signal.sosfiltfilt(sos, x, axis=axis)


def rms(
    x: np.ndarray,
    sample_rate_hz: float | None = None,
    band_hz: tuple[float, float] | None = None,
    axis: int = -1,
) -> np.ndarray:
    """rms = sqrt(mean((a - mean(a))^2)) with 1/N (MODEL.md section 4).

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
    x = np.asarray(x, dtype=float)
    centred = x - x.mean(axis=axis, keepdims=True)
    if band_hz is not None:
        if sample_rate_hz is None:
            raise ValueError("a band needs the sample rate")
        centred = bandpass(centred, sample_rate_hz, band_hz, axis=axis)
    return np.sqrt(_mean_square(centred, axis))


def _mean_square(centred: np.ndarray, axis: int = -1) -> np.ndarray:
    """mean(c^2) along ``axis``: the one summation :func:`rms` and ingest both use.

    A sum of products (einsum: no temporary, and no BLAS call, which is slow on a
    busy machine; see :func:`recording_features`), so that an rms stored at ingest
    and one computed offline from the same samples are equal to the last bit.
    """
    moved = np.moveaxis(centred, axis, -1)
    return np.einsum("...i,...i->...", moved, moved) / moved.shape[-1]


# --- time-domain shape features ---------------------------------------------


def _as_record(x: np.ndarray) -> np.ndarray:
    """One record as a 1-D float array with at least two samples."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"expected a 1-D record, got shape {x.shape}")
    if x.size < 2:
        raise ValueError(f"a record needs at least 2 samples, got {x.size}")
    return x


def _records(x: np.ndarray, axis: int) -> np.ndarray:
    """Records along ``axis`` as a float array with that axis last, at least 2 samples each.

    C-contiguous (a copy only when ``axis`` is not already last), so that every
    record is reduced along contiguous memory exactly as a 1-D record is.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        raise ValueError("expected an array of samples, got a scalar")
    x = np.ascontiguousarray(np.moveaxis(x, axis, -1))
    if x.shape[-1] < 2:
        raise ValueError(f"a record needs at least 2 samples, got {x.shape[-1]}")
    return x


def _float_or_array(value: np.ndarray) -> float | np.ndarray:
    """A Python float for the value of one 1-D record, else the array of values."""
    value = np.asarray(value)
    return float(value) if value.ndim == 0 else value


def peak(x: np.ndarray, axis: int = -1) -> float | np.ndarray:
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
    r = _records(x, axis)
    return _float_or_array(np.max(np.abs(r - r.mean(axis=-1, keepdims=True)), axis=-1))


def crest_factor(x: np.ndarray, axis: int = -1) -> float | np.ndarray:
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
    r = _records(x, axis)
    rm = rms(r)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _float_or_array(np.where(rm > 0, peak(r) / rm, math.nan))


def kurtosis(x: np.ndarray, axis: int = -1) -> float | np.ndarray:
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
    r = _records(x, axis)
    c = r - r.mean(axis=-1, keepdims=True)
    c2 = c * c
    m2 = np.mean(c2, axis=-1)
    m4 = np.mean(c2 * c2, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _float_or_array(np.where(m2 > 0, m4 / (m2 * m2) - 3.0, math.nan))  # m4 / m2^2 - 3


# --- spectra -----------------------------------------------------------------


def band_velocity_rms(
    samples_m_s2: np.ndarray,
    sample_rate_hz: float,
    bands_hz: dict[str, tuple[float, float]] | None = None,
    axis: int = -1,
) -> dict[str, float | np.ndarray | None]:
    """Velocity rms in the ISO 15242-style bands, from acceleration [mm/s].

    The acceleration spectrum is integrated in the frequency domain,
    V(f) = A(f) / (i 2 pi f), and the band's mean square follows from
    Parseval's theorem on the one-sided spectrum of the whole record
    (rectangular window, no padding, so a sine on any bin in the band gives
    exactly A / (2 pi f) / sqrt(2)).

    Parameters
    ----------
    samples_m_s2 : ndarray
        Acceleration records along ``axis`` [m/s^2].
    sample_rate_hz : float
        Sample rate [Hz].
    bands_hz : dict, optional
        name -> (lo, hi) [Hz], each band half-open [lo, hi); default
        :data:`ISO_VELOCITY_BANDS_HZ` (``low`` 50-300, ``medium`` 300-1800,
        ``high`` 1800-10000 Hz).
    axis : int
        The axis of the samples (default -1).

    Returns
    -------
    dict
        name -> velocity rms [mm/s] (a float for a 1-D record, else one per
        record), or None when the band's upper edge is above the Nyquist
        frequency (not measurable at this sample rate).

    Examples
    --------
    1 m/s^2 at 100 Hz is a velocity of amplitude 1 / (2 pi 100) m/s, rms 1.1254 mm/s:

    >>> t = np.arange(5000) / 5000.0
    >>> v = band_velocity_rms(np.sin(2 * np.pi * 100 * t), 5000.0)
    >>> round(v["low"], 4), round(v["medium"], 4), v["high"]
    (1.1254, 0.0, None)
    """
    a = _records(samples_m_s2, axis)
    return _band_velocity_rms_centred(a - a.mean(axis=-1, keepdims=True), sample_rate_hz, bands_hz)


def _bin_at_or_above(f_hz: float, step_hz: float, size: int) -> int:
    """The first k in [0, size] with k * step_hz >= f_hz: ``searchsorted(freq, f, "left")``
    on freq = arange(size) * step_hz, found without building freq (same float products)."""
    k = min(max(math.ceil(f_hz / step_hz), 0), size)
    while k > 0 and (k - 1) * step_hz >= f_hz:
        k -= 1
    while k < size and k * step_hz < f_hz:
        k += 1
    return k


def _band_velocity_rms_centred(
    centred: np.ndarray,
    sample_rate_hz: float,
    bands_hz: dict[str, tuple[float, float]] | None = None,
) -> dict[str, float | np.ndarray | None]:
    """:func:`band_velocity_rms` of records whose mean is removed already (float64, samples last).

    Only the bins inside a band are squared and weighted (the default bands
    end at 10 kHz, 39 % of the bins at 51.2 kHz); ``centred`` is not changed.
    """
    fs = float(sample_rate_hz)
    if not fs > 0:
        raise ValueError(f"sample rate must be > 0 Hz, got {sample_rate_hz}")
    bands = ISO_VELOCITY_BANDS_HZ if bands_hz is None else bands_hz
    n = centred.shape[-1]
    nyquist = 0.5 * fs
    size = n // 2 + 1  # bins of the one-sided spectrum
    step = fs / n  # freq[k] = k * step, as rfftfreq(n, 1/fs)
    spectrum = None
    out: dict[str, float | np.ndarray | None] = {}
    for name, (lo, hi) in bands.items():
        if hi > nyquist:
            out[name] = None  # not measurable: do not pretend it is zero
            continue
        if spectrum is None:
            spectrum = _fft.rfft(centred, axis=-1)
        # half-open [lo, hi): a line exactly on a shared edge counts in one band only
        i0 = _bin_at_or_above(lo, step, size)
        i1 = _bin_at_or_above(hi, step, size)
        band = spectrum[..., i0:i1]
        power = band.real * band.real + band.imag * band.imag
        omega = np.arange(i0, i1) * step * (2.0 * np.pi)
        # |V|^2 = |A|^2 / (2 pi f)^2; one-sided Parseval: mean square =
        # (2 / N^2) sum |X_k|^2 over 0 < k < N/2; the Nyquist bin (even N) is
        # not mirrored, so it counts once.
        total = 2.0 * np.einsum("...i,i->...", power, 1.0 / (omega * omega))
        if n % 2 == 0 and i1 == size and i1 > i0:
            total = total - power[..., -1] / (omega[-1] * omega[-1])
        out[name] = _float_or_array(1e3 * np.sqrt(total / (n * n)))  # m/s -> mm/s
    return out


def amplitude_spectrum(
    x: np.ndarray, fs: float, window: str | None = "hann", axis: int = -1
) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum, amplitude-correct for a sine.

    amplitude_k = 2 |X_k| / sum(w) for 0 < f < Nyquist (DC and Nyquist not
    doubled), X = FFT(w (x - mean x)): a sine of amplitude A on a bin shows
    its peak A at its frequency whatever the window.

    Parameters
    ----------
    x : ndarray
        Records along ``axis`` (unit u).
    fs : float
        Sample rate [Hz].
    window : str or None
        A ``scipy.signal.get_window`` name (default Hann); None: rectangular.
    axis : int
        The axis of the samples (default -1); the spectrum runs along it.

    Returns
    -------
    freq_hz : ndarray
        Bin frequencies [Hz], resolution fs / N.
    amplitude : ndarray
        Peak amplitude per bin [u], shaped like ``x`` with N // 2 + 1 bins along ``axis``.

    Examples
    --------
    >>> t = np.arange(1000) / 1000.0
    >>> freq, amp = amplitude_spectrum(2.5 * np.sin(2 * np.pi * 50 * t), 1000.0)
    >>> float(freq[np.argmax(amp)]), round(float(amp.max()), 6)
    (50.0, 2.5)
    """
    r = _records(x, axis)
    n = r.shape[-1]
    w = np.ones(n) if window is None else _signal.get_window(window, n, fftbins=True)
    spectrum = np.abs(_fft.rfft((r - r.mean(axis=-1, keepdims=True)) * w, axis=-1, workers=-1))
    amplitude = spectrum * (2.0 / np.sum(w))  # coherent gain of the window
    amplitude[..., 0] *= 0.5  # DC has no negative-frequency twin
    if n % 2 == 0:
        amplitude[..., -1] *= 0.5  # nor has the Nyquist bin
    return _fft.rfftfreq(n, 1.0 / fs), np.moveaxis(amplitude, -1, axis)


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
    x: np.ndarray,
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
    """
    x = _as_record(x)
    if f_max is None:
        f_max = min(0.45 * fs, 20000.0)
    bands = _kurtosis_bands(fs, widths_hz, f_min, f_max)
    if not bands:
        raise ValueError(
            f"no band of widths {list(widths_hz)} Hz fits between {f_min} and {f_max} Hz "
            f"at a sample rate of {fs} Hz"
        )
    centred = x - x.mean()
    scores = [kurtosis(bandpass(centred, fs, band)) for band in bands]
    return bands[int(np.nanargmax(scores))]


def envelope_spectrum(
    x: np.ndarray, fs: float, band_hz: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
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
    """
    x = _as_record(x)
    band = kurtosis_band(x, fs) if band_hz is None else (float(band_hz[0]), float(band_hz[1]))
    filtered = bandpass(x - x.mean(), fs, band)
    # No padding: the envelope spectrum is of the whole record, resolution fs / N,
    # as the README's method (pocketfft handles any N, prime lengths included).
    envelope = np.abs(_signal.hilbert(filtered))
    freq, amplitude = amplitude_spectrum(envelope, fs, window="hann")  # removes the mean
    return freq, amplitude, band


# --- ingest ---------------------------------------------------------------------


def recording_features(samples_m_s2: np.ndarray, sample_rate_hz: float) -> dict[str, Any]:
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
    """
    a = _as_record(samples_m_s2)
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
        "band_velocity_rms_mm_s": _band_velocity_rms_centred(c, sample_rate_hz),
    }
