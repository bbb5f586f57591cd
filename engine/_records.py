"""Records of samples as the signal features take them: 1-D, or along an axis (engine.signals)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["as_record", "as_records", "float_or_array"]


def as_record(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """One record as a 1-D float array with at least two samples."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"expected a 1-D record, got shape {x.shape}")
    if x.size < 2:
        raise ValueError(f"a record needs at least 2 samples, got {x.size}")
    return x


def as_records(x: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
    """Records along ``axis`` as a float array with that axis last, at least 2 samples each.

    C-contiguous (a copy only when ``axis`` is not already last), so that every
    record is reduced along contiguous memory exactly as a 1-D record is.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        raise ValueError("expected an array of samples, got a scalar")
    x = np.ascontiguousarray(np.moveaxis(x, axis, -1))
    if x.shape[-1] < 2:
        raise ValueError(f"a record needs at least 2 samples, got {x.shape[-1]}")
    return x


def float_or_array(value: NDArray[np.float64]) -> float | NDArray[np.float64]:
    """A Python float for the value of one 1-D record, else the array of values."""
    value = np.asarray(value)
    return float(value) if value.ndim == 0 else value
