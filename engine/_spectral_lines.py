"""Lines in a spectrum: picking, naming and scoring the kinematic fault lines.

docs/MODEL.md, Signals; the kinematic frequencies are those of its section 1.

Part of :mod:`engine.signals`, which re-exports every public name here. The method
and its tolerances are the shared data README's (``shared/data/README.md``): a
line's prominence is its height in dB over the median of the spectrum in
[0.75 f, 1.25 f]; a kinematic line is looked for within +-3 % of its expected
frequency (rolling elements slip), shaft harmonics within +-2 %.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal as _signal

from engine.design import BearingDesign, characteristic_frequencies

__all__ = [
    "FAULT_LINES",
    "characteristic_amplitudes",
    "envelope_peaks",
    "fault_line_verdict",
    "pick_line",
]

FAULT_LINES: tuple[str, ...] = ("ftf", "bpfo", "bpfi", "bsf", "2xbsf")
"""The kinematic fault lines scored by :func:`fault_line_verdict` (shared data README)."""


def _local_floor(freq: NDArray[np.float64], amp: NDArray[np.float64], f: float) -> float:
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
    freq: NDArray[np.float64], amp: NDArray[np.float64], target_hz: float, tolerance: float = 0.03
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

    Examples
    --------
    A line at 97 Hz, looked for at 98 Hz (+-3 %):

    >>> freq = np.arange(0.0, 500.0, 1.0)
    >>> amp = np.full(freq.size, 0.01)
    >>> amp[97] = 1.0
    >>> line = pick_line(freq, amp, 98.0)
    >>> line["frequency_hz"], line["amplitude"], round(line["prominence_db"], 1)
    (97.0, 1.0, 40.0)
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
    freq: NDArray[np.float64],
    amp: NDArray[np.float64],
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
        Geometry for the kinematic frequencies (docs/MODEL.md section 1).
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

    Examples
    --------
    A line at the BPFO of the paper's bearing at 3815 rpm (136.6 Hz):

    >>> from engine.design import BearingDesign
    >>> freq = np.arange(0.0, 1000.0, 0.5)
    >>> amp = np.full(freq.size, 0.01)
    >>> amp[273] = 1.0  # 136.5 Hz
    >>> lines = characteristic_amplitudes(freq, amp, BearingDesign(), 3815.0)
    >>> lines["bpfo"]["frequency_hz"], lines["bpfo"]["harmonic"], sorted(lines)[:4]
    (136.5, 1, ['2xbpfi', '2xbpfo', '2xbsf', '2xftf'])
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

    Examples
    --------
    >>> lines = {"bpfo": {"prominence_db": 24.0}, "bpfi": {"prominence_db": 6.0}}
    >>> fault_line_verdict(lines)
    {'line': 'bpfo', 'most_prominent': 'bpfo', 'prominence_db': 24.0}
    >>> fault_line_verdict(lines, min_prominence_db=30.0)["line"] is None
    True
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
    freq: NDArray[np.float64],
    amp: NDArray[np.float64],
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
