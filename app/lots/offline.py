"""Screen a lot zip with no database: what ``bearing-screen screen LOT.zip`` does.

Reads a lot zip (``manifest.csv`` + recordings, :func:`app.recordings.formats.iter_lot_zip`)
one recording at a time, takes each recording's rms with
:func:`engine.screening.measurement_rms` (as the service does: plain, the rms stored at
ingest; with a criterion from the model in the model's measurement band ``band_hz`` when
its params set one, as the service then takes it from the stored raw files), derives or
takes the criterion (:func:`choose_criterion`) and screens every bearing
(:func:`engine.screening.screen`). Bad recordings (unreadable, wrong format, bad manifest
line) are listed with file, manifest line, column and what is wrong; the rest of the lot
goes on.

The messages name the options of ``bearing-screen screen`` that set each parameter
(``reference_speed_rpm`` is ``--reference-speed``), the command being the caller.
"""

from __future__ import annotations

import multiprocessing
import zipfile
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from app.core.bearing_roles import REFERENCE
from app.recordings.formats import LotEntry, LotError, iter_lot_zip, read_lot_manifest
from engine.design import BearingDesign
from engine.dynamics import ModelParams
from engine.screening import (
    Criterion,
    CriterionError,
    CurveFamily,
    Measurement,
    ScreeningResult,
    criterion_from_model,
    criterion_from_references,
    family_from_model,
    manual_criterion,
    measurement_rms,
    speed_key,
)

__all__ = [
    "LotReading",
    "ScreeningInputError",
    "choose_criterion",
    "count_rows",
    "model_family",
    "read_lot",
    "result_json",
    "write_report",
]


class ScreeningInputError(ValueError):
    """A criterion asked for that this lot cannot use (e.g. a speed it was not measured at)."""


@dataclass(frozen=True)
class LotReading:
    """What was read from a lot zip.

    Attributes
    ----------
    measurements : list of Measurement
        One per recording that could be used.
    problems : list of LotError
        Every manifest line or recording that could not be used (file, row, column, message),
        problems of the whole lot first, then by manifest line.
    n_rows : int
        Valid manifest lines (recordings attempted).
    unmeasured : list of (serial, role, grease_fraction)
        Bearings of the manifest none of whose recordings could be used (screened as
        incomplete, "no recordings").
    """

    measurements: list[Measurement]
    problems: list[LotError]
    n_rows: int
    unmeasured: list[tuple[str, str, float | None]] = field(default_factory=list)

    def unusable_reason(self) -> str | None:
        """Why nothing of the lot can be screened, or None when some recording is usable."""
        if self.measurements:
            return None
        if not self.n_rows and not any(not p.warning for p in self.problems):
            return (
                "manifest.csv lists no recordings (it has only its header); add "
                "one line per recording: serial,speed_rpm,file"
            )
        return "no usable recording in the lot"


# --- Reading the lot ------------------------------------------------------------------------
def count_rows(path: Path) -> tuple[int, int]:
    """(valid manifest lines, manifest problems) of a lot zip, e.g. for a progress bar's total.

    Raises
    ------
    zipfile.BadZipFile, OSError
        Not a zip, or unreadable.
    """
    with zipfile.ZipFile(path) as zf:
        rows, errors = read_lot_manifest(zf)
    return len(rows), len(errors)


def _role_conflict(item: LotEntry, first: tuple[str, float | None, int]) -> LotError:
    """The warning for a line that gives its bearing another role than the bearing's first line."""
    bearing_role, grease_first, line = first
    grease = item.grease_fraction if item.role == REFERENCE else None
    return LotError(
        item.file,
        item.row,
        "role" if bearing_role != item.role else "grease_fraction",
        f"Bearing {item.serial} is role {bearing_role} (grease_fraction {grease_first}) on manifest "
        f"line {line}, but this line says role {item.role} (grease_fraction "
        f"{grease}); one bearing has one role. The recording was used "
        f"with the first line's role; correct the manifest.",
        warning=True,
    )


