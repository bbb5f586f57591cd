"""A small lot zip made in memory, for the tests of jobs and of concurrent ingest.

Shared by ``tests/app/jobs`` and ``tests/concurrency``: a helper module, so no test
module imports another.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Sequence

import numpy as np

FS = 10_000.0
"""The sample rate of its recordings [Hz] (in the manifest's sample_rate_hz column)."""


def lot_zip(
    n_bearings: int = 3, speeds: Sequence[float] = (3815.0, 3960.0), bad: bool = False
) -> bytes:
    """A lot zip of ``n_bearings`` bearings (``Z0`` a nominal reference, the others to
    screen), one ``.f32`` recording per bearing and speed; ``bad``: Z0's first recording
    holds a NaN (the ingest job refuses it and stores the others)."""
    rng = np.random.default_rng(0)
    rows = ["serial,speed_rpm,file,sample_rate_hz,role,grease_fraction"]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for b in range(n_bearings):
            for s in speeds:
                name = f"rec/Z{b}_{s:g}.f32"
                x = rng.normal(scale=1 + b, size=2048).astype("<f4")
                if bad and b == 0 and s == speeds[0]:
                    x[5] = np.nan
                zf.writestr(name, x.tobytes())
                role = "reference,1.0" if b == 0 else "unknown,"
                rows.append(f"Z{b},{s:g},{name},{FS:g},{role}")
        zf.writestr("manifest.csv", "\n".join(rows) + "\n")
    return buf.getvalue()
