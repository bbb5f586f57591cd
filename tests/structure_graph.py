"""The import graph of our source, read with the standard library's ``ast`` (no import).

Shared by the layout's rules (tests/test_structure.py) and the map's checks
(tests/docs/test_architecture.py): a module of app/, engine/, benchmarks/ or tests/ is a
``.py`` file, named like its import (``app.reports.figures`` for its ``__init__.py``), and
each of its import statements is resolved to the module of ours it reaches (at module
level, inside functions and under ``if TYPE_CHECKING:`` alike).
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "engine")
"""The installed packages: the layout's rules and the map are about these."""
ALL_TOPS = ("app", "engine", "benchmarks", "tests")
"""Every folder of our Python source (benchmarks/ is a namespace package)."""


@dataclass(frozen=True)
class Import:
    """One imported name, resolved to a dotted name."""

    target: str  # a module of ours when it is one (or the longest prefix that is), else as written
    line: int
    written: str  # the full dotted name: `from a.b import c` is a.b.c, relative imports resolved


@dataclass(frozen=True)
class Module:
    """A source file and what it imports."""

    name: str
    path: Path
    imports: tuple[Import, ...]


def module_name(path: Path) -> str:
    """The dotted name of a source file of ours (its package's name for ``__init__.py``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def source_files(*tops: str) -> list[Path]:
    """The ``.py`` files under the folders ``tops`` of the repository."""
    return sorted(
        p for top in tops for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts
    )


def _import_nodes(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement: at module level, in functions and classes, in any block."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node


def _known(name: str, names: set[str]) -> str:
    """``name`` if it is a module of ours, else its longest prefix that is, else ``name``."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in names:
            return ".".join(parts[:end])
    return name


def _written(node: ast.Import | ast.ImportFrom, here: str, is_package: bool) -> Iterator[str]:
    """The full dotted name of each name ``node`` imports, relative imports resolved."""
    if isinstance(node, ast.Import):
        for alias in node.names:
            yield alias.name
        return
    base = node.module or ""
    if node.level:
        package = here if is_package else here.rpartition(".")[0]
        for _ in range(node.level - 1):
            package = package.rpartition(".")[0]
        base = f"{package}.{base}" if base else package
    for alias in node.names:
        yield f"{base}.{alias.name}"


@cache
def modules(tops: tuple[str, ...] = PACKAGES) -> dict[str, Module]:
    """Every module under ``tops`` (default app/ and engine/) with its resolved imports."""
    paths = {module_name(p): p for p in source_files(*tops)}
    names = set(paths)
    found = {}
    for name, path in paths.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        imports = tuple(
            Import(_known(written, names), node.lineno, written)
            for node in _import_nodes(tree)
            for written in _written(node, name, is_package)
        )
        found[name] = Module(name, path, imports)
    return found


def edges(graph: dict[str, Module]) -> dict[str, set[str]]:
    """Module to the modules of ``graph`` it imports (itself left out)."""
    return {
        name: {i.target for i in module.imports if i.target in graph and i.target != name}
        for name, module in graph.items()
    }


def under(prefix: str, graph: dict[str, Module] | None = None) -> list[str]:
    """The modules named ``prefix`` or inside it (default graph: app/ and engine/)."""
    return [n for n in graph or modules() if n == prefix or n.startswith(prefix + ".")]


def strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's components (iterative), those of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out = []
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return out


def path(edges: dict[str, set[str]], start: str, goal: Iterable[str]) -> list[str]:
    """A shortest import chain from ``start`` to any module of ``goal`` (breadth first)."""
    goal = set(goal)
    came: dict[str, str | None] = {start: None}
    queue = [start]
    for node in queue:
        for child in sorted(edges.get(node, ())):
            if child in came:
                continue
            came[child] = node
            if child in goal:
                chain = [child]
                step = came[child]
                while step is not None:
                    chain.append(step)
                    step = came[step]
                return chain[::-1]
            queue.append(child)
    return []


def reachable(edges: dict[str, set[str]], start: str) -> list[str]:
    """Every module reachable from ``start`` (not ``start`` itself)."""
    seen = {start}
    queue = [start]
    for node in queue:
        for child in sorted(edges.get(node, ())):
            if child not in seen:
                seen.add(child)
                queue.append(child)
    return queue[1:]


def cycle(edges: dict[str, set[str]], component: list[str]) -> list[str]:
    """One circle through a strongly connected ``component``, its first module repeated."""
    inside = {n: edges[n] & set(component) for n in component}
    first = component[0]
    back = [n for n in component if first in inside[n]]
    return path(inside, first, back) + [first]


def _line_of(graph: dict[str, Module], importer: str, target: str) -> int:
    return min(i.line for i in graph[importer].imports if i.target == target)


def chain_text(graph: dict[str, Module], chain: list[str]) -> str:
    """``a -> b (line 3 of a.py) -> c (...)``: an import chain with where each import is."""
    steps = [chain[0]]
    for a, b in zip(chain, chain[1:], strict=False):
        steps.append(f"-> {b} (line {_line_of(graph, a, b)} of {graph[a].path.relative_to(ROOT)})")
    return " ".join(steps)


def import_cycles() -> list[str]:
    """Each import circle among app/ and engine/, as a chain of imports with their lines."""
    graph = modules()
    found = edges(graph)
    return [chain_text(graph, cycle(found, c)) for c in strongly_connected(found)]


