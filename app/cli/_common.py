"""What the command modules share: a JSON file that an option names, a progress bar.

Imported by the commands' run functions, not at the top of the command modules:
``bearing-screen --help`` needs neither (tqdm is imported here).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tqdm import tqdm

__all__ = ["JsonFileError", "count_bar", "fraction_bar", "load_json_file"]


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


@contextmanager
def fraction_bar(desc: str, *, disable: bool = False) -> Iterator[Callable[[float], None]]:
    """A 0-100 % progress bar on stderr; yields the callback that takes the fraction done.

    Parameters
    ----------
    desc : str
        The bar's label (``model``, ``RK4 steps``).
    disable : bool
        No bar (``--quiet``).

    Yields
    ------
    callable
        ``progress(fraction)`` with fraction in [0, 1], as the engine calls it.
    """
    with tqdm(
        total=100,
        desc=desc,
        unit="%",
        disable=disable,
        bar_format="{l_bar}{bar}| {elapsed}<{remaining}",
    ) as bar:

        def progress(fraction: float) -> None:
            bar.n = round(100 * fraction)
            bar.refresh()

        yield progress


@contextmanager
def count_bar(
    total: int, desc: str, unit: str, *, disable: bool = False
) -> Iterator[Callable[[int], object]]:
    """A progress bar of ``total`` items on stderr; yields the callback that counts items done.

    Parameters
    ----------
    total : int
        Items to do (0: unknown).
    desc, unit : str
        The bar's label and unit (``recordings``, ``rec``).
    disable : bool
        No bar (``--quiet``).

    Yields
    ------
    callable
        ``advance(n)``: n more items done (tqdm's ``update``).
    """
    with tqdm(total=total, desc=desc, unit=unit, disable=disable) as bar:
        yield bar.update
