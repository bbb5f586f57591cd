"""What the command modules share: their usage error (the one way a command reports one), an output file's check, a JSON file
that an option names, a number or a placeholder, a progress bar.

Light enough for the top of the command modules: ``bearing-screen --help`` imports it,
and tqdm is imported only when a bar is drawn.
"""

from __future__ import annotations

import argparse
import errno
import getpass
import json
import socket
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeAlias, overload

__all__ = [
    "CommandError",
    "JsonFileError",
    "UsageError",
    "count_bar",
    "format_optional",
    "fraction_bar",
    "load_json_file",
    "output_file_problem",
    "port_in_use",
    "read_new_password",
    "subcommands_or_help",
    "SubParsers",
]

SubParsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"
"""What ``add_subparsers`` returns: each command module's ``add_parser`` registers on it."""


class CommandError(Exception):
    """A command cannot go on: :func:`app.cli.main` prints ``error: <message>`` on stderr and
    exits with ``status``; the command raises it instead of printing and returning."""

    def __init__(self, message: str, status: int = 2) -> None:
        super().__init__(message)
        self.status = status


class UsageError(CommandError):
    """Bad input on the command line, in a file it names or in the settings: exit code 2."""

    def __init__(self, message: str) -> None:
        super().__init__(message, 2)


def output_file_problem(path: Path, option: str) -> str | None:
    """Why a command's output file ``path`` (given as ``option``) cannot be written, or None.

    The commands check it before their work, so that a long run does not end in
    a traceback at the last step.

    Parameters
    ----------
    path : Path
        The output file.
    option : str
        The option that names it (``--json``), for the message.

    Returns
    -------
    str or None
        The problem, naming the option and the path; None when the file can be written.
    """
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        return f"{option} {path}: the folder {folder} does not exist; create it first"
    if path.is_dir():
        return f"{option} {path} is a folder; give a file name"
    return None


def format_optional(value: float | None, spec: str, missing: str = "-") -> str:
    """``format(value, spec)``, or ``missing`` for a value that is not there.

    Parameters
    ----------
    value : float or None
        The number.
    spec : str
        Its format spec (``".3f"``).
    missing : str
        What a None is written as.

    Returns
    -------
    str
    """
    return missing if value is None else format(value, spec)


class JsonFileError(Exception):
    """A JSON file an option names cannot be used; ``what`` names the option without ``--``.

    ``str()`` is ``"{what}: {problem}"``; :meth:`option_error` is the usage error that adds ``--``.
    """

    def __init__(self, what: str, problem: str) -> None:
        super().__init__(f"{what}: {problem}")
        self.what = what
        self.problem = problem

    def option_error(self) -> UsageError:
        """The usage error that names the option: ``--{what}: {problem}``."""
        return UsageError(f"--{self.what}: {self.problem}")


@overload
def load_json_file(path: Path, what: str) -> dict[str, Any]: ...
@overload
def load_json_file(path: Path | None, what: str) -> dict[str, Any] | None: ...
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
    # lazy: tqdm (bearing-screen --help imports this module and draws no bar)
    from tqdm import tqdm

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
) -> Iterator[Callable[[int], None]]:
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
    # lazy: tqdm (bearing-screen --help imports this module and draws no bar)
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit=unit, disable=disable) as bar:

        def advance(n: int) -> None:
            bar.update(n)

        yield advance


def subcommands_or_help(parser: argparse.ArgumentParser, dest: str) -> SubParsers:
    """The subcommands of a command group (``token``, ``user``); the group given alone
    prints its help (its commands) and exits 0, instead of "required: token_command".

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The group's parser.
    dest : str
        Where the chosen subcommand's name goes.

    Returns
    -------
    SubParsers
        Add the group's commands to it.
    """

    def show_help(args: argparse.Namespace) -> int:
        parser.print_help()
        return 0

    parser.set_defaults(func=show_help)
    return parser.add_subparsers(dest=dest, metavar="COMMAND", title="commands")


def read_new_password(password_stdin: bool) -> str:
    """A new user's password: one line of stdin, or typed twice at a terminal.

    Parameters
    ----------
    password_stdin : bool
        ``--password-stdin``: read the first line of stdin.

    Returns
    -------
    str
        The password.

    Raises
    ------
    UsageError
        No terminal to ask on (and no ``--password-stdin``), or the two differ.
    """
    if password_stdin:
        return sys.stdin.readline().rstrip("\r\n")
    if not sys.stdin.isatty():
        raise UsageError(
            "no terminal to ask the password on; pipe it in with --password-stdin "
            "(e.g. printf '%s\\n' \"$PW\" | bearing-screen user create ... --password-stdin)"
        )
    try:
        password = getpass.getpass("password: ")
        again = getpass.getpass("again: ")
    except EOFError:
        raise UsageError(
            "the password was not typed; or pipe it in with --password-stdin"
        ) from None
    if password != again:
        raise UsageError("the passwords differ")
    return password


def port_in_use(host: str, port: int) -> str | None:
    """Why a server cannot listen on ``host:port`` (checked before a long start-up), or None.

    Parameters
    ----------
    host : str
        The address to listen on.
    port : int
        The TCP port.

    Returns
    -------
    str or None
        One line for ``error: ...`` naming the port and what to do, None when it is free.
    """
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        return f"--host {host}: not an address to listen on ({exc.strerror})"
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
        try:
            probe.bind(address)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return (
                    f"--port {port}: {host}:{port} is in use (another bearing-screen serve or "
                    "demo?); stop it or choose another port with --port"
                )
            return f"--port {port}: cannot listen on {host}:{port} ({exc.strerror})"
    return None
