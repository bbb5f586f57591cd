"""What every format shares: the refusal, the parsed result and the checks of samples and rate.

Private to :mod:`app.recordings.formats` (which re-exports the public names):
each format's decoder returns a :class:`Decoded`, and
:func:`app.recordings.formats.parse_recording` turns it into a
:class:`ParsedRecording` with :func:`check_samples`, :func:`resolve_rate` and
:func:`units_factor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

G_M_S2 = 9.80665
"""Standard gravity [m/s^2] (CGPM 1901): the factor from ``g`` to m/s^2."""

MIN_SAMPLES = 64
"""Fewest samples a recording may have; below this rms and spectra mean little."""

RATE_TOLERANCE = 1e-3
"""Largest relative disagreement between the file's and the given sample rate (0.1 %)."""

_UNITS: dict[str, float] = {"m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "g": G_M_S2}

TRUNCATED = "The file was probably not copied or exported completely; copy or export it again."
"""The advice that ends the message about a file cut short."""


class RecordingError(ValueError):
    """A recording that cannot be used; the message says why and what to do.

    Attributes
    ----------
    field : str or None
        The input at fault when it is not the file's content itself:
        ``sample_rate_hz``, ``units``, ``variable``, ``content_type``.
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


@dataclass(frozen=True)
class ParsedRecording:
    """Samples of one recording, in SI.

    Attributes
    ----------
    samples_m_s2 : ndarray
        Acceleration [m/s^2], float64, 1-D, all finite.
    sample_rate_hz : float
        Sample rate [Hz].
    source_format : str
        ``csv``, ``wav``, ``npy``, ``f32``, ``tdms`` or ``mat``.
    channel : str or None
        Which variable / channel / column the samples came from, when the file had a choice.
    speed_rpm : float or None
        Shaft speed stored in the file (a CWRU ``X###RPM`` variable), else None.
    """

    samples_m_s2: np.ndarray
    sample_rate_hz: float
    source_format: str
    channel: str | None = None
    speed_rpm: float | None = None


class Decoded(NamedTuple):
    """What a format's decoder read from the bytes, before the checks all formats share.

    Attributes
    ----------
    samples : ndarray
        The samples as stored (any real numeric dtype), 1-D, in the file's units.
    rate_hz : float or None
        The sample rate [Hz] the file states, None when it stores none.
    channel : str or None
        Which variable / channel / column the samples came from, when the file had a choice.
    speed_rpm : float or None
        Shaft speed [rpm] stored in the file (a CWRU ``X###RPM`` variable), else None.
    """

    samples: np.ndarray
    rate_hz: float | None
    channel: str | None = None
    speed_rpm: float | None = None


def units_factor(units: str | None) -> float:
    """Factor from the given units to m/s^2 (``m/s^2`` -> 1, ``g`` -> 9.80665).

    Raises
    ------
    RecordingError
        Units other than m/s^2 or g.
    """
    key = "m/s^2" if units is None or str(units).strip() == "" else str(units).strip()
    if key.lower() == "g":
        key = "g"
    if key not in _UNITS:
        raise RecordingError(
            f"Unknown units {units!r}. Use 'm/s^2' (acceleration in metres per second squared) "
            f"or 'g' (multiples of standard gravity, 9.80665 m/s^2).",
            field="units",
        )
    return _UNITS[key]


def check_rate_argument(sample_rate_hz: Any) -> float | None:
    """The sample-rate argument as a float, or None; refuses <= 0, NaN, text."""
    if sample_rate_hz is None:
        return None
    try:
        rate = float(sample_rate_hz)
    except (TypeError, ValueError):
        raise RecordingError(
            f"The sample rate {sample_rate_hz!r} is not a number. Give it in Hz "
            f"(samples per second), e.g. 51200.",
            field="sample_rate_hz",
        ) from None
    if not math.isfinite(rate) or rate <= 0:
        raise RecordingError(
            f"The sample rate must be a positive number of samples per second (Hz), "
            f"got {sample_rate_hz!r}.",
            field="sample_rate_hz",
        )
    return rate


def resolve_rate(file_rate: float | None, given: float | None, what: str) -> float:
    """File's rate wins; a given rate must agree within 0.1 %; one of them is needed."""
    if file_rate is not None:
        if not math.isfinite(file_rate) or file_rate <= 0:
            raise RecordingError(
                f"The {what} states a sample rate of {file_rate!r} Hz, which is not a positive "
                f"number. Re-export the recording, or export it without a rate and give "
                f"sample_rate_hz.",
                field="sample_rate_hz",
            )
        if given is not None and abs(given - file_rate) > RATE_TOLERANCE * file_rate:
            raise RecordingError(
                f"The {what} says the sample rate is {file_rate:g} Hz, but {given:g} Hz was "
                f"given; they differ by more than 0.1 %. Leave the sample rate out (the file's "
                f"own value is used) or correct it.",
                field="sample_rate_hz",
            )
        return float(file_rate)
    if given is None:
        raise RecordingError(
            f"The sample rate is missing: a {what} does not store it. Give it as "
            f"sample_rate_hz in Hz (the lot manifest's sample_rate_hz column, or the upload's "
            f"sample rate), e.g. 51200.",
            field="sample_rate_hz",
        )
    return given


def describe_nonfinite(value: float) -> str:
    """How a non-finite sample is named in a message: NaN or infinite."""
    return "NaN (not a number)" if math.isnan(value) else "infinite"


def check_samples(x: np.ndarray, what: str) -> np.ndarray:
    """1-D float64, at least MIN_SAMPLES, all finite (naming the first bad sample)."""
    x = np.asarray(x)
    # sum(x^2) is finite only when every sample is (NaN and inf propagate); einsum
    # allocates nothing, is 3x faster than np.sum(x * x) and, unlike np.dot, calls no
    # threaded BLAS (whose ddot/sdot of a long record takes 5-10 ms instead of 0.1 ms
    # when the other cores are busy). Taken on the samples as stored (float32: half the
    # bytes). The exact, slower search runs only when it is not finite (which may also
    # be an overflow of huge but finite samples).
    flat = x.reshape(-1)
    all_finite = x.dtype.kind in "iu" or math.isfinite(float(np.einsum("i,i->", flat, flat)))
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
    if not x.flags.writeable:  # a view into the upload's bytes: hand out an array of our own
        x = x.copy()
    if x.size == 0:
        raise RecordingError(
            f"The {what} holds no samples. Check that the recording finished and that the "
            f"right file was exported."
        )
    if x.size < MIN_SAMPLES:
        raise RecordingError(
            f"The {what} holds only {x.size} samples; at least {MIN_SAMPLES} are needed to "
            f"compute rms and spectra. Check that the whole recording was exported."
        )
    finite = None if all_finite else np.isfinite(x)
    if finite is not None and not finite.all():
        i = int(np.argmin(finite))
        raise RecordingError(
            f"Sample {i + 1} (counting from 1) of the {what} is {describe_nonfinite(x[i])}. "
            f"The recording has a gap or a sensor overload there; re-export it or cut the bad "
            f"part out."
        )
    return x


def vector_or_none(arr: np.ndarray) -> np.ndarray | None:
    """A 1-D view of a numeric real vector (N, 1xN, Nx1), else None (npy and mat)."""
    if arr.dtype.kind not in "iuf" or arr.size < 2:
        return None
    if arr.ndim == 1:
        return arr
    if arr.ndim == 2 and 1 in arr.shape:
        return arr.reshape(-1)
    return None
