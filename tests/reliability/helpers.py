"""What the live reliability tests share: the memory and the processes of a live server.

A helper module, not a test module: the tests import it, never each other.
"""

from __future__ import annotations

import psutil


def rss_bytes(pid: int) -> int:
    """Resident memory of process ``pid`` [bytes]."""
    return psutil.Process(pid).memory_info().rss


def descendants(pid: int) -> list[psutil.Process]:
    """Every live process below ``pid``."""
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