def _duplicate(item: LotEntry, line: int) -> LotError:
    """The problem of a recording with the same bytes as an earlier one of its bearing and speed."""
    return LotError(
        item.file,
        item.row,
        "file",
        f"The recording has the same bytes as the one on manifest line {line} (bearing "
        f"{item.serial} at {item.speed_rpm:g} rpm); one recording counts once, not as "
        f"another repeat. Remove the duplicate line, or name the repeat's own recording.",
    )


def _measure(
    entry: LotEntry, band_hz: tuple[float, float] | None, out: list[Measurement]
) -> LotError | None:
    """Append the entry's Measurement to ``out``, or return why it cannot be used."""
    if band_hz is not None and band_hz[1] >= 0.5 * entry.sample_rate_hz:
        column = "sample_rate_hz"  # measurement_rms says why: the rate is below the band's
    else:
        column = None
    try:
        value = measurement_rms(entry.samples_m_s2, entry.sample_rate_hz, band_hz)
        out.append(
            Measurement(
                serial=entry.serial,
                role=entry.role,
                grease_fraction=entry.grease_fraction,
                speed_rpm=float(entry.speed_rpm),
                repeat=int(entry.repeat),
                rms_m_s2=value,
                band_hz=band_hz,
            )
        )
    except ValueError as exc:  # the rms, or a Measurement the engine refuses
        return LotError(entry.file, entry.row, column, str(exc))
    return None


def read_lot(
    path: Path,
    *,
    band_hz: tuple[float, float] | None = None,
    progress: Callable[[int], None] | None = None,
) -> LotReading:
    """Every usable recording's rms as a Measurement, and every problem, from a lot zip.

    As the service: a bearing keeps the role of its first manifest line (a line that
    says otherwise is a warning), and the same bytes for the same bearing and speed
    count once.

    Parameters
    ----------
    path : Path
        The lot zip.
    band_hz : (float, float), optional
        Measurement band [Hz] for the rms (the model's band, when it has one).
    progress : callable, optional
        Called with 1 after each manifest line handled (a tqdm ``update``).

    Returns
    -------
    LotReading

    Raises
    ------
    LotZipError
        Not a zip, or no usable manifest.
    """
    try:
        n_rows, n_manifest_errors = count_rows(path)
    except (zipfile.BadZipFile, OSError):
        n_rows, n_manifest_errors = 0, 0  # iter_lot_zip raises with the reason
    measurements: list[Measurement] = []
    problems: list[LotError] = []
    first_line: dict[tuple[str, float, str], int] = {}  # (serial, speed, sha256) -> manifest line
    bearing_roles: dict[str, tuple[str, float | None, int]] = {}  # serial -> (role, grease, line)
    for item in iter_lot_zip(path):
        if isinstance(item, LotError):
            problems.append(item)  # the manifest's own problems come first
            if len(problems) > n_manifest_errors and progress is not None:
                progress(1)
            continue
        grease = item.grease_fraction if item.role == REFERENCE else None  # else ignored
        first = bearing_roles.setdefault(item.serial, (item.role, grease, item.row))
        if first[:2] != (item.role, grease):
            problems.append(_role_conflict(item, first))
            item = replace(item, role=first[0], grease_fraction=first[1])
        line = first_line.setdefault((item.serial, item.speed_rpm, item.sha256), item.row)
        problem = (
            _duplicate(item, line) if line != item.row else _measure(item, band_hz, measurements)
        )
        if problem is not None:
            problems.append(problem)
        if progress is not None:
            progress(1)
    problems.sort(key=lambda p: (p.row is not None, p.row or 0))  # lot-wide first, then by line
    measured = {m.serial for m in measurements}
    unmeasured = [b for b in _manifest_bearings(path, bearing_roles) if b[0] not in measured]
    return LotReading(measurements, problems, n_rows, unmeasured)


