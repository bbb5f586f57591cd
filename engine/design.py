"""Bearing geometry, material and kinematics (docs/MODEL.md section 1).

Everything here is SI (m, kg, N, Pa, rad). The JSON form of a design, the one
``bearing-screen simulate --design`` and ``POST /api/v1/designs`` take, carries
its units in the key names (``ball_diameter_mm``) and is converted at the
boundary by :func:`design_from_json` / :func:`design_to_json`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BearingDesign",
    "ParameterError",
    "characteristic_frequencies",
    "characteristic_multiples",
    "design_from_json",
    "design_to_json",
    "json_value",
    "validate_design",
    "DESIGN_JSON_KEYS",
]


class ParameterError(ValueError):
    """A design or parameter set that cannot be used; ``key`` names the culprit."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


@dataclass(frozen=True)
class BearingDesign:
    """A deep-groove / angular-contact ball bearing and the rotor it carries.

    Defaults are docs/MODEL.md section 1 (the paper's Table 1, plus the groove
    conformities and rotor mass docs/MODEL.md adds).

    Attributes
    ----------
    ball_count : int
        Number of balls n_b.
    ball_diameter : float
        D_b [m].
    pitch_diameter : float
        D_p [m].
    contact_angle : float
        alpha [rad].
    bearing_mass : float
        Mass of one bearing [kg] (Table 1).
    rotor_mass : float
        Mass of the rotor carried by the two bearings, half each [kg].
    youngs_modulus, poisson_ratio : float
        E [Pa] and nu of balls and races (the same steel).
    groove_conformity_inner, groove_conformity_outer : float
        f_i, f_o = groove radius / D_b (> 0.5).
    radial_clearance : float
        c_r [m].
    load : float
        Radial load on each bearing, +y [N].
    contact_stiffness : float or None
        k_b [N/m^1.5]; when given it overrides the Hertz value from geometry.
    name : str
        A label for people; no physics.
    """

    ball_count: int = 6
    ball_diameter: float = 1.588e-3
    pitch_diameter: float = 5.5e-3
    contact_angle: float = math.radians(10.4)
    bearing_mass: float = 0.76e-3
    rotor_mass: float = 223.28e-3
    youngs_modulus: float = 210e9
    poisson_ratio: float = 0.3
    groove_conformity_inner: float = 0.52
    groove_conformity_outer: float = 0.52
    radial_clearance: float = 0.0
    load: float = 0.69
    contact_stiffness: float | None = None
    name: str = "Table 1 (paper)"

    @property
    def gamma(self) -> float:
        """gamma = D_b cos(alpha) / D_p (docs/MODEL.md section 1)."""
        return self.ball_diameter * math.cos(self.contact_angle) / self.pitch_diameter

    @property
    def moving_mass(self) -> float:
        """m_b = m_bearing + m_rotor / 2 [kg], the mass of eqs. 3-6 (docs/MODEL.md section 1)."""
        return self.bearing_mass + 0.5 * self.rotor_mass

    def with_contact_stiffness(self, k_b: float | None) -> BearingDesign:
        """The same design with k_b given directly (None: from geometry)."""
        return replace(self, contact_stiffness=k_b)


def characteristic_multiples(design: BearingDesign) -> dict[str, float]:
    """Characteristic frequencies as multiples of the shaft frequency f_s.

    Outer race fixed, inner race turning (docs/MODEL.md section 1; Harris ch. 1).

    Returns
    -------
    dict
        ``ftf``, ``bpfo``, ``bpfi``, ``bsf`` (dimensionless, per unit f_s).

    Examples
    --------
    >>> m = characteristic_multiples(BearingDesign())
    >>> {k: round(v, 4) for k, v in m.items()}
    {'ftf': 0.358, 'bpfo': 2.148, 'bpfi': 3.852, 'bsf': 1.5921}
    """
    g = design.gamma
    n = design.ball_count
    ftf = 0.5 * (1.0 - g)  # cage: f_s/2 (1 - gamma)
    return {
        "ftf": ftf,
        "bpfo": n * ftf,  # n_b FTF
        "bpfi": 0.5 * n * (1.0 + g),  # n_b f_s/2 (1 + gamma)
        "bsf": design.pitch_diameter / (2.0 * design.ball_diameter) * (1.0 - g * g),
    }


