"""The import graph of the toolkit's packages has no cycle.

A cycle (``cogdata.dataset`` imported ``cogdata.trials`` inside ``Dataset.trials()`` while
``cogdata.trials`` imported ``cogdata.dataset`` at the top) makes the import order matter and
the modules impossible to read one at a time. The graph is read from the source with :mod:`ast`,
every ``import`` counted wherever it stands, at module level or inside a function: a lazy import
is still an edge. Only imports under ``if TYPE_CHECKING:`` are left out: they never run (the
idiom for an annotation that names a class of a module that imports this one).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cogdata", "analysis", "rewardmodel", "rl_demo", "cogreward")


def _modules(root: Path, packages) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package ``__init__``) for every ``.py`` file."""
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            modules[".".join(parts)] = (path, is_package)
    return modules


def _imported(module: str, is_package: bool, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The dotted names an import statement of ``module`` may refer to (modules or attributes)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level:  # relative: from .x import y / from .. import z
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        prefix = ".".join(base + ([node.module] if node.module else []))
    else:
        prefix = node.module or ""
    return [f"{prefix}.{alias.name}" for alias in node.names]


def _is_type_checking(test: ast.expr) -> bool:
    """``TYPE_CHECKING`` or ``typing.TYPE_CHECKING``."""
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_statements(tree: ast.AST):
    """Every import statement that can run: anywhere but in an ``if TYPE_CHECKING:`` body."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)  # the else branch does run
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def import_graph(root: Path, packages=PACKAGES) -> dict[str, set[str]]:
    """Module -> the modules of ``packages`` it imports, anywhere in its source.

    ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``
    (its ``__init__``); a module's own ancestors, which Python imports anyway, count only where
    the module names something from them.
    """
    modules = _modules(root, packages)
    graph: dict[str, set[str]] = {}
    for module, (path, is_package) in modules.items():
        edges = set()
        for node in _import_statements(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            for name in _imported(module, is_package, node):
                while name and name not in modules:  # pkg.mod.attr -> pkg.mod
                    name = name.rpartition(".")[0]
                if name and name != module:
                    edges.add(name)
        graph[module] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as ``[a, b, ..., a]``, or None (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)) is not None:
                return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)) is not None:
            return cycle
    return None


def test_cycle_finder_sees_lazy_imports(tmp_path):
    """The checker itself: a cycle made of a function-level import and a top-level one is found;
    the same package with the back import under ``TYPE_CHECKING`` only, or without it, has
    none."""
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "io.py").write_text("X = 1\n")
    (package / "view.py").write_text("from .base import io\n")
    lazy = "def view():\n    from .view import io\n    return io\n"
    (package / "base.py").write_text("from . import io\n" + lazy)
    assert find_cycle(import_graph(tmp_path, ["pkg"])) == ["pkg.base", "pkg.view", "pkg.base"]
    for back in ("", "import typing\nif typing.TYPE_CHECKING:\n    from .view import io\n"):
        (package / "base.py").write_text("from . import io\n" + back)
        graph = import_graph(tmp_path, ["pkg"])
        assert graph["pkg.base"] == {"pkg.io"} and graph["pkg.view"] == {"pkg.base"}
        assert find_cycle(graph) is None
    else_branch = "if TYPE_CHECKING:\n    pass\nelse:\n    from .view import io\n"
    (package / "base.py").write_text("from typing import TYPE_CHECKING\n" + else_branch)
    assert find_cycle(import_graph(tmp_path, ["pkg"])) == ["pkg.base", "pkg.view", "pkg.base"]


def test_cogdata_import_graph_is_acyclic():
    graph = import_graph(ROOT, ["cogdata"])
    # the graph holds function-level imports: cogdata.validate() imports cogdata.validation
    assert "cogdata.validation" in graph["cogdata"]
    # the trial view sits on the recording, and the dataset on both: one way
    assert "cogdata.recording" in graph["cogdata.trials"]
    assert {"cogdata.recording", "cogdata.trials"} <= graph["cogdata.dataset"]
    assert "cogdata.dataset" not in graph["cogdata.trials"] | graph["cogdata.recording"]
    assert "cogdata.trials" not in graph["cogdata.recording"]
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


@pytest.mark.parametrize("package", PACKAGES)
def test_package_import_graph_is_acyclic(package):
    graph = import_graph(ROOT, [package])
    assert len(graph) > 1
    cycle = find_cycle(graph)
    assert cycle is None, f"import cycle in {package}: {' -> '.join(cycle)}"


def test_import_graph_of_all_packages_is_acyclic():
    cycle = find_cycle(import_graph(ROOT))
    assert cycle is None, f"import cycle across packages: {' -> '.join(cycle)}"


def test_every_package_folder_is_installed():
    """pyproject.toml lists its packages by name: a new package folder missing there is left out
    of a wheel or a non-editable install (the tests, run from the source tree, would not notice)."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])  # fmt: skip
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for package in PACKAGES for p in (ROOT / package).rglob("__init__.py")}  # fmt: skip
    assert found - listed == set(), f"add to pyproject.toml's packages: {sorted(found - listed)}"
