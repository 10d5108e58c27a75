"""The layers of the code, read from the sources with ``ast`` (nothing is imported).

The rules (docs/comparisons.md, "Where the code is"):

- ``covert_nmpc.cli`` is the top: no module of the library (``covert_nmpc``,
  ``tree_search``, ``comparisons``) imports it; the tests may.
- The core (``covert_nmpc`` but its CLI, and ``tree_search``) never imports
  ``comparisons``; no library module imports ``tests``.
- ``comparisons`` is split by role, no module at its top level:
  ``experiments`` run things and save results, and never import ``reporting``;
  ``reporting`` reads saved results and draws and tabulates them (it may read the
  experiments' result classes); ``benchmarks`` are scripts: every ``bench_*`` module is
  there, and nothing outside ``benchmarks`` imports one, the tests neither.
- No import cycle between project modules. Every import statement is an edge wherever it
  stands: at module level, inside a function or under ``if TYPE_CHECKING``. An import
  inside a function may defer loading a heavy module (CasADi, matplotlib, Dask, a
  subcommand's code); it never hides a cycle, because it counts like any other.
  Importing ``a.b.c`` also runs the ``__init__`` of ``a`` and ``a.b``: those are edges too,
  except to the importing module's own packages (already being imported).
- Imports stand at the top of a module, after the docstring and other imports only: no
  module-level import after another statement (the ``# noqa: E402`` pattern).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("covert_nmpc", "tree_search", "comparisons", "tests")
LIBRARY = ("covert_nmpc", "tree_search", "comparisons")
CLI = "covert_nmpc.cli"
COMPARISONS_ROLES = ("benchmarks", "experiments", "reporting")


@dataclass(frozen=True)
class Import:
    source: str  #: the importing module
    target: str  #: the project module it names (or whose package __init__ it runs)
    line: int
    module_level: bool  #: not inside a function or class body
    implicit: bool = False  #: a package __init__ run on the way to ``target``


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


@lru_cache(maxsize=None)
def modules(root: Path = ROOT) -> dict[str, Path]:
    """Dotted name -> source file of every module of the project's packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The deepest project module ``name`` starts with (None for another library)."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def _named(node: ast.Import | ast.ImportFrom, module: str, is_package: bool, known: dict[str, Path]) -> list[str]:
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        base = node.module or ""
        if node.level:
            parts = module.split(".") if is_package else module.split(".")[:-1]
            parts = parts[: len(parts) - (node.level - 1)]
            base = ".".join(parts + ([node.module] if node.module else []))
        names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
    return [t for t in (_resolve(n, known) for n in names) if t is not None]


@lru_cache(maxsize=None)
def imports(root: Path = ROOT) -> tuple[Import, ...]:
    known = modules(root)
    found: list[Import] = []
    for module, path in known.items():
        is_package = path.name == "__init__.py"

        def visit(node: ast.AST, module_level: bool) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    for target in _named(child, module, is_package, known):
                        if target == module:
                            continue
                        found.append(Import(module, target, child.lineno, module_level))
                        package = target.rpartition(".")[0]
                        while package:
                            if not _in(module, package):
                                found.append(Import(module, package, child.lineno, module_level, implicit=True))
                            package = package.rpartition(".")[0]
                else:
                    body = isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef))
                    visit(child, module_level and not body)

        visit(ast.parse(path.read_text(), str(path)), True)
    return tuple(found)


