"""Fixtures of the service tests: the app with a real migrated database (tests/servers.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.servers import Service, running_service


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    """One service per test module (a worker pool costs a second to start)."""
    with running_service(tmp_path_factory.mktemp("svc") / "data") as svc:
        yield svc
