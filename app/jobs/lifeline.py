"""Worker processes die with their server: orphans of a ``kill -9`` would run jobs twice.

A pool worker calls :func:`die_with_parent` as it starts (:func:`start_worker`, the
pools' initializer). It asks the kernel for
SIGKILL when the parent goes (``prctl(PR_SET_PDEATHSIG)``, Linux) *and* starts a
daemon thread that checks ``os.getppid()`` every ``POLL_S`` and ends the process
when the parent has changed (re-parented to init or a subreaper). The thread is the
guarantee: the kernel's signal is tied to the parent *thread* that forked the worker,
not its process, and is Linux-only; and it covers a parent that died before the
worker got this far. ``os._exit`` skips all clean-up on purpose: the worker's open
SQLite transaction is rolled back by SQLite, and the job, still ``running``, is
re-queued by the next server's start-up recovery, with nothing left running it.

The multiprocessing resource tracker needs nothing: it exits when the last process
holding its pipe (the server and these workers) is gone.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import os
import signal
import threading
import time

POLL_S = 0.2
"""How often a worker looks for its parent [s]."""
PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal sent when the parent thread exits."""
ORPHAN_EXIT_CODE = 70
"""The exit status of a worker that ended because its server was gone."""


def _ask_kernel(parent_pid: int) -> bool:
    """``prctl(PR_SET_PDEATHSIG, SIGKILL)``; False where there is no prctl (not Linux)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:
        return False
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        return False
    return os.getppid() == parent_pid  # the parent may have gone before the call


def _watch(parent_pid: int, poll_s: float) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(ORPHAN_EXIT_CODE)
        time.sleep(poll_s)


def die_with_parent(poll_s: float = POLL_S) -> None:
    """End this process as soon as its parent is gone (call it first in a worker).

    Parameters
    ----------
    poll_s
        Period of the watchdog thread [s]; the worker outlives its parent by at most this.
    """
    parent = os.getppid()
    if parent == 1 or not _ask_kernel(parent) and os.getppid() != parent:
        os._exit(ORPHAN_EXIT_CODE)  # already orphaned
    threading.Thread(target=_watch, args=(parent, poll_s), name="lifeline", daemon=True).start()


def start_worker(init: str) -> None:
    """A pool worker's initializer: :func:`die_with_parent`, then ``init`` (``module:function``).

    This module imports only the standard library, so the worker is watched before it
    imports the service (a second or more); ``init`` is named, not imported here, so
    that the pool that uses this module is no import of it.

    Parameters
    ----------
    init
        The worker's own initializer, as ``"package.module:function"``.
    """
    die_with_parent()
    # A stop signal sent to the whole process group (Ctrl-C, ``kill -TERM -PGID``) is the
    # server's to handle: it lets its requests finish, which need these workers, and then
    # ends them itself (kill_workers, or the lifeline when it is gone).
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    module, _, name = init.partition(":")
    getattr(importlib.import_module(module), name)()


def kill_workers(executor: object) -> None:
    """SIGKILL a ``ProcessPoolExecutor``'s processes (at shutdown: running tasks are abandoned
    anyway, and start-up recovery re-queues their jobs). Without it an interpreter that exits
    normally (SIGINT) joins workers still loading their model, for seconds."""
    kill = getattr(executor, "kill_workers", None)  # Python 3.14
    if kill is not None:
        kill()
        return
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        with contextlib.suppress(OSError, ValueError):  # gone already, or closed
            process.kill()