def characteristic_frequencies(
    design: BearingDesign, speed_rpm: ArrayLike
) -> dict[str, NDArray[np.float64]]:
    """FTF, BPFO, BPFI and BSF in Hz at the given shaft speeds.

    Parameters
    ----------
    design : BearingDesign
    speed_rpm : float or array_like
        Shaft speed [rpm]; f_s = N / 60 Hz.

    Returns
    -------
    dict of ndarray
        ``ftf``, ``bpfo``, ``bpfi``, ``bsf`` [Hz], each shaped like ``speed_rpm``.

    Examples
    --------
    At the paper's 3815 rpm (f_s = 63.58 Hz) and at 3000 rpm:

    >>> f = characteristic_frequencies(BearingDesign(), [3000.0, 3815.0])
    >>> f["bpfo"].round(2)
    array([107.4 , 136.58])
    """
    f_s: NDArray[np.float64] = np.asarray(speed_rpm, dtype=np.float64) / 60.0
    return {k: m * f_s for k, m in characteristic_multiples(design).items()}


# --- JSON boundary -----------------------------------------------------------
# key -> (attribute, factor from JSON unit to SI, kind)
_JSON_FIELDS: dict[str, tuple[str, float, str]] = {
    "ball_count": ("ball_count", 1.0, "int"),
    "ball_diameter_mm": ("ball_diameter", 1e-3, "float"),
    "pitch_diameter_mm": ("pitch_diameter", 1e-3, "float"),
    "contact_angle_deg": ("contact_angle", math.pi / 180.0, "float"),
    "bearing_mass_g": ("bearing_mass", 1e-3, "float"),
    "rotor_mass_g": ("rotor_mass", 1e-3, "float"),
    "youngs_modulus_gpa": ("youngs_modulus", 1e9, "float"),
    "poisson_ratio": ("poisson_ratio", 1.0, "float"),
    "groove_conformity_inner": ("groove_conformity_inner", 1.0, "float"),
    "groove_conformity_outer": ("groove_conformity_outer", 1.0, "float"),
    "radial_clearance_um": ("radial_clearance", 1e-6, "float"),
    "load_n": ("load", 1.0, "float"),
    "contact_stiffness_n_per_m1_5": ("contact_stiffness", 1.0, "float?"),
    "name": ("name", 1.0, "str"),
}
DESIGN_JSON_KEYS: tuple[str, ...] = tuple(_JSON_FIELDS)


