"""Hertzian point-contact stiffness of a ball between two races (docs/MODEL.md section 2).

The load-deflection law of one contact is Q = K delta^1.5 (paper eqs. 1-2).
The exact solution uses the complete elliptic integrals; the Hamrock-Brewe
closed forms (Hamrock & Brewe 1983, as in Harris "Rolling Bearing Analysis")
are kept as a cross-check. SI throughout: m, Pa, N/m^1.5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

from engine.design import BearingDesign

__all__ = [
    "RaceContact",
    "race_contacts",
    "ellipticity",
    "dimensionless_deflection",
    "race_stiffness",
    "race_stiffness_hamrock_brewe",
    "contact_stiffness",
    "contact_stiffness_hamrock_brewe",
    "series_stiffness",
]


@dataclass(frozen=True)
class RaceContact:
    """Curvatures of one ball-race contact (Harris; docs/MODEL.md section 2).

    Attributes
    ----------
    rho_i1, rho_ii1, rho_i2, rho_ii2 : float
        Principal curvatures of ball (1) and race (2) in planes I (rolling)
        and II (transverse) [1/m]; concave surfaces are negative.
    """

    rho_i1: float
    rho_ii1: float
    rho_i2: float
    rho_ii2: float

    @property
    def curvature_sum(self) -> float:
        """S = sum of the four curvatures [1/m]."""
        return self.rho_i1 + self.rho_ii1 + self.rho_i2 + self.rho_ii2

    @property
    def curvature_difference(self) -> float:
        """F(rho) = (rho_I2 - rho_II2) / S, in [0, 1) (ball curvatures are equal)."""
        return (self.rho_i2 - self.rho_ii2) / self.curvature_sum


def race_contacts(design: BearingDesign) -> tuple[RaceContact, RaceContact]:
    """Inner- and outer-race contact curvatures (docs/MODEL.md section 2, after Harris)."""
    d = design.ball_diameter
    g = design.gamma
    ball = 2.0 / d  # rho_I1 = rho_II1 = 2 / D_b
    inner = RaceContact(
        ball, ball, (2.0 / d) * g / (1.0 - g), -1.0 / (design.groove_conformity_inner * d)
    )
    outer = RaceContact(
        ball, ball, -(2.0 / d) * g / (1.0 + g), -1.0 / (design.groove_conformity_outer * d)
    )
    return inner, outer


def _f_of_kappa(kappa: float) -> float:
    """F(kappa) = ((kappa^2 + 1) E - 2 K) / ((kappa^2 - 1) E), m = 1 - 1/kappa^2 (docs/MODEL.md section 2)."""
    m = 1.0 - 1.0 / kappa**2
    kk, ee = ellipk(m), ellipe(m)
    return float(((kappa**2 + 1.0) * ee - 2.0 * kk) / ((kappa**2 - 1.0) * ee))


def ellipticity(curvature_difference: float) -> float:
    """Contact ellipticity kappa = a/b >= 1 from F(rho), exact (bracketing root find).

    Parameters
    ----------
    curvature_difference : float
        F(rho) in [0, 1).

    Returns
    -------
    float
        kappa; exactly 1 for the circular case F = 0.

    Examples
    --------
    >>> ellipticity(0.0)
    1.0
    >>> round(ellipticity(0.9), 3)
    6.713
    """
    f = float(curvature_difference)
    if not 0.0 <= f < 1.0:
        raise ValueError(f"curvature difference F must be in [0, 1), got {f}")
    if f < 1e-12:
        return 1.0
    # F(kappa) rises monotonically from 0 at kappa = 1 toward 1; bracket it.
    lo, hi = 1.0 + 1e-9, 2.0
    while _f_of_kappa(hi) < f:
        hi *= 2.0
        if hi > 1e6:
            raise ValueError(f"no ellipticity found for F = {f}")
    return float(brentq(lambda k: _f_of_kappa(k) - f, lo, hi, xtol=1e-14, rtol=1e-14))


def dimensionless_deflection(kappa: float) -> float:
    """delta* = (2 K / pi) (pi / (2 kappa^2 E))^(1/3) (docs/MODEL.md section 2; Harris)."""
    m = 1.0 - 1.0 / kappa**2
    kk, ee = ellipk(m), ellipe(m)
    return float((2.0 * kk / math.pi) * (math.pi / (2.0 * kappa**2 * ee)) ** (1.0 / 3.0))


def _reduced_modulus(design: BearingDesign) -> float:
    """E* with 1/E* = 2 (1 - nu^2) / E, both bodies the same steel [Pa]."""
    return design.youngs_modulus / (2.0 * (1.0 - design.poisson_ratio**2))


def race_stiffness(contact: RaceContact, reduced_modulus: float) -> float:
    """K = (2^(5/2) / 3) E* S^(-1/2) delta*^(-3/2) [N/m^1.5] (docs/MODEL.md section 2; Harris)."""
    kappa = ellipticity(contact.curvature_difference)
    delta_star = dimensionless_deflection(kappa)
    return float(
        (2.0**2.5 / 3.0) * reduced_modulus * contact.curvature_sum**-0.5 * delta_star**-1.5
    )


def race_stiffness_hamrock_brewe(contact: RaceContact, reduced_modulus: float) -> float:
    """Hamrock-Brewe closed-form K [N/m^1.5], a cross-check of :func:`race_stiffness`.

    kappa ~ 1.0339 (Ry/Rx)^0.636, E ~ 1.0003 + 0.5968 Rx/Ry, K ~ 1.5277 + 0.6023 ln(Ry/Rx),
    and Q = pi kappa E' sqrt(2 E R / 9) / K^1.5 delta^1.5 with E' = 2 E*, 1/R = S
    (Hamrock & Brewe 1983; Harris section 6).
    """
    rx = 1.0 / (contact.rho_i1 + contact.rho_i2)  # rolling direction
    ry = 1.0 / (contact.rho_ii1 + contact.rho_ii2)  # transverse
    ratio = ry / rx
    kappa = 1.0339 * ratio**0.636
    ee = 1.0003 + 0.5968 / ratio
    kk = 1.5277 + 0.6023 * math.log(ratio)
    r = 1.0 / contact.curvature_sum
    e_prime = 2.0 * reduced_modulus
    return float(math.pi * kappa * e_prime * math.sqrt(2.0 * ee * r / 9.0) / kk**1.5)


def series_stiffness(k_inner: float, k_outer: float) -> float:
    """Ball between two races: k_b = (K_i^(-2/3) + K_o^(-2/3))^(-3/2) (docs/MODEL.md section 2).

    Deflections of the two contacts in series add: delta = (Q/K_i)^(2/3) + (Q/K_o)^(2/3).

    Examples
    --------
    Two equal contacts in series: each deflects as much, so k_b = K / 2^1.5.

    >>> round(series_stiffness(1.0, 1.0), 6)
    0.353553
    """
    return float((k_inner ** (-2.0 / 3.0) + k_outer ** (-2.0 / 3.0)) ** -1.5)


def contact_stiffness(design: BearingDesign) -> float:
    """k_b of the design [N/m^1.5]: the given value, or the exact Hertz value from geometry.

    Examples
    --------
    The paper's bearing (Table 1), from geometry, and given directly:

    >>> from engine.design import BearingDesign
    >>> f"{contact_stiffness(BearingDesign()):.4e}"
    '4.1894e+09'
    >>> contact_stiffness(BearingDesign(contact_stiffness=5e9))
    5000000000.0
    """
    if design.contact_stiffness is not None:
        return float(design.contact_stiffness)
    e_star = _reduced_modulus(design)
    inner, outer = race_contacts(design)
    return series_stiffness(race_stiffness(inner, e_star), race_stiffness(outer, e_star))


def contact_stiffness_hamrock_brewe(design: BearingDesign) -> float:
    """k_b from geometry by the Hamrock-Brewe closed forms [N/m^1.5] (cross-check).

    Examples
    --------
    Within about 1.2 % of the exact value for the paper's bearing:

    >>> from engine.design import BearingDesign
    >>> f"{contact_stiffness_hamrock_brewe(BearingDesign()):.4e}"
    '4.2411e+09'
    """
    e_star = _reduced_modulus(design)
    inner, outer = race_contacts(design)
    return series_stiffness(
        race_stiffness_hamrock_brewe(inner, e_star), race_stiffness_hamrock_brewe(outer, e_star)
    )
