"""What the command modules share: a JSON file that an option names."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["JsonFileError", "load_json_file"]


class JsonFileError(Exception):
    """A JSON file an option names cannot be used; ``what`` names the option without ``--``.

    ``str()`` is ``"{what}: {problem}"``; commands that name the option add ``--``.
    """

    def __init__(self, what: str, problem: str) -> None:
        super().__init__(f"{what}: {problem}")
        self.what = what
        self.problem = problem


def load_json_file(path: Path | None, what: str) -> dict[str, Any] | None:
    """The JSON object in a file, or None without a path.

    Parameters
    ----------
    path : Path, optional
        The file the option names.
    what : str
        The option's name without ``--`` (``design``, ``params``), for the messages.

    Returns
    -------
    dict or None

    Raises
    ------
    JsonFileError
        The file is missing or unreadable, not JSON, or not a JSON object.
    """
    if path is None:
        return None
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise JsonFileError(what, f"file {path} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise JsonFileError(what, f"cannot read {path} ({exc})") from None
    except json.JSONDecodeError as exc:
        raise JsonFileError(what, f"{path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise JsonFileError(what, f"{path} must hold a JSON object")
    return data
