"""Simulated lots: bearings of known grease measured at several speeds, by the model.

One batched :func:`engine.dynamics.simulate` call computes every distinct
(stiffness, damping, speed) scenario of a lot; ``Scatter.levels`` quantises the
per-bearing scatter so that a big lot stays a small batch. Repeats differ by
measurement noise and a small re-mounting gain, as repeated runs on a rig do.

Scatter model (all multiplicative, per bearing unless stated; :class:`Scatter`):

- contact stiffness factor: 1 for nominal grease, ``under_factor`` (default
  1.5, docs/MODEL.md section 6) for under-lubricated, times ``1 + stiffness z``
  with z ~ N(0, 1) (or, with ``levels``, one of ``levels`` scores evenly over
  +-2): moves each bearing's resonance a little;
- contact damping factor ``1 + N(0, damping)`` (with ``levels``: one per level);
- sensor / mounting gain, log-normal ``gain`` per bearing and ``repeat`` per
  recording (cancels in R, widens the boxes);
- white measurement noise of ``noise_rms_m_s2`` added to every recording.

Random streams: the bearings are drawn from ``default_rng(seed)`` in the order
they are listed (references, then the shuffled bearings to screen, then the
borderline ones); the recordings' gain and noise from ``default_rng(seed + 1)``.
A scatter of 0 draws nothing.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np

from app.core.bearing_roles import REFERENCE, TO_SCREEN
from engine.design import BearingDesign
from engine.dynamics import ModelParams, simulate
from engine.screening import Measurement
from engine.signals import rms

__all__ = [
    "NOMINAL",
    "UNDER",
    "Scatter",
    "SerialNames",
    "SimulatedBearing",
    "SimulatedLot",
    "SimulatedRecording",
    "simulate_lot",
]

NOMINAL = "nominal"
"""The truth of a bearing with its full grease."""
UNDER = "under-lubricated"
"""The truth of a bearing short of grease."""


@dataclass(frozen=True)
class Scatter:
    """How the bearings and recordings of a simulated lot differ (module docstring).

    Attributes
    ----------
    stiffness : float
        Standard deviation of the relative contact stiffness scatter.
    damping : float
        Standard deviation of the relative contact damping scatter.
    levels : int or None
        None: every bearing its own stiffness and damping. An integer: the
        stiffness scores are quantised to that many levels evenly over +-2
        (each level with its own damping), so the batch is groups x levels x
        speeds however many bearings there are.
    gain : float
        Log-normal sensor gain scatter per bearing.
    repeat : float
        Log-normal re-mounting gain scatter per recording.
    noise_rms_m_s2 : float
        White measurement noise [m/s^2 rms].
    """

    stiffness: float = 0.02
    damping: float = 0.05
    levels: int | None = None
    gain: float = 0.10
    repeat: float = 0.03
    noise_rms_m_s2: float = 3e-4


@dataclass(frozen=True)
class SerialNames:
    """Serial formats of the bearings, ``str.format`` with the 1-based index in the group."""

    nominal_reference: str = "REF-N{:02d}"
    under_reference: str = "REF-U{:02d}"
    unknown: str = "B{:04d}"
    borderline: str = "X{:03d}"


@dataclass(frozen=True)
class SimulatedBearing:
    """One bearing of a simulated lot and its hidden truth."""

    serial: str
    role: str  # the bearing role: REFERENCE or TO_SCREEN (app.core.bearing_roles)
    grease_fraction: float | None  # known for references only
    under_lubricated: bool  # the truth
    stiffness_factor: float
    damping_factor: float
    gain: float

    @property
    def truth(self) -> str:
        """:data:`NOMINAL` or :data:`UNDER`."""
        return UNDER if self.under_lubricated else NOMINAL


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
    repeats: int = 1

    @property
    def truth(self) -> dict[str, str]:
        """serial -> :data:`NOMINAL` or :data:`UNDER`."""
        return {b.serial: b.truth for b in self.bearings}

    def bearing(self, serial: str) -> SimulatedBearing:
        """The bearing with this serial."""
        return next(b for b in self.bearings if b.serial == serial)

    def measurements(self) -> list[Measurement]:
        """Every recording's rms (:func:`engine.signals.rms`) as a Measurement, without files."""
        by_serial = {b.serial: b for b in self.bearings}
        return [
            Measurement(
                r.serial,
                by_serial[r.serial].role,
                by_serial[r.serial].grease_fraction,
                r.speed_rpm,
                r.repeat,
                float(rms(r.samples_m_s2)),
            )
            for r in self.recordings
        ]