def _manifest_bearings(
    path: Path, bearing_roles: dict[str, tuple[str, float | None, int]]
) -> list[tuple[str, str, float | None]]:
    """(serial, role, grease_fraction) of every bearing the manifest names, in the order of
    their first line: the roles read with their recordings, the manifest's for the others
    (whose every recording was refused before it was read)."""
    try:
        with zipfile.ZipFile(path) as zf:
            rows, _ = read_lot_manifest(zf)
    except (zipfile.BadZipFile, OSError):
        rows = []
    out: dict[str, tuple[str, str, float | None]] = {}
    for row in rows:
        bearing_role, grease, _ = bearing_roles.get(row.serial, (row.role, row.grease_fraction, 0))
        grease = grease if bearing_role == REFERENCE else None
        out.setdefault(row.serial, (row.serial, bearing_role, grease))
    return list(out.values())


# --- The criterion --------------------------------------------------------------------------
def _reference_counts(measurements: list[Measurement]) -> tuple[int, int]:
    """(nominal references, under-lubricated references) by distinct serial."""
    nominal = {
        m.serial for m in measurements if m.role == REFERENCE and (m.grease_fraction or 0) >= 1
    }
    under = {
        m.serial
        for m in measurements
        if m.role == REFERENCE and m.grease_fraction is not None and m.grease_fraction < 1
    }
    return len(nominal), len(under)


def _manual(
    measurements: list[Measurement],
    reference_speed_rpm: float,
    fault_speed_rpm: float,
    threshold: float,
) -> Criterion:
    """The criterion by hand, refused when the lot has no recording at one of its speeds."""
    try:
        crit = manual_criterion(reference_speed_rpm, fault_speed_rpm, threshold)
    except ValueError as exc:
        raise ScreeningInputError(str(exc)) from None
    measured = {speed_key(m.speed_rpm) for m in measurements}
    for option, speed in (
        ("--reference-speed", crit.reference_speed_rpm),
        ("--fault-speed", crit.fault_speed_rpm),
    ):
        if speed_key(speed) not in measured:
            listed = ", ".join(speed_key(v) for v in sorted({m.speed_rpm for m in measurements}))
            raise ScreeningInputError(
                f"{option} {speed:g}: the lot has no usable recording at {speed:g} rpm, so "
                f"every bearing would be incomplete. Its measured speeds [rpm]: {listed}"
            )
    return crit


def _default_mode(measurements: list[Measurement]) -> str:
    """``references`` when the lot has nominal and under-lubricated ones; else CriterionError."""
    n_nom, n_under = _reference_counts(measurements)
    if n_nom and n_under:
        return "references"
    missing = []
    if not n_nom:
        missing.append("nominal reference bearings (role reference, grease_fraction 1.0)")
    if not n_under:
        missing.append("under-lubricated reference bearings (role reference, grease_fraction < 1)")
    raise CriterionError(
        "no criterion given, and the lot cannot supply one: it has no "
        + " and no ".join(missing)
        + f" ({n_nom} nominal, {n_under} under-lubricated references). Give "
        "--reference-speed RPM --fault-speed RPM, or --criterion model --design design.json"
    )


