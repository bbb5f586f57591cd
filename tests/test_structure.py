"""The layout's rules, read from the source with the standard library's ``ast`` (no import).

- no import circle among the modules of app/ and engine/ (every import: at module level,
  inside functions, and under ``if TYPE_CHECKING:`` too, since a type is a dependency);
- engine/ imports nothing of app/;
- no module of app/, engine/, benchmarks/ or tests/ over 600 lines;
- no function in them over 80 lines of code (non-blank, non-comment, docstring excluded),
  except where a comment ``# long: <why>`` on its ``def`` line (or a decorator line, or
  the line just above) says why;
- the parsers need no database: app/recordings/formats/, with everything of app/ and engine/ they import, import neither
  sqlalchemy nor app.core.db / app.core.models;
- the reports draw without the pages: app/reports/, with everything it imports, imports
  nothing of app/pages.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "engine")
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
LONG_REASON = re.compile(r"#\s*long:\s*\S")
DATABASE = ("sqlalchemy", "app.core.db", "app.core.models")


@dataclass(frozen=True)
class Import:
    """One import statement's target, resolved to a dotted name."""

    target: str  # a module of app/engine when it is one, else the dotted name as written
    line: int


@dataclass(frozen=True)
class Module:
    """A source file of app/ or engine/ and what it imports."""

    name: str
    path: Path
    imports: tuple[Import, ...]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _source_files(*tops: str) -> list[Path]:
    return sorted(
        p for top in tops for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts
    )


