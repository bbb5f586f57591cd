"""Refusals found by a black-box check of the CLI against docs/ARCHITECTURE.md and the README.

Each case used to end in a traceback (or ran a whole sweep first, or ran on
nonsense input); now it is one `error:` line naming the key, option or
variable and how to fix it, with exit status 2.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.simulation import encode_recording
from tests.cli.helpers import FAST


def _simulate(argv, capsys):
    code = main(["simulate", *argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--speeds", "nan"], ["speeds:", "'nan' is not a finite number"]),
        (["--speeds", "3800,inf"], ["speeds:", "'inf' is not a finite number"]),
        (["--speeds", "3000:inf:10"], ["speeds:", "'inf'"]),  # was an OverflowError
        (["--speeds", "1:100000000:1"], ["speeds:", "100000000 speeds", "larger step"]),
        (["--factors", "1,nan"], ["factors:", "'nan' is not a finite number"]),
        (["--factors", "inf"], ["factors:", "'inf'"]),
    ],
)
def test_simulate_refuses_non_finite_and_huge_grids(argv, words, capsys):
    code, out, err = _simulate(argv, capsys)
    assert code == 2 and out == ""
    assert err.startswith("error: ") and err.count("\n") == 1
    for w in words:
        assert w in err


@pytest.mark.parametrize("option", ["--json", "--plot"])
def test_simulate_refuses_an_output_folder_that_does_not_exist_before_the_sweep(
    option, tmp_path, params_file, capsys
):
    target = tmp_path / "no-such-folder" / "out.file"
    code, out, err = _simulate(
        ["--params", str(params_file), "--speeds", "3800", "--factors", "1", option, str(target)],
        capsys,
    )
    assert code == 2
    assert "k_b" not in out  # refused before the sweep, not after it
    assert err.startswith(f"error: {option}:") and "does not exist" in err


def test_simulate_refuses_a_folder_as_output_file(tmp_path, params_file, capsys):
    code, _out, err = _simulate(
        [
            "--params",
            str(params_file),
            "--speeds",
            "3800",
            "--factors",
            "1",
            "--json",
            str(tmp_path),
        ],
        capsys,
    )
    assert code == 2 and "is a folder" in err


def test_simulate_reports_a_diverging_integration_as_an_error_line(tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({**FAST, "fs_sim_hz": 5000}))  # below the fastest mode
    code, _out, err = _simulate(
        ["--params", str(params), "--speeds", "3800", "--factors", "1", "--workers", "1"], capsys
    )
    assert code == 2
    assert "Traceback" not in err
    assert "error: fs_sim_hz:" in err and "use fs_sim_hz of at least" in err


@pytest.mark.parametrize(
    ("env", "words"),
    [
        ({"BEARING_SCREEN_WORKERS": "abc"}, ["BEARING_SCREEN_WORKERS:", "'abc'"]),
        ({"BEARING_SCREEN_MAX_UPLOAD_MB": "-1"}, ["BEARING_SCREEN_MAX_UPLOAD_MB:", "'-1'"]),
        (
            {"BEARING_SCREEN_DATABASE_URL": "bogus://x"},
            ["BEARING_SCREEN_DATABASE_URL:", "sqlite:///"],
        ),
        (
            {"BEARING_SCREEN_DATABASE_URL": "sqlite:////no-such-folder-xyz/x.sqlite3"},
            ["cannot open the database", "BEARING_SCREEN_DATABASE_URL"],
        ),
    ],
)
@pytest.mark.parametrize(
    "argv",
    [
        ["token", "create", "--role", "rig", "--name", "rig-07"],
        ["user", "create", "--name", "u", "--role", "qa", "--password-stdin"],
    ],
)
def test_service_commands_name_a_bad_setting(argv, env, words, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BEARING_SCREEN_DATA_DIR", str(tmp_path / "data"))
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setattr("sys.stdin", io.StringIO("a-long-password\n"))
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.startswith("error: ") and "Traceback" not in err
    for w in words:
        assert w in err


def test_serve_names_a_bad_setting_before_serving(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BEARING_SCREEN_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("BEARING_SCREEN_WORKERS", "0")
    code = main(["serve", "--port", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: BEARING_SCREEN_WORKERS:")


def test_token_create_names_a_data_dir_it_cannot_create(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code = main(
        ["token", "create", "--role", "rig", "--name", "r", "--data-dir", str(blocker / "sub")]
    )
    err = capsys.readouterr().err
    assert code == 2 and "BEARING_SCREEN_DATA_DIR (or --data-dir)" in err


def test_demo_refuses_a_negative_bearing_count_and_a_bad_setting(tmp_path, monkeypatch, capsys):
    target = tmp_path / "demo"
    assert main(["demo", "--no-serve", "--data-dir", str(target), "--bearings", "-1"]) == 2
    assert "--bearings -1" in capsys.readouterr().err
    monkeypatch.setenv("BEARING_SCREEN_WORKERS", "x")
    assert main(["demo", "--no-serve", "--data-dir", str(target)]) == 2
    assert "BEARING_SCREEN_WORKERS" in capsys.readouterr().err
    assert not target.exists()  # refused before anything was made


def test_demo_help_counts_every_bearing(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "38 bearings in all" in " ".join(capsys.readouterr().out.split())


def test_readme_inspect_example_makes_the_design_file_it_uses():
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert "--design cwru-6205.json" in readme
    assert "> cwru-6205.json" in readme  # the file is made, not assumed


@pytest.mark.parametrize("speed", ["inf", "nan", "1e30", "100001", "0"])
def test_inspect_refuses_a_shaft_speed_outside_the_rest_range(speed, tmp_path, capsys):
    """`--speed-rpm inf` passed `> 0` and was killed for memory naming envelope lines."""
    rec = tmp_path / "r.wav"
    rec.write_bytes(encode_recording(np.random.default_rng(0).normal(size=4096), 25600, "wav"))
    code = main(["inspect", str(rec), f"--speed-rpm={speed}"])
    err = capsys.readouterr().err
    assert code == 2 and "the shaft speed must be > 0 and <= 100000 rpm" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--reference-speed", "nan", "--fault-speed", "4000"], "--reference-speed must be"),
        (["--reference-speed", "3800", "--fault-speed", "inf"], "--fault-speed must be"),
        (["--reference-speed", "3800", "--fault-speed", "4000", "--threshold", "inf"], "finite"),
        (["--criterion", "model", "--design", "d.json", "--under-factor", "nan"], "--under-factor"),
    ],
)
def test_screen_names_the_option_of_a_non_finite_number(argv, message, tmp_path, capsys):
    """The engine's messages named its fields (reference_speed_rpm, 'the under-lubrication
    factor'), not the options a user typed; refused before the zip is read."""
    (tmp_path / "d.json").write_text("{}")
    lot = tmp_path / "lot.zip"
    lot.write_bytes(b"")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        code = main(["screen", str(lot), *argv, "--quiet"])
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    assert code == 2 and message in err, err
