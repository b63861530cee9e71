"""The curated public API: ``driveobs`` and its subpackages export what users call, lazily.

Every exported name is the object its module defines; the static imports that type checkers read (under
``if TYPE_CHECKING:``) list the same names from the same modules as the lazy table; no export is shadowed by
a submodule of the same name; every exported name resolves and has a docstring (a constant: a ``#:`` comment);
and ``import driveobs`` imports none of the heavy libraries.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

SRC = Path(__file__).resolve().parent.parent / "src" / "driveobs"

#: the packages whose ``__init__`` exports lazily through :func:`driveobs.lazy.lazy_exports`
LAZY_PACKAGES = (
    "driveobs",
    "driveobs.estimation",
    "driveobs.io",
    "driveobs.observability",
    "driveobs.report",
    "driveobs.studies",
    "driveobs.studies.paper",
    "driveobs.simulation",
)

#: every package with a curated ``__all__``: the lazy ones and the machine library (imported eagerly)
PUBLIC_PACKAGES = (*LAZY_PACKAGES, "driveobs.machines")

#: what users call, in the package itself (issue 10)
USER_NAMES = (
    "analyze",
    "Analysis",
    "Model",
    "MonitorConfig",
    "ObservabilityMonitor",
    "generic_rank",
    "get_machine",
    "induction_conditions",
    "load_model",
    "monitor_recording",
    "observability_vector",
    "read_recording",
    "run_ekf",
    "simulate",
)


def _init_file(package: str) -> Path:
    return SRC.joinpath(*package.split(".")[1:], "__init__.py")


def _type_checking_imports(package: str) -> dict[str, str]:
    """Name -> module (as written, relative) of the imports under ``if TYPE_CHECKING:`` in the ``__init__``."""
    tree = ast.parse(_init_file(package).read_text(encoding="utf-8"))
    out: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for sub in node.body:
                assert isinstance(sub, ast.ImportFrom), ast.dump(sub)
                for alias in sub.names:
                    assert alias.asname == alias.name, f"{package}: re-export {alias.name} as itself"
                    out[alias.name] = "." * sub.level + (sub.module or "")
    return out


def _submodules(package: ModuleType) -> set[str]:
    root = Path(package.__file__ or "").parent
    return {p.stem for p in root.glob("*.py") if p.stem != "__init__"} | {
        p.name for p in root.iterdir() if (p / "__init__.py").is_file()
    }


@pytest.mark.parametrize("package", LAZY_PACKAGES)
def test_exports_are_the_objects_of_their_modules(package: str) -> None:
    pkg = importlib.import_module(package)
    exports: dict[str, str] = pkg._EXPORTS
    assert exports and set(exports) <= set(pkg.__all__)
    for name, module in exports.items():
        defining = importlib.import_module(module, package)
        assert getattr(pkg, name) is getattr(defining, name), name
        assert name in dir(pkg)


@pytest.mark.parametrize("package", LAZY_PACKAGES)
def test_static_imports_match_the_lazy_table(package: str) -> None:
    pkg = importlib.import_module(package)
    assert _type_checking_imports(package) == pkg._EXPORTS


@pytest.mark.parametrize("package", LAZY_PACKAGES)
def test_no_export_is_shadowed_by_a_submodule(package: str) -> None:
    pkg = importlib.import_module(package)
    assert not set(pkg._EXPORTS) & _submodules(pkg)


def test_unknown_names_and_submodules() -> None:
    import driveobs

    with pytest.raises(AttributeError, match="no_such_name"):
        _ = driveobs.no_such_name  # type: ignore[attr-defined]
    from driveobs import kernels  # a submodule is still imported by ``from package import``

    assert kernels.__name__ == "driveobs.kernels"


def test_what_users_call_is_in_the_package() -> None:
    import driveobs

    assert set(USER_NAMES) <= set(driveobs.__all__)
    assert driveobs.__version__ == importlib.import_module("driveobs.version").__version__


def _documented_constant(package: ModuleType, name: str) -> bool:
    """A value that is not a class or function is documented by a ``#:`` comment on the line above its
    top-level assignment (or by a string right after it) in a module of ``package``."""
    root = Path(package.__file__ or "").parent
    for path in [*root.rglob("*.py"), SRC / "version.py"]:
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        body = ast.parse(text).body
        for i, node in enumerate(body):
            targets = (
                node.targets
                if isinstance(node, ast.Assign)
                else [node.target]
                if isinstance(node, ast.AnnAssign)
                else []
            )
            if any(isinstance(t, ast.Name) and t.id == name for t in targets):
                after = body[i + 1] if i + 1 < len(body) else None
                if lines[node.lineno - 2].lstrip().startswith("#:"):
                    return True
                if (
                    isinstance(after, ast.Expr)
                    and isinstance(after.value, ast.Constant)
                    and isinstance(after.value.value, str)
                ):
                    return True
    return False


@pytest.mark.parametrize("package", PUBLIC_PACKAGES)
def test_every_export_resolves_and_is_documented(package: str) -> None:
    pkg = importlib.import_module(package)
    assert pkg.__doc__ and pkg.__all__ and len(set(pkg.__all__)) == len(pkg.__all__)
    undocumented = []
    for name in pkg.__all__:
        assert not name.startswith("_") or name == "__version__", f"{package}: {name} is private"
        obj = getattr(pkg, name)  # resolves (AttributeError otherwise)
        if inspect.isclass(obj):
            documented = bool(vars(obj).get("__doc__"))  # its own docstring, not a base class's
        elif inspect.isroutine(obj) or hasattr(obj, "py_func"):  # a function, or a numba-compiled one
            documented = bool(obj.__doc__)
        else:  # a constant or a type alias
            documented = _documented_constant(pkg, name)
        if not documented:
            undocumented.append(name)
    assert not undocumented, f"{package}: exported without a docstring: {', '.join(undocumented)}"


def test_the_documentation_check_can_fail() -> None:
    import driveobs.machines

    assert _documented_constant(driveobs.machines, "MACHINES")
    assert not _documented_constant(driveobs.machines, "no_such_constant")
    assert not _documented_constant(driveobs.machines, "Callable")  # imported, not assigned


def test_import_driveobs_is_light() -> None:
    code = "import sys, driveobs; print(sorted(m for m in ('numba', 'numpy', 'sympy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
