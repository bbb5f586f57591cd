"""Hostile zips made at test time from small recipes (nothing large is committed or kept).

Each recipe streams its member through zlib 1 MiB at a time, so making a 512 MiB bomb
costs the test process a few MB and the disk the compressed size (under 1 MB).
"""

from __future__ import annotations

import random
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

MANIFEST = "manifest.csv"


def _stream_member(zf: zipfile.ZipFile, name: str, chunk: bytes, total: int, **kw: Any) -> None:
    info = zipfile.ZipInfo(name)
    info.compress_type = kw.get("compress_type", zipfile.ZIP_DEFLATED)
    with zf.open(info, "w", force_zip64=total > 2**31 - 1) as out:
        left = total
        while left > 0:
            piece = chunk if left >= len(chunk) else chunk[:left]
            out.write(piece)
            left -= len(piece)


def big_member(path: Path, member_bytes: int, *, name: str = "big.f32") -> Path:
    """A lot whose one recording is ``member_bytes`` of zero samples (the 512 MiB .f32 attack)."""
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(MANIFEST, f"serial,speed_rpm,file,sample_rate_hz\nB1,3000,{name},25600\n")
        _stream_member(zf, name, bytes(1 << 20), member_bytes)
    return path


def long_manifest(path: Path, lines: int) -> Path:
    """A lot whose manifest has ``lines`` lines naming one small file (the 3.1 M-line attack)."""
    line = b"B1,3000,a.f32,25600\n"
    with zipfile.ZipFile(path, "w", compresslevel=1) as zf:
        zf.writestr("a.f32", bytes(4 * 4096))
        per_chunk = (1 << 20) // len(line)
        header = b"serial,speed_rpm,file,sample_rate_hz\n"
        info = zipfile.ZipInfo(MANIFEST)
        info.compress_type = zipfile.ZIP_DEFLATED
        with zf.open(info, "w", force_zip64=lines * len(line) > 2**31 - 1) as out:
            out.write(header)
            left = lines
            while left > 0:
                n = min(left, per_chunk)
                out.write(line * n)
                left -= n
    return path


def lying_manifest(path: Path, inflated_bytes: int, declared_bytes: int = 57) -> Path:
    """A lot whose manifest declares ``declared_bytes`` but inflates to ``inflated_bytes``.

    The zip is written honestly, then both size fields (local header and central
    directory) are overwritten with ``declared_bytes``.
    """
    long_manifest(path, max(1, inflated_bytes // 20))
    return patch_sizes(path, MANIFEST, declared_bytes)


def patch_sizes(path: Path, name: str, declared: int) -> Path:
    """Overwrite the member's uncompressed size in its local header and central directory
    entry (no zip64: the honest size stays under 2 GiB)."""
    data = bytearray(path.read_bytes())
    encoded = name.encode()
    for signature, size_at, name_len_at, name_at in (
        (b"PK\x03\x04", 22, 26, 30),
        (b"PK\x01\x02", 24, 28, 46),
    ):
        pos = data.find(signature)
        while pos != -1:
            name_len = struct.unpack_from("<H", data, pos + name_len_at)[0]
            if data[pos + name_at : pos + name_at + name_len] == encoded:
                struct.pack_into("<I", data, pos + size_at, declared)
            pos = data.find(signature, pos + 4)
    path.write_bytes(bytes(data))
    return path


def ratio_bomb(path: Path, member_bytes: int = 32 << 20) -> Path:
    """A recording of ``member_bytes`` zeros (under the member limit) deflated some 1000:1."""
    return big_member(path, member_bytes, name="zeros.f32")


def bzip2_member(path: Path) -> Path:
    """A lot whose recording is bzip2-compressed (its reads are unbounded)."""
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(MANIFEST, "serial,speed_rpm,file,sample_rate_hz\nB1,3000,a.f32,25600\n")
        zf.writestr(zipfile.ZipInfo("a.f32"), bytes(4 * 4096), compress_type=zipfile.ZIP_BZIP2)
    return path


def one_file_many_lines(path: Path, lines: int, member_bytes: int = 1 << 20) -> Path:
    """A lot naming one incompressible ``member_bytes`` file on ``lines`` lines."""
    noise = random.Random(0).randbytes(member_bytes)
    with zipfile.ZipFile(path, "w") as zf:
        rows = "".join(f"B{i},3000,r.f32,25600\n" for i in range(lines))
        zf.writestr(MANIFEST, "serial,speed_rpm,file,sample_rate_hz\n" + rows)
        zf.writestr("r.f32", noise)
    return path


def valid_lot(path: Path, serial: str = "B0") -> Path:
    """A small lot that ingests (one second of noise at 25.6 kHz)."""
    noise = np.random.default_rng(0).normal(size=25_600).astype("<f4").tobytes()
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(MANIFEST, f"serial,speed_rpm,file,sample_rate_hz\n{serial},3000,ok.f32,25600\n")
        zf.writestr("ok.f32", noise)
    return path


def mat_zlib_bomb(path: Path, n_values: int = 50_000_000) -> Path:
    """A MATLAB 5 file of one compressed float32 vector of ``n_values`` zeros (200 MB inflated,
    some 200 kB on disk), written element by element (MAT-File Format, "Data Element Format")."""

    def tag(kind: int, size: int) -> bytes:
        return struct.pack("<II", kind, size)

    flags = tag(6, 8) + struct.pack("<II", 7, 0)  # miUINT32: mxSINGLE_CLASS
    dims = tag(5, 8) + struct.pack("<ii", n_values, 1)  # miINT32
    name = tag(1, 1) + b"x" + bytes(7)  # miINT8, padded to 8
    real_size = 4 * n_values
    inner = len(flags) + len(dims) + len(name) + 8 + real_size + (-real_size % 8)
    deflate = zlib.compressobj(6)
    stream = [deflate.compress(tag(14, inner) + flags + dims + name + tag(7, real_size))]
    zeros = bytes(1 << 20)
    left = real_size + (-real_size % 8)
    while left > 0:
        stream.append(deflate.compress(zeros[: min(left, len(zeros))]))
        left -= len(zeros)
    stream.append(deflate.flush())
    compressed = b"".join(stream)
    header = (
        b"MATLAB 5.0 MAT-file, hostile".ljust(116) + bytes(8) + struct.pack("<H", 0x0100) + b"IM"
    )
    path.write_bytes(header + tag(15, len(compressed)) + compressed)
    return path
