"""engine.signals: physics of the features, and the verdicts on real CWRU recordings.

The CWRU expectations (rms, kurtosis, kurtogram bands, prominences, which
fault line stands out) are the shared data README's (shared/data/README.md).
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from engine import signals
from engine.design import BearingDesign, characteristic_frequencies, characteristic_multiples

INCH = 0.0254
CWRU_DESIGN = BearingDesign(
    ball_count=9,
    ball_diameter=0.3126 * INCH,
    pitch_diameter=1.537 * INCH,
    contact_angle=0.0,
    name="SKF 6205-2RS JEM (CWRU drive end)",
)
DATA_DIR = Path(__file__).parents[2].parent / "shared" / "data" / "cwru"


def _sine(amplitude: float, f_hz: float, fs: float, seconds: float) -> np.ndarray:
    t = np.arange(int(round(fs * seconds))) / fs
    return amplitude * np.sin(2 * np.pi * f_hz * t + 0.3)


# --- time-domain features -----------------------------------------------------------


def test_sine_rms_peak_crest_kurtosis():
    x = _sine(3.0, 50.0, 10_000.0, 2.0) + 7.0  # an offset must not matter
    assert signals.rms(x) == pytest.approx(3.0 / math.sqrt(2), rel=1e-9)
    assert signals.peak(x) == pytest.approx(
        3.0, rel=1e-3
    )  # sampled: the crest may fall between samples
    assert signals.crest_factor(x) == pytest.approx(math.sqrt(2), rel=1e-3)
    assert signals.kurtosis(x) == pytest.approx(-1.5, abs=1e-6)  # sine: 3/2 / 1 - 3


def test_gaussian_kurtosis_is_zero_and_impacts_raise_it():
    rng = np.random.default_rng(0)
    noise = rng.normal(size=200_000)
    assert abs(signals.kurtosis(noise)) < 0.05
    impulsive = noise.copy()
    impulsive[::2000] += 25.0
    assert signals.kurtosis(impulsive) > 10.0
    assert signals.crest_factor(impulsive) > 20.0


# --- amplitude spectrum ---------------------------------------------------------------


@pytest.mark.parametrize("window", ["hann", None])
def test_amplitude_spectrum_of_sine_peaks_at_its_amplitude(window):
    fs, seconds, f, a = 8192.0, 2.0, 437.0, 2.5  # f on a bin (resolution 0.5 Hz)
    freq, amp = signals.amplitude_spectrum(_sine(a, f, fs, seconds), fs, window=window)
    k = int(np.argmax(amp))
    assert freq[k] == pytest.approx(f)
    assert amp[k] == pytest.approx(a, rel=1e-6)
    assert freq[1] - freq[0] == pytest.approx(1 / seconds)


# --- records along an axis --------------------------------------------------------------


@pytest.mark.parametrize("n", [4096, 4097])
def test_features_along_an_axis_equal_the_features_of_each_record(n):
    # Like scipy.signal: an array of records gives one value per record along ``axis``,
    # the value of that record alone; a 1-D record gives the Python float it always did.
    fs = 20_480.0
    rng = np.random.default_rng(n)
    t = np.arange(n) / fs
    rows = np.stack([_sine(1.0 + k, 200.0 * (k + 1), fs, n / fs) for k in range(3)])
    rows += 0.1 * rng.normal(size=rows.shape) + 5.0
    rows[2, ::400] += 30.0 * np.cos(t[::400])  # impulsive: kurtosis and crest factor differ
    bands = {**signals.ISO_VELOCITY_BANDS_HZ, "to_nyquist": (5000.0, fs / 2)}
    scalar_features = {
        "rms": lambda x, axis=-1: signals.rms(x, axis=axis),
        "rms_band": lambda x, axis=-1: signals.rms(x, fs, (500.0, 5000.0), axis=axis),
        "peak": signals.peak,
        "crest_factor": signals.crest_factor,
        "kurtosis": signals.kurtosis,
    }
    for name, feature in scalar_features.items():
        one_by_one = np.array([feature(row) for row in rows])
        for axis, x in ((-1, rows), (0, rows.T), (1, rows[:, None, :].transpose(1, 2, 0))):
            got = feature(x, axis=axis)
            np.testing.assert_allclose(got.ravel(), one_by_one, rtol=1e-12, atol=0, err_msg=name)
    for name in ("peak", "crest_factor", "kurtosis"):
        assert type(scalar_features[name](rows[0])) is float, name
    for axis, x in ((-1, rows), (0, rows.T)):
        velocity = signals.band_velocity_rms(x, fs, bands, axis=axis)
        for k, row in enumerate(rows):
            alone = signals.band_velocity_rms(row, fs, bands)
            assert all(type(v) is float for v in alone.values())
            for band, value in alone.items():
                assert velocity[band][k] == pytest.approx(value, rel=1e-12), band
        freq, amp = signals.amplitude_spectrum(x, fs, axis=axis)
        for k, row in enumerate(rows):
            freq_1, amp_1 = signals.amplitude_spectrum(row, fs)
            np.testing.assert_array_equal(freq, freq_1)
            np.testing.assert_allclose(np.take(amp, k, axis=1 + axis), amp_1, rtol=1e-12)
    assert signals.band_velocity_rms(rows[:, :1000], 2000.0)["high"] is None  # above Nyquist
    filtered = signals.bandpass(rows.T, fs, (500.0, 5000.0), axis=0)
    for k, row in enumerate(rows):
        np.testing.assert_allclose(filtered[:, k], signals.bandpass(row, fs, (500.0, 5000.0)))


# --- ISO velocity bands ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("f_hz", "band"), [(120.0, "low"), (1000.0, "medium"), (5000.0, "high"), (173.3, "low")]
)
def test_band_velocity_rms_of_sine_acceleration(f_hz, band):
    fs, a = 51_200.0, 4.0  # 4 m/s^2
    x = _sine(a, f_hz, fs, 2.0)
    v = signals.band_velocity_rms(x, fs)
    expected_mm_s = 1e3 * a / (2 * np.pi * f_hz) / math.sqrt(2)  # v = a / omega
    # 173.3 Hz is off-bin: leakage of the rectangular window stays mostly in the band
    assert v[band] == pytest.approx(expected_mm_s, rel=1e-6 if f_hz != 173.3 else 5e-3)
    for other in {"low", "medium", "high"} - {band}:
        assert v[other] < 0.01 * expected_mm_s


def test_band_above_nyquist_is_none_not_zero():
    fs = 12_000.0  # Nyquist 6 kHz < 10 kHz upper edge of "high"
    v = signals.band_velocity_rms(_sine(1.0, 200.0, fs, 1.0), fs)
    assert v["high"] is None
    assert v["low"] == pytest.approx(1e3 / (2 * np.pi * 200.0) / math.sqrt(2), rel=1e-6)
    assert v["medium"] is not None and v["medium"] < 1e-3


def test_recording_features_of_a_long_record_is_fast_and_right():
    fs = 51_200.0
    rng = np.random.default_rng(1)
    x = _sine(2.0, 1000.0, fs, 10.0) + 0.1 * rng.normal(size=512_000)
    signals.recording_features(x[:4096], fs)  # warm-up (FFT plans, imports)
    t0 = time.perf_counter()
    f = signals.recording_features(x, fs)
    elapsed = time.perf_counter() - t0
    assert elapsed < 0.5, f"recording_features took {elapsed:.3f} s for 10 s at 51.2 kHz"
    assert f["rms_m_s2"] == pytest.approx(math.sqrt(2.0**2 / 2 + 0.1**2), rel=2e-3)
    assert f["crest_factor"] == pytest.approx(f["peak_m_s2"] / f["rms_m_s2"])
    assert f["kurtosis"] == pytest.approx(signals.kurtosis(x))
    assert f["band_velocity_rms_mm_s"]["medium"] == pytest.approx(
        1e3 * 2.0 / (2 * np.pi * 1000.0) / math.sqrt(2), rel=0.01
    )
    assert set(f) == {"rms_m_s2", "peak_m_s2", "crest_factor", "kurtosis", "band_velocity_rms_mm_s"}


# --- envelope ---------------------------------------------------------------------------


def test_envelope_of_am_carrier_shows_the_modulation_frequency():
    fs, fm = 20_000.0, 97.0
    t = np.arange(int(fs * 4)) / fs
    x = (1.0 + 0.5 * np.sin(2 * np.pi * fm * t)) * np.sin(2 * np.pi * 3000.0 * t)
    freq, amp, band = signals.envelope_spectrum(x, fs, band_hz=(2000.0, 4000.0))
    assert band == (2000.0, 4000.0)
    above = freq > 5.0
    k = int(np.argmax(np.where(above, amp, 0.0)))
    assert freq[k] == pytest.approx(fm, abs=0.3)
    assert amp[k] == pytest.approx(0.5, rel=0.02)  # envelope 1 + 0.5 sin: line of 0.5


def _impacts(rate_hz: float, fs: float, seconds: float, resonance_hz: float, seed: int):
    """A local defect: a resonance rung at rate_hz, in noise, under a strong 4 x shaft tone."""
    rng = np.random.default_rng(seed)
    n = int(fs * seconds)
    x = np.zeros(n)
    x[(np.arange(0, seconds, 1 / rate_hz) * fs).astype(int)] = 1.0
    tt = np.arange(int(0.005 * fs)) / fs
    ring = np.exp(-800.0 * tt) * np.sin(2 * np.pi * resonance_hz * tt)
    t = np.arange(n) / fs
    tone = 2.0 * np.sin(2 * np.pi * 4 * 1796.0 / 60.0 * t)  # dominates the raw signal
    return np.convolve(x, ring)[:n] + 0.3 * rng.normal(size=n) + tone


@pytest.mark.parametrize("line", ["bpfo", "bpfi"])
def test_kurtogram_and_envelope_name_a_synthetic_defect(line):
    fs, speed = 24_000.0, 1796.0
    f_line = float(characteristic_frequencies(CWRU_DESIGN, speed)[line])
    x = _impacts(f_line, fs, 4.0, resonance_hz=6500.0, seed=3)
    assert signals.kurtosis(x) < 0  # the raw signal hides the impacts under the tone
    lo, hi = signals.kurtosis_band(x, fs)
    assert lo <= 6500.0 <= hi
    freq, amp, band = signals.envelope_spectrum(x, fs)
    assert band == (lo, hi)
    peaks = signals.envelope_peaks(freq, amp, CWRU_DESIGN, speed)
    assert peaks[0]["match"] == line
    assert peaks[0]["frequency_hz"] == pytest.approx(f_line, abs=0.5)
    verdict = signals.fault_line_verdict(
        signals.characteristic_amplitudes(freq, amp, CWRU_DESIGN, speed)
    )
    assert verdict["line"] == line and verdict["prominence_db"] > 20


def test_pick_line_tolerance_covers_slip_only():
    freq = np.arange(0, 500, 0.1)
    amp = np.full(freq.size, 0.01)
    amp[np.argmin(abs(freq - 105.2))] = 1.0  # 2 % below a 107.3 Hz BPFO: slip
    hit = signals.pick_line(freq, amp, 107.3, tolerance=0.03)
    assert hit["frequency_hz"] == pytest.approx(105.2) and hit["amplitude"] == 1.0
    assert hit["prominence_db"] == pytest.approx(40.0)
    miss = signals.pick_line(freq, amp, 107.3, tolerance=0.01)
    assert miss["amplitude"] == pytest.approx(0.01)


def test_characteristic_amplitudes_names_harmonics():
    freq = np.arange(0, 2000, 0.1)
    amp = np.full(freq.size, 1e-3)
    cf = characteristic_frequencies(CWRU_DESIGN, 1800.0)
    for h in (1, 2):
        amp[np.argmin(abs(freq - h * cf["bpfi"]))] = 1.0 / h
    lines = signals.characteristic_amplitudes(freq, amp, CWRU_DESIGN, 1800.0, harmonics=2)
    assert {"ftf", "bpfo", "bpfi", "bsf", "2xbsf", "2xbpfo", "2xbpfi", "4xbsf"} <= set(lines)
    assert lines["bpfi"]["amplitude"] == 1.0 and lines["2xbpfi"]["amplitude"] == 0.5
    assert lines["4xbsf"]["target_hz"] == pytest.approx(4 * float(cf["bsf"]))
    assert signals.fault_line_verdict(lines)["line"] == "bpfi"


def test_cwru_geometry_gives_cwru_defect_factors():
    m = characteristic_multiples(CWRU_DESIGN)
    assert m["bpfi"] == pytest.approx(5.4152, abs=1e-4)
    assert m["bpfo"] == pytest.approx(3.5848, abs=1e-4)
    assert m["ftf"] == pytest.approx(0.39828, abs=5e-5)  # CWRU rounds its inputs
    assert 2 * m["bsf"] == pytest.approx(4.7135, abs=1e-4)


# --- real recordings (CWRU) -------------------------------------------------------------

# file -> (rms, excess kurtosis, kurtogram band, fault line the README sees, or None)
CWRU = {
    "97_normal_0hp_48k_DE.mat": (0.0727, -0.24, (9500.0, 10500.0), None),
    "105_IR007_0hp_12k_DE.mat": (0.2912, 2.40, (1000.0, 5000.0), "bpfi"),
    "130_OR007at6_0hp_12k_DE.mat": (0.6691, 4.65, (1000.0, 5000.0), "bpfo"),
    "109_IR007_0hp_48k_DE.mat": (0.5830, 3.03, (11000.0, 12000.0), "bpfi"),
    "135_OR007at6_0hp_48k_DE.mat": (1.2579, 3.74, (15000.0, 19000.0), "bpfo"),
    "223_B021_1hp_12k_DE.mat": (0.1290, 6.41, (2000.0, 3000.0), "not seen"),
}
FIXED_BAND = (2000.0, 5000.0)


def _load_cwru(name: str) -> tuple[np.ndarray, float, float]:
    path = DATA_DIR / name
    if not path.exists():
        reason = f"CWRU recording {path} is absent (shared/data is not beside the repo)"
        print(reason)
        pytest.skip(reason)
    mat = scipy.io.loadmat(path)
    de = next(k for k in mat if k.endswith("_DE_time"))
    rpm = float(next(v for k, v in mat.items() if re.fullmatch(r"X\d+RPM", k)).ravel()[0])
    fs = 48_000.0 if "_48k_" in name else 12_000.0
    return mat[de].ravel(), fs, rpm


@pytest.fixture(scope="module")
def cwru_spectra():
    """name -> (samples, rpm, {band label: (freq, amp, band)}), computed once."""
    cache = {}

    def get(name):
        if name not in cache:
            x, fs, rpm = _load_cwru(name)
            spectra = {
                "fixed": signals.envelope_spectrum(x, fs, FIXED_BAND),
                "kurt": signals.envelope_spectrum(x, fs),
            }
            cache[name] = (x, rpm, spectra)
        return cache[name]

    return get


@pytest.mark.parametrize("name", list(CWRU))
def test_cwru_rms_and_kurtosis_match_the_readme(name):
    x, _, _ = _load_cwru(name)
    rms_expected, kurt_expected, _, _ = CWRU[name]
    assert round(float(signals.rms(x)), 4) == rms_expected
    assert round(signals.kurtosis(x), 2) == kurt_expected


@pytest.mark.parametrize("name", list(CWRU))
def test_cwru_kurtogram_picks_the_readme_band(name, cwru_spectra):
    _, _, spectra = cwru_spectra(name)
    assert spectra["kurt"][2] == CWRU[name][2]


@pytest.mark.parametrize("name", list(CWRU))
@pytest.mark.parametrize("band", ["fixed", "kurt"])
def test_cwru_fault_line_verdict_matches_the_readme(name, band, cwru_spectra):
    _, rpm, spectra = cwru_spectra(name)
    freq, amp, _ = spectra[band]
    lines = signals.characteristic_amplitudes(freq, amp, CWRU_DESIGN, rpm, harmonics=3)
    verdict = signals.fault_line_verdict(lines)
    expected = CWRU[name][3]
    if expected is None:  # healthy: no fault line reaches 10 dB over its floor
        assert verdict["line"] is None
        assert verdict["prominence_db"] < 10.0
    elif expected == "not seen":  # ball fault: BPFI stands out, not 2xBSF (README)
        assert verdict["line"] == "bpfi"
    else:
        assert verdict["line"] == expected
        if band == "fixed":  # README: 44-57 dB, with strong 2x and 3x harmonics
            assert verdict["prominence_db"] > 40.0
            assert lines[f"2x{expected}"]["prominence_db"] > 30.0


@pytest.mark.parametrize("name", list(CWRU))
@pytest.mark.parametrize("band", ["fixed", "kurt"])
def test_cwru_envelope_peaks_name_the_fault(name, band, cwru_spectra):
    _, rpm, spectra = cwru_spectra(name)
    freq, amp, _ = spectra[band]
    peaks = signals.envelope_peaks(freq, amp, CWRU_DESIGN, rpm, n=10)
    assert [p["amplitude"] for p in peaks] == sorted((p["amplitude"] for p in peaks), reverse=True)
    expected = CWRU[name][3]
    fundamentals = [p for p in peaks if p["match"] in signals.FAULT_LINES]
    if expected is None:
        assert all(p["prominence_db"] < 10.0 for p in fundamentals)
        assert peaks[0]["match"] in {"4xshaft", "15xshaft"}  # README: 4 x fr, 15 x fr
    elif expected in ("bpfo", "bpfi") and not (name.startswith("109") and band == "kurt"):
        # the strongest envelope line is the fault line (README's "strongest env. line")
        assert peaks[0]["match"] == expected
        assert peaks[0]["prominence_db"] > 35.0
    elif name.startswith("109"):
        # 11-12 kHz band: shaft harmonics dominate the strongest lines (README: 3 x fr)
        assert peaks[0]["match"] == "3xshaft"
    else:  # 223, ball fault: README's strongest lines are 130.3 Hz (unassigned), 159.8 ~ BPFI
        assert peaks[0]["match"] == {"fixed": None, "kurt": "bpfi"}[band]
        assert not any(p["match"] == "2xbsf" for p in peaks[:3])


def _band_velocity_rms_reference(x, fs, bands):
    """The plain form of the bands (full spectrum, freq by rfftfreq, searchsorted edges)."""
    n = x.size
    spectrum = np.fft.rfft(x - x.mean())
    freq = np.fft.rfftfreq(n, 1.0 / fs)
    power = np.abs(spectrum) ** 2
    out = {}
    for name, (lo, hi) in bands.items():
        if hi > fs / 2:
            out[name] = None
            continue
        i0, i1 = np.searchsorted(freq, [lo, hi], side="left")
        weight = np.full(i1 - i0, 2.0)
        if n % 2 == 0 and i1 == freq.size:
            weight[-1] = 1.0  # the Nyquist bin has no mirror
        p = power[i0:i1] / (2 * np.pi * freq[i0:i1]) ** 2
        out[name] = 1e3 * math.sqrt(float(np.sum(weight * p)) / n**2)
    return out


@pytest.mark.parametrize(
    ("fs", "n"), [(51_200.0, 262_144), (51_200.0, 262_143), (12_000.0, 50_000), (20_480.0, 4097)]
)
def test_ingest_features_equal_the_plain_definitions(fs, n):
    # recording_features takes shortcuts (one centred copy, dot-product moments, only the
    # bins inside a band squared, bin edges found without a frequency array): the values
    # must be those of the plain definitions to float rounding.
    rng = np.random.default_rng(n)
    t = np.arange(n) / fs
    x = 9.81 + 3.0 * np.sin(2 * np.pi * 1000.0 * t) + rng.normal(size=n).astype(np.float32)
    f = signals.recording_features(x, fs)
    assert f["rms_m_s2"] == pytest.approx(float(signals.rms(x)), rel=1e-12)
    assert f["peak_m_s2"] == pytest.approx(signals.peak(x), rel=1e-12)
    assert f["kurtosis"] == pytest.approx(signals.kurtosis(x), rel=1e-9)
    bands = {
        **signals.ISO_VELOCITY_BANDS_HZ,
        "to_nyquist": (5000.0, fs / 2),
        "edge": (300.0, 300.0),
    }
    for got, want in [
        (
            f["band_velocity_rms_mm_s"],
            _band_velocity_rms_reference(x, fs, signals.ISO_VELOCITY_BANDS_HZ),
        ),
        (signals.band_velocity_rms(x, fs, bands), _band_velocity_rms_reference(x, fs, bands)),
    ]:
        assert set(got) == set(want)
        for name, value in want.items():
            if value is None:
                assert got[name] is None
            else:
                assert got[name] == pytest.approx(value, rel=1e-9, abs=1e-300), name


def test_band_edges_are_half_open_on_exact_bins():
    fs, n = 51_200.0, 262_144  # resolution 0.1953125 Hz: 300 Hz and 1800 Hz are bins
    t = np.arange(n) / fs
    x = np.sin(2 * np.pi * 300.0 * t)  # exactly on the low/medium edge
    v = signals.band_velocity_rms(x, fs)
    assert v["medium"] == pytest.approx(1e3 / (2 * np.pi * 300.0) / math.sqrt(2), rel=1e-6)
    assert v["low"] < 1e-6 * v["medium"]


def test_ingest_rms_equals_the_offline_rms_to_the_last_bit():
    # The service stores recording_features' rms; offline screening takes
    # engine.screening.measurement_rms. Verdicts agree only if these are the same number.
    from engine.screening import measurement_rms

    rng = np.random.default_rng(7)
    for n in (2, 3, 2500, 100_003, 262_144):
        x = (rng.standard_normal(n) * 3.0 + 1.0).astype(np.float32).astype(float)
        assert signals.recording_features(x, 10_000.0)["rms_m_s2"] == measurement_rms(x, 10_000.0)
