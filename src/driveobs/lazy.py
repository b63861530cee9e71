"""Lazy exports of a package's public API (PEP 562 module ``__getattr__``).

A package's ``__init__`` lists what users call and the module that defines each name; the module is imported
on first use only. So ``import driveobs`` stays cheap (no sympy, numpy or numba until a name needs them), and
importing one submodule (``driveobs.observability.lie``) does not import its siblings through the package's
``__init__``.

Example, in a package's ``__init__.py``::

    _EXPORTS = {"generic_rank": ".rank", "observability_vector": ".conditions"}
    __all__ = sorted(_EXPORTS)
    __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

A name must not be the name of a submodule of the package: importing that submodule would replace the
export by the module (Python sets the package attribute of every imported submodule).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, exports: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` for the lazy ``exports``.

    Parameters
    ----------
    package
        The package's ``__name__``.
    exports
        Public name -> module that defines it (relative to ``package``, e.g. ``".rank"``, or absolute).
    namespace
        The package's ``globals()``: a resolved name is stored there, so it is looked up only once.

    Returns
    -------
    (__getattr__, __dir__)
        ``__getattr__(name)`` imports the defining module and returns the name, or raises
        :class:`AttributeError` for a name that is not exported (so that ``from package import submodule``
        still imports the submodule); ``__dir__()`` lists the package's names and its exports.
    """

    def getattr_(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        namespace[name] = value
        return value

    def dir_() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return getattr_, dir_
