"""`bearing-screen inspect`: features and named envelope lines of one recording."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from engine.design import BearingDesign, characteristic_frequencies

CWRU_DIR = Path(__file__).parents[2].parent / "shared" / "data" / "cwru"
CWRU_DESIGN_JSON = {
    "ball_count": 9,
    "ball_diameter_mm": 7.94004,
    "pitch_diameter_mm": 39.0398,
    "contact_angle_deg": 0,
}


def test_inspect_names_bpfo_in_the_real_outer_race_recording(tmp_path, capsys):
    mat = CWRU_DIR / "130_OR007at6_0hp_12k_DE.mat"
    if not mat.exists():
        reason = f"CWRU recording {mat} is absent (shared/data is not beside the repo)"
        print(reason)
        pytest.skip(reason)
    design = tmp_path / "cwru.json"
    design.write_text(json.dumps(CWRU_DESIGN_JSON))
    out = tmp_path / "out.json"
    argv = [str(mat), "--sample-rate-hz", "12000", "--design", str(design), "--json", str(out)]
    assert main(["inspect", *argv]) == 0
    result = json.loads(out.read_text())
    assert result["envelope_peaks"][0]["match"] == "bpfo"
    assert result["envelope_peaks"][0]["frequency_hz"] == pytest.approx(107.6, abs=0.3)
    amplitudes = [p["amplitude"] for p in result["envelope_peaks"]]
    assert amplitudes == sorted(amplitudes, reverse=True)
    assert result["speed_rpm"] == 1796.0  # from the file's X130RPM
    assert round(result["rms_m_s2"], 4) == 0.6691
    assert result["band_velocity_rms_mm_s"]["high"] is None  # 10 kHz > Nyquist of 12 kHz
    assert result["band_velocity_rms_mm_s"]["low"] > 0
    assert result["envelope_band_hz"] == [1000.0, 5000.0]  # the README's kurtogram band
    printed = capsys.readouterr().out
    assert "most prominent fault line: BPFO" in printed


def _defect_recording(design: BearingDesign, speed_rpm: float, fs: float) -> np.ndarray:
    """A resonance at 8 kHz rung at BPFI, with noise and a strong 1 x shaft tone."""
    rng = np.random.default_rng(11)
    f_bpfi = float(characteristic_frequencies(design, speed_rpm)["bpfi"])
    n = int(fs * 3.0)
    x = np.zeros(n)
    x[(np.arange(0, 3.0, 1 / f_bpfi) * fs).astype(int)] = 5.0
    tt = np.arange(int(0.003 * fs)) / fs
    ring = np.exp(-1500.0 * tt) * np.sin(2 * np.pi * 8000.0 * tt)
    t = np.arange(n) / fs
    return (
        np.convolve(x, ring)[:n] + rng.normal(size=n) + 5 * np.sin(2 * np.pi * speed_rpm / 60 * t)
    )


def test_inspect_simulated_inner_race_defect_with_the_default_design(tmp_path):
    fs, speed = 51_200.0, 3815.0
    path = tmp_path / "rec.npy"
    buf = io.BytesIO()
    np.save(buf, _defect_recording(BearingDesign(), speed, fs))
    path.write_bytes(buf.getvalue())
    out = tmp_path / "out.json"
    argv = [str(path), "--sample-rate-hz", str(fs), "--speed-rpm", str(speed), "--json", str(out)]
    assert main(["inspect", *argv]) == 0
    result = json.loads(out.read_text())
    assert result["envelope_peaks"][0]["match"] == "bpfi"
    lo, hi = result["envelope_band_hz"]
    assert lo <= 8000.0 <= hi
    assert all(v is not None for v in result["band_velocity_rms_mm_s"].values())


def test_inspect_without_speed_or_rate_says_what_to_give(tmp_path, capsys):
    path = tmp_path / "rec.npy"
    buf = io.BytesIO()
    np.save(buf, np.random.default_rng(0).normal(size=4096))
    path.write_bytes(buf.getvalue())
    assert main(["inspect", str(path)]) == 2
    assert "--sample-rate-hz" in capsys.readouterr().err
    assert main(["inspect", str(path), "--sample-rate-hz", "10000"]) == 2
    assert "--speed-rpm" in capsys.readouterr().err
    assert main(["inspect", str(tmp_path / "missing.wav"), "--speed-rpm", "3000"]) == 2
    assert "cannot read" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text('{"ball_count": 2}')
    assert (
        main(
            [
                "inspect",
                str(path),
                "--sample-rate-hz",
                "1e4",
                "--speed-rpm",
                "1",
                "--design",
                str(bad),
            ]
        )
        == 2
    )
    assert "ball_count" in capsys.readouterr().err


def test_inspect_refuses_a_constant_recording_and_bad_peaks(tmp_path, capsys):
    path = tmp_path / "flat.npy"
    buf = io.BytesIO()
    np.save(buf, np.zeros(5000))
    path.write_bytes(buf.getvalue())
    argv = [str(path), "--sample-rate-hz", "51200", "--speed-rpm", "3815"]
    assert main(["inspect", *argv]) == 2
    err = capsys.readouterr().err
    assert "no vibration" in err and "NaN" not in err
    np.save(buf := io.BytesIO(), np.random.default_rng(1).normal(size=5000))
    path.write_bytes(buf.getvalue())
    assert main(["inspect", *argv, "--peaks", "-1"]) == 2
    assert "--peaks must be a whole number >= 1" in capsys.readouterr().err
    assert main(["inspect", *argv, "--peaks", "2"]) == 0


def test_inspect_json_in_a_missing_folder_is_refused(tmp_path, capsys):
    path = tmp_path / "rec.npy"
    np.save(buf := io.BytesIO(), np.random.default_rng(2).normal(size=5000))
    path.write_bytes(buf.getvalue())
    out = tmp_path / "no" / "out.json"
    argv = [str(path), "--sample-rate-hz", "51200", "--speed-rpm", "3815", "--json", str(out)]
    assert main(["inspect", *argv]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_inspect_band_beyond_nyquist_names_the_option(tmp_path, capsys):
    path = tmp_path / "rec.npy"
    np.save(buf := io.BytesIO(), np.random.default_rng(3).normal(size=5000))
    path.write_bytes(buf.getvalue())
    argv = [str(path), "--sample-rate-hz", "12000", "--speed-rpm", "1800"]
    for band in ("5000:7000", "3000:2000"):
        assert main(["inspect", *argv, "--band", band]) == 2
        err = capsys.readouterr().err
        assert f"--band {band}" in err and "6000 Hz (half the sample rate" in err
    assert main(["inspect", *argv, "--band", "2000:5000", "--peaks", "3"]) == 0
