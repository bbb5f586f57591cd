"""Simulated lots: bearings of known grease measured at several speeds, by the model.

One batched :func:`engine.dynamics.simulate` call computes every distinct
(stiffness, damping, speed) scenario of a lot (``levels`` quantises the
per-bearing scatter, as ``tests/lotgen.py`` does, so a big lot stays a small batch); repeats differ by measurement noise and a small
re-mounting gain, as repeated runs on a rig do. The lot is written as a zip
in the lot format (``manifest.csv`` + recordings, read by
``app.recordings.parsers``), so the demo, the tests and the benchmarks feed
the same code path the QA staff use.

Why it lives in ``app``: ``bearing-screen demo`` needs it, and ``tests/`` is
not installed. ``tests/lotgen.py`` may build on it.

Scatter model (all multiplicative, per bearing unless stated):

- contact stiffness factor: 1 for nominal grease, ``under_factor`` (default
  1.5, MODEL.md section 6) for under-lubricated, times ``1 + N(0,
  stiffness_scatter)``: moves each bearing's resonance a little;
- contact damping factor ``1 + N(0, damping_scatter)``;
- sensor / mounting gain, log-normal ``gain_scatter`` per bearing and
  ``repeat_scatter`` per repeat (cancels in R, widens the boxes);
- white measurement noise of ``noise_rms_m_s2`` added to every recording.
"""

from __future__ import annotations

import csv
import io
import zipfile
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.design import BearingDesign
from engine.dynamics import ModelParams, simulate

__all__ = [
    "SimulatedBearing",
    "SimulatedLot",
    "SimulatedRecording",
    "simulate_lot",
    "write_lot_zip",
    "lot_zip_bytes",
    "encode_recording",
    "FORMATS",
    "MANIFEST_COLUMNS",
]

FORMATS = ("csv", "wav", "npy", "f32", "tdms", "mat")
"""Every recording format of the lot zip (issue 3), as :func:`encode_recording` writes them."""
MANIFEST_COLUMNS = (
    "serial",
    "speed_rpm",
    "file",
    "sample_rate_hz",
    "units",
    "repeat",
    "role",
    "grease_fraction",
)
"""The manifest.csv header of a simulated lot."""


@dataclass(frozen=True)
class SimulatedBearing:
    """One bearing of a simulated lot and its hidden truth."""

    serial: str
    role: str  # "reference" or "unknown"
    grease_fraction: float | None  # known for references only
    under_lubricated: bool  # the truth
    stiffness_factor: float
    damping_factor: float
    gain: float


@dataclass(frozen=True)
class SimulatedRecording:
    """One recording: acceleration [m/s^2] of one bearing at one speed, one repeat."""

    serial: str
    speed_rpm: float
    repeat: int
    sample_rate_hz: float
    samples_m_s2: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class SimulatedLot:
    """A simulated lot: its bearings (with the truth) and recordings."""

    bearings: list[SimulatedBearing]
    recordings: list[SimulatedRecording]
    speeds_rpm: list[float]
    sample_rate_hz: float

    def bearing(self, serial: str) -> SimulatedBearing:
        """The bearing with this serial."""
        return next(b for b in self.bearings if b.serial == serial)


def _bearing_plan(
    rng: np.random.Generator,
    n_nominal_refs: int,
    n_under_refs: int,
    n_unknown: int,
    under_share_unknown: float,
    under_grease_fraction: float,
) -> list[tuple[str, str, float | None, bool]]:
    plan: list[tuple[str, str, float | None, bool]] = []
    for i in range(n_nominal_refs):
        plan.append((f"REF-N{i + 1:02d}", "reference", 1.0, False))
    for i in range(n_under_refs):
        plan.append((f"REF-U{i + 1:02d}", "reference", under_grease_fraction, True))
    n_under = int(round(under_share_unknown * n_unknown))
    truths = np.array([True] * n_under + [False] * (n_unknown - n_under))
    rng.shuffle(truths)
    for i, under in enumerate(truths):
        plan.append((f"B{i + 1:04d}", "unknown", None, bool(under)))
    return plan


