"""What the CLI tests share (a helper module: tests import it, never each other)."""

FAST = {"settle_s": 0.02, "record_s": 0.01}
"""Model params for a quick simulate run: a short settle and record (physics untested)."""
