"""docs/VALIDITY.md's study section and its figures (docs/validity/*.svg), from bench_verdicts.py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from benchmarks._verdicts_lots import N_NOMINAL_REFS, N_UNDER_REFS, N_UNKNOWN, UNDER_SHARE
from benchmarks._verdicts_svg import bar_chart, xy_chart
from benchmarks.perfdoc import replace_section

SECTION = "bench_verdicts"
COLUMNS = (
    ("lots", "lots", "{:d}"),
    ("errors_per_24", "errors / 24", "{:.2f}"),
    ("marginal_per_24", "marginal / 24", "{:.2f}"),
    ("accuracy", "accuracy", "{:.3f}"),
    ("confidently_wrong", "confidently wrong", "{:.3f}"),
    ("auc", "AUC", "{:.3f}"),
    ("far_marginal", "far marginal", "{:.3f}"),
    ("worst_lot_errors", "worst lot", "{:d}"),
    ("lots_with_at_most_1_error", "lots <= 1 error", "{:.2f}"),
    ("threshold_errors_per_24", "of them threshold / 24", "{:.2f}"),
    ("best_threshold_errors_per_24", "at the best threshold / 24", "{:.2f}"),
    ("threshold_mean", "factor threshold", "{:.3f}"),
)
TARGETS = "curve fit <= 1 error and <= 1 marginal in 24; R alone about 2 errors in 24"


def _cell(fmt: str, value: object) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return fmt.format(value)


def _recipe(c) -> str:
    return (
        f"scatter {c.nominal_scatter:.0%}, {c.stiff_nominal} stiff, under {c.under_factor:g} x "
        f"(sd {c.under_scatter:.0%}), jitter sd {c.jitter_rpm:g} rpm, gain sd {c.gain_scatter:.0%}, "
        f"noise {c.noise:.0%}, {c.repeats} repeats, speeds {c.speeds_label}"
    )


def results_table(results: list[dict]) -> str:
    """One row per condition and rule, R alone and the curve fit side by side."""
    head = "| condition | rule | " + " | ".join(label for _, label, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for res in results:
        if "R alone" not in res["rows"]:
            lines.append(
                f"| {res['condition'].name} | R alone | no criterion: both peaks are nearest one "
                "set point, so the references give no s_ref != s_fault |"
                + " |"
                * (len(COLUMNS) - 1)
            )
        for rule, row in res["rows"].items():
            cells = " | ".join(_cell(fmt, row[key]) for key, _, fmt in COLUMNS)
            lines.append(f"| {res['condition'].name} | {rule} | {cells} |")
    return "\n".join(lines)


def hard_lot_lines(results: list[dict]) -> list[str]:
    """The hard lot's figures against the study's targets, in words."""
    out = []
    for res in results[:2]:
        rows = res["rows"]
        words = [f"**{res['condition'].name}**:"]
        for rule, row in rows.items():
            lo, hi = row["threshold_range"] or (float("nan"), float("nan"))
            words.append(
                f"{rule} {row['errors_per_24']:.2f} errors and {row['marginal_per_24']:.2f} marginal "
                f"per 24 (worst lot {row['worst_lot_errors']} errors; AUC {row['auc']:.3f}; "
                f"{row['threshold_errors_per_24']:.2f} of the errors are the factor threshold's "
                f"place, {row['threshold_mean']:.3f} on average ({lo:.3f}-{hi:.3f}); at the best "
                f"threshold in hindsight {row['best_threshold_errors_per_24']:.2f});"
            )
        fit = rows.get("curve fit")
        if fit is not None:
            met = fit["errors_per_24"] <= 1 and fit["marginal_per_24"] <= 1
            words.append(f"target ({TARGETS}) {'met' if met else 'NOT met'} by the curve fit.")
        out.append("- " + " ".join(words))
    return out


def _figures(fig_dir: Path, results: list[dict], truth) -> list[str]:
    """Write the SVGs; their Markdown."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    names = [r["condition"].name for r in results]
    rules = sorted({rule for r in results for rule in r["rows"]}, key=lambda x: x != "R alone")
    md = []
    for key, title, fname in (
        ("errors_per_24", "Wrong verdicts per 24 bearings", "errors.svg"),
        ("marginal_per_24", "Marginal verdicts per 24 bearings", "marginal.svg"),
    ):
        series = {
            rule: [r["rows"].get(rule, {}).get(key, math.nan) for r in results] for rule in rules
        }
        (fig_dir / fname).write_text(bar_chart(names, series, title=title, ylabel="per 24"))
        md.append(f"![{title}](validity/{fname})")
    pts = results[0]["points"]
    truth_f = np.concatenate([p["truth"] for p in pts])
    under = np.concatenate([p["under"] for p in pts])
    thr = float(np.mean([p["threshold"] for p in pts]))
    for label, key, fname in (
        ("R", "ratio", "hard_lot_ratio.svg"),
        ("fitted factor", "factor", "hard_lot_fit.svg"),
    ):
        if pts[0][key] is None:
            continue
        y = np.concatenate([p[key] for p in pts])
        series = {
            "nominal": (truth_f[~under], y[~under], "markers"),
            "under-lubricated": (truth_f[under], y[under], "markers"),
        }
        lines = [(1.0, "R threshold 1")] if key == "ratio" else [(thr, f"threshold {thr:.3f}")]
        (fig_dir / fname).write_text(
            xy_chart(series, title=f"Hard lot: {label} against the true factor", xlabel="true k/k_b",
                     ylabel=label, hlines=lines, vlines=[(thr, "factor threshold")])
        )  # fmt: skip
        md.append(f"![Hard lot: {label} against the true factor](validity/{fname})")
    speeds = truth.speeds_rpm
    curves = {f"k/k_b {f:g}": (speeds, truth.rms(np.full(speeds.size, f), speeds), "line")
              for f in (1.0, 1.2, 1.3, 1.45, 1.6)}  # fmt: skip
    (fig_dir / "family.svg").write_text(
        xy_chart(
            curves,
            title="The truth's family of curves (model)",
            xlabel="speed [rpm]",
            ylabel="rms [m/s^2]",
        )
    )
    md.append("![The family of curves](validity/family.svg)")
    return md


