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
expected frequency (rolling elements slip), shaft harmonics within +-2 %.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import fft as _fft
from scipy import signal as _signal

from engine.design import BearingDesign, characteristic_frequencies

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

FAULT_LINES: tuple[str, ...] = ("ftf", "bpfo", "bpfi", "bsf", "2xbsf")
"""The kinematic fault lines scored by :func:`fault_line_verdict` (shared data README)."""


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

    Returns
    -------
    ndarray
        The filtered samples, same shape as ``x``.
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

    Returns
    -------
    ndarray or float
        rms in the unit of ``x``, reduced along ``axis``.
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


def peak(x: np.ndarray) -> float:
    """Peak value max |a - mean(a)|, in the unit of ``x``.

    The mean is removed first, as for :func:`rms`, so that a sensor offset
    changes neither and the crest factor stays a pure shape number.

    Parameters
    ----------
    x : ndarray
        One record (e.g. acceleration [m/s^2]).

    Returns
    -------
    float
        Peak of the mean-removed record [unit of ``x``].
    """
    x = _as_record(x)
    return float(np.max(np.abs(x - x.mean())))


def crest_factor(x: np.ndarray) -> float:
    """Crest factor = peak / rms of the mean-removed record (dimensionless).

    A sine gives sqrt(2); impacts from a local defect raise it.

    Parameters
    ----------
    x : ndarray
        One record.

    Returns
    -------
    float
        peak / rms; ``nan`` for a constant record (rms 0).
    """
    x = _as_record(x)
    r = float(rms(x))
    return peak(x) / r if r > 0 else math.nan


def kurtosis(x: np.ndarray) -> float:
    """Excess kurtosis m4 / m2^2 - 3 with 1/N moments (dimensionless).

    The biased (population) estimator, as ``scipy.stats.kurtosis(x)`` with its
    defaults and as the shared data README's table: 0 for Gaussian noise,
    -1.5 for a sine, large for impulsive signals.

    Parameters
    ----------
    x : ndarray
        One record.

    Returns
    -------
    float
        Excess kurtosis; ``nan`` for a constant record.
    """
    x = _as_record(x)
    c = x - x.mean()
    c2 = c * c
    m2 = float(np.mean(c2))
    if m2 <= 0:
        return math.nan
    return float(np.mean(c2 * c2)) / (m2 * m2) - 3.0  # m4 / m2^2 - 3


# --- spectra -----------------------------------------------------------------


def band_velocity_rms(
    samples_m_s2: np.ndarray,
    sample_rate_hz: float,
    bands_hz: dict[str, tuple[float, float]] | None = None,
) -> dict[str, float | None]:
    """Velocity rms in the ISO 15242-style bands, from acceleration [mm/s].

    The acceleration spectrum is integrated in the frequency domain,
    V(f) = A(f) / (i 2 pi f), and the band's mean square follows from
    Parseval's theorem on the one-sided spectrum of the whole record
    (rectangular window, no padding, so a sine on any bin in the band gives
    exactly A / (2 pi f) / sqrt(2)).

    Parameters
    ----------
    samples_m_s2 : ndarray
        One acceleration record [m/s^2].
    sample_rate_hz : float
        Sample rate [Hz].
    bands_hz : dict, optional
        name -> (lo, hi) [Hz], each band half-open [lo, hi); default
        :data:`ISO_VELOCITY_BANDS_HZ` (``low`` 50-300, ``medium`` 300-1800,
        ``high`` 1800-10000 Hz).

    Returns
    -------
    dict
        name -> velocity rms [mm/s], or None when the band's upper edge is
        above the Nyquist frequency (not measurable at this sample rate).
    """
    a = _as_record(samples_m_s2)
    return _band_velocity_rms_centred(a - a.mean(), sample_rate_hz, bands_hz)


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
) -> dict[str, float | None]:
    """:func:`band_velocity_rms` of a record whose mean is removed already (float64, 1-D).

    Only the bins inside a band are squared and weighted (the default bands
    end at 10 kHz, 39 % of the bins at 51.2 kHz); ``centred`` is not changed.
    """
    fs = float(sample_rate_hz)
    if not fs > 0:
        raise ValueError(f"sample rate must be > 0 Hz, got {sample_rate_hz}")
    bands = ISO_VELOCITY_BANDS_HZ if bands_hz is None else bands_hz
    n = centred.size
    nyquist = 0.5 * fs
    size = n // 2 + 1  # bins of the one-sided spectrum
    step = fs / n  # freq[k] = k * step, as rfftfreq(n, 1/fs)
    spectrum = None
    out: dict[str, float | None] = {}
    for name, (lo, hi) in bands.items():
        if hi > nyquist:
            out[name] = None  # not measurable: do not pretend it is zero
            continue
        if spectrum is None:
            spectrum = _fft.rfft(centred)
        # half-open [lo, hi): a line exactly on a shared edge counts in one band only
        i0 = _bin_at_or_above(lo, step, size)
        i1 = _bin_at_or_above(hi, step, size)
        band = spectrum[i0:i1]
        power = band.real * band.real + band.imag * band.imag
        omega = np.arange(i0, i1) * step * (2.0 * np.pi)
        # |V|^2 = |A|^2 / (2 pi f)^2; one-sided Parseval: mean square =
        # (2 / N^2) sum |X_k|^2 over 0 < k < N/2; the Nyquist bin (even N) is
        # not mirrored, so it counts once.
        total = 2.0 * float(np.einsum("i,i->", power, 1.0 / (omega * omega)))
        if n % 2 == 0 and i1 == size and i1 > i0:
            total -= float(power[-1] / (omega[-1] * omega[-1]))
        out[name] = 1e3 * math.sqrt(total / (n * n))  # m/s -> mm/s
    return out


