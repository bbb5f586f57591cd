"""Turn the bytes of a recording, or a lot zip and its manifest, into samples.

Pure functions: no database, no network, no files written. The offline CLI
(``bearing-screen screen``, ``inspect``) and the service share them
(docs/INTERFACES.md). Every refusal is a :class:`RecordingError` (or, for the
lot zip, a :class:`LotError` / :class:`LotZipError`) whose message says what
is wrong and how to fix it, in words a QA technician can act on.

One module per format (:mod:`~app.recordings.formats.csv`, ``wav``, ``npy``,
``f32`` (raw float32), ``tdms``, ``mat``), each with a ``decode`` of the
bytes; :mod:`~app.recordings.formats.recording` picks the format and applies
the checks they share; :mod:`~app.recordings.formats.manifest` reads a lot's
manifest.csv and :mod:`~app.recordings.formats.lot_zip` the lot zip. Use the
names exported here.
"""

from __future__ import annotations

from app.recordings.formats._decoded import (
    G_M_S2,
    MIN_SAMPLES,
    ParsedRecording,
    RecordingError,
    units_factor,
)
from app.recordings.formats.lot_zip import DEFAULT_MAX_MEMBER_BYTES, LotEntry, iter_lot_zip
from app.recordings.formats.manifest import (
    MANIFEST_NAME,
    MAX_REPEAT,
    MAX_SPEED_RPM,
    LotError,
    LotZipError,
    ManifestRow,
    read_lot_manifest,
)
from app.recordings.formats.recording import (
    CONTENT_TYPES,
    EXTENSIONS,
    FORMAT_CONTENT_TYPES,
    detect_format,
    parse_recording,
)
from app.recordings.formats.zip_limits import ZipLimitError, ZipLimits, check_named_members

__all__ = [
    "CONTENT_TYPES",
    "FORMAT_CONTENT_TYPES",
    "DEFAULT_MAX_MEMBER_BYTES",
    "EXTENSIONS",
    "G_M_S2",
    "MANIFEST_NAME",
    "MAX_REPEAT",
    "MAX_SPEED_RPM",
    "MIN_SAMPLES",
    "LotEntry",
    "LotError",
    "LotZipError",
    "ManifestRow",
    "ParsedRecording",
    "ZipLimitError",
    "ZipLimits",
    "check_named_members",
    "RecordingError",
    "detect_format",
    "iter_lot_zip",
    "parse_recording",
    "read_lot_manifest",
    "units_factor",
]
