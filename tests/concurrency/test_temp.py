"""Each process receives uploads into its own temp folder; a clean-up removes only the
folders of processes that have ended, never a live process's ``.part`` file.

Before, a second server's start-up clean-up deleted an upload still arriving at the
first one (the client got a 500, ``FileNotFoundError ... tmp/....part``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from app.recordings.store import STALE_TEMP_S, BlobStore
from tests.servers import ROOT

CHILD = """
import sys
from app.recordings.store import BlobStore
store = BlobStore(sys.argv[1])
part = store.temp_path(".part")
part.write_bytes(b"half an upload")
print(part, flush=True)
sys.stdin.read()  # alive until the test closes stdin or kills it
"""


def test_clean_up_keeps_a_live_process_s_part_file(tmp_path: Path) -> None:
    data = tmp_path / "data"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(data)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        part = Path(child.stdout.readline().strip())
        assert part.exists() and part.parent.parent == data / "tmp"
        store = BlobStore(data)  # this process: another one on the same data dir
        mine = store.temp_path(".part")
        mine.write_bytes(b"mine")
        old_loose = data / "tmp" / "123-abc.part"  # an older version's leftover
        old_loose.write_bytes(b"x")
        os.utime(old_loose, (time.time() - STALE_TEMP_S - 10,) * 2)
        fresh_loose = data / "tmp" / "456-def.part"
        fresh_loose.write_bytes(b"y")
        assert store.clear_temp() == 1  # the old loose file only
        assert part.exists() and mine.exists() and fresh_loose.exists()
        assert not old_loose.exists()
        child.kill()
        child.wait(10)
        assert store.clear_temp() == 1  # the ended process's folder
        assert not part.parent.exists() and mine.exists()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
