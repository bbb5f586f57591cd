"""Fixtures shared by the CLI tests."""

import json

import pytest

FAST = {"settle_s": 0.02, "record_s": 0.01}
"""Model params for a quick simulate run: a short settle and record (physics untested)."""


@pytest.fixture
def params_file(tmp_path):
    """A params.json with :data:`FAST`."""
    path = tmp_path / "params.json"
    path.write_text(json.dumps(FAST))
    return path
