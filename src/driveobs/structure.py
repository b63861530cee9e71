"""Caches of symbolic results keyed on a model's *structure*, parameter values passed as numbers.

A determinant, an observability vector or a machine condition depends on the model's names, symbols (with
their sign assumptions), expressions, angle states and declared roles (:mod:`driveobs.flux`), never on the
values of its parameters: they stay symbols in every symbolic result and are given as numbers where a
result is evaluated. Two models that differ only in parameter values (:meth:`Model.with_parameters
<driveobs.model.Model.with_parameters>`) therefore share one cached result, as the compiled kernels
already do (:func:`driveobs.kernels.model_key`).

:func:`structure_key` is the sha256 of :func:`driveobs.kernels.structure_text` of the model as written
(derived quantities kept as atoms, their definitions included) plus what the symbolic engine reads beyond
``f`` and ``h``: which states are angles and the declared roles. Units, descriptions, nominal magnitudes
and parameter values are left out.

:class:`StructureCache` is a bounded least-recently-used cache (one per cached function, at most
``maxsize`` entries, so that a sweep over thousands of parameter variants keeps one entry, not thousands).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

import sympy as sp

from .kernels import structure_text
from .model import Model

T = TypeVar("T")

#: bump when a symbolic result changes in a way the key would not see
STRUCTURE_VERSION = "driveobs-structure-1"


def _canonical(value: object) -> str:
    """Exact text of a declaration's field: ``srepr`` for sympy objects (assumptions included)."""
    if isinstance(value, sp.Basic):
        return sp.srepr(value)
    if isinstance(value, tuple):
        return "(" + ", ".join(_canonical(v) for v in value) + ",)"
    if isinstance(value, (str, int, float, bool)) or value is None:
        return repr(value)
    raise TypeError(f"no canonical text for {type(value).__name__}")


def roles_text(model: Model) -> str:
    """Canonical text of the model's declared roles (:mod:`driveobs.flux`), ``roles None`` if none."""
    roles = model.flux
    if roles is None:
        return "roles None"
    fields = [f"{f.name}={_canonical(getattr(roles, f.name))}" for f in dataclasses.fields(roles)]
    return f"roles {type(roles).__name__} {roles.kind} " + " ".join(fields)


def symbolic_structure_text(model: Model) -> str:
    """Everything the symbolic results of ``model`` depend on, without parameter values."""
    return "\n".join(
        [
            STRUCTURE_VERSION,
            f"sympy {sp.__version__}",
            structure_text(model, expand=False),
            f"angles {tuple(v.name for v in model.states if v.angle)!r}",
            roles_text(model),
        ]
    )


class StructureCache(Generic[T]):
    """A bounded LRU cache of values by key (thread-safe).

    Parameters
    ----------
    maxsize
        Most entries kept; the least recently used one is dropped beyond it.
    """

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be at least 1, got {maxsize}")
        self.maxsize = maxsize
        self._data: OrderedDict[Hashable, T] = OrderedDict()
        self._lock = threading.RLock()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._data

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        """The value for ``key``, built by ``build()`` (and kept) if absent.

        ``build`` runs outside the lock (a symbolic derivation may take seconds); if it raises, nothing is
        kept and the error propagates.
        """
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                self.hits += 1
                return self._data[key]
            self.misses += 1
        value = build()
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self.hits = self.misses = 0


def _digest(model: Model) -> str:
    return hashlib.sha256(symbolic_structure_text(model).encode("utf-8")).hexdigest()


#: keys already computed, by the identity of the model's expression containers (shared by the parameter
#: variants of one model, which :meth:`~driveobs.model.Model.with_parameters` copies by reference)
_KEYS: StructureCache[tuple[tuple[object, ...], str]] = StructureCache(256)


def structure_key(model: Model) -> str:
    """sha256 of :func:`symbolic_structure_text`: equal for models that differ only in parameter values.

    The text (``srepr`` of every expression) takes milliseconds for a machine model; it is computed once
    per set of expression objects: a variant that shares them (e.g. from ``with_parameters``) reuses the
    key. The objects are held with the key, so their identities cannot be reused while it is kept.
    """
    held = (model.dynamics, model.outputs, model.derived, model.flux)
    ident = (
        model.name,
        tuple((v.name, v.angle) for v in model.states),
        model.input_names,
        tuple((p.name, p.constraint) for p in model.parameters),
        tuple(id(h) for h in held),
    )
    objects, key = _KEYS.get(ident, lambda: (held, _digest(model)))
    if all(a is b for a, b in zip(objects, held)):
        return key
    return _digest(model)


def structure_cached(maxsize: int = 32) -> Callable[[Callable[..., T]], Callable[..., T]]:
    """Decorator: cache ``fn(model, *args, **kwargs)`` on ``(structure_key(model), args, kwargs)``.

    For functions whose result does not depend on the parameter values (parameters are arguments of the
    functions it holds, given as numbers where they are called); the first model of a structure derives it,
    its parameter variants reuse it. At most ``maxsize`` results are kept (``wrapper.cache``).
    """

    def decorate(fn: Callable[..., T]) -> Callable[..., T]:
        cache: StructureCache[T] = StructureCache(maxsize)

        @functools.wraps(fn)
        def wrapper(model: Model, *args: Hashable, **kwargs: Hashable) -> T:
            key = (structure_key(model), args, tuple(sorted(kwargs.items())))
            return cache.get(key, lambda: fn(model, *args, **kwargs))

        wrapper.cache = cache  # type: ignore[attr-defined]
        return wrapper

    return decorate


__all__ = [
    "STRUCTURE_VERSION",
    "StructureCache",
    "roles_text",
    "structure_cached",
    "structure_key",
    "symbolic_structure_text",
]
