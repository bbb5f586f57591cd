"""NumPy ``.npy`` recordings: one numeric vector (N, 1xN or Nx1), read in place; no rate stored."""

from __future__ import annotations

import io
import math

import numpy as np
from numpy.lib import format as npy_format

from app.recordings.formats._decoded import Decoded, RecordingError, vector_or_none


def decode(data: bytes) -> Decoded:
    """The vector of a .npy file (the file stores no sample rate).

    Parameters
    ----------
    data : bytes
        The file's bytes, as written by ``numpy.save``.

    Returns
    -------
    Decoded
        The samples as stored (a view into ``data``), ``rate_hz`` None.

    Raises
    ------
    RecordingError
        No NumPy header, cut short, Python objects, or not one vector.
    """
    if not data.startswith(b"\x93NUMPY"):
        raise RecordingError(
            "This is not a .npy file (it lacks the NumPy header). Save it with numpy.save, or "
            "send it with its real format's extension or content type."
        )
    try:
        arr = _npy_array(data)
    except (ValueError, EOFError) as exc:
        raise RecordingError(
            f"The .npy file cannot be read ({exc}). It is cut short or holds Python objects; "
            f"save a plain numeric array with numpy.save."
        ) from None
    vec = vector_or_none(arr)
    if vec is None:
        raise RecordingError(
            f"The .npy file holds an array of shape {arr.shape} and type {arr.dtype}; a "
            f"recording is one numeric vector (N, 1xN or Nx1). Save one channel."
        )
    return Decoded(vec, None, None)


def _npy_array(data: bytes) -> np.ndarray:
    """The array of a .npy file, read in place from the bytes (np.load would copy them twice)."""
    head = io.BytesIO(data[: 1 << 16])
    version = npy_format.read_magic(head)
    if version == (1, 0):
        shape, fortran, dtype = npy_format.read_array_header_1_0(head)
    elif version in ((2, 0), (3, 0)):
        shape, fortran, dtype = npy_format.read_array_header_2_0(head)
    else:
        raise ValueError(f"unknown .npy version {version}")
    if dtype.hasobject:
        raise ValueError("the array holds Python objects")
    count = math.prod(shape)
    offset = head.tell()
    if len(data) - offset < count * dtype.itemsize:
        raise ValueError(
            f"the header announces {count} values but only {len(data) - offset} bytes follow"
        )
    flat = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return flat.reshape(shape, order="F" if fortran else "C")
