"""The package's layers: the import graph of ``src/driveobs`` has no cycle and no module imports from a layer
above its own.

The graph is read from the source with :mod:`ast` (no module is imported): absolute and relative imports,
at module level, inside functions and under ``if TYPE_CHECKING:`` (a type-only import is still a dependency
of the code that names the type). ``from package import name`` is an edge to ``package.name`` when that is a
module, else to ``package``. The implicit import of a parent package's ``__init__`` is not an edge (every
module would otherwise depend on its package and the package on its modules).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator, Mapping
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "src" / "driveobs"

#: the layers, bottom to top: a module may import from its own layer or a layer below, never from above.
#: A module belongs to the layer of the longest listed dotted prefix of its name under ``driveobs``
#: (``driveobs.observability.rank`` -> ``observability``, ``driveobs.studies.analyze`` -> ``studies.analyze``,
#: ``driveobs.studies.maps`` -> ``studies``); ``driveobs`` itself (the package's ``__init__``: the public API)
#: is the top.
LAYERS: tuple[tuple[str, frozenset[str]], ...] = (
    (
        "core",  # the library: models, machines, observability, kernels, simulation, estimation, monitor, io
        frozenset(
            {
                "atomic",
                "codegen",  # generated C for the controller (issue 11): from the core's plans
                "observers",  # observers for the closed loop (issue 12): the contract and the observers
                "errors",
                "estimation",
                "expressions",
                "flux",
                "frames",
                "io",
                "jsonfile",
                "kernels",
                "lazy",
                "limits",
                "machines",
                "model",
                "modelfile",
                "monitor",
                "names",
                "nominal",
                "observability",
                "outdir",
                "params",
                "points",
                "recording",
                "simulation",
                "structure",
                "tomltable",  # TOML tables read with errors naming file, table, key and line
                "version",
            }
        ),
    ),
    ("report", frozenset({"report"})),  # figures, metrics and formatting of results: ``driveobs/report/``
    ("analysis", frozenset({"studies.analyze"})),  # ``driveobs analyze``: the library analysis of any model
    (
        "applications",  # the paper's analysis, the section-5 studies, the section-6 recordings, maps
        frozenset({"studies"}),  # ``driveobs/studies/``
    ),
    ("cli", frozenset({"cli", "codegen.command"})),  # codegen.command: ``driveobs codegen`` (reads EKF.toml)
    ("api", frozenset({""})),  # ``driveobs/__init__.py``
)


# ---------------------------------------------------------------------------------------------- the graph
def module_files(root: Path = SRC) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package ``__init__``), for every ``.py`` file under ``root``."""
    out: dict[str, tuple[Path, bool]] = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts.pop()
        out[".".join(parts)] = (path, is_package)
    return out


