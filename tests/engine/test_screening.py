"""Screening: criterion, R, verdicts, ROC (engine/screening/; docs/MODEL.md section 6)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from app.simulation import FAST_PARAMS, NOMINAL, lot_measurements
from engine.design import BearingDesign
from engine.screening import (
    Criterion,
    CriterionError,
    Measurement,
    box_stats,
    criterion_from_model,
    criterion_from_references,
    manual_criterion,
    roc_curve,
    screen,
    speed_key,
)

MODEL_GRID = np.round(np.arange(0.6, 1.8 + 1e-9, 0.1), 10)  # coarse: keeps the model tests short


@pytest.fixture(scope="module")
def lot():
    """4 + 4 references and 16 bearings to screen, 6 speeds, 3 repeats (one shared batch)."""
    return lot_measurements(4, 4, 10, 6, repeats=3, seed=1)


def test_criterion_from_references_finds_the_two_peaks(lot) -> None:
    ms, _ = lot
    c = criterion_from_references(ms)
    assert (c.reference_speed_rpm, c.fault_speed_rpm, c.source) == (3815.0, 3960.0, "references")
    assert c.reference_peak_rpm == pytest.approx(3815, abs=30)
    assert c.fault_peak_rpm == pytest.approx(3960, abs=30)
    assert c.details["nominal_references"] == 4 and c.details["under_lubricated_references"] == 4


def test_verdicts_match_the_truth(lot) -> None:
    ms, truth = lot
    result = screen(ms, criterion_from_references(ms))
    assert len(result.bearings) == len(truth)
    for b in result.bearings:
        expected = "pass" if truth[b.serial] == NOMINAL else "fail"
        assert b.verdict == expected, (b.serial, b.ratio, b.ratio_uncertainty)
        assert (b.ratio > 1) == (truth[b.serial] == NOMINAL)
    s = result.summary
    n_nominal = sum(t == NOMINAL for t in truth.values())
    assert s["counts"] == {
        "pass": n_nominal,
        "fail": len(truth) - n_nominal,
        "marginal": 0,
        "incomplete": 0,
    }
    assert s["pass_rate"] == pytest.approx(n_nominal / len(truth))
    assert s["by_role"]["unknown"]["counts"]["pass"] == 10
    assert s["reference_agreement"] == 1.0


def test_roc_on_separated_references(lot) -> None:
    ms, _ = lot
    result = screen(ms, criterion_from_references(ms))
    roc = result.roc
    assert roc is not None and roc.n_nominal == 4 and roc.n_under_lubricated == 4
    assert roc.auc == pytest.approx(1.0) and roc.best_j == pytest.approx(1.0)
    refs = [b for b in result.bearings if b.role == "reference"]
    worst_nominal = min(b.ratio for b in refs if b.grease_fraction == 1.0)
    best_under = max(b.ratio for b in refs if b.grease_fraction < 1.0)
    assert best_under < roc.best_threshold < worst_nominal
    assert (roc.fpr[0], roc.tpr[0], roc.fpr[-1], roc.tpr[-1]) == (0.0, 0.0, 1.0, 1.0)
    assert result.summary["roc"]["default_threshold"] == 1.0


def test_roc_with_overlap_and_youden() -> None:
    roc = roc_curve([0.9, 1.2, 1.4, 1.6], [0.5, 0.7, 1.1])
    # Best split between 0.7 and 0.9 (J = 2/3 - 0) or between 1.1 and 1.2 (J = 1 - 1/4).
    assert roc.best_j == pytest.approx(0.75)
    assert 1.1 < roc.best_threshold < 1.2
    assert 0.5 < roc.auc < 1.0
    assert roc.default_tpr == pytest.approx(2 / 3) and roc.default_fpr == pytest.approx(1 / 4)


def test_json_is_exactly_the_cli_shape_and_json_safe(lot) -> None:
    ms, _ = lot
    extra = Measurement("LONE", "unknown", None, 3815.0, 1, 0.01)  # incomplete: NaN-free nulls
    js = screen([*ms, extra], criterion_from_references(ms)).to_json()
    text = json.dumps(js, allow_nan=False)
    assert set(js) == {"criterion", "bearings", "summary"}
    assert {"reference_speed_rpm", "fault_speed_rpm", "threshold", "source"} <= set(js["criterion"])
    b = js["bearings"][0]
    assert {
        "serial",
        "role",
        "grease_fraction",
        "ratio",
        "verdict",
        "ratio_uncertainty",
        "rms_by_speed_rpm",
    } <= set(b)
    assert set(b["rms_by_speed_rpm"]) == {"3480", "3650", "3815", "3960", "4100", "4300"}
    lone = js["bearings"][-1]
    assert (lone["verdict"], lone["ratio"], lone["ratio_uncertainty"]) == ("incomplete", None, None)
    assert "3960" in lone["note"]
    assert js["summary"]["counts"]["incomplete"] == 1
    # The pass rate leaves incomplete bearings out.
    c = js["summary"]["counts"]
    assert js["summary"]["pass_rate"] == pytest.approx(
        c["pass"] / (js["summary"]["n_bearings"] - 1)
    )
    assert "NaN" not in text


def test_another_rules_verdicts_are_counted_again_and_only_they_carry_an_error_probability(
    lot,
) -> None:
    ms, _ = lot
    result = screen(ms, criterion_from_references(ms))
    # The fixed plan's verdicts: no error_probability, in the JSON or as a CSV column.
    assert all("error_probability" not in b for b in result.to_json()["bearings"])
    assert "error_probability" not in result.to_csv().splitlines()[0]
    # Every bearing to screen called "fail" by another rule, with its error probability.
    called = [
        replace(b, verdict="fail", error_probability=0.01) if b.role == "unknown" else b
        for b in result.bearings
    ]
    again = result.with_bearings(called)
    n_unknown = sum(1 for b in called if b.role == "unknown")
    assert again.summary["by_role"]["unknown"]["counts"]["fail"] == n_unknown
    assert again.summary["by_role"]["reference"] == result.summary["by_role"]["reference"]
    assert again.summary["counts"]["fail"] == sum(1 for b in called if b.verdict == "fail")
    assert again.summary["ratio_counts"] == result.summary["ratio_counts"]  # R's own, as they were
    assert [b.get("error_probability") for b in again.to_json()["bearings"]] == [
        0.01 if b.role == "unknown" else None for b in called
    ]
    assert "error_probability" in again.to_csv().splitlines()[0].split(",")
    with pytest.raises(ValueError, match="same order"):
        result.with_bearings(called[::-1])


def _bearing(
    serial: str, ref: list[float], fault: list[float], role: str = "unknown"
) -> list[Measurement]:
    gf = 1.0 if role == "reference" else None
    out = [Measurement(serial, role, gf, 3815.0, i + 1, v) for i, v in enumerate(ref)]
    return out + [Measurement(serial, role, gf, 3960.0, i + 1, v) for i, v in enumerate(fault)]


def test_marginal_incomplete_and_single_repeat() -> None:
    crit = manual_criterion(3815, 3960)
    ms = (
        _bearing("NEAR", [1.00, 1.10, 0.92], [1.0, 0.95, 1.04])  # R ~ 1.0, wide scatter: marginal
        + _bearing("CLEAR", [2.00, 2.02, 1.98], [1.0, 1.01, 0.99])  # R = 2, tight: pass
        + _bearing("LOW", [0.50, 0.51, 0.49], [1.0, 1.01, 0.99])  # R = 0.5: fail
        + _bearing("ONE", [1.01], [1.0])  # R just above 1, no scatter: never marginal
        + [Measurement("HALF", "unknown", None, 3815.0, 1, 1.0)]  # no s_fault: incomplete
    )
    r = {b.serial: b for b in screen(ms, crit).bearings}
    near = r["NEAR"]
    assert near.verdict == "marginal" and near.verdict_basis.startswith("ratio:")
    # Paired repeats (docs/MODEL.md section 7): ln R per repeat, variance moderated toward the
    # other bearings' pooled one (CLEAR and LOW: 2 + 2 degrees of freedom), Student-t.
    logs = {
        name: np.log(np.array(ref) / np.array(fault))
        for name, ref, fault in (
            ("NEAR", [1.00, 1.10, 0.92], [1.0, 0.95, 1.04]),
            ("CLEAR", [2.00, 2.02, 1.98], [1.0, 1.01, 0.99]),
            ("LOW", [0.50, 0.51, 0.49], [1.0, 1.01, 0.99]),
        )
    }
    ss = {k: float(np.sum((v - v.mean()) ** 2)) for k, v in logs.items()}
    var = (ss["CLEAR"] + ss["LOW"] + ss["NEAR"]) / (2 + 2 + 2)
    assert near.ratio_uncertainty == pytest.approx(near.ratio * math.sqrt(var / 3))
    lo, hi = near.ratio_interval
    t = stats.t.ppf(0.975, 6)
    assert (lo, hi) == pytest.approx(
        (
            near.ratio * math.exp(-t * math.sqrt(var / 3)),
            near.ratio * math.exp(t * math.sqrt(var / 3)),
        )
    )
    assert r["CLEAR"].verdict == "pass" and r["CLEAR"].ratio == pytest.approx(2.0)
    assert r["LOW"].verdict == "fail"
    # One pair: the lot's pooled variance gives it an interval (R = 1.01 straddles 1).
    assert r["ONE"].verdict == "marginal" and r["ONE"].ratio_uncertainty is not None
    assert r["HALF"].verdict == "incomplete" and "3960" in r["HALF"].note
    # A higher threshold turns CLEAR into a fail; a low coverage leaves NEAR decided.
    assert screen(ms, manual_criterion(3815, 3960, 2.5)).bearings[1].verdict == "fail"
    at_093 = manual_criterion(3815, 3960, 0.93)
    assert screen(ms, at_093).bearings[0].verdict == "marginal"
    assert screen(ms, at_093, coverage=0.5).bearings[0].verdict == "pass"
    # A lot of single repeats has no scatter at all: never marginal.
    single = _bearing("A", [1.01], [1.0]) + _bearing("B", [0.99], [1.0])
    assert [b.verdict for b in screen(single, crit).bearings] == ["pass", "fail"]


def test_box_stats() -> None:
    s = box_stats([1.0, 2.0, 3.0, 4.0, 100.0])
    assert (s.median, s.q1, s.q3, s.n) == (3.0, 2.0, 4.0, 5)
    assert (s.whisker_low, s.whisker_high, s.outliers) == (1.0, 4.0, (100.0,))
    assert box_stats([7.0]).whisker_high == 7.0


def test_speed_keys() -> None:
    assert speed_key(3815.0) == "3815"
    assert speed_key(3815.5) == "3815.5"
    assert speed_key(np.float64(4100)) == "4100"


def test_refusals() -> None:
    ms = _bearing("A", [1.0], [1.0], role="reference")
    with pytest.raises(CriterionError, match="under-lubricated reference bearings"):
        criterion_from_references(ms)
    with pytest.raises(CriterionError, match="nominal reference bearings"):
        criterion_from_references([Measurement("F", "reference", 0.5, 3815.0, 1, 1.0)])
    with pytest.raises(ValueError, match="must differ"):
        Criterion(3815.0, 3815.0)
    with pytest.raises(ValueError, match="source"):
        Criterion(3815.0, 3960.0, source="guess")
    with pytest.raises(ValueError, match="one bearing has one role"):
        screen(
            [*ms, Measurement("A", "unknown", None, 3815.0, 2, 1.0)], manual_criterion(3815, 3960)
        )
    with pytest.raises(ValueError, match="grease_fraction"):
        Measurement("B", "reference", None, 3815.0, 1, 1.0)


def test_same_peak_speed_is_refused() -> None:
    ms = [
        Measurement(s, "reference", gf, v, 1, r)
        for s, gf in (("N", 1.0), ("F", 0.5))
        for v, r in ((3700.0, 1.0), (3815.0, 2.0), (3960.0, 1.5))
    ]
    with pytest.raises(CriterionError, match="both peak at 3815"):
        criterion_from_references(ms)


def test_criterion_from_model_with_references(lot) -> None:
    ms, truth = lot
    fractions: list[float] = []
    c = criterion_from_model(
        ms, BearingDesign(), FAST_PARAMS, factors=MODEL_GRID, progress=fractions.append
    )
    assert (c.reference_speed_rpm, c.fault_speed_rpm, c.source) == (3815.0, 3960.0, "model")
    assert c.details["calibrated_on"] == "nominal reference bearings"
    assert c.details["calibration_factor"] == pytest.approx(1.0, abs=0.05)
    assert c.details["model_fault_peak_rpm"] == pytest.approx(3960, abs=25)
    assert fractions[-1] == 1.0 and all(
        b >= a for a, b in zip(fractions, fractions[1:], strict=False)
    )
    verdicts = {b.serial: b.verdict for b in screen(ms, c).bearings}
    assert all((v == "pass") == (truth[s] == NOMINAL) for s, v in verdicts.items())


def test_criterion_from_model_without_references_calibrates_on_all(lot) -> None:
    ms, _ = lot
    unknown = [m for m in ms if m.role == "unknown"]
    c = criterion_from_model(unknown, BearingDesign(), FAST_PARAMS, factors=MODEL_GRID)
    assert c.details["calibrated_on"].startswith("all bearings")
    assert (c.reference_speed_rpm, c.fault_speed_rpm) == (3815.0, 3960.0)


def test_incomplete_note_says_no_usable_recording() -> None:
    # The CLI drops unreadable recordings before screening: the bearing may have been measured
    # at that speed, so the note must not claim it was not.
    ms = [Measurement("HALF", "unknown", None, 3815.0, 1, 1.0)]
    (b,) = screen(ms, manual_criterion(3815, 3960)).bearings
    assert b.verdict == "incomplete" and b.note == "no usable recording at 3960 rpm"
