"""More lots from one simulated lot's family of curves, without running the model again.

:func:`lot_from_family` draws a new lot's bearings (nominal and under-lubricated
references, bearings to screen with a given share under-lubricated) and gives each one
the recordings of a bearing of the same truth in ``family`` (a lot made by
:func:`app.simulation.simulate_lot`), rescaled by a new sensor gain and re-mounting gain
and with new measurement noise (the scatter model of :mod:`app.simulation._lot`). The
curves are the model's; only the draw is new, so a dozen lots cost milliseconds. The
demo's lots across time are made this way (:mod:`app.simulation._demo_lots`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.core.bearing_roles import REFERENCE, TO_SCREEN
from app.simulation._lot import (
    Scatter,
    SerialNames,
    SimulatedBearing,
    SimulatedLot,
    SimulatedRecording,
)

__all__ = ["lot_from_family"]


def _templates(
    family: SimulatedLot, under: bool, speeds: Sequence[float]
) -> list[SimulatedBearing]:
    """The family's bearings of one truth; the half-greased borderline ones are left out (their
    stiffness factor is well below the median of the under-lubricated, most of which lost it
    all: a scatter of a few % cannot bridge 1.25 to 1.5), and so are those not measured at
    every speed of ``speeds``."""
    factors = [b.stiffness_factor for b in family.bearings if b.under_lubricated]
    cut = 0.9 * float(np.median(factors)) if factors else 0.0
    measured: dict[str, set[float]] = {}
    for r in family.recordings:
        if r.repeat == 1:
            measured.setdefault(r.serial, set()).add(r.speed_rpm)
    out = [
        b
        for b in family.bearings
        if b.under_lubricated == under
        and (not under or b.stiffness_factor > cut)
        and set(speeds) <= measured.get(b.serial, set())
    ]
    if not out:
        raise ValueError(f"the family has no {'under-lubricated' if under else 'nominal'} bearing")
    return out


def _record(
    family: SimulatedLot, template: SimulatedBearing, speeds: Sequence[float]
) -> dict[float, np.ndarray]:
    """The template's first repeat at each speed, its own gain taken out."""
    out = {
        r.speed_rpm: r.samples_m_s2.astype(np.float64) / template.gain
        for r in family.recordings
        if r.serial == template.serial and r.repeat == 1 and r.speed_rpm in speeds
    }
    if len(out) < len(speeds):
        raise ValueError(f"bearing {template.serial} of the family lacks a speed of {speeds}")
    return out


def lot_from_family(
    family: SimulatedLot,
    *,
    speeds_rpm: Sequence[float],
    n_nominal_refs: int,
    n_under_refs: int,
    n_unknown: int,
    under_share_unknown: float,
    repeats: int = 1,
    scatter: Scatter = Scatter(),
    serials: SerialNames = SerialNames(),
    seed: int = 0,
) -> SimulatedLot:
    """A new lot whose bearings take the recordings of ``family``'s bearings of their truth.

    Parameters
    ----------
    family : SimulatedLot
        A lot simulated by the model (:func:`app.simulation.simulate_lot`) with nominal
        and under-lubricated bearings measured at ``speeds_rpm``.
    speeds_rpm : sequence of float
        The speeds the new lot is measured at [rpm]: some of the family's.
    n_nominal_refs, n_under_refs, n_unknown : int
        References of grease 1.0 and 0.5, and bearings to screen.
    under_share_unknown : float
        The share of the bearings to screen that is under-lubricated (0-1).
    repeats : int
        Recordings per bearing and speed.
    scatter : Scatter
        Its ``gain``, ``repeat`` and ``noise_rms_m_s2`` are used.
    serials : SerialNames
    seed : int
        Everything random derives from it.

    Returns
    -------
    SimulatedLot
        The truth of each bearing is kept (``stiffness_factor`` and ``damping_factor`` are its
        template's).
    """
    rng = np.random.default_rng(seed)
    speeds = [float(s) for s in sorted(speeds_rpm)]
    pools = {u: _templates(family, u, speeds) for u in (False, True)}
    n_under = int(round(under_share_unknown * n_unknown))
    truths = [False] * (n_unknown - n_under) + [True] * n_under
    rng.shuffle(truths)
    plan: list[tuple[str, str, float | None, bool]] = [
        (serials.nominal_reference.format(i + 1), REFERENCE, 1.0, False)
        for i in range(n_nominal_refs)
    ]
    plan += [
        (serials.under_reference.format(i + 1), REFERENCE, 0.5, True) for i in range(n_under_refs)
    ]
    plan += [(serials.unknown.format(i + 1), TO_SCREEN, None, u) for i, u in enumerate(truths)]  # fmt: skip
    bearings: list[SimulatedBearing] = []
    recordings: list[SimulatedRecording] = []
    records: dict[str, dict[float, np.ndarray]] = {}
    for serial, bearing_role, grease, under in plan:
        template = pools[under][int(rng.integers(len(pools[under])))]
        if template.serial not in records:
            records[template.serial] = _record(family, template, speeds)
        gain = float(np.exp(scatter.gain * rng.standard_normal()))
        bearings.append(
            SimulatedBearing(
                serial,
                bearing_role,
                grease,
                under,
                template.stiffness_factor,
                template.damping_factor,
                gain,
            )
        )
        for speed in speeds:
            clean = records[template.serial][speed]
            for r in range(1, repeats + 1):
                g = gain * float(np.exp(scatter.repeat * rng.standard_normal()))
                noisy = g * clean + scatter.noise_rms_m_s2 * rng.standard_normal(clean.size)
                recordings.append(
                    SimulatedRecording(
                        serial, speed, r, family.sample_rate_hz, noisy.astype(np.float32)
                    )
                )
    return SimulatedLot(bearings, recordings, speeds, family.sample_rate_hz, repeats)