def simulate_lot(
    design: BearingDesign,
    params: ModelParams,
    *,
    speeds_rpm: Sequence[float] = (3600, 3700, 3800, 3900, 4000, 4100, 4200),
    n_nominal_refs: int = 6,
    n_under_refs: int = 6,
    n_unknown: int = 24,
    under_share_unknown: float = 0.3,
    n_borderline: int = 0,
    repeats: int = 2,
    under_factor: float = 1.5,
    under_grease_fraction: float = 0.5,
    stiffness_scatter: float = 0.02,
    damping_scatter: float = 0.05,
    levels: int | None = None,
    gain_scatter: float = 0.10,
    repeat_scatter: float = 0.03,
    noise_rms_m_s2: float = 3e-4,
    output_rate_hz: float | None = 25_600.0,
    missing: Iterable[tuple[str, float]] = (),
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
) -> SimulatedLot:
    """Simulate a lot in one batch of ``bearings x speeds`` scenarios.

    Parameters
    ----------
    design, params
        The bearing design and model parameters.
    speeds_rpm
        Speed set points [rpm].
    n_nominal_refs, n_under_refs
        Reference bearings of grease fraction 1.0 and ``under_grease_fraction``.
    n_unknown, under_share_unknown
        Bearings to screen, and the share of them that is under-lubricated.
    n_borderline
        Further bearings to screen with half the grease loss (stiffness factor
        midway between 1 and ``under_factor``): the hard cases, R near 1.
    repeats
        Recordings per bearing and speed.
    levels
        None: every bearing its own stiffness and damping (a batch of bearings x
        speeds). An integer: each group's scatter is quantised to that many
        levels (normal scores evenly spread over +-2 sigma, each with its own
        damping), so the batch is groups x levels x speeds however many bearings
        there are; gain and noise stay per bearing and recording.
    missing
        (serial, speed_rpm) pairs left unmeasured (to make incomplete bearings).
    seed
        Everything random derives from it.
    """
    rng = np.random.default_rng(seed)
    plan = _bearing_plan(
        rng, n_nominal_refs, n_under_refs, n_unknown, under_share_unknown, under_grease_fraction
    )
    bases = [under_factor if under else 1.0 for _, _, _, under in plan]
    for i in range(n_borderline):
        plan.append((f"X{i + 1:03d}", "unknown", None, True))
        bases.append(0.5 * (1.0 + under_factor))
    speeds = np.asarray(sorted(float(s) for s in speeds_rpm))
    bearings: list[SimulatedBearing] = []
    level_scores = np.linspace(-2.0, 2.0, levels) if levels and levels > 1 else np.zeros(1)
    level_damping: dict[tuple[float, int], float] = {}
    for (serial, role, grease, under), base in zip(plan, bases, strict=True):
        if levels:
            k = int(rng.integers(level_scores.size))
            z = float(level_scores[k])
            if (base, k) not in level_damping:
                level_damping[(base, k)] = float(
                    max(0.2, 1.0 + damping_scatter * rng.standard_normal())
                )
            damping_factor = level_damping[(base, k)]
        else:
            z = float(rng.standard_normal())
            damping_factor = float(max(0.2, 1.0 + damping_scatter * rng.standard_normal()))
        bearings.append(
            SimulatedBearing(
                serial=serial,
                role=role,
                grease_fraction=grease,
                under_lubricated=under,
                stiffness_factor=float(base * (1.0 + stiffness_scatter * z)),
                damping_factor=damping_factor,
                gain=float(np.exp(gain_scatter * rng.standard_normal())),
            )
        )
    # One scenario per distinct (stiffness, damping) and speed: with levels, far fewer than bearings.
    pairs = list(dict.fromkeys((b.stiffness_factor, b.damping_factor) for b in bearings))
    slot = {pair: i for i, pair in enumerate(pairs)}
    n_s = speeds.size
    stiffness = np.repeat([p[0] for p in pairs], n_s)
    damping = np.repeat([p[1] for p in pairs], n_s)
    speed_grid = np.tile(speeds, len(pairs))
    sim = simulate(
        design,
        params,
        speed_grid,
        stiffness,
        damping,
        keep_record=True,
        output_rate_hz=output_rate_hz,
        progress=progress,
        executor=executor,
    )
    assert sim.record is not None
    rate = float(output_rate_hz) if output_rate_hz else float(params.fs_sim)
    skip = {(s, float(v)) for s, v in missing}
    recordings: list[SimulatedRecording] = []
    for b in bearings:
        i = slot[(b.stiffness_factor, b.damping_factor)]
        for j, speed in enumerate(speeds):
            if (b.serial, float(speed)) in skip:
                continue
            clean = sim.record[i * n_s + j]
            for r in range(repeats):
                gain = b.gain * float(np.exp(repeat_scatter * rng.standard_normal()))
                noisy = gain * clean + noise_rms_m_s2 * rng.standard_normal(clean.size)
                recordings.append(
                    SimulatedRecording(
                        serial=b.serial,
                        speed_rpm=float(speed),
                        repeat=r + 1,
                        sample_rate_hz=rate,
                        samples_m_s2=noisy.astype(np.float32),
                    )
                )
    return SimulatedLot(
        bearings=bearings, recordings=recordings, speeds_rpm=speeds.tolist(), sample_rate_hz=rate
    )


