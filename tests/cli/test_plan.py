"""`bearing-screen plan`: the table of plans, --json, the noise model from a lot, and bad input."""

from __future__ import annotations

import json
import zipfile
from dataclasses import replace

import numpy as np
import pytest

from app.cli import main
from app.simulation import TEST_SCATTER, write_test_lot
from engine.advisor import NoiseModel, Population, advise, candidate_plans, family_from_sweep_json
from engine.design import BearingDesign, design_to_json
from engine.dynamics import DEFAULT_PARAMS, params_to_json
from engine.sweep import sweep, sweep_to_json

FAST = replace(DEFAULT_PARAMS, fs_sim=25e3, settle=0.15, record=0.1)
FACTORS = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.45, 1.6, 1.8)
SMALL = ["--speed-counts", "2,4", "--repeats", "1,2", "--record-s", "1", "--bearings", "60"]
"""A small table: 2 and 4 speeds x 1 and 2 repeats x 1 s, 60 bearings of each kind."""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """design.json, params.json (short model) and a sweep of 9 factors x 61 speeds (10 rpm)."""
    d = tmp_path_factory.mktemp("plan")
    (d / "design.json").write_text(json.dumps(design_to_json(BearingDesign())))
    (d / "params.json").write_text(json.dumps(params_to_json(FAST)))
    result = sweep(BearingDesign(), FAST, np.arange(3600.0, 4201.0, 10.0), FACTORS)
    (d / "sweep.json").write_text(json.dumps(sweep_to_json(result, BearingDesign(), FAST)))
    return d


def _run(files, *extra, capsys):
    code = main(["plan", "--design", str(files / "design.json"), "--params",
                 str(files / "params.json"), "--quiet", *extra])  # fmt: skip
    out, err = capsys.readouterr()
    return code, out, err


def test_table_and_json_equal_the_engines_advice(files, tmp_path, capsys):
    """The printed table lists every plan fewest speeds first; --json is engine.advisor.advise's."""
    out_json = tmp_path / "advice.json"
    code, out, _ = _run(files, "--sweep", str(files / "sweep.json"), *SMALL, "--json",
                        str(out_json), capsys=capsys)  # fmt: skip
    assert code == 0
    data = json.loads(out_json.read_text())
    assert [p["n_speeds"] for p in data["plans"]] == [2, 2, 4, 4]
    family = family_from_sweep_json(json.loads((files / "sweep.json").read_text()))
    pop = Population()
    plans = candidate_plans(family, pop, speed_counts=(2, 4), repeats=(1, 2), record_s=(1.0,))
    expected = advise(family, NoiseModel(), pop, plans=plans, n_per_group=60).to_json()
    assert data["plans"] == expected["plans"] and data["recommended"] == expected["recommended"]
    rows = [line for line in out.splitlines() if line[:3].strip().rstrip("*").isdigit()]
    assert len(rows) == 4
    for row, p in zip(rows, data["plans"], strict=True):
        assert f"{p['false_accept_rate']:.1%}" in row and f"{p['rig_time_s'] / 60:.1f} min" in row
    assert "family of curves: from" in out and "noise (the defaults)" in out


def test_without_a_sweep_one_batched_sweep_makes_the_family(files, tmp_path, capsys):
    out_json = tmp_path / "advice.json"
    code, out, _ = _run(files, "--speeds", "3600:4200:20", "--factors", "0.8,1,1.2,1.5,1.8",
                        "--speed-counts", "2", "--repeats", "2", "--record-s", "1,4",
                        "--bearings", "30", "--json", str(out_json), capsys=capsys)  # fmt: skip
    assert code == 0, out
    assert "one sweep of 5 factors x 31 speeds" in out
    data = json.loads(out_json.read_text())
    assert data["family"]["n_factors"] == 5 and len(data["plans"]) == 2


def test_noise_fitted_from_a_lot_folder(files, tmp_path, capsys):
    """--lot-dir: the folder of a lot (manifest.csv + recordings). app.simulation's test lot
    draws its re-mounting gain per recording (TEST_SCATTER.repeat), not per repeat: the fit
    finds it as each recording's own scatter, and no gain shared by a repeat's speeds."""
    lot = write_test_lot(tmp_path / "lot.zip", 4, 4, 6, 6, repeats=3)
    folder = tmp_path / "lot"
    with zipfile.ZipFile(lot.path) as zf:
        zf.extractall(folder)
    out_json = tmp_path / "advice.json"
    code, out, _ = _run(files, "--sweep", str(files / "sweep.json"), "--lot-dir", str(folder),
                        "--speed-counts", "2", "--repeats", "1", "--record-s", "1",
                        "--bearings", "20", "--json", str(out_json), capsys=capsys)  # fmt: skip
    assert code == 0, out
    noise = json.loads(out_json.read_text())["noise"]
    assert noise["rms_noise"] == pytest.approx(TEST_SCATTER.repeat, rel=0.25)
    assert noise["gain_scatter"] < 0.3 * TEST_SCATTER.repeat
    assert noise["record_s"] == pytest.approx(
        lot.lot.recordings[0].samples_m_s2.size / lot.sample_rate_hz
    )
    assert f"fitted to the lot {folder}" in out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--noise", "missing.json"], "--noise: file missing.json not found"),
        (["--speed-counts", "1,2"], "--speed-counts: a plan needs at least 2 speeds"),
        (["--repeats", "two"], "--repeats: expected a comma list of numbers"),
        (["--bearings", "0"], "--bearings must be >= 1"),
        (["--target-false-accept", "2"], "--target-false-accept must be a rate in [0, 1]"),
        (["--json", "no/such/folder/a.json"], "--json no/such/folder/a.json: the folder"),
        (["--lot-dir", "no-such-lot"], "--lot-dir: no-such-lot: no such folder or file"),
        (["--speeds", "4000:3000:10"], "--speeds: start:stop:step needs step > 0"),
    ],
)
def test_bad_input_exits_2_with_one_line(files, capsys, extra, message):
    code, out, err = _run(files, *extra, capsys=capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err


def test_bad_files_exit_2_with_one_line(files, tmp_path, capsys):
    noise = tmp_path / "noise.json"
    noise.write_text(json.dumps({"gain": 0.1}))
    code, _, err = _run(files, "--noise", str(noise), capsys=capsys)
    assert code == 2 and err.count("\n") == 1 and "unknown noise-model key(s) gain" in err
    one = tmp_path / "one.json"
    one.write_text(
        json.dumps({"speeds_rpm": [1, 2, 3, 4], "factors": [1.0], "rms_m_s2": [[1, 1, 1, 1]]})
    )
    code, _, err = _run(files, "--sweep", str(one), capsys=capsys)
    assert (
        code == 2 and err.count("\n") == 1 and "--sweep: the sweep has 1 factors x 4 speeds" in err
    )
    design = tmp_path / "design.json"
    design.write_text(json.dumps({"ball_count": -3}))
    code = main(["plan", "--design", str(design), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: --design: ball_count")
