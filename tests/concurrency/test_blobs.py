"""Removing an unreferenced raw file never races an upload of the same bytes.

A refused upload removes the raw file it placed (``discard_new_blob``) unless a
``blobs`` row refers to it. A concurrent upload of the same bytes that has placed and
referred to the file, but not yet committed, holds the blob (``lock_blob``): the removal
waits for its commit, then sees the row and keeps the file. On PostgreSQL, without that
lock, the removal saw no committed row and deleted a file about to be referenced.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from sqlalchemy import select

from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.migrate import upgrade
from app.core.models import Blob
from app.recordings.service import discard_new_blob, ensure_blob_row
from app.recordings.store import BlobStore
from tests.pg import database_url_for

HOLD_S = 1.0


def test_discard_waits_for_an_uncommitted_reference(tmp_path: Path) -> None:
    url = database_url_for(tmp_path)
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    store = BlobStore(tmp_path / "data")
    sha, new = store.put_bytes(b"the same bytes, uploaded twice at once")
    assert new
    held, committed_at = threading.Event(), []

    def upload_referring_to_it() -> None:
        with session_scope(factory) as s:
            ensure_blob_row(s, store, sha, 38)  # holds the blob until the commit
            held.set()
            time.sleep(HOLD_S)
            committed_at.append(time.monotonic())

    t = threading.Thread(target=upload_referring_to_it)
    t.start()
    assert held.wait(10)
    discard_new_blob(factory, store, sha)  # the refused upload's clean-up
    returned_at = time.monotonic()
    t.join()
    assert returned_at >= committed_at[0]  # it waited for the other transaction
    assert store.exists(sha)  # and kept the file the committed row refers to
    with session_scope(factory, read_only=True) as s:
        assert s.scalar(select(Blob.sha256)) == sha
    discard_new_blob(factory, store, sha)  # referenced: never removed
    assert store.exists(sha)


def test_discard_removes_a_file_nothing_refers_to(tmp_path: Path) -> None:
    url = database_url_for(tmp_path)
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    store = BlobStore(tmp_path / "data")
    sha, _ = store.put_bytes(b"refused")
    discard_new_blob(factory, store, sha)
    assert not store.exists(sha)
