"""docs/ARCHITECTURE.md kept true to the code: the map is read and compared with the source.

- the rooms: every module of app/ and engine/ (each ``.py`` file but ``__init__.py``) is
  named in "The rooms" table, in the row of its folder (a name like ``service.py`` is that
  row's folder's; one starting with the row's own top folder, ``app/`` in an ``app/...``
  row, is from the top of the repository), and every module named there exists;
- the picture: the mermaid flowchart's arrows (``a --> b & c``) are the imports between
  rooms (tests/structure_graph.py's graph: a room is a folder of app/, with
  app/recordings/formats a room of its own, app/main.py and engine/), the arrows into
  ``core`` and ``auth`` left out (every room but the parsers and the engine imports them);
- the engine's public face: the names of its paragraph are ``engine.__all__``;
- the CLI contract: its commands are the subcommands of ``app.cli.build_parser()``, each in
  the module its line names (``app/cli/<module>.py``);
- the tests listing: every folder of tests/ is named in the table's tests rows.

Each failure says what to change in docs/ARCHITECTURE.md (or in the code, if the map is
right and the code strayed).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator

from tests.structure_graph import ROOT, modules, room_edges, room_of

DOC = ROOT / "docs" / "ARCHITECTURE.md"
LEFT_OUT = ("core", "auth")
"""The rooms whose incoming arrows the picture leaves out (the doc says so)."""
TICKED = re.compile(r"`([^`]+)`")


def _doc() -> str:
    return DOC.read_text(encoding="utf-8")


def _section(title: str) -> str:
    """The text of the ``## {title}`` section (up to the next ``## ``)."""
    text = _doc()
    start = re.search(rf"^## {re.escape(title)}.*$", text, flags=re.M)
    assert start, f"docs/ARCHITECTURE.md has no '## {title}' section: put it back"
    rest = text[start.end() :]
    end = re.search(r"^## ", rest, flags=re.M)
    return rest[: end.start()] if end else rest


def _room_rows() -> Iterator[tuple[str, str]]:
    """(folder, the rest of the row) of each row of "The rooms" table."""
    for line in _section("The rooms").splitlines():
        match = re.match(r"^\|\s*`([^`]+/)`\s*\|(.*)\|\s*$", line)
        if match:
            yield match.group(1), match.group(2)


def _resolve(folder: str, name: str) -> str:
    """A name of a row, as a path from the repository's top: from the row's folder, or from
    the top when it starts with the row's own top folder (``app/`` in an ``app/...`` row)."""
    top = folder.split("/")[0] + "/"
    return name if name.startswith(top) else folder + name


def _named_files() -> dict[str, str]:
    """Path of each ``.py`` the rooms table names -> the first row that names it."""
    named = {}
    for folder, rest in _room_rows():
        for token in TICKED.findall(rest):
            if re.fullmatch(r"[\w./]+\.py", token):
                named.setdefault(_resolve(folder, token), folder)
    return named


def _module_files() -> set[str]:
    return {
        str(m.path.relative_to(ROOT)) for m in modules().values() if m.path.name != "__init__.py"
    }


def test_every_module_is_in_the_rooms_table_and_every_named_one_exists() -> None:
    named = _named_files()
    assert named, "docs/ARCHITECTURE.md's rooms table names no module (`name.py` in a row)"
    missing = sorted(_module_files() - set(named))
    gone = sorted(
        f"{path} (row `{row}`)" for path, row in named.items() if not (ROOT / path).exists()
    )
    message = []
    if missing:
        message.append(
            "modules not named in docs/ARCHITECTURE.md's rooms table (add each, as `name.py` "
            "in its folder's row, with what it holds):\n  " + "\n  ".join(missing)
        )
    if gone:
        message.append(
            "modules the rooms table names that do not exist (rename or remove them in the "
            "doc):\n  " + "\n  ".join(gone)
        )
    print(*message, sep="\n")
    assert not message, "\n".join(message)


def test_every_row_of_the_rooms_table_is_a_folder() -> None:
    gone = [folder for folder, _ in _room_rows() if not (ROOT / folder).is_dir()]
    assert not gone, f"rows of docs/ARCHITECTURE.md's rooms table for no folder: {gone}"


def _mermaid() -> str:
    blocks = re.findall(r"^```mermaid\n(.*?)^```$", _section("The picture"), flags=re.S | re.M)
    assert len(blocks) == 1, "docs/ARCHITECTURE.md's picture: one ```mermaid block expected"
    return blocks[0]


def picture_nodes(chart: str) -> set[str]:
    """The node ids of a mermaid flowchart (``id["label"]``)."""
    return set(re.findall(r"^\s*(\w+)\[", chart, flags=re.M))


def picture_edges(chart: str) -> set[tuple[str, str]]:
    """The arrows of a mermaid flowchart: ``a --> b & c`` is (a, b) and (a, c)."""
    edges = set()
    for line in chart.splitlines():
        if "-->" not in line:
            continue
        sources, targets = line.split("-->", 1)
        for source in sources.split("&"):
            for target in targets.split("&"):
                edges.add((source.strip(), target.strip()))
    return edges


def _arrow_lines(edges: set[tuple[str, str]]) -> list[str]:
    by_source: dict[str, list[str]] = {}
    for a, b in sorted(edges):
        by_source.setdefault(a, []).append(b)
    return [f"{a} --> {' & '.join(bs)}" for a, bs in by_source.items()]


