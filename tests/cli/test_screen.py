"""`bearing-screen screen LOT.zip` on simulated lots (app/cli/screen.py, app/lots/offline.py)."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.lots.offline import read_lot
from app.simulation import FAST_PARAMS, FORMATS, NOMINAL, lot_measurements, write_test_lot

ROOT = Path(__file__).resolve().parents[2]
FAST_PARAMS_JSON = {
    "fs_sim_hz": FAST_PARAMS.fs_sim,
    "settle_s": FAST_PARAMS.settle,
    "record_s": FAST_PARAMS.record,
}


@pytest.fixture(scope="session")
def lot(tmp_path_factory):
    """4 + 4 references and 16 bearings to screen, 6 speeds x 2 repeats, in every file format."""
    return write_test_lot(
        tmp_path_factory.mktemp("lot") / "lot.zip", 4, 4, 10, 6, repeats=2, seed=3
    )


@pytest.fixture(scope="session")
def lot_without_references(tmp_path_factory):
    return write_test_lot(
        tmp_path_factory.mktemp("lot") / "norefs.zip", 0, 0, 12, 6, repeats=2, seed=4
    )


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main(["screen", *argv, "--quiet"])
    out, err = capsys.readouterr()
    return code, out, err


def check_verdicts(js: dict, truth: dict[str, str]) -> None:
    verdicts = {b["serial"]: b["verdict"] for b in js["bearings"]}
    assert set(verdicts) == set(truth)
    wrong = {s: v for s, v in verdicts.items() if v != ("pass" if truth[s] == NOMINAL else "fail")}
    assert not wrong, wrong


def test_every_format_is_read_and_verdicts_match_the_truth(lot, tmp_path, capsys) -> None:
    assert set(lot.formats) == set(FORMATS) and min(lot.formats.values()) > 0
    out_json = tmp_path / "r.json"
    code, out, _ = run([str(lot.path), "--json", str(out_json)], capsys)
    assert code == 0
    js = json.loads(out_json.read_text())
    assert set(js) == {"criterion", "bearings", "summary"}
    check_verdicts(js, lot.truth)
    assert js["criterion"]["source"] == "references"  # no option: the lot has both kinds
    assert (js["criterion"]["reference_speed_rpm"], js["criterion"]["fault_speed_rpm"]) == (
        3815,
        3960,
    )
    assert js["summary"]["problems"] == []
    # Each bearing's stiffness factor (the references' curves: no --design) rules, R
    # and its verdict beside it; the table says so.
    for b in js["bearings"]:
        lo, hi = b["stiffness_factor_interval"]
        assert lo <= b["stiffness_factor"] <= hi and b["verdict"] == b["stiffness_verdict"]
        assert b["verdict_basis"].startswith("stiffness_factor:") and b["ratio_verdict"]
    assert js["summary"]["stiffness"]["family"]["source"] == "references"
    assert "k/k_b [95 % interval]" in out and "R says" in out and "(by k)" in out
    assert "stiffness factor: fitted to the references' curves" in out
    # Every recording was used: 6 speeds x 2 repeats per bearing.
    assert all(sum(b["repeats_by_speed_rpm"].values()) == 12 for b in js["bearings"])
    assert f"recordings used: {lot.n_recordings} of {lot.n_recordings}" in out
    for serial in lot.truth:
        assert serial in out
    assert "from the lot's reference bearings" in out and "pass rate" in out


def test_criterion_references_with_csv_and_report(lot, tmp_path, capsys) -> None:
    csv_out, report = tmp_path / "r.csv", tmp_path / "r.html"
    code, _, _ = run(
        [
            str(lot.path),
            "--criterion",
            "references",
            "--csv",
            str(csv_out),
            "--report",
            str(report),
        ],
        capsys,
    )
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(csv_out.read_text())))
    assert {r["serial"]: r["verdict"] for r in rows} == {
        s: "pass" if t == NOMINAL else "fail" for s, t in lot.truth.items()
    }
    assert "rms_m_s2_at_3815_rpm" in rows[0]
    html = report.read_text()
    assert "Plotly" in html and "<script src=" not in html  # plotly.js inlined: opens offline
    assert "RN001" in html and "s_ref 3815 rpm" in html


def test_manual_speeds_and_threshold(lot, tmp_path, capsys) -> None:
    out_json = tmp_path / "m.json"
    code, _, _ = run(
        [
            str(lot.path),
            "--reference-speed",
            "3815",
            "--fault-speed",
            "3960",
            "--json",
            str(out_json),
        ],
        capsys,
    )
    assert code == 0
    js = json.loads(out_json.read_text())
    assert js["criterion"]["source"] == "manual"
    check_verdicts(js, lot.truth)
    # Nominal bearings have R of about 4-5: a threshold of 10 fails every bearing.
    code, _, _ = run(
        [str(lot.path), "--reference-speed", "3815", "--fault-speed", "3960", "--threshold", "10",
         "--json", str(out_json)],
        capsys,
    )  # fmt: skip
    # R's own verdict fails every bearing; the stiffness factor's, which rules, has its own
    # threshold (docs/MODEL.md section 7).
    bearings = json.loads(out_json.read_text())["bearings"]
    assert {b["ratio_verdict"] for b in bearings} == {"fail"}
    check_verdicts({"bearings": bearings}, lot.truth)
    assert all("R says fail" in b["verdict_basis"] for b in bearings if b["verdict"] == "pass")


def test_criterion_from_the_model_without_references(
    lot_without_references, tmp_path, capsys
) -> None:
    design, params, out_json = (
        tmp_path / "design.json",
        tmp_path / "params.json",
        tmp_path / "o.json",
    )
    design.write_text("{}")  # Table 1
    params.write_text(json.dumps(FAST_PARAMS_JSON))
    code, out, err = run(
        [str(lot_without_references.path), "--criterion", "model", "--design", str(design),
         "--params", str(params), "--workers", "1", "--json", str(out_json)],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    js = json.loads(out_json.read_text())
    assert js["criterion"]["source"] == "model"
    assert js["criterion"]["details"]["calibrated_on"].startswith("all bearings")
    assert (js["criterion"]["reference_speed_rpm"], js["criterion"]["fault_speed_rpm"]) == (
        3815,
        3960,
    )
    check_verdicts(js, lot_without_references.truth)
    assert "from the model" in out and "calibrated on all bearings" in out


def test_no_criterion_and_no_references_says_what_is_missing(
    lot_without_references, capsys
) -> None:
    code, _, err = run([str(lot_without_references.path)], capsys)
    assert code == 2
    assert "nominal reference bearings" in err and "under-lubricated reference bearings" in err
    assert "--reference-speed" in err and "--criterion model" in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--reference-speed", "3815"], "both --reference-speed and --fault-speed"),
        (["--criterion", "model"], "needs --design"),
        (["--reference-speed", "3815", "--fault-speed", "3815"], "must differ"),
        (["--reference-speed", "1", "--fault-speed", "2", "--criterion", "references"], "not both"),
        (["--threshold", "0"], "--threshold must be > 0"),
        (["--params", "p.json"], "--params needs --design"),
    ],
)
def test_usage_refusals(lot, capsys, argv, message) -> None:
    code, _, err = run([str(lot.path), *argv], capsys)
    assert code == 2 and message in err, err


def test_unreadable_lot_files(tmp_path, capsys) -> None:
    code, _, err = run([str(tmp_path / "missing.zip")], capsys)
    assert code == 2 and "no such file" in err
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip at all")
    code, _, err = run([str(junk)], capsys)
    assert code == 2 and "zip" in err


def _damaged_copy(lot, path: Path) -> tuple[Path, dict[str, int]]:
    """The lot plus broken lines: a missing file, a corrupt WAV, text in a CSV, a bad speed;
    and bearing U0001 loses its recordings at 3960 rpm (incomplete). Returns line numbers."""
    with zipfile.ZipFile(lot.path) as src:
        manifest = src.read("manifest.csv").decode().splitlines()
        members = {n: src.read(n) for n in src.namelist() if n != "manifest.csv"}
    header, rows = manifest[0], manifest[1:]
    rows = [r for r in rows if not (r.startswith("U0001,3960,"))]
    rn4_file = next(r for r in rows if r.startswith("RN004,")).split(",")[2]
    extra = {
        "missing": "RN001,3815,recordings/nowhere.csv,10000,m/s^2,3,reference,1",
        "corrupt": "RN002,3815,recordings/broken.wav,10000,m/s^2,3,reference,1",
        "text": "RN003,3815,recordings/text.csv,10000,m/s^2,3,reference,1",
        "speed": f"RN004,fast,{rn4_file},10000,m/s^2,4,reference,1",
    }
    lines = {k: len(rows) + 2 + i for i, k in enumerate(extra)}  # header is line 1
    members["recordings/broken.wav"] = b"RIFF\x00\x00\x00\x00WAVEjunk"
    members["recordings/text.csv"] = b"acceleration\n0.1\nhello\n0.3\n" + b"0.2\n" * 100
    with zipfile.ZipFile(path, "w") as dst:
        dst.writestr("manifest.csv", "\n".join([header, *rows, *extra.values()]) + "\n")
        for name, data in members.items():
            dst.writestr(name, data)
    return path, lines


def test_bad_recordings_are_listed_and_the_rest_goes_on(lot, tmp_path, capsys) -> None:
    damaged, lines = _damaged_copy(lot, tmp_path / "damaged.zip")
    out_json = tmp_path / "d.json"
    code, out, _ = run([str(damaged), "--json", str(out_json)], capsys)
    assert code == 0
    js = json.loads(out_json.read_text())
    problems = js["summary"]["problems"]
    by_line = {p["row"]: p for p in problems}
    assert len(by_line) == len(problems) == 4
    for key in ("missing", "corrupt", "text", "speed"):
        assert lines[key] in by_line, (key, problems)
        assert str(lines[key]) in out  # listed for people too, with the manifest line
    assert by_line[lines["missing"]]["file"] == "recordings/nowhere.csv"
    assert by_line[lines["speed"]]["column"] == "speed_rpm"
    assert "problem(s) in the lot" in out
    verdicts = {b["serial"]: b for b in js["bearings"]}
    # U0001 lost its recording at s_fault: R has no verdict, but its curve at the other
    # speeds still gives a stiffness factor, and the factor rules (docs/MODEL.md section 7).
    u1 = verdicts["U0001"]
    assert u1["ratio_verdict"] == "incomplete" and "3960" in u1["note"] and u1["ratio"] is None
    assert (
        u1["verdict_basis"].startswith("stiffness_factor:")
        and "R has no verdict" in (u1["verdict_basis"])
    )
    check_verdicts(js, lot.truth)
    assert js["summary"]["counts"]["incomplete"] == 0
    assert js["summary"]["ratio_counts"]["incomplete"] == 1


def test_the_console_command_is_registered(lot, tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "app.cli", "screen", str(lot.path), "--quiet"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "pass rate" in proc.stdout


def test_every_format_and_unit_gives_the_rms_of_the_samples_written(lot) -> None:
    """The zip path (6 formats, some files in g) gives the in-memory rms of the same lot."""
    reading = read_lot(lot.path)
    assert not reading.problems and len(reading.measurements) == lot.n_recordings
    direct, truth = lot_measurements(4, 4, 10, 6, lot.speeds_rpm, lot.repeats, seed=3)
    assert truth == lot.truth
    expected = {(m.serial, m.speed_rpm, m.repeat): m.rms_m_s2 for m in direct}
    for m in reading.measurements:
        # float32 samples, CSV with 7 significant digits, g -> m/s^2 and back
        assert m.rms_m_s2 == pytest.approx(expected[(m.serial, m.speed_rpm, m.repeat)], rel=1e-5)


# --- small hand-made lots (sines of chosen rms) ----------------------------------------------
def _sine_csv(rms: float, fs: float = 10_000.0, n: int = 4000) -> bytes:
    t = np.arange(n) / fs
    x = rms * np.sqrt(2) * np.sin(2 * np.pi * 125.0 * t)  # whole periods: rms exact
    return ("\n".join(repr(float(v)) for v in x) + "\n").encode()


def _small_lot(path: Path, manifest: str, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("manifest.csv", manifest)
        for name, data in files.items():
            zf.writestr(name, data)
    return path


MANUAL = ["--reference-speed", "3815", "--fault-speed", "3960"]


def test_the_same_recording_twice_counts_once(tmp_path, capsys) -> None:
    # The service stores the same bytes for a bearing and speed once; offline must agree.
    manifest = (
        "serial,speed_rpm,file,sample_rate_hz\n"
        "A,3815,a.csv,10000\nA,3815,a.csv,10000\nA,3815,b.csv,10000\nA,3960,c.csv,10000\n"
    )
    files = {"a.csv": _sine_csv(2.0), "b.csv": _sine_csv(2.0), "c.csv": _sine_csv(1.0)}
    path = _small_lot(tmp_path / "dup.zip", manifest, files)
    out_json = tmp_path / "r.json"
    code, out, _ = run([str(path), *MANUAL, "--json", str(out_json)], capsys)
    assert code == 0
    js = json.loads(out_json.read_text())
    (b,) = js["bearings"]
    assert b["repeats_by_speed_rpm"] == {"3815": 1, "3960": 1}
    problems = js["summary"]["problems"]
    assert [(p["row"], p["column"]) for p in problems] == [(3, "file"), (4, "file")]
    assert "same bytes as the one on manifest line 2" in problems[0]["message"]
    assert "recordings used: 2 of 4" in out


def test_a_manual_speed_the_lot_was_not_measured_at_is_refused(tmp_path, capsys) -> None:
    manifest = "serial,speed_rpm,file,sample_rate_hz\nA,3815.0,a.csv,10000\nA,3960,b.csv,10000\n"
    path = _small_lot(tmp_path / "l.zip", manifest, {"a.csv": _sine_csv(2), "b.csv": _sine_csv(1)})
    code, _, err = run([str(path), "--reference-speed", "3800", "--fault-speed", "3960"], capsys)
    assert code == 2
    assert "--reference-speed 3800" in err and "measured speeds [rpm]: 3815, 3960" in err
    code, out, _ = run([str(path), "--reference-speed", "3815.0", "--fault-speed", "3960"], capsys)
    assert code == 0 and " pass" in out


def test_unknown_column_is_a_warning_not_an_unused_recording(tmp_path, capsys) -> None:
    manifest = (
        "serial,speed_rpm,file,sample_rate_hz,notes\nA,3815,a.csv,10000,x\nA,3960,b.csv,10000,y\n"
    )
    path = _small_lot(tmp_path / "l.zip", manifest, {"a.csv": _sine_csv(2), "b.csv": _sine_csv(1)})
    out_json = tmp_path / "r.json"
    code, out, _ = run([str(path), *MANUAL, "--json", str(out_json)], capsys)
    assert code == 0
    assert "were not used" not in out and "1 warning(s)" in out and "'notes'" in out
    (p,) = json.loads(out_json.read_text())["summary"]["problems"]
    assert p["warning"] is True and p["column"] == "notes"


def test_a_manifest_with_only_its_header_says_so(tmp_path, capsys) -> None:
    path = _small_lot(tmp_path / "l.zip", "serial,speed_rpm,file\n", {})
    code, _, err = run([str(path), *MANUAL], capsys)
    assert code == 2 and "lists no recordings" in err


def test_an_output_in_a_missing_folder_is_refused_before_the_work(tmp_path, capsys) -> None:
    manifest = "serial,speed_rpm,file,sample_rate_hz\nA,3815,a.csv,10000\nA,3960,b.csv,10000\n"
    path = _small_lot(tmp_path / "l.zip", manifest, {"a.csv": _sine_csv(2), "b.csv": _sine_csv(1)})
    for option in ("--json", "--csv", "--report"):
        missing = tmp_path / "no" / "such" / "out"
        code, out, err = run([str(path), *MANUAL, option, str(missing)], capsys)
        assert code == 2 and out == ""
        assert f"{option} {missing}: the folder {missing.parent} does not exist" in err


def test_a_bearing_with_two_roles_is_named_by_line_and_the_rest_goes_on(tmp_path, capsys) -> None:
    manifest = (
        "serial,speed_rpm,file,sample_rate_hz,role,grease_fraction\n"
        "A,3815,a.csv,10000,reference,1.0\nA,3960,b.csv,10000,unknown,\n"
        "B,3815,a.csv,10000,unknown,1.0\nB,3960,b.csv,10000,,\n"  # grease ignored: no conflict
        "C,3815,a.csv,10000,reference,1.0\nC,3960,b.csv,10000,reference,0.5\n"
    )
    path = _small_lot(tmp_path / "l.zip", manifest, {"a.csv": _sine_csv(2), "b.csv": _sine_csv(1)})
    out_json = tmp_path / "r.json"
    code, _, _ = run([str(path), *MANUAL, "--json", str(out_json)], capsys)
    assert code == 0  # was: exit 2 for the whole lot, naming no manifest line
    js = json.loads(out_json.read_text())
    assert {b["serial"]: (b["role"], b["verdict"]) for b in js["bearings"]} == {
        "A": ("reference", "pass"),
        "B": ("unknown", "pass"),
        "C": ("reference", "pass"),
    }
    problems = js["summary"]["problems"]
    assert [(p["row"], p["column"], p["warning"]) for p in problems] == [
        (3, "role", True),
        (7, "grease_fraction", True),
    ]
    assert "on manifest line 2" in problems[0]["message"]


def test_report_lists_only_unused_recordings_under_not_used(tmp_path, capsys) -> None:
    manifest = (
        "serial,speed_rpm,file,sample_rate_hz,notes\n"
        "A,3815,a.csv,10000,x\nA,3960,b.csv,10000,y\nA,3960,missing.csv,10000,z\n"
    )
    path = _small_lot(tmp_path / "l.zip", manifest, {"a.csv": _sine_csv(2), "b.csv": _sine_csv(1)})
    report = tmp_path / "r.html"
    code, _, _ = run([str(path), *MANUAL, "--report", str(report)], capsys)
    assert code == 0
    html = report.read_text()
    assert "Recordings not used (1)" in html and "missing.csv" in html
    assert "Unknown column" not in html  # a warning: nothing was left out
    assert "<script src=" not in html  # opens offline: plotly.js inlined


def test_reference_peak_at_the_edge_of_the_speeds_is_warned(tmp_path, capsys) -> None:
    manifest = (
        "serial,speed_rpm,file,sample_rate_hz,role,grease_fraction\n"
        "N,3815,a.csv,10000,reference,1\nN,3960,b.csv,10000,reference,1\n"
        "L,3815,b.csv,10000,reference,0.5\nL,3960,a.csv,10000,reference,0.5\n"
    )
    path = _small_lot(tmp_path / "l.zip", manifest, {"a.csv": _sine_csv(2), "b.csv": _sine_csv(1)})
    code, out, _ = run([str(path)], capsys)
    assert code == 0 and "at the edge of its measured speeds" in out


def test_no_criterion_error_also_lists_what_was_left_out(tmp_path, capsys) -> None:
    manifest = "serial,speed_rpm,file,sample_rate_hz\nA,3815,a.csv,10000,x\nA,3960,b.csv,10000\n"
    path = _small_lot(tmp_path / "l.zip", manifest, {"a.csv": _sine_csv(2), "b.csv": _sine_csv(1)})
    code, _, err = run([str(path), *MANUAL], capsys)
    assert code == 2
    assert "manifest line 2" in err and "stray comma" in err  # why 3815 rpm has no recording
    assert "no usable recording at 3815 rpm" in err


def test_a_bearing_with_no_usable_recording_is_listed_incomplete(tmp_path, capsys) -> None:
    # Its only recording has a NaN: refused, and the bearing is still in the table and counts.
    manifest = (
        "serial,speed_rpm,file,sample_rate_hz\nA,3815,a.csv,10000\nA,3960,b.csv,10000\n"
        "B0900,3815,nan.csv,10000\n"
    )
    files = {"a.csv": _sine_csv(2), "b.csv": _sine_csv(1), "nan.csv": b"0.1\nnan\n0.2\n" * 100}
    path = _small_lot(tmp_path / "l.zip", manifest, files)
    out_json = tmp_path / "r.json"
    code, out, _ = run([str(path), *MANUAL, "--json", str(out_json)], capsys)
    assert code == 0
    js = json.loads(out_json.read_text())
    b0900 = next(b for b in js["bearings"] if b["serial"] == "B0900")
    assert (b0900["verdict"], b0900["note"]) == ("incomplete", "no recordings")
    assert js["summary"]["by_role"]["unknown"]["counts"]["incomplete"] == 1
    assert "bearings to screen: 2 (1 pass" in out