def write_doc(doc: Path, fig_dir: Path, results: list[dict], meta: dict) -> None:
    """Replace the study's section of docs/VALIDITY.md and write its figures."""
    factors, speeds = meta["truth_grid"]
    p = meta["params"]
    figs = _figures(fig_dir, results, meta["truth"])
    body = [
        "## The study (written by `benchmarks/bench_verdicts.py`)",
        "",
        "Reproduce: `.venv/bin/python benchmarks/bench_verdicts.py` "
        f"(seed {meta['seed']}, {meta['lots']} lots per condition; `--quick` for a short check).",
        "",
        f"Run: {meta['total_s']:.0f} s in all on {meta['machine']} (load at the end "
        f"{meta['load'][0]:.2f}); the truth's sweep {meta['truth_s']:.0f} s (0: from the cache), "
        f"the code under test's families {meta['family_s']:.0f} s. Model: fs_sim {p.fs_sim:g} Hz, "
        f"settle {p.settle:g} s, record {p.record:g} s.",
        "",
        "**The cheap model path.** The truth's family of rms-speed curves is computed once per "
        f"design by ONE batched sweep (`engine.sweep.sweep`) of {factors.size} stiffness factors "
        f"({factors[0]:g}-{factors[-1]:g}) x {speeds.size} speeds ({speeds[0]:g}-{speeds[-1]:g} "
        f"rpm); each bearing is drawn from it by interpolation (bicubic spline of ln rms in factor "
        "and speed) at its true factor and at its set points plus the rig's jitter, times its "
        "sensor gain and each mounting's gain, times each recording's own scatter. No RK4 per "
        "bearing. The code under test gets its own family from `engine.screening.family_from_model` "
        "at the lot's set points (one sweep per set of speeds).",
        "",
        f"**Each lot**: {N_NOMINAL_REFS} nominal and {N_UNDER_REFS} under-lubricated references "
        f"(the criterion and the factor threshold come from them), {N_UNKNOWN} bearings to screen, "
        f"{UNDER_SHARE:.0%} of them under-lubricated; the figures count the {N_UNKNOWN} only. "
        'A spread given as "+-x" (e.g. under-lubricated 1.45 x +-10 %) is read as 2 standard '
        "deviations; the second row reads it as 1 sd.",
        "",
        "### The hard lot",
        "",
        *hard_lot_lines(results),
        "",
        "### Every condition",
        "",
        "Recipes (one knob changed from the hard lot each):",
        "",
        *[f"- {r['condition'].name}: {_recipe(r['condition'])}" for r in results],
        "",
        results_table(results),
        "",
        "### Figures",
        "",
        *figs,
    ]
    if not meta["fit_available"]:
        body.insert(2, "**The curve fit was not yet in engine.screening: R alone only.**\n")
    replace_section(SECTION, "\n".join(body), doc=doc)
