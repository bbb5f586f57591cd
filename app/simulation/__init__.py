"""The one lot simulator: the demo, the tests and the benchmarks make their lots with it.

:func:`simulate_lot` draws a lot's bearings (references of known grease,
bearings to screen, borderline ones) and measures them by the model in one
batch; :func:`write_lot_zip` / :func:`lot_zip_bytes` write it in the lot format
(``manifest.csv`` + recordings, read by ``app.recordings.formats``).
:func:`write_test_lot`, :func:`make_test_lot` and :func:`lot_measurements` are
the same with the tests' settings (:data:`FAST_PARAMS`, :data:`TEST_SCATTER`).

Why it lives in ``app``: ``bearing-screen demo`` needs it, and ``tests/`` is
not installed. :mod:`app.simulation.demo` builds the demo from it.
"""

from app.simulation._family_lots import lot_from_family
from app.simulation._lot import (
    NOMINAL,
    UNDER,
    Scatter,
    SerialNames,
    SimulatedBearing,
    SimulatedLot,
    SimulatedRecording,
    simulate_lot,
)
from app.simulation._testing import (
    FAST_PARAMS,
    LOT_SPEEDS_RPM,
    TEST_SCATTER,
    TEST_SERIALS,
    LotZip,
    lot_measurements,
    make_test_lot,
    write_test_lot,
)
from app.simulation._zip import (
    FORMATS,
    MANIFEST_COLUMNS,
    encode_recording,
    lot_zip_bytes,
    recording_formats,
    write_lot_zip,
)

__all__ = [
    "FAST_PARAMS",
    "FORMATS",
    "LOT_SPEEDS_RPM",
    "MANIFEST_COLUMNS",
    "NOMINAL",
    "TEST_SCATTER",
    "TEST_SERIALS",
    "UNDER",
    "LotZip",
    "Scatter",
    "SerialNames",
    "SimulatedBearing",
    "SimulatedLot",
    "SimulatedRecording",
    "encode_recording",
    "lot_from_family",
    "lot_measurements",
    "lot_zip_bytes",
    "make_test_lot",
    "recording_formats",
    "simulate_lot",
    "write_lot_zip",
    "write_test_lot",
]
