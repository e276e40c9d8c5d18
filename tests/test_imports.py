"""No import cycle among the host's modules (the ``lsdflow`` package, ``host/`` in the repository).

Every module under the package folder is parsed with ``ast``; every import of an lsdflow module,
at module level or inside a function (a deferred import still ties the two modules together),
relative or absolute, is an edge of the graph. ``from lsdflow.x import y`` is an edge to
``lsdflow.x.y`` where that is a module, else to ``lsdflow.x``. A package's ``__init__`` that a
submodule's import runs implicitly is not an edge (every package would be in a cycle with the
submodules its ``__init__`` re-exports). The test fails naming one cycle, e.g.
``lsdflow.bench -> lsdflow.cli -> lsdflow.bench``.
"""
from __future__ import annotations

import ast
from pathlib import Path

import lsdflow

PACKAGE = "lsdflow"


def module_names(root: Path, package: str = PACKAGE) -> dict[str, Path]:
    """Dotted module name -> file, for every .py under ``root`` (the package folder)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join([package, *parts])] = path
    return out


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def import_graph(root: Path, package: str = PACKAGE) -> dict[str, set[str]]:
    """Module -> the lsdflow modules it imports anywhere in its source."""
    modules = module_names(root, package)
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        here = name if _is_package(path) else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")
                    base = base[:len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod
                           for a in node.names]
            for target in targets:
                # `import lsdflow.a.b` names lsdflow.a.b; keep the longest known module prefix
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name and (target == package or target.startswith(package + ".")):
                    graph[name].add(target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle as a list of modules (first == last), or None. Deterministic (sorted order)."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour = {n: WHITE for n in graph}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        colour[n] = GREY
        stack.append(n)
        for m in sorted(graph[n]):
            if colour.get(m, BLACK) == GREY:
                return stack[stack.index(m):] + [m]
            if colour.get(m) == WHITE:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        colour[n] = BLACK
        return None

    for n in sorted(graph):
        if colour[n] == WHITE:
            found = visit(n)
            if found:
                return found
    return None


def test_no_import_cycle_among_the_host_modules():
    root = Path(lsdflow.__file__).parent
    graph = import_graph(root)
    assert len(graph) > 30 and graph[f"{PACKAGE}.cli"], "the package's modules were found"
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = root / PACKAGE / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root / PACKAGE


def test_a_cycle_through_a_deferred_import_is_found(tmp_path):
    """The shape the package had before: cli imports bench inside a function, bench imports a
    helper of cli inside a function."""
    root = _write(tmp_path, {
        "__init__.py": "",
        "cli.py": "def cmd_bench():\n    from .bench import bench\n",
        "bench.py": "def bench():\n    from .cli import _helper\n",
        "datasets/__init__.py": "from lsdflow.datasets.tum import Reader\n",
        "datasets/tum.py": "from lsdflow.datasets.frame import Frame\n",
        "datasets/frame.py": "from .. import errors\n",
        "errors.py": "",
    })
    graph = import_graph(root)
    assert graph[f"{PACKAGE}.datasets.tum"] == {f"{PACKAGE}.datasets.frame"}
    assert graph[f"{PACKAGE}.datasets.frame"] == {f"{PACKAGE}.errors"}
    assert find_cycle(graph) == [f"{PACKAGE}.bench", f"{PACKAGE}.cli", f"{PACKAGE}.bench"]
    (root / "bench.py").write_text("def bench():\n    from .datasets import frame\n")
    graph = import_graph(root)
    assert graph[f"{PACKAGE}.bench"] == {f"{PACKAGE}.datasets.frame"}
    assert find_cycle(graph) is None


def test_absolute_and_module_level_cycles_are_found(tmp_path):
    root = _write(tmp_path, {
        "__init__.py": "",
        "a.py": "import lsdflow.b\n",
        "b.py": "from lsdflow import c\n",
        "c.py": "if True:\n    from lsdflow.a import thing\n",
    })
    assert find_cycle(import_graph(root)) == [f"{PACKAGE}.a", f"{PACKAGE}.b", f"{PACKAGE}.c",
                                              f"{PACKAGE}.a"]
