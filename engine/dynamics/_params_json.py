"""The JSON form of the model parameters (the params of ``simulate --params`` and the API)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from engine.design import BearingDesign, ParameterError, json_value
from engine.dynamics._model import FS_SIM_HZ, Housing, ModelParams
from engine.dynamics._modes import housing_from_modal

__all__ = ["PARAMS_JSON_KEYS", "params_from_json", "params_to_json"]

_PARAM_FIELDS: dict[str, tuple[str, float]] = {
    "contact_damping_factor": ("contact_damping_factor", 1.0),
    "shaft_stiffness_n_per_m": ("shaft_stiffness", 1.0),
    "shaft_damping_n_s_per_m": ("shaft_damping", 1.0),
    "second_bearing_phase_rad": ("second_bearing_phase", 1.0),
    "fs_sim_hz": ("fs_sim", 1.0),
    "settle_s": ("settle", 1.0),
    "record_s": ("record", 1.0),
}
PARAMS_JSON_KEYS: tuple[str, ...] = (*_PARAM_FIELDS, "housing", "band_hz")


def _housing_from_json(data: Any, design: BearingDesign, params: ModelParams) -> Housing | None:
    """The three housing forms of the params JSON."""
    if data is None:
        return None
    if not isinstance(data, dict):
        raise ParameterError("housing", "expected an object or null")
    keys = set(data)
    modal = {"mass_g", "natural_frequency_hz", "damping_ratio"}
    direct = {"mass_g", "stiffness_n_per_m", "damping_n_s_per_m"}
    for key in keys - modal - direct:
        raise ParameterError(
            f"housing.{key}",
            "unknown key; give mass_g with either "
            "natural_frequency_hz and damping_ratio, or stiffness_n_per_m and damping_n_s_per_m",
        )
    values = {k: json_value(f"housing.{k}", v, "float") for k, v in data.items()}
    if keys == modal:
        return housing_from_modal(
            design,
            params,
            values["mass_g"] * 1e-3,
            values["natural_frequency_hz"],
            values["damping_ratio"],
        )
    if keys == direct:
        for key in direct:
            if values[key] < 0 or (key != "damping_n_s_per_m" and values[key] == 0):
                raise ParameterError(
                    f"housing.{key}",
                    "must be > 0" if key != "damping_n_s_per_m" else "must be >= 0",
                )
        return Housing(
            values["mass_g"] * 1e-3, values["stiffness_n_per_m"], values["damping_n_s_per_m"]
        )
    raise ParameterError(
        "housing",
        "give mass_g with either natural_frequency_hz and damping_ratio, "
        "or stiffness_n_per_m and damping_n_s_per_m",
    )


def params_from_json(data: dict[str, Any] | None, design: BearingDesign) -> ModelParams:
    """Build model parameters from their JSON form; missing keys take the defaults.

    ``housing`` may be ``{"mass_g", "natural_frequency_hz", "damping_ratio"}``
    (k_h found as docs/MODEL.md section 5 says, for ``design``),
    ``{"mass_g", "stiffness_n_per_m", "damping_n_s_per_m"}``, or null (fixed
    outer races); missing, it is docs/MODEL.md's default housing.

    Raises
    ------
    ParameterError
        Unknown key, wrong type or impossible value; the message names the key.

    Examples
    --------
    >>> from engine.design import BearingDesign
    >>> params = params_from_json({"fs_sim_hz": 100e3, "housing": None}, BearingDesign())
    >>> params.fs_sim, params.housing
    (100000.0, None)
    >>> params_from_json({"fs_sim_hz": 0}, BearingDesign())
    Traceback (most recent call last):
    ...
    engine.design.ParameterError: fs_sim_hz: must be > 0
    """
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ParameterError("params", "expected a JSON object")
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key in ("housing", "band_hz"):
            continue
        if key not in _PARAM_FIELDS:
            raise ParameterError(key, f"unknown key; known keys: {', '.join(PARAMS_JSON_KEYS)}")
        attr, _unit = _PARAM_FIELDS[key]
        values[attr] = json_value(
            key, value, "float?" if key == "second_bearing_phase_rad" else "float"
        )
    for key, ok, message in (
        ("contact_damping_factor", values.get("contact_damping_factor", 0) >= 0, "must be >= 0"),
        ("shaft_stiffness_n_per_m", values.get("shaft_stiffness", 0) >= 0, "must be >= 0"),
        ("shaft_damping_n_s_per_m", values.get("shaft_damping", 0) >= 0, "must be >= 0"),
        ("fs_sim_hz", values.get("fs_sim", 1) > 0, "must be > 0"),
        ("settle_s", values.get("settle", 0) >= 0, "must be >= 0"),
        ("record_s", values.get("record", 1) > 0, "must be > 0"),
    ):
        if not ok:
            raise ParameterError(key, message)
    if "band_hz" in data:
        band = data["band_hz"]
        if band is not None:
            if not isinstance(band, list | tuple) or len(band) != 2:
                raise ParameterError("band_hz", "expected [lo, hi] in Hz, or null")
            lo, hi = (json_value("band_hz", b, "float") for b in band)
            fs = values.get("fs_sim", FS_SIM_HZ)
            if not 0 < lo < hi < fs / 2:
                raise ParameterError("band_hz", f"needs 0 < lo < hi < fs_sim_hz / 2 = {fs / 2:g}")
            band = (lo, hi)
        values["band"] = band
    params = ModelParams(**values)
    if "housing" in data:
        params = replace(params, housing=_housing_from_json(data["housing"], design, params))
    return params


def params_to_json(params: ModelParams) -> dict[str, Any]:
    """The JSON form of the parameters actually used (housing as mass/stiffness/damping).

    Examples
    --------
    >>> from engine.design import BearingDesign
    >>> from engine.dynamics import DEFAULT_PARAMS
    >>> data = params_to_json(DEFAULT_PARAMS)
    >>> data["fs_sim_hz"], data["housing"]["mass_g"]
    (50000.0, 10.0)
    >>> params_from_json(data, BearingDesign()) == DEFAULT_PARAMS
    True
    """
    out: dict[str, Any] = {key: getattr(params, attr) for key, (attr, _) in _PARAM_FIELDS.items()}
    h = params.housing
    out["housing"] = (
        None
        if h is None
        else {
            "mass_g": h.mass * 1e3,
            "stiffness_n_per_m": h.stiffness,
            "damping_n_s_per_m": h.damping,
        }
    )
    out["band_hz"] = None if params.band is None else list(params.band)
    return out
