"""Fixtures shared by the CLI tests."""

import json
from pathlib import Path

import pytest

from tests.cli.helpers import FAST


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    """A params.json with :data:`FAST`."""
    path = tmp_path / "params.json"
    path.write_text(json.dumps(FAST))
    return path
