"""The truth of the verdict study: the model's curves and lots drawn from them (bench_verdicts.py).

This module holds the truth, not the code under test: each simulated bearing's
true stiffness factor k/k_b and grease, and its measured rms.

The cheap model path: the family of rms-speed curves is computed ONCE per design
and params, by one batched :func:`engine.sweep.sweep` over a grid of factors x a
fine grid of speeds, and kept on disk (a temp folder, keyed by everything that
makes it). A bearing's rms at a set point is then that family interpolated
(bicubic spline of ln rms in factor and speed) at its true factor and at the speed
the rig really ran (set point + jitter), times its sensor gain and its mounting's
gain (one per repeat), times a recording's own scatter. No RK4 per bearing.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import RectBivariateSpline

from engine.design import BearingDesign, design_to_json
from engine.dynamics import ModelParams, params_to_json
from engine.screening import Measurement
from engine.sweep import sweep

CACHE = Path(tempfile.gettempdir()) / "bearing-screen-bench-verdicts"


@dataclass(frozen=True)
class TruthFamily:
    """ln rms of the model on a grid of factors x speeds, with its bicubic interpolant."""

    factors: np.ndarray
    speeds_rpm: np.ndarray
    log_rms: np.ndarray  # (F, S)

    def rms(self, factor: np.ndarray, speed_rpm: np.ndarray) -> np.ndarray:
        """rms [m/s^2] at each (factor, speed) (the grid's edges clip)."""
        spline = RectBivariateSpline(self.factors, self.speeds_rpm, self.log_rms, kx=3, ky=3)
        f = np.clip(factor, self.factors[0], self.factors[-1])
        v = np.clip(speed_rpm, self.speeds_rpm[0], self.speeds_rpm[-1])
        return np.exp(spline.ev(f, v))


def truth_family(
    design: BearingDesign, params: ModelParams, factors: np.ndarray, speeds_rpm: np.ndarray, log
) -> tuple[TruthFamily, float]:
    """The truth's family from one batched sweep, from the disk cache when it was made before.

    Returns
    -------
    (family, seconds)
        The seconds the sweep took (0 from the cache).
    """
    key = json.dumps(
        [design_to_json(design), params_to_json(params), factors.tolist(), speeds_rpm.tolist()],
        sort_keys=True,
    )
    path = CACHE / f"family-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"
    if path.exists():
        with np.load(path) as data:
            return TruthFamily(data["factors"], data["speeds"], data["log_rms"]), 0.0
    log(f"truth family: one sweep of {factors.size} factors x {speeds_rpm.size} speeds")

    t0 = time.perf_counter()
    result = sweep(design, params, speeds_rpm, factors)
    seconds = time.perf_counter() - t0
    fam = TruthFamily(factors, speeds_rpm, np.log(result.rms))
    CACHE.mkdir(exist_ok=True)
    np.savez(path, factors=fam.factors, speeds=fam.speeds_rpm, log_rms=fam.log_rms)
    return fam, seconds


@dataclass(frozen=True)
class Condition:
    """One lot recipe of the study. A spread given as "+-x" is read as 2 standard deviations.

    Attributes
    ----------
    name : str
    nominal_scatter : float
        Relative sd of a nominal bearing's factor about 1.
    stiff_nominal : int
        Nominal bearings to screen that are 20-25 % stiff (uniform), besides the scatter.
    under_factor, under_scatter : float
        Mean factor of an under-lubricated bearing, and its relative sd.
    jitter_rpm : float
        sd of the rig's actual speed about each set point [rpm].
    gain_scatter : float
        Log-normal sigma of each bearing's sensor gain.
    mount_scatter : float
        Log-normal sigma of each mounting's (repeat's) gain on top.
    noise : float
        Log-normal sigma of one recording's rms about its curve (measurement noise).
    repeats : int
    speeds_rpm : tuple of float
    speeds_label : str
    """

    name: str
    nominal_scatter: float = 0.08
    stiff_nominal: int = 2
    under_factor: float = 1.45
    under_scatter: float = 0.05
    jitter_rpm: float = 5.0
    gain_scatter: float = 0.10
    mount_scatter: float = 0.03
    noise: float = 0.02
    repeats: int = 2
    speeds_rpm: tuple[float, ...] = ()
    speeds_label: str = ""

    def row(self) -> dict[str, object]:
        """The recipe as table cells."""
        d = asdict(self)
        d.pop("speeds_rpm")
        return d


@dataclass(frozen=True)
class Lot:
    """A simulated lot: its measurements and every bearing's truth."""

    measurements: list[Measurement]
    true_factor: dict[str, float]  # serial -> k / k_b
    under: dict[str, bool]  # serial -> truly under-lubricated
    unknown: list[str]  # serials to screen, in order


N_NOMINAL_REFS, N_UNDER_REFS, N_UNKNOWN, UNDER_SHARE = 6, 6, 24, 0.3
"""Each lot: 6 + 6 references of known grease, 24 bearings to screen, 30 % of them
under-lubricated (7 of 24), as the simulated lots of app.simulation."""


def _factors(rng: np.random.Generator, c: Condition, n_nominal: int, n_under: int, stiff: int):
    nominal = 1.0 + c.nominal_scatter * rng.standard_normal(n_nominal)
    nominal[:stiff] = rng.uniform(1.20, 1.25, stiff)  # "a few are 20-25 % stiff"
    under = c.under_factor * (1.0 + c.under_scatter * rng.standard_normal(n_under))
    return nominal, under


def draw_lot(fam: TruthFamily, c: Condition, rng: np.random.Generator) -> Lot:
    """One lot of the condition (module docstring): 12 references and 24 bearings to screen."""
    n_under_unknown = int(round(UNDER_SHARE * N_UNKNOWN))
    ref_nom, ref_under = _factors(rng, c, N_NOMINAL_REFS, N_UNDER_REFS, 0)
    unk_nom, unk_under = _factors(
        rng, c, N_UNKNOWN - n_under_unknown, n_under_unknown, c.stiff_nominal
    )
    bearings = [(f"RN{i:02d}", "reference", 1.0, f, False) for i, f in enumerate(ref_nom)]
    bearings += [(f"RU{i:02d}", "reference", 0.5, f, True) for i, f in enumerate(ref_under)]
    unknown = [(f, False) for f in unk_nom] + [(f, True) for f in unk_under]
    order = rng.permutation(len(unknown))
    bearings += [
        (f"B{i:03d}", "unknown", None, unknown[j][0], unknown[j][1]) for i, j in enumerate(order)
    ]
    speeds = np.asarray(c.speeds_rpm, dtype=float)
    n, r, s = len(bearings), c.repeats, speeds.size
    factor = np.array([b[3] for b in bearings])
    actual = speeds[None, None, :] + c.jitter_rpm * rng.standard_normal((n, r, s))
    clean = fam.rms(np.broadcast_to(factor[:, None, None], (n, r, s)), actual)
    gain = np.exp(c.gain_scatter * rng.standard_normal(n))[:, None, None]
    mount = np.exp(c.mount_scatter * rng.standard_normal((n, r)))[:, :, None]
    rms = clean * gain * mount * np.exp(c.noise * rng.standard_normal((n, r, s)))
    ms = [
        Measurement(serial, role, grease, float(speeds[k]), j + 1, float(rms[i, j, k]))
        for i, (serial, role, grease, _f, _u) in enumerate(bearings)
        for j in range(r)
        for k in range(s)
    ]
    return Lot(
        ms,
        {b[0]: float(b[3]) for b in bearings},
        {b[0]: bool(b[4]) for b in bearings},
        [b[0] for b in bearings if b[1] == "unknown"],
    )