def cycles(edges: tuple[Import, ...]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.source, set()).add(e.target)
        graph.setdefault(e.target, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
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
                        found.append(sorted(component))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return found


def late_imports(path: Path) -> list[int]:
    """Lines of module-level imports that follow a statement other than the docstring,
    an import, or an ``if``/``try`` block holding imports (``if TYPE_CHECKING:``)."""
    body = ast.parse(path.read_text(), str(path)).body
    late, header = [], True
    for k, node in enumerate(body):
        is_docstring = k == 0 and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
        holds_imports = isinstance(node, (ast.If, ast.Try)) and any(isinstance(n, (ast.Import, ast.ImportFrom)) for n in ast.walk(node))
        if isinstance(node, (ast.Import, ast.ImportFrom)) or holds_imports:
            if not header:
                late.append(node.lineno)
        elif not is_docstring:
            header = False
    return late


def _show(edges) -> str:
    lines = dict.fromkeys(f"{e.source} (line {e.line}) imports {e.target}" for e in edges)
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the rules


def test_the_graph_is_read_from_every_module():
    found = modules()
    assert {"covert_nmpc.cli", "covert_nmpc.planners.registry", "tree_search.backends", "tests.test_layers"} <= set(found)
    targets = {(e.source, e.target) for e in imports()}
    assert ("covert_nmpc.planners.registry", "covert_nmpc.planners.base") in targets  # a module-level import
    assert ("covert_nmpc.cli", "covert_nmpc.runs") in targets  # one inside a function


def test_nothing_in_the_library_imports_the_cli():
    bad = [e for e in imports() if e.target == CLI and e.source.split(".")[0] in LIBRARY]
    assert not bad, _show(bad)


def test_the_core_never_imports_comparisons_and_the_library_never_imports_tests():
    core = [e for e in imports() if e.source.split(".")[0] in ("covert_nmpc", "tree_search") and e.source != CLI and _in(e.target, "comparisons")]
    assert not core, _show(core)
    tests = [e for e in imports() if e.source.split(".")[0] in LIBRARY and _in(e.target, "tests")]
    assert not tests, _show(tests)


def test_comparisons_is_split_by_role():
    found = [m for m in modules() if _in(m, "comparisons") and m != "comparisons"]
    assert found
    loose = [m for m in found if m.split(".")[1] not in COMPARISONS_ROLES]
    assert not loose, f"modules of comparisons outside {COMPARISONS_ROLES}: {loose}"
    benches = {m for m in modules() if m.rpartition(".")[2].startswith("bench_")}
    assert benches and all(_in(m, "comparisons.benchmarks") for m in benches), sorted(benches)


def test_experiments_never_import_reporting_or_benchmarks():
    assert any(_in(m, "comparisons.experiments") for m in modules()) and any(_in(m, "comparisons.reporting") for m in modules())
    bad = [
        e for e in imports()
        if _in(e.source, "comparisons.experiments") and (_in(e.target, "comparisons.reporting") or _in(e.target, "comparisons.benchmarks"))
    ]
    assert not bad, _show(bad)


def test_only_benchmarks_import_benchmarks():
    benches = {m for m in modules() if m.rpartition(".")[2].startswith("bench_") or _in(m, "comparisons.benchmarks")}
    bad = [e for e in imports() if e.target in benches and not e.implicit and not _in(e.source, "comparisons.benchmarks")]
    assert not bad, _show(bad)


def test_no_import_cycles_counting_every_import_wherever_it_stands():
    found = cycles(imports())
    detail = "\n".join(
        " <-> ".join(c) + "\n" + _show([e for e in imports() if e.source in c and e.target in c]) for c in found
    )
    assert not found, detail


def test_imports_stand_at_the_top_of_every_module():
    late = {name: lines for name, path in modules().items() if (lines := late_imports(path))}
    assert not late, late


# ----------------------------------------------------------------------------- the checks themselves


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    for package in PACKAGES:
        (tmp_path / package).mkdir(exist_ok=True)
    return tmp_path


def test_a_cycle_hidden_in_a_function_is_found(tmp_path):
    root = _tree(tmp_path, {
        "comparisons/__init__.py": "",
        "comparisons/a.py": "from comparisons.b import g\n",
        "comparisons/b.py": "def g():\n    from comparisons import a\n    return a\n",
        "comparisons/c.py": "import comparisons.a\n",
    })
    edges = imports(root)
    assert {(e.source, e.target, e.module_level) for e in edges if not e.implicit} == {
        ("comparisons.a", "comparisons.b", True), ("comparisons.b", "comparisons.a", False), ("comparisons.c", "comparisons.a", True),
    }
    assert cycles(edges) == [["comparisons.a", "comparisons.b"]]


def test_a_package_init_run_on_the_way_closes_a_cycle(tmp_path):
    # covert_nmpc.x imports covert_nmpc.p.q, which runs covert_nmpc/p/__init__, which imports covert_nmpc.x
    root = _tree(tmp_path, {
        "covert_nmpc/__init__.py": "",
        "covert_nmpc/x.py": "from covert_nmpc.p.q import f\n",
        "covert_nmpc/p/__init__.py": "from covert_nmpc.x import y\n",
        "covert_nmpc/p/q.py": "from . import r\n",
        "covert_nmpc/p/r.py": "",
    })
    edges = imports(root)
    assert ("covert_nmpc.p.q", "covert_nmpc.p.r") in {(e.source, e.target) for e in edges}  # relative import
    assert cycles(edges) == [["covert_nmpc.p", "covert_nmpc.x"]]


def test_a_late_import_is_found(tmp_path):
    late = tmp_path / "late.py"
    late.write_text('"""Doc."""\nimport os\n\nX = 1\nfrom os import path  # noqa: E402\n')
    header = tmp_path / "header.py"
    header.write_text('"""Doc."""\nfrom typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    import os\n\nX = 1\n\ndef f():\n    import os\n')
    assert late_imports(late) == [5]
    assert late_imports(header) == []