def choose_criterion(
    measurements: list[Measurement],
    *,
    reference_speed_rpm: float | None = None,
    fault_speed_rpm: float | None = None,
    mode: str | None = None,
    threshold: float = 1.0,
    under_factor: float = 1.5,
    design: BearingDesign | None = None,
    params: ModelParams | None = None,
    workers: int = 1,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
) -> Criterion:
    """The criterion asked for, in this order of precedence.

    - ``reference_speed_rpm`` and ``fault_speed_rpm``: by hand;
    - ``mode="references"``: from the lot's reference bearings;
    - ``mode="model"`` with ``design`` and ``params``: the paper's three-step method
      (calibrate, x ``under_factor``, sweep), on ``workers`` processes;
    - none of these: references when the lot has nominal and under-lubricated ones.

    Parameters
    ----------
    measurements : list of Measurement
        The lot's (:attr:`LotReading.measurements`).
    reference_speed_rpm, fault_speed_rpm : float, optional
        s_ref and s_fault by hand [rpm].
    mode : {"references", "model"}, optional
    threshold : float
        Pass when R > threshold.
    under_factor : float
        k_b multiplier of an under-lubricated bearing (model only).
    design, params : optional
        The model (:func:`app.designs.model.model_from_json`), for ``mode="model"``.
    workers : int
        Processes for the model (when no ``executor`` is given).
    progress : callable, optional
        Called with the fraction of the model's work done.
    executor : concurrent.futures.Executor, optional
        Runs the model's batches instead of ``workers`` local processes (e.g. a Dask
        cluster's ``app.jobs.cluster.ClusterExecutor``).

    Returns
    -------
    Criterion

    Raises
    ------
    ScreeningInputError
        Speeds by hand that cannot be used with this lot.
    CriterionError
        The lot cannot supply the criterion asked for.
    """
    if reference_speed_rpm is not None and fault_speed_rpm is not None:
        return _manual(measurements, reference_speed_rpm, fault_speed_rpm, threshold)
    mode = mode or _default_mode(measurements)
    if mode == "references":
        return criterion_from_references(measurements, threshold)
    assert design is not None and params is not None
    kwargs: dict[str, Any] = {"threshold": threshold, "under_lubrication_factor": under_factor}
    if executor is not None:
        return criterion_from_model(
            measurements, design, params, progress=progress, executor=executor, **kwargs
        )
    if workers > 1:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            return criterion_from_model(
                measurements, design, params, progress=progress, executor=pool, **kwargs
            )
    return criterion_from_model(measurements, design, params, progress=progress, **kwargs)


def model_family(
    measurements: list[Measurement],
    criterion: Criterion,
    design: BearingDesign,
    params: ModelParams,
    *,
    under_factor: float = 1.5,
    workers: int = 1,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
) -> CurveFamily:
    """The model's curve family for the stiffness factor: one batched sweep of the design at
    the lot's speeds, in the criterion's band (as the service's screening job computes it,
    :func:`app.lots.tasks.lot_family`), on ``executor`` (a Dask cluster) when one is given,
    else on ``workers`` processes."""
    speeds = sorted({m.speed_rpm for m in measurements})
    kwargs: dict[str, Any] = {
        "band_hz": criterion.band_hz,
        "under_lubrication_factor": under_factor,
        "progress": progress,
    }
    if executor is not None:
        return family_from_model(design, params, speeds, executor=executor, **kwargs)
    if workers > 1:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            return family_from_model(design, params, speeds, executor=pool, **kwargs)
    return family_from_model(design, params, speeds, **kwargs)


# --- Output ---------------------------------------------------------------------------------
def _problem_json(p: LotError) -> dict[str, Any]:
    return {
        "file": p.file,
        "row": p.row,
        "column": p.column,
        "message": p.message,
        "warning": p.warning,
    }


def result_json(result: ScreeningResult, problems: list[LotError]) -> dict[str, Any]:
    """``result.to_json()`` with the unusable recordings listed in ``summary.problems``."""
    out: dict[str, Any] = result.to_json()
    out["summary"] = {**out["summary"], "problems": [_problem_json(p) for p in problems]}
    return out


def write_report(
    result: ScreeningResult, path: Path, problems: list[LotError] | None = None
) -> Path:
    """A self-contained HTML report of a screening (plotly.js inlined once; opens offline).

    The shared lot report of :func:`app.reports.html.build_lot_report_html`
    (summary, criterion, the lot figures, the bearings) plus the problems.

    Parameters
    ----------
    result : ScreeningResult
    path : Path
        The HTML file to write.
    problems : list of LotError, optional
        Unusable recordings, listed in the report.

    Returns
    -------
    Path
    """
    # lazy: only a report needs the report builder (plotly, jinja2)
    from app.reports.html import LotReportData, build_lot_report_html

    path = Path(path)
    # The report lists its problems under "Recordings not used": warnings left nothing out.
    js = result_json(result, [p for p in problems or [] if not p.warning])
    # The lot's name is not known here: the report says "Lot screening report".
    data = LotReportData(code="", source_note="screened offline with bearing-screen screen")
    path.write_text(build_lot_report_html(js, data), encoding="utf-8")
    return path