class _BearingDraw:
    """Draws each bearing's stiffness, damping and gain (the plan's random stream)."""

    def __init__(self, rng: np.random.Generator, scatter: Scatter) -> None:
        self.rng = rng
        self.scatter = scatter
        levels = scatter.levels
        self.scores = np.linspace(-2.0, 2.0, levels) if levels and levels > 1 else np.zeros(1)
        self.level_damping: dict[tuple[float, int], float] = {}

    def _damping(self) -> float:
        if not self.scatter.damping:
            return 1.0
        return float(max(0.2, 1.0 + self.scatter.damping * self.rng.standard_normal()))

    def __call__(
        self, serial: str, bearing_role: str, grease: float | None, under: bool, base: float
    ) -> SimulatedBearing:
        """One bearing of stiffness factor ``base`` before its scatter."""
        if self.scatter.levels:
            k = int(self.rng.integers(self.scores.size))
            z = float(self.scores[k])
            if (base, k) not in self.level_damping:
                self.level_damping[(base, k)] = self._damping()
            damping = self.level_damping[(base, k)]
        else:
            z = float(self.rng.standard_normal())
            damping = self._damping()
        gain = 1.0
        if self.scatter.gain:
            gain = float(np.exp(self.scatter.gain * self.rng.standard_normal()))
        stiffness = float(base * (1.0 + self.scatter.stiffness * z))
        return SimulatedBearing(serial, bearing_role, grease, under, stiffness, damping, gain)


def _draw_bearings(
    rng: np.random.Generator,
    scatter: Scatter,
    serials: SerialNames,
    *,
    n_nominal_refs: int,
    n_under_refs: int,
    n_unknown: int,
    under_share_unknown: float,
    n_borderline: int,
    under_factor: float,
    under_grease_fractions: Sequence[float],
) -> list[SimulatedBearing]:
    """The lot's bearings, drawn in the order they are listed (module docstring)."""
    draw = _BearingDraw(rng, scatter)
    out = [
        draw(serials.nominal_reference.format(i + 1), REFERENCE, 1.0, False, 1.0)
        for i in range(n_nominal_refs)
    ]
    for i in range(n_under_refs):
        grease = under_grease_fractions[i % len(under_grease_fractions)]
        out.append(
            draw(serials.under_reference.format(i + 1), REFERENCE, grease, True, under_factor)
        )
    n_under = int(round(under_share_unknown * n_unknown))
    truths = [False] * (n_unknown - n_under) + [True] * n_under
    rng.shuffle(truths)
    for i, under in enumerate(truths):
        base = under_factor if under else 1.0
        out.append(draw(serials.unknown.format(i + 1), TO_SCREEN, None, under, base))
    for i in range(n_borderline):  # half the grease loss: R near 1, the hard cases
        out.append(
            draw(
                serials.borderline.format(i + 1), TO_SCREEN, None, True, 0.5 * (1.0 + under_factor)
            )
        )
    return out


def _batch_records(
    design: BearingDesign,
    params: ModelParams,
    speeds: tuple[float, ...],
    pairs: tuple[tuple[float, float], ...],
    output_rate_hz: float | None,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
) -> tuple[np.ndarray, float]:
    """Steady-state records of every (stiffness, damping) pair at every speed, in one batch.

    Returns
    -------
    (records, rate_hz)
        records (pairs, speeds, n) [m/s^2], read-only, at rate_hz.
    """
    n_s = len(speeds)
    sim = simulate(
        design,
        params,
        np.tile(speeds, len(pairs)),
        np.repeat([p[0] for p in pairs], n_s),
        np.repeat([p[1] for p in pairs], n_s),
        keep_record=True,
        output_rate_hz=output_rate_hz,
        progress=progress,
        executor=executor,
    )
    assert sim.record is not None and sim.record_rate_hz is not None
    records = sim.record.reshape(len(pairs), n_s, -1)
    records.setflags(write=False)
    return records, float(sim.record_rate_hz)