def encode_recording(
    samples: np.ndarray, rate_hz: float, fmt: str, *, with_time: bool = False
) -> bytes:
    """The bytes of one recording in a lot file format (values in the caller's unit).

    Parameters
    ----------
    samples : ndarray
    rate_hz : float
    fmt : str
        ``csv`` (one value column with a header, or ``time_s`` + value when
        ``with_time``), ``wav`` (float32), ``npy``, ``f32`` (raw LE), ``tdms``
        (``wf_increment`` set), ``mat`` (an Nx1 variable and a scalar ``fs``).
    """
    x = np.asarray(samples, dtype=np.float32)
    if fmt == "f32":
        return x.astype("<f4").tobytes()
    if fmt == "npy":
        buf = io.BytesIO()
        np.save(buf, x)
        return buf.getvalue()
    if fmt == "csv":
        if with_time:
            t = np.arange(x.size) / rate_hz
            body = "\n".join(f"{a:.9g},{v:.7g}" for a, v in zip(t, x, strict=True))
            return ("time_s,acceleration\n" + body + "\n").encode()
        return ("acceleration\n" + "\n".join(f"{v:.7g}" for v in x) + "\n").encode()
    if fmt == "wav":
        from scipy.io import wavfile

        buf = io.BytesIO()
        wavfile.write(buf, int(round(rate_hz)), x)
        return buf.getvalue()
    if fmt == "tdms":
        from nptdms import ChannelObject, TdmsWriter

        buf = io.BytesIO()
        with TdmsWriter(buf) as writer:
            writer.write_segment(
                [
                    ChannelObject(
                        "vibration", "acceleration", x, properties={"wf_increment": 1.0 / rate_hz}
                    )
                ]
            )
        return buf.getvalue()
    if fmt == "mat":
        from scipy.io import savemat

        buf = io.BytesIO()
        savemat(buf, {"acceleration": x.astype(float)[:, None], "fs": float(rate_hz)})
        return buf.getvalue()
    raise ValueError(f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")


def lot_zip_bytes(
    lot: SimulatedLot,
    *,
    fmt: str = "f32",
    serials: Iterable[str] | None = None,
    compress: bool = False,
) -> bytes:
    """The lot (or the named bearings of it) as a zip in the lot format."""
    wanted = set(serials) if serials is not None else None
    roles = {b.serial: b for b in lot.bearings}
    manifest = io.StringIO()
    writer = csv.writer(manifest, lineterminator="\n")
    writer.writerow(MANIFEST_COLUMNS)
    buf = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for rec in lot.recordings:
            if wanted is not None and rec.serial not in wanted:
                continue
            b = roles[rec.serial]
            name = f"recordings/{rec.serial}_{rec.speed_rpm:.0f}rpm_r{rec.repeat}.{fmt}"
            zf.writestr(name, encode_recording(rec.samples_m_s2, rec.sample_rate_hz, fmt))
            writer.writerow(
                [
                    rec.serial,
                    f"{rec.speed_rpm:g}",
                    name,
                    f"{rec.sample_rate_hz:g}",
                    "m/s^2",
                    rec.repeat,
                    b.role,
                    "" if b.grease_fraction is None else f"{b.grease_fraction:g}",
                ]
            )
        zf.writestr("manifest.csv", manifest.getvalue())
    return buf.getvalue()


def write_lot_zip(lot: SimulatedLot, path: Path, **kwargs: object) -> Path:
    """Write :func:`lot_zip_bytes` to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(lot_zip_bytes(lot, **kwargs))  # type: ignore[arg-type]
    return path
