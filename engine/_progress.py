"""Progress of a part of the work, reported as a fraction of the whole."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["sub_progress"]


def sub_progress(
    progress: Callable[[float], None] | None, lo: float, hi: float
) -> Callable[[float], None] | None:
    """``progress`` for the share [lo, hi] of the work: fraction f of it reports lo + (hi - lo) f.

    Examples
    --------
    >>> seen = []
    >>> sub_progress(seen.append, 0.6, 1.0)(0.5)
    >>> seen
    [0.8]
    >>> sub_progress(None, 0.0, 0.5) is None
    True
    """
    if progress is None:
        return None
    return lambda f: progress(lo + (hi - lo) * f)
