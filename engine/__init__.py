"""bearing-screen's numerical core (numpy/scipy; no web, no database, no I/O)."""

from engine._json import finite_json, finite_or_none

__all__ = ["finite_json", "finite_or_none"]