def forbidden_imports(sources: Iterable[str], forbidden: tuple[str, ...]) -> list[str]:
    """Where a module of ``sources``, or a module of ours it imports, imports ``forbidden``.

    ``forbidden`` holds dotted prefixes: ``app.pages`` forbids app.pages and its modules.
    """
    graph = modules()
    found = edges(graph)

    def banned(name: str) -> bool:
        return any(name == f or name.startswith(f + ".") for f in forbidden)

    problems = []
    for source in sorted(sources):
        for module in [source, *reachable(found, source)]:
            for imp in graph[module].imports:
                if banned(imp.target) and not banned(module):
                    chain = path(found, source, [module]) if module != source else [source]
                    via = (
                        f" (imported through {chain_text(graph, chain)})" if len(chain) > 1 else ""
                    )
                    where = graph[module].path.relative_to(ROOT)
                    problems.append(f"{where}:{imp.line} imports {imp.target}{via}")
    return sorted(set(problems))


# The rooms: the picture of docs/ARCHITECTURE.md draws one node per room.

SUB_ROOMS = {"app.recordings.formats": "formats"}
"""Folders inside a room drawn as a room of their own (the parsers, which need no database)."""


def room_of(module: str) -> str | None:
    """The room (the picture's node id) of a module of app/ or engine/; None for app itself.

    engine/ is one room; app/main.py is ``main``; a folder of app/ is its name, except the
    sub-rooms of :data:`SUB_ROOMS`.
    """
    parts = module.split(".")
    if parts[0] == "engine":
        return "engine"
    for prefix, room in SUB_ROOMS.items():
        if module == prefix or module.startswith(prefix + "."):
            return room
    return parts[1] if len(parts) > 1 else None


def room_edges(left_out: Iterable[str] = ()) -> set[tuple[str, str]]:
    """(room, room) for each import between two rooms, arrows into ``left_out`` left out."""
    skip = set(left_out)
    out = set()
    for importer, targets in edges(modules()).items():
        here = room_of(importer)
        for target in targets:
            there = room_of(target)
            if here and there and here != there and there not in skip:
                out.add((here, there))
    return out


# Private names: `_name` (not `__dunder__`) is private to its module, a `_module` to its
# package.


def is_private(part: str) -> bool:
    """Whether one dotted part is a private name (``_x``; ``__init__``-like dunders are not)."""
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def private_module_problem(importer: str, module: str) -> str | None:
    """Why ``importer`` may not use the module of ours ``module``, or None when it may.

    A private module (a part ``_x`` of its dotted name) is for the package that holds it:
    ``a.b._c`` may be imported by ``a.b`` and the modules inside it, nobody else.
    """
    parts = module.split(".")
    for i, part in enumerate(parts):
        package = ".".join(parts[:i])
        if is_private(part) and not _inside(importer, package):
            return f"private module {module} used outside {package}"
    return None


def _module_aliases(tree: ast.AST, here: str, is_package: bool, names: set[str]) -> dict[str, str]:
    """Local name -> module of ours, for each import that binds a module (``import a.b as m``,
    ``import a.b`` (binds ``a``), ``from a import b`` where a.b is a module)."""
    aliases = {}
    for node in _import_nodes(tree):
        for alias, written in zip(node.names, _written(node, here, is_package), strict=True):
            if isinstance(node, ast.Import) and not alias.asname:
                local = written = alias.name.split(".")[0]
            else:
                local = alias.asname or alias.name
            if written in names:
                aliases[local] = written
    return aliases


def private_crossings(tops: tuple[str, ...] = ALL_TOPS) -> list[str]:
    """Where a module of ``tops`` uses a private name of another module, or a private module
    from outside its package: in an import (``from x import _name``, ``import a._b``) or as
    an attribute of a module it imported (``figures._builder``, ``module._helper``)."""
    graph = modules(tops)
    names = set(graph)
    problems = []
    for name, module in sorted(graph.items()):
        where = module.path.relative_to(ROOT)
        for imp in module.imports:
            if imp.target not in graph:
                continue  # not ours
            problem = private_module_problem(name, imp.target)
            rest = imp.written[len(imp.target) + 1 :] if imp.written != imp.target else ""
            if problem is None and rest and is_private(rest.split(".")[0]):
                problem = f"private name {rest} of {imp.target}"
            if problem and imp.target != name:
                problems.append(f"{where}:{imp.line} {problem}")
        tree = ast.parse(module.path.read_text(encoding="utf-8"), filename=str(module.path))
        aliases = _module_aliases(tree, name, module.path.name == "__init__.py", names)
        for node in ast.walk(tree):
            if not (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and is_private(node.attr)
            ):
                continue
            owner = aliases[node.value.id]
            used = f"{owner}.{node.attr}"
            if used in graph:
                problem = private_module_problem(name, used)
            else:
                problem = f"private name {node.attr} of {owner}" if owner != name else None
            if problem:
                problems.append(f"{where}:{node.lineno} {problem} ({node.value.id}.{node.attr})")
    return sorted(set(problems))


def is_test_module(module: str) -> bool:
    """A module pytest collects (``tests/**/test_*.py``) or loads itself (a ``conftest``)."""
    parts = module.split(".")
    return parts[0] == "tests" and (parts[-1].startswith("test_") or parts[-1] == "conftest")


def imports_of_test_modules() -> list[str]:
    """Where a module of ours imports a test module or a conftest (shared helpers belong in a
    helpers module, never in a module pytest collects or loads by itself)."""
    graph = modules(ALL_TOPS)
    problems = []
    for name, module in sorted(graph.items()):
        for imp in module.imports:
            if imp.target != name and is_test_module(imp.target):
                where = module.path.relative_to(ROOT)
                problems.append(f"{where}:{imp.line} imports the test module {imp.target}")
    return problems