def _known(name: str, modules: Mapping[str, object]) -> str | None:
    """The longest prefix of the dotted ``name`` that is a module of the package (``None``: not ours)."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in modules:
            return candidate
        parts.pop()
    return None


def imports_of(tree: ast.AST, module: str, is_package: bool, modules: Mapping[str, object]) -> set[str]:
    """The modules of the package that ``module`` (parsed as ``tree``) imports, anywhere in its code."""
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = _known(alias.name, modules)
                if target is not None:
                    found.add(target)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                if node.level - 1 > len(base) - 1:
                    raise ValueError(f"{module}: relative import beyond the top-level package")
                base = base[: len(base) - (node.level - 1)]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                target = sub if sub in modules else _known(source, modules)
                if target is not None:
                    found.add(target)
    found.discard(module)
    return found


def import_graph(root: Path = SRC) -> dict[str, set[str]]:
    modules = module_files(root)
    return {
        name: imports_of(ast.parse(path.read_text(encoding="utf-8"), str(path)), name, is_package, modules)
        for name, (path, is_package) in modules.items()
    }


def find_cycle(graph: Mapping[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as ``[a, b, ..., a]``, or ``None`` (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for start in sorted(graph):
        if state.get(start):
            continue
        path = [start]
        stack: list[Iterator[str]] = [iter(sorted(graph[start]))]
        state[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
                continue
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph.get(nxt, ()))))
    return None


def layer_of(module: str) -> int | None:
    """The index in :data:`LAYERS` of ``module`` (the layer of its longest listed prefix), or ``None``."""
    rest = module.split(".", 1)[1] if "." in module else ""
    parts = rest.split(".") if rest else [""]
    while parts:
        candidate = ".".join(parts)
        for index, (_, members) in enumerate(LAYERS):
            if candidate in members:
                return index
        parts.pop()
    return None


# ---------------------------------------------------------------------------------------------- the package
@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph()


def test_the_graph_is_read_from_the_source(graph: dict[str, set[str]]) -> None:
    # a few edges that the code certainly has, of each kind the reader must see
    assert "driveobs.model" in graph["driveobs.modelfile"]  # relative, module level
    assert "driveobs.kernels" in graph["driveobs.simulation.loop"]  # ``from .. import kernels`` in a function
    assert "driveobs.studies.paper.derive" in graph["driveobs.studies.paper.analysis"]  # ``from . import derive``
    assert "driveobs.observability.rank" in graph["driveobs.studies.analyze"]
    assert len(graph) > 60


def test_every_module_has_a_layer(graph: dict[str, set[str]]) -> None:
    names = [name for _, members in LAYERS for name in members]
    assert len(names) == len(set(names)), "a name is listed in two layers"
    unplaced = sorted(m for m in graph if layer_of(m) is None)
    assert not unplaced, f"modules in no layer of tests/test_layers.py (place them): {unplaced}"


def test_no_import_cycle(graph: dict[str, set[str]]) -> None:
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_no_module_imports_from_a_layer_above(graph: dict[str, set[str]]) -> None:
    upward = []
    for module, deps in sorted(graph.items()):
        own = layer_of(module)
        for dep in sorted(deps):
            theirs = layer_of(dep)
            if own is not None and theirs is not None and theirs > own:
                upward.append(f"{module} ({LAYERS[own][0]}) imports {dep} ({LAYERS[theirs][0]})")
    assert not upward, "imports from a layer above:\n" + "\n".join(upward)


def test_the_model_is_free_of_file_formats(graph: dict[str, set[str]]) -> None:
    # the former cycle model <-> modelfile: the file format depends on the model, not the other way round
    assert "driveobs.modelfile" not in graph["driveobs.model"]


# ---------------------------------------------------------------------------------------------- the checker
_MODULES = dict.fromkeys(["pkg", "pkg.a", "pkg.b", "pkg.sub", "pkg.sub.c", "pkg.sub.d"])


@pytest.mark.parametrize(
    ("module", "is_package", "code", "expected"),
    [
        ("pkg.a", False, "from . import b", {"pkg.b"}),
        ("pkg.a", False, "from .sub import c, helper", {"pkg.sub.c", "pkg.sub"}),
        ("pkg.sub.c", False, "def f():\n    from .. import a\n    from ..b import x\n", {"pkg.a", "pkg.b"}),
        ("pkg.sub", True, "from .d import y", {"pkg.sub.d"}),
        ("pkg.sub.c", False, "import pkg.sub.d as dd\nimport numpy\n", {"pkg.sub.d"}),
        ("pkg.a", False, "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.b import T\n", {"pkg.b"}),
        ("pkg.a", False, "from pkg import b, a", {"pkg.b"}),
    ],
)
def test_imports_are_resolved(module: str, is_package: bool, code: str, expected: set[str]) -> None:
    assert imports_of(ast.parse(code), module, is_package, _MODULES) == expected


def test_a_relative_import_beyond_the_package_is_refused() -> None:
    with pytest.raises(ValueError, match="beyond"):
        imports_of(ast.parse("from ... import x"), "pkg.a", False, _MODULES)


def test_find_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None  # a diamond is no cycle
    cycle = find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    assert cycle is not None and cycle[0] == cycle[-1] and set(cycle) == {"a", "b", "c"}
    assert find_cycle({"x": {"x"}}) == ["x", "x"]


def test_layer_of() -> None:
    assert LAYERS[layer_of("driveobs.observability.rank") or 0][0] == "core"
    assert LAYERS[layer_of("driveobs.studies.paper.analysis") or 0][0] == "applications"
    assert LAYERS[layer_of("driveobs") or 0][0] == "api"
    assert layer_of("driveobs.nowhere") is None
