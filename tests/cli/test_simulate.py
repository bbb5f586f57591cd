"""`bearing-screen simulate`: output files and refusals."""

import json

import pytest

from app.cli import main


def test_simulate_writes_json_and_plot(tmp_path, params_file, capsys):
    out, plot = tmp_path / "out.json", tmp_path / "sweep.html"
    code = main(
        [
            "simulate",
            "--params",
            str(params_file),
            "--speeds",
            "3000:3200:100",
            "--factors",
            "1,1.5",
            "--workers",
            "1",
            "--json",
            str(out),
            "--plot",
            str(plot),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "k_b = 4.1894e+09" in printed and "factor 1.5: peak rms at" in printed
    data = json.loads(out.read_text())
    assert data["speeds_rpm"] == [3000.0, 3100.0, 3200.0]
    assert data["factors"] == [1.0, 1.5]
    assert len(data["rms_m_s2"]) == 2 and len(data["rms_m_s2"][0]) == 3
    assert len(data["peak_speed_rpm"]) == 2 and len(data["stationary"][1]) == 3
    bpfo = data["characteristic_frequencies_hz"]["bpfo"]
    assert bpfo[0] == pytest.approx(6 * 3000 / 60 / 2 * (1 - 1.588 * 0.98357 / 5.5), rel=1e-4)
    assert data["contact_stiffness_n_per_m1_5"] == pytest.approx(4.189e9, rel=1e-3)
    assert data["params"]["settle_s"] == 0.02 and data["design"]["ball_count"] == 6
    html = plot.read_text()
    assert "plotly" in html.lower() and "3815" in html and "3960" in html


@pytest.mark.parametrize(
    ("design", "args", "words"),
    [
        ({"ball_diametre_mm": 1.6}, [], "ball_diametre_mm: unknown key"),
        ({"ball_count": "6"}, [], "ball_count: expected a number"),
        ({"bearing_mass_g": -0.76}, [], "bearing_mass_g: must be > 0"),
        ({"pitch_diameter_mm": 1.5}, [], "pitch_diameter_mm: must be larger than ball_diameter_mm"),
        ({"groove_conformity_inner": 0.5}, [], "groove_conformity_inner: must be > 0.5"),
        ({}, ["--speeds", "0,3000"], "speeds: every speed must be > 0 rpm"),
        ({}, ["--speeds=-100:3000:10"], "speeds: every speed must be > 0 rpm"),
        ({}, ["--factors", "1,x"], "factors"),
    ],
)
def test_simulate_refuses_bad_input_naming_the_key(tmp_path, capsys, design, args, words):
    path = tmp_path / "design.json"
    path.write_text(json.dumps(design))
    assert main(["simulate", "--design", str(path), *args]) == 2
    assert words in capsys.readouterr().err


def test_simulate_refuses_unknown_params_key(tmp_path, capsys):
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"settle": 0.1}))
    assert main(["simulate", "--params", str(path)]) == 2
    assert "settle: unknown key" in capsys.readouterr().err
