"""CPU time and page faults of other processes, read from /proc/<pid>/stat (Linux).

The benchmarks count what a server (and its worker processes) spent during a
run; the values are the kernel's, in clock ticks, turned into seconds here.
"""

from __future__ import annotations

import os
from pathlib import Path


def stat_fields(pid: int) -> list[str] | None:
    """The fields of /proc/<pid>/stat after the command name, or None when it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def cpu_seconds(pid: int, gone: float = 0.0) -> float:
    """utime + stime of one process so far [s]; ``gone`` when it has exited."""
    fields = stat_fields(pid)
    if fields is None:
        return gone
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def minor_faults(pid: int) -> int:
    """Minor page faults of one process so far (0 when it has exited)."""
    fields = stat_fields(pid)
    try:
        return int(fields[7]) if fields is not None else 0
    except (IndexError, ValueError):
        return 0


def descendants(pid: int) -> list[int]:
    """The live processes below ``pid`` (children, their children, ...)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = stat_fields(int(entry.name))
            if fields is None or len(fields) < 2 or not fields[1].isdigit():
                continue
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    below, todo = [], list(children.get(pid, []))
    while todo:
        p = todo.pop()
        below.append(p)
        todo.extend(children.get(p, []))
    return below


def load_text() -> str:
    """The load average over 1, 5 and 15 minutes, as "1.00/0.80/0.50"."""
    return "/".join(f"{x:.2f}" for x in os.getloadavg())