_cached_batch_records = functools.lru_cache(maxsize=8)(_batch_records)
""":func:`_batch_records` memoized (``simulate_lot(cache=True)``; no progress, no executor)."""


def _record_lot(
    bearings: list[SimulatedBearing],
    records: np.ndarray,
    slot: dict[tuple[float, float], int],
    speeds: Sequence[float],
    repeats: int,
    rng: np.random.Generator,
    scatter: Scatter,
    rate_hz: float,
    skip: set[tuple[str, float]],
) -> list[SimulatedRecording]:
    """Every recording: a bearing's record times its gain and a re-mounting gain, plus noise."""
    out: list[SimulatedRecording] = []
    for b in bearings:
        clean_by_speed = records[slot[(b.stiffness_factor, b.damping_factor)]]
        for speed, clean in zip(speeds, clean_by_speed, strict=True):
            if (b.serial, speed) in skip:
                continue
            for r in range(1, repeats + 1):
                gain = b.gain * float(np.exp(scatter.repeat * rng.standard_normal()))
                noisy = gain * clean + scatter.noise_rms_m_s2 * rng.standard_normal(clean.size)
                out.append(
                    SimulatedRecording(b.serial, speed, r, rate_hz, noisy.astype(np.float32))
                )
    return out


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
    under_grease_fractions: Sequence[float] = (0.5,),
    scatter: Scatter = Scatter(),
    output_rate_hz: float | None = 25_600.0,
    missing: Iterable[tuple[str, float]] = (),
    serials: SerialNames = SerialNames(),
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
    cache: bool = False,
) -> SimulatedLot:
    """Simulate a lot in one batch of ``scenarios x speeds``.

    Parameters
    ----------
    design, params
        The bearing design and model parameters.
    speeds_rpm
        Speed set points [rpm] (sorted here).
    n_nominal_refs, n_under_refs
        Reference bearings of grease fraction 1.0, and of ``under_grease_fractions``
        (taken in turn).
    n_unknown, under_share_unknown
        Bearings to screen, and the share of them that is under-lubricated.
    n_borderline
        Further bearings to screen with half the grease loss (stiffness factor
        midway between 1 and ``under_factor``): the hard cases, R near 1.
    repeats
        Recordings per bearing and speed.
    under_factor
        Contact stiffness factor of an under-lubricated bearing (docs/MODEL.md section 6).
    scatter
        How bearings and recordings differ (:class:`Scatter`).
    output_rate_hz
        Sample rate of the recordings [Hz] (None: the model's ``fs_sim``).
    missing
        (serial, speed_rpm) pairs left unmeasured (to make incomplete bearings).
    serials
        The serials' formats.
    seed
        Everything random derives from it (module docstring).
    progress, executor
        As :func:`engine.dynamics.simulate`.
    cache
        Reuse the batch of an earlier call with the same design, params, speeds,
        scenarios and rate (tests make several lots of one batch); no progress then.

    Returns
    -------
    SimulatedLot
    """
    rng = np.random.default_rng(seed)
    bearings = _draw_bearings(
        rng,
        scatter,
        serials,
        n_nominal_refs=n_nominal_refs,
        n_under_refs=n_under_refs,
        n_unknown=n_unknown,
        under_share_unknown=under_share_unknown,
        n_borderline=n_borderline,
        under_factor=under_factor,
        under_grease_fractions=under_grease_fractions,
    )
    speeds = tuple(sorted(float(s) for s in speeds_rpm))
    # One scenario per distinct (stiffness, damping) and speed: with levels, far fewer than bearings.
    pairs = tuple(sorted({(b.stiffness_factor, b.damping_factor) for b in bearings}))
    rate = None if output_rate_hz is None else float(output_rate_hz)
    if cache:
        records, rate_hz = _cached_batch_records(design, params, speeds, pairs, rate)
    else:
        records, rate_hz = _batch_records(design, params, speeds, pairs, rate, progress, executor)
    recordings = _record_lot(
        bearings,
        records,
        {pair: i for i, pair in enumerate(pairs)},
        speeds,
        repeats,
        np.random.default_rng(seed + 1),
        scatter,
        rate_hz,
        {(s, float(v)) for s, v in missing},
    )
    return SimulatedLot(bearings, recordings, list(speeds), rate_hz, repeats)