def amplitude_spectrum(
    x: np.ndarray, fs: float, window: str | None = "hann"
) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum, amplitude-correct for a sine.

    amplitude_k = 2 |X_k| / sum(w) for 0 < f < Nyquist (DC and Nyquist not
    doubled), X = FFT(w (x - mean x)): a sine of amplitude A on a bin shows
    its peak A at its frequency whatever the window.

    Parameters
    ----------
    x : ndarray
        One record (unit u).
    fs : float
        Sample rate [Hz].
    window : str or None
        A ``scipy.signal.get_window`` name (default Hann); None: rectangular.

    Returns
    -------
    freq_hz : ndarray
        Bin frequencies [Hz], resolution fs / N.
    amplitude : ndarray
        Peak amplitude per bin [u].
    """
    x = _as_record(x)
    n = x.size
    w = np.ones(n) if window is None else _signal.get_window(window, n, fftbins=True)
    spectrum = np.abs(_fft.rfft((x - x.mean()) * w, workers=-1))
    amplitude = spectrum * (2.0 / np.sum(w))  # coherent gain of the window
    amplitude[0] *= 0.5  # DC has no negative-frequency twin
    if n % 2 == 0:
        amplitude[-1] *= 0.5  # nor has the Nyquist bin
    return _fft.rfftfreq(n, 1.0 / fs), amplitude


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


# --- lines in a spectrum -------------------------------------------------------


def _local_floor(freq: np.ndarray, amp: np.ndarray, f: float) -> float:
    """Median of the spectrum in [0.75 f, 1.25 f], the local floor of a line at f."""
    i0 = int(np.searchsorted(freq, 0.75 * f, side="left"))
    i1 = int(np.searchsorted(freq, 1.25 * f, side="right"))
    return float(np.median(amp[i0:i1])) if i1 > i0 else math.nan


def _prominence_db(amplitude: float, floor: float) -> float:
    """20 log10(amplitude / floor) [dB], the height of a line over its local floor."""
    if not floor > 0 or not amplitude > 0:
        return math.nan
    return 20.0 * math.log10(amplitude / floor)


def pick_line(
    freq: np.ndarray, amp: np.ndarray, target_hz: float, tolerance: float = 0.03
) -> dict[str, float]:
    """The largest line within +-tolerance of an expected frequency.

    Parameters
    ----------
    freq, amp : ndarray
        A spectrum (e.g. from :func:`envelope_spectrum`), ``freq`` ascending [Hz].
    target_hz : float
        Expected frequency [Hz].
    tolerance : float
        Relative half-width of the search window (0.03: +-3 %, for slip).

    Returns
    -------
    dict
        ``target_hz``, ``frequency_hz`` (where the largest bin is),
        ``amplitude`` [unit of amp], ``prominence_db`` (over the median of the
        spectrum in [0.75 f, 1.25 f], f the target). Amplitude and frequency
        are ``nan`` when the window holds no bin (target above the spectrum).
    """
    freq = np.asarray(freq, dtype=float)
    amp = np.asarray(amp, dtype=float)
    target = float(target_hz)
    i0 = int(np.searchsorted(freq, target * (1.0 - tolerance), side="left"))
    i1 = int(np.searchsorted(freq, target * (1.0 + tolerance), side="right"))
    if i1 <= i0 or target <= 0:
        return {
            "target_hz": target,
            "frequency_hz": math.nan,
            "amplitude": math.nan,
            "prominence_db": math.nan,
        }
    k = i0 + int(np.argmax(amp[i0:i1]))
    a = float(amp[k])
    return {
        "target_hz": target,
        "frequency_hz": float(freq[k]),
        "amplitude": a,
        "prominence_db": _prominence_db(a, _local_floor(freq, amp, target)),
    }


def _kinematic_lines(design: BearingDesign, speed_rpm: float) -> dict[str, tuple[float, float]]:
    """Fault lines and their frequency per unit multiple: name -> (frequency Hz, BSF multiple).

    2xBSF (the rolling element hitting both races) is the second BSF harmonic,
    so its harmonics are named by the BSF multiple: 2 x 2xBSF = ``4xbsf``.
    """
    cf = {k: float(v) for k, v in characteristic_frequencies(design, float(speed_rpm)).items()}
    return {
        "ftf": (cf["ftf"], 1.0),
        "bpfo": (cf["bpfo"], 1.0),
        "bpfi": (cf["bpfi"], 1.0),
        "bsf": (cf["bsf"], 1.0),
        "2xbsf": (cf["bsf"], 2.0),
    }


def _harmonic_name(line: str, harmonic: int) -> str:
    """``bpfo``, ``2xbpfo``, ...; BSF family named by its BSF multiple (2xbsf h2 -> 4xbsf)."""
    if line == "2xbsf":
        return f"{2 * harmonic}xbsf"
    return line if harmonic == 1 else f"{harmonic}x{line}"


def characteristic_amplitudes(
    freq: np.ndarray,
    amp: np.ndarray,
    design: BearingDesign,
    speed_rpm: float,
    harmonics: int = 2,
    tolerance: float = 0.03,
) -> dict[str, dict[str, Any]]:
    """Lines at FTF, BPFO, BPFI, BSF, 2xBSF and their harmonics, picked with slip tolerance.

    Parameters
    ----------
    freq, amp : ndarray
        A spectrum, usually the envelope spectrum [Hz], [u].
    design : BearingDesign
        Geometry for the kinematic frequencies (MODEL.md section 1).
    speed_rpm : float
        Shaft speed [rpm].
    harmonics : int
        Highest harmonic order h looked at (1: fundamentals only).
    tolerance : float
        Relative search half-width (0.03: +-3 %).

    Returns
    -------
    dict
        name -> :func:`pick_line`'s dict plus ``line`` (the fundamental's name)
        and ``harmonic`` (h). Names are ``ftf``, ``bpfo``, ``bpfi``, ``bsf``,
        ``2xbsf`` for h = 1 and ``2xbpfo``, ``3xbpfi``, ``4xbsf`` ... above;
        the second BSF harmonic *is* ``2xbsf`` and appears once.
    """
    if harmonics < 1:
        raise ValueError(f"harmonics must be >= 1, got {harmonics}")
    out: dict[str, dict[str, Any]] = {}
    for h in range(1, harmonics + 1):  # fundamentals first: 2xbsf keeps line "2xbsf"
        for line, (f_line, multiple) in _kinematic_lines(design, speed_rpm).items():
            name = _harmonic_name(line, h)
            if name in out:
                continue
            picked = pick_line(freq, amp, h * multiple * f_line, tolerance)
            out[name] = {"line": line, "harmonic": h, **picked}
    return out


def fault_line_verdict(
    lines: dict[str, dict[str, Any]], min_prominence_db: float = 10.0
) -> dict[str, Any]:
    """The shared data README's verdict: the most prominent fundamental fault line.

    Of FTF, BPFO, BPFI, BSF and 2xBSF (fundamentals only: high harmonics of
    any of them fall within 3 % of some shaft harmonic and say little), the
    one with the largest prominence is named when it stands at least
    ``min_prominence_db`` over its local floor.

    Parameters
    ----------
    lines : dict
        :func:`characteristic_amplitudes`' result.
    min_prominence_db : float
        Threshold for "seen" [dB].

    Returns
    -------
    dict
        ``line`` (name, or None when none reaches the threshold),
        ``most_prominent`` (name regardless of the threshold),
        ``prominence_db`` of that line.
    """
    scored = [(lines[k]["prominence_db"], k) for k in FAULT_LINES if k in lines]
    scored = [(p, k) for p, k in scored if not math.isnan(p)]
    if not scored:
        return {"line": None, "most_prominent": None, "prominence_db": math.nan}
    best_db, best = max(scored)
    return {
        "line": best if best_db >= min_prominence_db else None,
        "most_prominent": best,
        "prominence_db": best_db,
    }


def _match_candidates(
    design: BearingDesign,
    speed_rpm: float,
    f_max_hz: float,
    kinematic_harmonics: int,
    kinematic_tolerance: float,
    shaft_tolerance: float,
) -> list[tuple[str, float, float]]:
    """Named frequencies a peak may match: (name, frequency Hz, relative tolerance)."""
    f_shaft = float(speed_rpm) / 60.0
    out: list[tuple[str, float, float]] = []
    for line, (f_line, multiple) in _kinematic_lines(design, speed_rpm).items():
        # The README names FTF itself only; its harmonics crowd the low end.
        top = 1 if line == "ftf" else kinematic_harmonics
        for h in range(1, top + 1):
            name = _harmonic_name(line, h)
            if all(name != c[0] for c in out):
                out.append((name, h * multiple * f_line, kinematic_tolerance))
    h = 1
    while h * f_shaft <= f_max_hz * (1.0 + shaft_tolerance):
        out.append((f"{h}xshaft", h * f_shaft, shaft_tolerance))
        h += 1
    return out


def envelope_peaks(
    freq: np.ndarray,
    amp: np.ndarray,
    design: BearingDesign,
    speed_rpm: float,
    n: int = 10,
    f_min_hz: float = 5.0,
    f_max_bpfi: float = 4.5,
    kinematic_harmonics: int = 3,
    kinematic_tolerance: float = 0.03,
    shaft_tolerance: float = 0.02,
    min_separation_hz: float = 1.0,
) -> list[dict[str, Any]]:
    """The strongest peaks of an envelope spectrum, named by what they match.

    Peaks are local maxima between ``f_min_hz`` and ``f_max_bpfi`` x BPFI, at
    least ``min_separation_hz`` apart (so one smeared, slipping line counts
    once), ranked by amplitude. A peak is named after the expected frequency
    it lies closest to relative to that frequency's tolerance: kinematic
    lines (``ftf``; ``bpfo``, ``bpfi``, ``bsf``, ``2xbsf`` and their harmonics
    up to ``kinematic_harmonics``, e.g. ``2xbpfo``, ``4xbsf``) within
    ``kinematic_tolerance``, shaft harmonics ``1xshaft``, ``2xshaft`` ...
    within ``shaft_tolerance`` (the shared data README's naming).

    Parameters
    ----------
    freq, amp : ndarray
        The envelope spectrum [Hz], [u].
    design : BearingDesign
        Geometry for the kinematic frequencies.
    speed_rpm : float
        Shaft speed [rpm].
    n : int
        How many peaks to return.
    f_min_hz : float
        Lowest peak frequency [Hz].
    f_max_bpfi : float
        Highest peak frequency as a multiple of BPFI.
    kinematic_harmonics : int
        Highest harmonic of BPFO, BPFI, BSF, 2xBSF that is named.
    kinematic_tolerance, shaft_tolerance : float
        Relative match tolerances (0.03, 0.02).
    min_separation_hz : float
        Minimum distance between two reported peaks [Hz].

    Returns
    -------
    list of dict
        Strongest first; each ``frequency_hz``, ``amplitude``, ``prominence_db``
        (over the median in [0.75 f, 1.25 f]) and ``match`` (a name or None).
    """
    freq = np.asarray(freq, dtype=float)
    amp = np.asarray(amp, dtype=float)
    f_hi = f_max_bpfi * float(characteristic_frequencies(design, float(speed_rpm))["bpfi"])
    i0 = int(np.searchsorted(freq, f_min_hz, side="left"))
    i1 = int(np.searchsorted(freq, f_hi, side="right"))
    if i1 - i0 < 3:
        return []
    df = float(freq[1] - freq[0])
    distance = max(1, int(round(min_separation_hz / df)))
    idx, _ = _signal.find_peaks(amp[i0:i1], distance=distance)
    idx = idx + i0
    idx = idx[np.argsort(amp[idx])[::-1][:n]]
    candidates = _match_candidates(
        design, speed_rpm, f_hi, kinematic_harmonics, kinematic_tolerance, shaft_tolerance
    )
    out = []
    for k in idx:
        f = float(freq[k])
        best, best_score = None, math.inf
        for name, f_c, tol in candidates:
            score = abs(f - f_c) / (tol * f_c)  # < 1 inside the window
            if score <= 1.0 and score < best_score:
                best, best_score = name, score
        a = float(amp[k])
        out.append(
            {
                "frequency_hz": f,
                "amplitude": a,
                "prominence_db": _prominence_db(a, _local_floor(freq, amp, f)),
                "match": best,
            }
        )
    return out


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
