"""The curated public API: ``driveobs`` and its subpackages export what users call, lazily.

Every exported name is the object its module defines; the static imports that type checkers read (under
``if TYPE_CHECKING:``) list the same names from the same modules as the lazy table; no export is shadowed by
a submodule of the same name; and ``import driveobs`` imports none of the heavy libraries.
"""

from __future__ import annotations

import ast
import importlib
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
    "driveobs.studies.paper",
    "driveobs.simulation",
)

#: what users call, in the package itself (issue 10)
USER_NAMES = (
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


def test_import_driveobs_is_light() -> None:
    code = "import sys, driveobs; print(sorted(m for m in ('numba', 'numpy', 'sympy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