def json_value(key: str, value: Any, kind: str) -> Any:
    """One value of a JSON form, checked for its kind; bool is not a number here.

    Parameters
    ----------
    key : str
        The JSON key, named by the error.
    value : object
        The value as parsed from JSON.
    kind : {"str", "int", "float", "float?"}
        What it must be ("float?": a number or None).

    Returns
    -------
    str, int, float or None
        The value: a whole number as int for "int", a float for "float".

    Raises
    ------
    ParameterError
        Wrong type, NaN or infinity, or a fraction where a whole number is needed.

    Examples
    --------
    >>> json_value("ball_count", 9.0, "int"), json_value("load_n", 2, "float")
    (9, 2.0)
    >>> json_value("load_n", True, "float")
    Traceback (most recent call last):
    ...
    engine.design.ParameterError: load_n: expected a number, got bool True
    """
    if kind == "str":
        if not isinstance(value, str):
            raise ParameterError(key, f"expected a string, got {type(value).__name__}")
        return value
    if kind == "float?" and value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(key, f"expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise ParameterError(key, f"expected a finite number, got {value!r}")
    if kind == "int":
        if int(value) != value:
            raise ParameterError(key, f"expected a whole number, got {value!r}")
        return int(value)
    return float(value)


def validate_design(design: BearingDesign) -> BearingDesign:
    """Refuse physically impossible designs, naming the JSON key at fault.

    Examples
    --------
    >>> validate_design(BearingDesign(ball_count=2))
    Traceback (most recent call last):
    ...
    engine.design.ParameterError: ball_count: needs at least 3 balls
    """
    checks = [
        ("ball_count", design.ball_count >= 3, "needs at least 3 balls"),
        ("ball_diameter_mm", design.ball_diameter > 0, "must be > 0"),
        (
            "pitch_diameter_mm",
            design.pitch_diameter > design.ball_diameter,
            "must be larger than ball_diameter_mm",
        ),
        (
            "contact_angle_deg",
            0 <= design.contact_angle < math.pi / 2,
            "must be in [0, 90) degrees",
        ),
        ("bearing_mass_g", design.bearing_mass > 0, "must be > 0"),
        ("rotor_mass_g", design.rotor_mass >= 0, "must be >= 0"),
        ("youngs_modulus_gpa", design.youngs_modulus > 0, "must be > 0"),
        ("poisson_ratio", 0 <= design.poisson_ratio < 0.5, "must be in [0, 0.5)"),
        ("groove_conformity_inner", design.groove_conformity_inner > 0.5, "must be > 0.5"),
        ("groove_conformity_outer", design.groove_conformity_outer > 0.5, "must be > 0.5"),
        ("radial_clearance_um", design.radial_clearance >= 0, "must be >= 0"),
        ("load_n", design.load >= 0, "must be >= 0"),
        (
            "contact_stiffness_n_per_m1_5",
            design.contact_stiffness is None or design.contact_stiffness > 0,
            "must be > 0 (or null: from geometry)",
        ),
    ]
    for key, ok, message in checks:
        if not ok:
            raise ParameterError(key, message)
    return design


def design_from_json(data: dict[str, Any] | None) -> BearingDesign:
    """Build a design from its JSON form; missing keys take the Table 1 defaults.

    Raises
    ------
    ParameterError
        Unknown key, wrong type or impossible value; the message names the key.

    Examples
    --------
    The CWRU drive-end bearing (SKF 6205), the rest from Table 1:

    >>> design = design_from_json(
    ...     {"ball_count": 9, "ball_diameter_mm": 7.94, "pitch_diameter_mm": 39.04}
    ... )
    >>> design.ball_count, round(design.ball_diameter, 8)
    (9, 0.00794)
    >>> design_from_json({"balls": 9})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    engine.design.ParameterError: balls: unknown key; known keys: ball_count, ...
    """
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ParameterError("design", "expected a JSON object")
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key not in _JSON_FIELDS:
            raise ParameterError(key, f"unknown key; known keys: {', '.join(DESIGN_JSON_KEYS)}")
        attr, factor, kind = _JSON_FIELDS[key]
        value = json_value(key, value, kind)
        values[attr] = value * factor if isinstance(value, float) else value
    return validate_design(BearingDesign(**values))


def design_to_json(design: BearingDesign) -> dict[str, Any]:
    """The JSON form of a design (inverse of :func:`design_from_json`).

    Examples
    --------
    >>> data = design_to_json(BearingDesign())
    >>> data["ball_diameter_mm"], data["contact_angle_deg"]
    (1.588, 10.4)
    >>> design_to_json(design_from_json(data)) == data
    True
    """
    out: dict[str, Any] = {}
    for key, (attr, factor, kind) in _JSON_FIELDS.items():
        value = getattr(design, attr)
        if kind in ("float", "float?") and value is not None:
            value = float(value) / factor
            value = float(f"{value:.12g}")  # drop float noise of the unit round trip
        out[key] = value
    return out


assert {f.name for f in fields(BearingDesign)} == {a for a, _, _ in _JSON_FIELDS.values()}
