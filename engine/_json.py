"""JSON has no NaN or infinity: the one conversion of results to JSON-safe values.

The engine's ``to_json`` methods and the service's responses both use it, so a
value missing for lack of data is ``null`` everywhere.
"""

from __future__ import annotations

import math
from typing import Any, overload

import numpy as np


def finite_or_none(value: Any) -> float | None:
    """``value`` as a finite float, or None (None, NaN, infinity, not a number at all).

    Examples
    --------
    >>> finite_or_none("2.5"), finite_or_none(float("nan")), finite_or_none(None)
    (2.5, None, None)
    """
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


@overload
def finite_json(value: dict[Any, Any]) -> dict[str, Any]: ...
@overload
def finite_json(value: list[Any] | tuple[Any, ...] | np.ndarray) -> list[Any]: ...
@overload
def finite_json(value: float | str | np.generic | None) -> float | int | str | bool | None: ...


def finite_json(value: Any) -> Any:
    """Recursively: numpy scalars and arrays to Python, NaN/inf to None, tuples to lists,
    keys to str.

    Examples
    --------
    >>> finite_json({"r": np.float64("nan"), 1: (np.int64(2), float("inf"))})
    {'r': None, '1': [2, None]}
    """
    if isinstance(value, dict):
        return {str(k): finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return [finite_json(v) for v in value.tolist()]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return finite_or_none(value)
    return value
