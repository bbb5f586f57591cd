"""What a lot zip may make the service unpack: member and manifest sizes, lines, ratio.

A zip's declared sizes are the sender's word. Python's ``zipfile`` stops a member at
its declared size, but ``ZipFile.read`` asks zlib for up to 2 GiB at once before it
cuts, so a 57-byte manifest that inflates to 1.9 GB cost 2 GB of memory.
Here a member is read in 1 MiB pieces, the bytes that actually come out are counted,
and the reading stops past the limit or past the compression ratio: at most one
piece over the limit is ever in memory. Only stored and deflated members are read
(bzip2 and LZMA inflate a whole read at once, without a bound).
"""

from __future__ import annotations

import zipfile
from dataclasses import asdict, dataclass
from typing import Any

CHUNK_BYTES = 1 << 20
"""How much is inflated at a time [bytes]."""
READABLE_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}
"""The compressions read (others inflate without a bound)."""


class LotZipError(ValueError):
    """A lot zip that cannot be read at all (not a zip, no manifest, unreadable manifest)."""

    def __init__(
        self,
        message: str,
        file: str | None = None,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.row = row
        self.column = column


@dataclass(frozen=True)
class ZipLimits:
    """The bounds of one lot zip (each refusal names the setting that changes it).

    Parameters
    ----------
    max_member_bytes
        Largest recording inflated [bytes] (``BEARING_SCREEN_MAX_MEMBER_MIB``).
    max_manifest_bytes
        Largest manifest.csv inflated [bytes] (``BEARING_SCREEN_MAX_MANIFEST_MIB``).
    max_manifest_lines
        Most lines in manifest.csv (``BEARING_SCREEN_MAX_MANIFEST_LINES``).
    max_ratio
        Largest inflated/compressed ratio of a member over 1 MiB (``BEARING_SCREEN_MAX_ZIP_RATIO``).
    max_lot_bytes
        Most bytes the manifest's lines may name in all, a file named twice counted twice
        [bytes] (``BEARING_SCREEN_MAX_LOT_MIB``).
    """

    max_member_bytes: int = 64 << 20
    max_manifest_bytes: int = 8 << 20
    max_manifest_lines: int = 100_000
    max_ratio: float = 200.0
    max_lot_bytes: int = 16 << 30

    def as_payload(self) -> dict[str, Any]:
        """The limits as a job payload's JSON (the worker applies the ones in force at upload)."""
        return asdict(self)

    @classmethod
    def from_payload(cls, value: dict[str, Any] | None) -> ZipLimits:
        """The limits a payload carries (the defaults when it has none: older jobs)."""
        return cls(**value) if value else cls()


class ZipLimitError(LotZipError):
    """A member or manifest past one of :class:`ZipLimits` (413 at upload)."""


def _mib(n: float) -> str:
    return f"{n / 2**20:.3g} MiB"


def refuse_method(info: zipfile.ZipInfo) -> str | None:
    """Why the member cannot be read safely (its compression), or None."""
    if info.compress_type in READABLE_METHODS:
        return None
    return (
        f"{info.filename!r} is compressed with method {info.compress_type} (not stored or "
        "deflate, which are all the service unpacks); zip the lot again with the standard "
        "deflate compression"
    )


def refuse_declared(
    info: zipfile.ZipInfo, limits: ZipLimits, *, limit: int, setting: str
) -> str | None:
    """Why the member's *declared* sizes are refused at once (size, ratio), or None.

    The declared sizes only serve to refuse early: :func:`read_bounded` counts the
    bytes that actually come out.
    """
    if info.file_size > limit:
        return (
            f"{info.filename!r} is {_mib(info.file_size)} uncompressed, over the limit of "
            f"{_mib(limit)} ({setting}); split it, or ask the administrator to raise {setting}"
        )
    return _ratio_problem(info, info.file_size, limits)


def _ratio_problem(info: zipfile.ZipInfo, inflated: int, limits: ZipLimits) -> str | None:
    if inflated <= CHUNK_BYTES:
        return None  # a small member is harmless whatever its ratio
    ratio = inflated / max(1, info.compress_size)
    if ratio <= limits.max_ratio:
        return None
    return (
        f"{info.filename!r} inflates {ratio:.0f} times its compressed size, over the limit of "
        f"{limits.max_ratio:g} (BEARING_SCREEN_MAX_ZIP_RATIO): a zip bomb, or padding; "
        "zip the real recordings"
    )


def read_bounded(
    zf: zipfile.ZipFile,
    info: zipfile.ZipInfo,
    limits: ZipLimits,
    *,
    limit: int,
    setting: str,
    check_ratio: bool = True,
) -> bytes:
    """The member's bytes, inflated 1 MiB at a time and counted as they come.

    Parameters
    ----------
    zf, info
        The open zip and the member.
    limits
        Gives the ratio limit.
    limit
        Most bytes the member may inflate to [bytes].
    setting
        The environment variable that sets ``limit`` (named in the refusal).
    check_ratio
        Refuse past ``limits.max_ratio`` too (not for a manifest: its few MiB are bounded
        anyway, and repetitive lines compress well).

    Returns
    -------
    bytes

    Raises
    ------
    ZipLimitError
        Past ``limit`` or the ratio, whatever the member declares.
    LotZipError
        A compression that is not read (bzip2, LZMA: no bound on one read).
    """
    problem = refuse_method(info)
    if problem:
        raise LotZipError(problem, file=info.filename)
    problem = refuse_declared(info, limits, limit=limit, setting=setting)
    if problem and (check_ratio or info.file_size > limit):
        raise ZipLimitError(problem, file=info.filename)
    pieces: list[bytes] = []
    inflated = 0
    with zf.open(info) as member:
        while piece := member.read(CHUNK_BYTES):
            inflated += len(piece)
            if inflated > limit:
                raise ZipLimitError(
                    f"{info.filename!r} inflates past {_mib(limit)} (declared "
                    f"{_mib(info.file_size)}), over the limit ({setting}); zip the real files",
                    file=info.filename,
                )
            problem = _ratio_problem(info, inflated, limits) if check_ratio else None
            if problem:
                raise ZipLimitError(problem, file=info.filename)
            pieces.append(piece)
    return b"".join(pieces)


def check_lines(raw: bytes, limits: ZipLimits) -> None:
    """Refuse a manifest of more lines than ``limits.max_manifest_lines`` (before parsing).

    Raises
    ------
    ZipLimitError
        Too many lines (each line is a recording the job would read).
    """
    lines = raw.count(b"\n") + (0 if raw.endswith(b"\n") else 1)
    if lines > limits.max_manifest_lines:
        raise ZipLimitError(
            f"manifest.csv has {lines} lines, over the limit of {limits.max_manifest_lines} "
            "(BEARING_SCREEN_MAX_MANIFEST_LINES); split the lot into several zips",
            file="manifest.csv",
        )


def check_named_members(zf: zipfile.ZipFile, members: list[str], limits: ZipLimits) -> None:
    """Refuse at upload what the job could not read within ``limits`` (declared sizes).

    Parameters
    ----------
    zf
        The open zip.
    members
        The member of each manifest line (a member named twice appears twice).
    limits
        The bounds.

    Raises
    ------
    LotZipError
        A member compressed with a method that is not read.
    ZipLimitError
        A member declared over the member limit or the ratio; the lines naming more
        than ``max_lot_bytes`` in all.
    """
    total = 0
    for name in members:
        info = zf.getinfo(name)
        problem = refuse_method(info)
        if problem:
            raise LotZipError(problem, file=name)
        problem = refuse_declared(
            info, limits, limit=limits.max_member_bytes, setting="BEARING_SCREEN_MAX_MEMBER_MIB"
        )
        if problem:
            raise ZipLimitError(problem, file=name)
        total += info.file_size
    if total > limits.max_lot_bytes:
        raise ZipLimitError(
            f"the manifest's lines name {_mib(total)} of recordings in all (a file named on "
            f"several lines counts each time), over the limit of {_mib(limits.max_lot_bytes)} "
            "(BEARING_SCREEN_MAX_LOT_MIB); split the lot into several zips",
            file="manifest.csv",
        )
