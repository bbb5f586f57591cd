"""Moved to :mod:`app.recordings.formats` (issue 9); import from there.

Kept only while ``app/cli/screen.py`` and ``app/cli/inspect.py`` still import
from here (another change of issue 9 owns them); delete it with their imports.
"""

from app.recordings.formats import *  # noqa: F403
from app.recordings.formats import __all__  # noqa: F401