def test_the_pictures_arrows_are_the_imports_between_rooms() -> None:
    chart = _mermaid()
    rooms = {r for name in modules() if (r := room_of(name))}
    nodes = picture_nodes(chart)
    assert nodes == rooms, (
        "docs/ARCHITECTURE.md's picture: nodes for rooms that do not exist "
        f"{sorted(nodes - rooms)}, rooms with no node {sorted(rooms - nodes)} "
        "(a node's id is its folder's name: main for app/main.py, formats for "
        "app/recordings/formats)"
    )
    drawn = picture_edges(chart)
    real = room_edges(LEFT_OUT)
    missing, extra = real - drawn, drawn - real
    message = []
    if missing:
        message.append(
            "imports between rooms the picture lacks (add these arrows):\n  "
            + "\n  ".join(_arrow_lines(missing))
        )
    if extra:
        message.append(
            "arrows of the picture no import draws (remove them, or into core/auth: those are "
            "left out):\n  " + "\n  ".join(_arrow_lines(extra))
        )
    if message:
        message.append(
            "the whole picture as the imports draw it:\n    " + "\n    ".join(_arrow_lines(real))
        )
    print(*message, sep="\n")
    assert not message, "\n".join(message)


def _public_face() -> set[str]:
    """The names of the paragraph that starts "**The engine's public face**"."""
    text = _section("The rooms")
    match = re.search(r"^\*\*The engine's public face\*\*(.*?)(?:\n\n|\Z)", text, flags=re.S | re.M)
    assert match, (
        "docs/ARCHITECTURE.md's rooms section has no paragraph starting "
        '"**The engine\'s public face**" listing `engine.<name>` for each of engine.__all__'
    )
    return {n for n in re.findall(r"`engine\.(\w+)`", match.group(1)) if not n.startswith("__")}


def test_the_engines_public_face_is_its_all() -> None:
    import engine

    listed, real = _public_face(), set(engine.__all__)
    assert listed == real, (
        "docs/ARCHITECTURE.md's \"The engine's public face\" against engine.__all__: add "
        f"{sorted(real - listed)}, remove {sorted(listed - real)}"
    )


def _commands() -> dict[str, argparse.ArgumentParser]:
    from app.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _documented_commands() -> dict[str, str | None]:
    """Command -> the ``app/cli/<module>.py`` its line names, for each "- `bearing-screen
    <command> ...`" line of the CLI contract."""
    found = {}
    for line in _section("The CLI contract").splitlines():
        match = re.match(r"^- `bearing-screen ([a-z][\w-]*)[^`]*`(.*)$", line)
        if match:
            module = re.search(r"`app/cli/(\w+)\.py`", match.group(2))
            found[match.group(1)] = module.group(1) if module else None
    return found


def _func_modules(parser: argparse.ArgumentParser) -> set[str]:
    """The modules of the functions a command (and its subcommands) runs."""
    out = set()
    func = parser._defaults.get("func")
    if func is not None:
        out.add(func.__module__)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                out |= _func_modules(child)
    return out


def test_the_cli_contract_names_every_command_and_its_module() -> None:
    documented, real = _documented_commands(), _commands()
    assert set(documented) == set(real), (
        'docs/ARCHITECTURE.md\'s CLI contract (one line "- `bearing-screen <command> ...`" '
        f"each) against app.cli's parser: add {sorted(set(real) - set(documented))}, remove "
        f"{sorted(set(documented) - set(real))}"
    )
    wrong = []
    for command, parser in sorted(real.items()):
        runs = _func_modules(parser) - {"app.cli._console", "app.cli._common"}
        said = documented[command]
        if said is None or runs != {f"app.cli.{said}"}:
            wrong.append(f"{command}: the doc says {said}.py, the command runs {sorted(runs)}")
    assert not wrong, (
        "docs/ARCHITECTURE.md's CLI contract: each command's line names its module as "
        "`app/cli/<module>.py` (one module per command):\n  " + "\n  ".join(wrong)
    )


def _test_folders() -> set[str]:
    return {
        str(p.relative_to(ROOT)) + "/"
        for p in (ROOT / "tests").rglob("*")
        if p.is_dir() and "__pycache__" not in p.parts and not p.name.startswith(".")
    }


def test_every_folder_of_tests_is_in_the_listing() -> None:
    named = {
        _resolve(folder, token)
        for folder, rest in _room_rows()
        if folder.startswith("tests/")
        for token in TICKED.findall(rest)
        if token.endswith("/")
    }
    missing = sorted(_test_folders() - named)
    gone = sorted(f for f in named if f.startswith("tests/") and not (ROOT / f).is_dir())
    assert not missing and not gone, (
        "docs/ARCHITECTURE.md's tests rows (`tests/`, `tests/app/`): add the folders "
        f"{missing}, remove {gone} (a folder is named `name/` in its parent's row)"
    )


def test_the_pictures_parser_reads_what_it_is_given() -> None:
    chart = 'flowchart TD\n    a["x"]\n    b["y"]\n    a --> b & c\n'
    assert picture_nodes(chart) == {"a", "b"}
    assert picture_edges(chart) == {("a", "b"), ("a", "c")}
    assert _arrow_lines({("a", "c"), ("a", "b")}) == ["a --> b & c"]
