"""Writes the small hostile files of this folder (run once; the files are committed).

``python tests/data/hostile/make_corpus.py`` rewrites them byte for byte (fixed seeds).
The large attacks are not files here: cases.json names a recipe of
``tests/reliability/bombs.py`` and the test makes them in its temp dir.
"""

from __future__ import annotations

import io
import struct
import zipfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RNG = np.random.default_rng(14)
GOOD = RNG.normal(size=4096).astype("<f4").tobytes()
MANIFEST = "serial,speed_rpm,file,sample_rate_hz\n"


def _zip(files: dict[str, bytes], **info_kw) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zi = zipfile.ZipInfo(name)
            zi.compress_type = info_kw.get(name, zipfile.ZIP_DEFLATED)
            zf.writestr(zi, data)
    return buf.getvalue()


def _wav(
    rate: int, data: bytes, *, fmt: int = 1, bits: int = 16, data_size: int | None = None
) -> bytes:
    fmt_chunk = struct.pack("<HHIIHH", fmt, 1, rate, rate * bits // 8, bits // 8, bits)
    size = len(data) if data_size is None else data_size
    body = (
        b"WAVE"
        + b"fmt "
        + struct.pack("<I", 16)
        + fmt_chunk
        + b"data"
        + struct.pack("<I", size)
        + data
    )
    return b"RIFF" + struct.pack("<I", 4 + len(body)) + body


def _npy(header: str, data: bytes) -> bytes:
    head = header.encode("latin-1")
    pad = 64 - (10 + len(head) + 1) % 64
    head += b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(head)) + head + data


def _encrypted_zip() -> bytes:
    data = bytearray(
        _zip({"manifest.csv": (MANIFEST + "B1,3000,a.f32,25600\n").encode(), "a.f32": GOOD})
    )
    for sig, flag_at in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        pos = data.find(sig)
        while pos != -1:
            data[pos + flag_at] |= 0x01  # "encrypted"
            pos = data.find(sig, pos + 4)
    return bytes(data)


FILES: dict[str, bytes] = {
    # CSV
    "empty.csv": b"",
    "words.csv": b"time,accel\nzero,one\ntwo,three\n" * 20,
    "nan.csv": b"accel\n" + b"nan\n" * 3000,
    "inf.csv": b"accel\n" + b"1.0\ninf\n" * 1500,
    "ragged.csv": b"t,a\n0,1\n1,2,3\n2\n" * 500,
    "binary.csv": RNG.bytes(8192),
    "latin1.csv": "accélération\n".encode("latin-1") + b"1.0\n" * 3000,
    "one_sample.csv": b"accel\n1.0\n",
    "long_line.csv": b"1.0," * 5000 + b"\n",
    "header_only.csv": b"time,accel\n",
    # WAV
    "truncated.wav": b"RIFF\x24\x00\x00\x00WAVEfmt ",
    "zero_rate.wav": _wav(0, GOOD[:4096]),
    "lying_data_size.wav": _wav(25600, GOOD[:200], data_size=0xFFFFFFF0),
    "not_riff.wav": b"this is not a wav file\n" * 10,
    "mp3_in_wav.wav": _wav(25600, GOOD[:4096], fmt=0x55),
    # NPY
    "bad_magic.npy": b"\x93NUMPZ" + GOOD[:512],
    "huge_shape.npy": _npy(
        "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000000,), }", GOOD[:64]
    ),
    "object_dtype.npy": _npy(
        "{'descr': '|O', 'fortran_order': False, 'shape': (3,), }", b"\x80\x04N." * 3
    ),
    "code_header.npy": _npy("__import__('os').system('touch /tmp/pwned-by-npy')", GOOD[:64]),
    "three_dims.npy": _npy(
        "{'descr': '<f4', 'fortran_order': False, 'shape': (4, 4, 256), }", GOOD
    ),
    # F32 / unknown
    "odd_length.f32": GOOD[:4095],
    "all_nan.f32": np.full(4096, np.nan, dtype="<f4").tobytes(),
    "tiny.f32": GOOD[:4],
    # TDMS / MAT
    "garbage.tdms": RNG.bytes(4096),
    "lying_segment.tdms": b"TDSm" + struct.pack("<iIQQ", 0xE, 4713, 2**62, 2**61) + RNG.bytes(64),
    "garbage.mat": RNG.bytes(4096),
    "hdf5_signature.mat": b"MATLAB 7.3 MAT-file".ljust(512, b" ")
    + b"\x89HDF\r\n\x1a\n"
    + RNG.bytes(256),
    "empty_header.mat": b"MATLAB 5.0 MAT-file".ljust(124, b" ") + b"\x00\x01IM",
    # Lot zips
    "not_a_zip.zip": b"PK\x03\x04" + RNG.bytes(200),
    "no_manifest.zip": _zip({"a.f32": GOOD}),
    "traversal_member.zip": _zip(
        {
            "manifest.csv": (MANIFEST + "B1,3000,a.f32,25600\n").encode(),
            "a.f32": GOOD,
            "../../evil.f32": GOOD,
        }
    ),
    "absolute_member.zip": _zip(
        {"manifest.csv": (MANIFEST + "B1,3000,/etc/passwd,25600\n").encode(), "/etc/passwd": GOOD}
    ),
    "manifest_names_missing.zip": _zip(
        {"manifest.csv": (MANIFEST + "B1,3000,missing.f32,25600\n").encode(), "a.f32": GOOD}
    ),
    "manifest_traversal.zip": _zip(
        {"manifest.csv": (MANIFEST + "B1,3000,../a.f32,25600\n").encode(), "a.f32": GOOD}
    ),
    "encrypted.zip": _encrypted_zip(),
    "bzip2_member.zip": _zip(
        {"manifest.csv": (MANIFEST + "B1,3000,a.f32,25600\n").encode(), "a.f32": GOOD},
        **{"a.f32": zipfile.ZIP_BZIP2},
    ),
    "latin1_manifest.zip": _zip(
        {"manifest.csv": "numéro,speed_rpm,file\n".encode("latin-1"), "a.f32": GOOD}
    ),
    "two_manifests.zip": _zip(
        {"x/manifest.csv": MANIFEST.encode(), "y/manifest.csv": MANIFEST.encode()}
    ),
    "truncated.zip": _zip(
        {"manifest.csv": (MANIFEST + "B1,3000,a.f32,25600\n").encode(), "a.f32": GOOD}
    )[:300],
    "empty_manifest.zip": _zip({"manifest.csv": MANIFEST.encode(), "a.f32": GOOD}),
    "rig_reference.zip": _zip(
        {
            "manifest.csv": b"serial,speed_rpm,file,sample_rate_hz,role,grease_fraction\nB9,3000,a.f32,25600,reference,1\n",
            "a.f32": GOOD,
        }
    ),
    "bad_serial.zip": _zip(
        {"manifest.csv": (MANIFEST + "../B1,3000,a.f32,25600\n").encode(), "a.f32": GOOD}
    ),
}


def main() -> None:
    """Write every file of :data:`FILES` next to this script."""
    for name, data in FILES.items():
        (HERE / name).write_bytes(data)
    print(f"wrote {len(FILES)} files to {HERE}")


if __name__ == "__main__":
    main()