def _import_nodes(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement: at module level, in functions and classes, in any block."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node


def _known(name: str, modules: set[str]) -> str:
    """``name`` if it is a module of ours, else its longest prefix that is, else ``name``."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in modules:
            return ".".join(parts[:end])
    return name


def _targets(
    node: ast.Import | ast.ImportFrom, here: str, is_package: bool, modules: set[str]
) -> Iterator[str]:
    if isinstance(node, ast.Import):
        for alias in node.names:
            yield _known(alias.name, modules)
        return
    base = node.module or ""
    if node.level:
        package = here if is_package else here.rpartition(".")[0]
        for _ in range(node.level - 1):
            package = package.rpartition(".")[0]
        base = f"{package}.{base}" if base else package
    for alias in node.names:
        submodule = f"{base}.{alias.name}"
        yield submodule if submodule in modules else _known(base, modules)


@cache
def modules() -> dict[str, Module]:
    """Every module of app/ and engine/ with its resolved imports."""
    paths = {_module_name(p): p for p in _source_files(*PACKAGES)}
    names = set(paths)
    found = {}
    for name, path in paths.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        imports = tuple(
            Import(target, node.lineno)
            for node in _import_nodes(tree)
            for target in _targets(node, name, is_package, names)
        )
        found[name] = Module(name, path, imports)
    return found


def _edges(graph: dict[str, Module]) -> dict[str, set[str]]:
    return {
        name: {i.target for i in module.imports if i.target in graph and i.target != name}
        for name, module in graph.items()
    }


def _strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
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


def _path(edges: dict[str, set[str]], start: str, goal: Iterable[str]) -> list[str]:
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
                while came[chain[-1]] is not None:
                    chain.append(came[chain[-1]])  # type: ignore[arg-type]
                return chain[::-1]
            queue.append(child)
    return []


def _cycle(edges: dict[str, set[str]], component: list[str]) -> list[str]:
    inside = {n: edges[n] & set(component) for n in component}
    first = component[0]
    back = [n for n in component if first in inside[n]]
    return _path(inside, first, back) + [first]


def _line_of(graph: dict[str, Module], importer: str, target: str) -> int:
    return min(i.line for i in graph[importer].imports if i.target == target)


def _chain_text(graph: dict[str, Module], chain: list[str]) -> str:
    steps = [chain[0]]
    for a, b in zip(chain, chain[1:], strict=False):
        steps.append(f"-> {b} (line {_line_of(graph, a, b)} of {graph[a].path.relative_to(ROOT)})")
    return " ".join(steps)


def import_cycles() -> list[str]:
    """Each import circle among app/ and engine/, as a chain of imports with their lines."""
    graph = modules()
    edges = _edges(graph)
    return [_chain_text(graph, _cycle(edges, c)) for c in _strongly_connected(edges)]


def forbidden_imports(sources: Iterable[str], forbidden: tuple[str, ...]) -> list[str]:
    """Where a module of ``sources``, or a module of ours it imports, imports ``forbidden``.

    ``forbidden`` holds dotted prefixes: ``app.pages`` forbids app.pages and its modules.
    """
    graph = modules()
    edges = _edges(graph)

    def banned(name: str) -> bool:
        return any(name == f or name.startswith(f + ".") for f in forbidden)

    problems = []
    for source in sorted(sources):
        reachable = [source, *_path_all(edges, source)]
        for module in reachable:
            for imp in graph[module].imports:
                if banned(imp.target) and not banned(module):
                    chain = _path(edges, source, [module]) if module != source else [source]
                    via = (
                        f" (imported through {_chain_text(graph, chain)})" if len(chain) > 1 else ""
                    )
                    where = graph[module].path.relative_to(ROOT)
                    problems.append(f"{where}:{imp.line} imports {imp.target}{via}")
    return sorted(set(problems))


def _path_all(edges: dict[str, set[str]], start: str) -> list[str]:
    """Every module reachable from ``start`` (not ``start`` itself)."""
    seen = {start}
    queue = [start]
    for node in queue:
        for child in sorted(edges.get(node, ())):
            if child not in seen:
                seen.add(child)
                queue.append(child)
    return queue[1:]


def long_modules() -> list[str]:
    """Modules of app/, engine/, benchmarks/ and tests/ over MAX_MODULE_LINES lines."""
    out = []
    for path in _source_files(*PACKAGES, "benchmarks", "tests"):
        lines = len(path.read_text(encoding="utf-8").splitlines())
        if lines > MAX_MODULE_LINES:
            out.append(f"{path.relative_to(ROOT)}: {lines} lines")
    return out


def _code_lines(lines: list[str], node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of ``node`` that are not blank, not a comment, not its docstring."""
    skip: set[int] = set()
    first = node.body[0]
    if isinstance(first, ast.Expr) and isinstance(getattr(first.value, "value", None), str):
        skip = set(range(first.lineno, (first.end_lineno or first.lineno) + 1))
    count = 0
    for number in range(node.lineno, (node.end_lineno or node.lineno) + 1):
        text = lines[number - 1].strip()
        if number not in skip and text and not text.startswith("#"):
            count += 1
    return count


def _says_why(lines: list[str], node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
    around = lines[max(first - 2, 0) : node.lineno]
    return any(LONG_REASON.search(line) for line in around)


def long_functions() -> list[str]:
    """Functions over MAX_FUNCTION_LINES lines of code without a ``# long:`` reason."""
    out = []
    for path in _source_files(*PACKAGES, "benchmarks", "tests"):
        source = path.read_text(encoding="utf-8")
        lines = source.splitlines()
        for node in ast.walk(ast.parse(source, filename=str(path))):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            count = _code_lines(lines, node)
            if count > MAX_FUNCTION_LINES and not _says_why(lines, node):
                out.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {count} lines")
    return out


def _under(prefix: str) -> list[str]:
    return [n for n in modules() if n == prefix or n.startswith(prefix + ".")]


def _report(problems: list[str], what: str) -> str:
    print(f"{len(problems)} {what}:", *problems, sep="\n  ")
    return f"{len(problems)} {what}:\n  " + "\n  ".join(problems)


def test_no_import_circle_in_app_or_engine() -> None:
    cycles = import_cycles()
    assert not cycles, _report(cycles, "import circles")


def test_engine_imports_nothing_of_app() -> None:
    problems = forbidden_imports(_under("engine"), ("app",))
    assert not problems, _report(problems, "imports of app/ by engine/")


def test_no_module_over_600_lines() -> None:
    problems = long_modules()
    assert not problems, _report(problems, f"modules over {MAX_MODULE_LINES} lines")


def test_no_function_over_80_lines_of_code() -> None:
    problems = long_functions()
    assert not problems, _report(problems, f"functions over {MAX_FUNCTION_LINES} lines of code")


def test_parsers_need_no_database() -> None:
    parsers = _under("app.recordings.formats")
    assert parsers, "no parser modules found"
    problems = forbidden_imports(parsers, DATABASE)
    assert not problems, _report(problems, "database imports of the parsers")


def test_reports_draw_without_pages() -> None:
    problems = forbidden_imports(_under("app.reports"), ("app.pages",))
    assert not problems, _report(problems, "imports of app/pages by app/reports")


def test_the_checks_find_what_they_look_for() -> None:
    """The helpers themselves: a circle, a chain to a banned import, a long function."""
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _strongly_connected(edges) == [["a", "b", "c"]]
    assert _cycle(edges, ["a", "b", "c"]) == ["a", "b", "c", "a"]
    assert _path(edges, "d", ["c"]) == ["d", "a", "b", "c"]
    body = "\n".join(f"    x{i} = {i}" for i in range(81))
    for prefix, flagged in (("", True), ("# long: a table\n", False)):
        source = f'{prefix}def f():\n    """Doc."""\n\n    # a comment\n{body}\n'
        lines = source.splitlines()
        node = ast.parse(source).body[0]
        assert _code_lines(lines, node) == 82  # the def line and 81 statements
        assert _says_why(lines, node) is not flagged
