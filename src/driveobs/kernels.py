"""Compiled numeric functions generated from any :class:`~driveobs.model.Model`.

One generator serves every model: the sympy expressions of ``f``, ``df/dx``, ``df/du``, ``h`` and
``dh/dx`` (derived quantities expanded, common subexpressions eliminated by :func:`sympy.cse`) are printed
as Python source with :mod:`math` functions, written as a module into a disk cache and compiled with
``numba.njit(cache=True)``. The fixed-step transitions of one sample (forward Euler and the classical
fourth-order Runge-Kutta scheme) and their exact Jacobians are part of the same generated module, so the
EKF of the paper's figure ``ekf`` can call them without any Python overhead.

Parameters are never compiled in: every function takes the parameter vector ``p`` (order of
``model.parameters``, see :meth:`~driveobs.model.Model.parameter_array`) and unpacks it at its top. The
generated code therefore depends on the model's *structure* only, and so does the cache key: the sha256 of
the generator version, the generator's own source file, and a canonical text of the expanded model without
its parameter values (names, sign assumptions, :func:`sympy.srepr` of ``f`` and ``h``). A model that
differs only in parameter values reuses the same compiled code.

Cache directory: ``$DRIVEOBS_CACHE`` if set, else ``~/.cache/driveobs/kernels``. Each model gives one
file ``driveobs_kernels_<name>_<hash>.py`` (``<name>`` the model name reduced to ASCII letters, digits and
``_``); numba keeps its machine code next to it in ``__pycache__``, so a second process loads the compiled
functions instead of compiling them again.

What may reach generated code, and what is imported from the cache (issue 8):

- only names that pass :func:`driveobs.names.check_identifier` (states, inputs, parameters; the model and
  output names never enter the source, not even its docstrings), and before any generated source is
  written or compiled, :class:`SourcePolicy` checks its syntax tree: every name, attribute, import and
  string literal must be one of the generator's own or a checked identifier;
- the cache folder is created ``0700`` and used only if it is the user's and neither group- nor
  world-writable, and every folder above it belongs to the user or root and is not world-writable
  (sticky folders such as ``/tmp`` excepted); otherwise the kernels are compiled in a private folder from
  :func:`tempfile.mkdtemp`, with a warning. numba's ``__pycache__`` inside it is kept ``0700``;
- every cached file ends with an HMAC-SHA256 of its content and cache key under a per-user secret
  (``.driveobs-cache-key``, ``0600``, in the cache folder); a file whose HMAC does not verify is not
  imported but generated again and replaced atomically. The verified bytes themselves are compiled (no
  ``.pyc`` is read), so nothing the user's driveobs did not write runs.

Example
-------
>>> from driveobs.machines import get_machine
>>> k = compile_model(get_machine("pm_dc"))
>>> k.f(np.array([1.0, 10.0, 0.0]), np.array([12.0]), k.params).shape
(3,)
"""

from __future__ import annotations

import ast
import atexit
import builtins
import contextlib
import functools
import hashlib
import hmac
import importlib.util
import math
import os
import re
import secrets
import shutil
import stat
import sys
import tempfile
import threading
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from .errors import GeneratedCodeError
from .model import Model
from .names import check_identifier

#: bump when the generated code changes in a way the key would not see
GENERATOR_VERSION = "driveobs-kernels-2"

_ARG_X, _ARG_U, _ARG_P = "x", "u", "p"
_RESERVED = {
    "x",
    "u",
    "p",
    "dt",
    "out",
    "fout",
    "jout",
    "hout",
    "wv",
    "wm",
    "math",
    "np",
    "numba",
    "njit",
    "N",
    "M",
    "NY",
    "NP",
    "KEY",
    "MODEL_NAME",
    "i",
    "j",
    "l",
    "s",
    "c",
    "st",
    # module-level names of the generated EKF modules (driveobs.estimation.ekf)
    "OK",
    "STATE_NOT_FINITE",
    "P_NOT_PD",
    "S_NOT_PD",
    "chol_ok",
}

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
#: names of the generators' own temporaries: one leading underscore, never a dunder
_TEMPORARY = re.compile(r"_[A-Za-z0-9][A-Za-z0-9_]*\Z")
_HEX_KEY = re.compile(r"[0-9a-f]{64}\Z")


def cache_dir() -> Path:
    """The kernel cache directory asked for: ``$DRIVEOBS_CACHE`` if set, else ``~/.cache/driveobs/kernels``.

    It is used only if it is private (see the module docstring); :func:`load_generated_module` falls back
    to a private temporary folder otherwise.
    """
    env = os.environ.get("DRIVEOBS_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "driveobs" / "kernels"


# ---------------------------------------------------------------------------------------------- printing
class _KernelPrinter(PythonCodePrinter):  # type: ignore[misc]
    """Python printer with ``math`` functions and model names mapped to checked local identifiers."""

    def __init__(self, names: dict[sp.Symbol, str]) -> None:
        super().__init__({"fully_qualified_modules": True, "standard": "python3"})
        self._names = names

    def _print_Symbol(self, expr: sp.Symbol) -> str:
        name = self._names.get(expr)
        if name is not None:
            return name
        # generator temporaries: plain symbols whose names start with one "_"; anything else is a symbol the
        # model did not declare (its expressions were not validated) and never becomes code
        if not _TEMPORARY.match(str(expr.name)):
            raise GeneratedCodeError(f"symbol {str(expr.name)[:80]!r} is not a declared name of the model")
        return str(expr.name)

    def _print_not_supported(self, expr: Any) -> str:
        raise GeneratedCodeError(f"{type(expr).__name__} in {str(expr)[:80]!r} cannot be compiled")


def code_printer(model: Model) -> tuple[_KernelPrinter, dict[str, str]]:
    """A printer for the (expanded) model's expressions and the model-name -> identifier map it uses.

    Model symbols print as identifiers that never start with ``_``; any plain ``sympy.Symbol`` (no
    assumptions) whose name starts with one ``_`` prints as its name, so generators use such names for
    their temporaries; any other symbol is refused (:class:`GeneratedCodeError`).
    """
    names = _local_names(model)
    return _KernelPrinter({model.sym(n): ident for n, ident in names.items()}), names


def _local_names(model: Model) -> dict[str, str]:
    """Model symbol name -> Python identifier that cannot collide with the generator's own names.

    Every name is first checked by :func:`~driveobs.names.check_identifier` (an ASCII identifier, not a
    keyword, not a dunder): this is the only way a user's text enters generated code.
    """
    taken = set(_RESERVED)
    out: dict[str, str] = {}
    banned = set(dir(builtins)) | _RESERVED
    where = f"model {model.name!r}"[:90]
    groups = (
        ("state", model.state_names),
        ("input", model.input_names),
        ("parameter", model.parameter_names),
        ("output", model.output_names),
    )
    for kind, group in groups:
        for name in group:
            check_identifier(name, f"{where}: {kind}")
    for name in (*model.state_names, *model.input_names, *model.parameter_names):
        ident = name
        if ident in banned or ident.startswith("_"):
            ident = "m_" + name
        while ident in taken:
            ident += "_"
        taken.add(ident)
        out[name] = ident
    return out


# ---------------------------------------------------------------------------------------------- guard
#: names any generated module may use besides its templates': the printer's math functions and builtins
_PRINTER_NAMES = frozenset(
    {n for n in dir(math) if not n.startswith("_")}
    | {
        "math",
        "numba",
        "numpy",
        "np",
        "njit",
        "cache",
        "error_model",
        "parallel",
        "prange",
        "float",
        "abs",
        "min",
        "max",
        "range",
        "int",
        "bool",
        "len",
        "round",
        "pow",
    }
)
#: string literals any generated module may use: the numba error model, the printer's infinities
_PRINTER_STRINGS = frozenset({"numpy", "nan", "inf", "-inf"})
_FORBIDDEN_NODES = (
    ast.ClassDef,
    ast.AsyncFunctionDef,
    ast.Lambda,
    ast.Global,
    ast.Nonlocal,
    ast.Delete,
    ast.With,
    ast.AsyncWith,
    ast.Try,
    ast.Await,
    ast.Yield,
    ast.YieldFrom,
    ast.JoinedStr,
)


@dataclass(frozen=True)
class SourcePolicy:
    """What a generated module may contain; :meth:`check` refuses anything else before it is compiled.

    Attributes
    ----------
    names
        Identifiers that may appear as a name, an attribute, an argument, a keyword, a function or an
        imported name (besides the generators' temporaries ``_name``).
    strings
        The only string literals allowed (the generator's own docstrings and constants).
    modules
        The only modules that may be imported.
    """

    names: frozenset[str]
    strings: frozenset[str]
    modules: frozenset[str]

    def check(self, source: str, where: str) -> None:
        """Raise :class:`GeneratedCodeError` unless every node of ``source`` is allowed by this policy."""
        try:
            tree = ast.parse(source)
        except SyntaxError as exc:
            raise GeneratedCodeError(f"{where}: the generated source does not parse (line {exc.lineno})") from None
        for node in ast.walk(tree):
            line = getattr(node, "lineno", "?")
            if isinstance(node, _FORBIDDEN_NODES):
                raise GeneratedCodeError(f"{where}: line {line}: {type(node).__name__} is not generated code")
            if isinstance(node, ast.Constant):
                if isinstance(node.value, bytes) or (isinstance(node.value, str) and node.value not in self.strings):
                    raise GeneratedCodeError(
                        f"{where}: line {line}: the literal {str(node.value)[:60]!r} is not one of the generator's"
                    )
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name not in self.modules:
                        raise GeneratedCodeError(f"{where}: line {line}: import of {alias.name!r} is not allowed")
                    self._name(alias.asname, where, line)
            elif isinstance(node, ast.ImportFrom):
                if node.level or node.module not in self.modules:
                    raise GeneratedCodeError(f"{where}: line {line}: import from {node.module!r} is not allowed")
                for alias in node.names:
                    self._name(alias.name, where, line)
                    self._name(alias.asname, where, line)
            else:
                for text in _identifiers(node):
                    self._name(text, where, line)

    def _name(self, text: str | None, where: str, line: object) -> None:
        if text is None:
            return
        if not _IDENT.match(text) or not (text in self.names or _TEMPORARY.match(text)):
            raise GeneratedCodeError(
                f"{where}: line {line}: the name {text[:60]!r} is neither the generator's own nor a checked "
                "identifier of the model"
            )


def _identifiers(node: ast.AST) -> list[str | None]:
    """The identifiers a node introduces or refers to (names, attributes, arguments, keywords, functions)."""
    if isinstance(node, ast.Name):
        return [node.id]
    if isinstance(node, ast.Attribute):
        return [node.attr]
    if isinstance(node, ast.arg):
        return [node.arg]
    if isinstance(node, ast.keyword):
        return [node.arg if node.arg is not None else "**"]
    if isinstance(node, ast.FunctionDef):
        return [node.name]
    return []


@functools.lru_cache(maxsize=64)
def _vocabulary(text: str) -> tuple[frozenset[str], frozenset[str]]:
    """Identifiers and string literals of one of the generators' own template texts (never user text)."""
    names: set[str] = set()
    strings: set[str] = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            strings.add(node.value)
        elif isinstance(node, ast.alias):
            names.update(n for n in (node.name, node.asname) if n)
        else:
            names.update(n for n in _identifiers(node) if n)
    return frozenset(names), frozenset(strings)


def _template_vocabulary(texts: Iterable[str]) -> tuple[set[str], set[str]]:
    names: set[str] = set()
    strings: set[str] = set()
    for text in texts:
        tnames, tstrings = _vocabulary(text)
        names |= tnames
        strings |= tstrings
    return names, strings


def source_policy(
    templates: Iterable[str] = (),
    *,
    identifiers: Iterable[str] = (),
    strings: Iterable[str] = (),
    modules: Iterable[str] = (),
) -> SourcePolicy:
    """The policy of a generated module made of the generator's fixed ``templates`` (whose names and
    literals are allowed), the model's checked ``identifiers``, further literals ``strings`` (the
    generator's docstrings), the printer's math functions, and imports of ``math``, ``numba``, ``numpy``
    and ``modules`` (e.g. the kernel module it calls)."""
    tnames, tstrings = _template_vocabulary(templates)
    idents = set(identifiers)
    bad = [i for i in idents if not _IDENT.match(i)]
    if bad:
        raise GeneratedCodeError(f"not an identifier: {bad[0][:60]!r}")
    return SourcePolicy(
        names=frozenset(_PRINTER_NAMES | tnames | idents),
        strings=frozenset(_PRINTER_STRINGS | tstrings | set(strings)),
        modules=frozenset({"math", "numba", "numpy", *modules}),
    )


def _block(
    printer: _KernelPrinter,
    targets: Sequence[str],
    exprs: Sequence[sp.Expr],
    indent: str = "    ",
) -> list[str]:
    """Assignments ``target = expr`` with common subexpressions factored out (``sympy.cse``)."""
    pairs = [(t, sp.sympify(e)) for t, e in zip(targets, exprs, strict=True)]
    nonzero = [(t, e) for t, e in pairs if e != 0]
    lines: list[str] = []
    if nonzero:
        repl, reduced = sp.cse([e for _, e in nonzero], symbols=sp.numbered_symbols("_t"), order="none")
        for sym, sub in repl:
            lines.append(f"{indent}{sym} = {printer.doprint(sub)}")
        values = dict(zip([t for t, _ in nonzero], reduced, strict=True))
    else:
        values = {}
    for t, _ in pairs:
        lines.append(f"{indent}{t} = {printer.doprint(values[t]) if t in values else '0.0'}")
    return lines


def _unpack(names: dict[str, str], model: Model, *, states: bool = True, inputs: bool = True) -> list[str]:
    lines: list[str] = []
    if states:
        lines += [f"    {names[n]} = {_ARG_X}[{i}]" for i, n in enumerate(model.state_names)]
    if inputs:
        lines += [f"    {names[n]} = {_ARG_U}[{i}]" for i, n in enumerate(model.input_names)]
    lines += [f"    {names[n]} = {_ARG_P}[{i}]" for i, n in enumerate(model.parameter_names)]
    return lines


_DECORATOR = '@numba.njit(cache=True, error_model="numpy")'

#: fixed code of every generated module (integrators and allocating wrappers)
_TEMPLATE = '''

# ------------------------------------------------------------------ allocating wrappers
@numba.njit(cache=True, error_model="numpy")
def f(x, u, p):
    out = np.empty(N)
    f_into(x, u, p, out)
    return out


@numba.njit(cache=True, error_model="numpy")
def dfdx(x, u, p):
    out = np.empty((N, N))
    dfdx_into(x, u, p, out)
    return out


@numba.njit(cache=True, error_model="numpy")
def dfdu(x, u, p):
    out = np.empty((N, M))
    dfdu_into(x, u, p, out)
    return out


@numba.njit(cache=True, error_model="numpy")
def h(x, p):
    out = np.empty(NY)
    h_into(x, p, out)
    return out


@numba.njit(cache=True, error_model="numpy")
def dhdx(x, p):
    out = np.empty((NY, N))
    dhdx_into(x, p, out)
    return out


# ------------------------------------------------------------------ one sample: forward Euler
@numba.njit(cache=True, error_model="numpy")
def step_euler_into(x, u, p, dt, out):
    """out = x + dt f(x, u)  (out must not alias x)"""
    f_into(x, u, p, out)
    for i in range(N):
        out[i] = x[i] + dt * out[i]


@numba.njit(cache=True, error_model="numpy")
def stepjac_euler_into(x, u, p, dt, out, jout, wv):
    """out = x + dt f(x, u), jout = I + dt df/dx(x, u); wv: work array (>= 1, N)"""
    fj_into(x, u, p, wv[0], jout)
    for i in range(N):
        out[i] = x[i] + dt * wv[0, i]
        for j in range(N):
            jout[i, j] = dt * jout[i, j]
        jout[i, i] += 1.0


# ------------------------------------------------------------------ one sample: classical RK4
@numba.njit(cache=True, error_model="numpy")
def step_rk4_into(x, u, p, dt, out, wv):
    """out = RK4 step of dt from x with u held; wv: work array (>= 2, N); out must not alias x"""
    k = wv[0]
    xs = wv[1]
    f_into(x, u, p, k)
    for i in range(N):
        out[i] = k[i]
        xs[i] = x[i] + 0.5 * dt * k[i]
    f_into(xs, u, p, k)
    for i in range(N):
        out[i] += 2.0 * k[i]
        xs[i] = x[i] + 0.5 * dt * k[i]
    f_into(xs, u, p, k)
    for i in range(N):
        out[i] += 2.0 * k[i]
        xs[i] = x[i] + dt * k[i]
    f_into(xs, u, p, k)
    for i in range(N):
        out[i] = x[i] + dt / 6.0 * (out[i] + k[i])


@numba.njit(cache=True, error_model="numpy")
def stepjac_rk4_into(x, u, p, dt, out, jout, wv, wm):
    """RK4 step and its exact Jacobian d(out)/dx by the chain rule through the four stages.

    Stage s: x_s = x + c_s dt k_{s-1}, k_s = f(x_s), dk_s/dx = A(x_s) (I + c_s dt dk_{s-1}/dx).
    wv: work array (>= 2, N); wm: work array (>= 3, N, N); out, jout must not alias x.
    """
    k = wv[0]
    xs = wv[1]
    A = wm[0]
    K = wm[1]
    G = wm[2]
    fj_into(x, u, p, k, A)
    for i in range(N):
        out[i] = k[i]
        for j in range(N):
            K[i, j] = A[i, j]
            jout[i, j] = A[i, j]
    for stage in range(3):
        c = dt if stage == 2 else 0.5 * dt
        w = 1.0 if stage == 2 else 2.0
        for i in range(N):
            xs[i] = x[i] + c * k[i]
        fj_into(xs, u, p, k, A)
        # G = I + c K (dx_s/dx), then K = A G (dk_s/dx)
        for i in range(N):
            for j in range(N):
                G[i, j] = c * K[i, j]
            G[i, i] += 1.0
        for i in range(N):
            for j in range(N):
                s = 0.0
                for l in range(N):
                    s += A[i, l] * G[l, j]
                K[i, j] = s
        for i in range(N):
            out[i] += w * k[i]
            for j in range(N):
                jout[i, j] += w * K[i, j]
    for i in range(N):
        out[i] = x[i] + dt / 6.0 * out[i]
        for j in range(N):
            jout[i, j] = dt / 6.0 * jout[i, j]
        jout[i, i] += 1.0


@numba.njit(cache=True, error_model="numpy")
def step_euler(x, u, p, dt):
    out = np.empty(N)
    step_euler_into(x, u, p, dt, out)
    return out


@numba.njit(cache=True, error_model="numpy")
def step_rk4(x, u, p, dt):
    out = np.empty(N)
    wv = np.empty((2, N))
    step_rk4_into(x, u, p, dt, out, wv)
    return out


@numba.njit(cache=True, error_model="numpy")
def jac_euler(x, u, p, dt):
    out = np.empty(N)
    jout = np.empty((N, N))
    wv = np.empty((1, N))
    stepjac_euler_into(x, u, p, dt, out, jout, wv)
    return jout


@numba.njit(cache=True, error_model="numpy")
def jac_rk4(x, u, p, dt):
    out = np.empty(N)
    jout = np.empty((N, N))
    wv = np.empty((2, N))
    wm = np.empty((3, N, N))
    stepjac_rk4_into(x, u, p, dt, out, jout, wv, wm)
    return jout
'''


def structure_text(model: Model, *, expand: bool = True) -> str:
    """Canonical text of a model without its parameter values: what the generated code depends on.

    Names, the parameters' sign assumptions (they steer sympy's simplifications) and the exact expressions
    (:func:`sympy.srepr`, symbols with their assumptions); values, units and descriptions are left out.
    ``expand`` (the kernels' view): derived quantities expanded; without it they are kept as atoms and
    their definitions are part of the text (the symbolic results' view, :mod:`driveobs.structure`).
    """
    m = model.expand_derived() if expand else model
    lines = [
        f"name {m.name!r}",
        f"states {m.state_names!r}",
        f"inputs {m.input_names!r}",
        f"parameters {[(p.name, p.constraint) for p in m.parameters]!r}",
        f"outputs {m.output_names!r}",
    ]
    lines += [f"derived {d.name!r} {sp.srepr(d.expr)}" for d in m.derived]  # none when expanded
    lines += [f"f {sp.srepr(e)}" for e in m.dynamics]
    lines += [f"h {sp.srepr(o.expr)}" for o in m.outputs]
    return "\n".join(lines)


@functools.cache
def source_digest(path: str) -> str:
    """sha256 of a generator's own source file, part of the cache keys: editing a generator invalidates."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def model_key(model: Model) -> str:
    """sha256 cache key of the code generated for ``model`` (independent of parameter values)."""
    text = "\n".join([GENERATOR_VERSION, f"sympy {sp.__version__}", source_digest(__file__), structure_text(model)])
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


#: docstrings of the generated functions (fixed text: no name of the model ever enters the source)
_DOCS = {
    "f_into": "out = f(x, u)",
    "dfdx_into": "out = df/dx(x, u)",
    "dfdu_into": "out = df/du(x, u)",
    "fj_into": "fout = f(x, u), jout = df/dx(x, u)",
    "h_into": "out = h(x)",
    "dhdx_into": "out = dh/dx(x)",
    "hj_into": "hout = h(x), jout = dh/dx(x)",
}
_HEADER = """import math

import numba
import numpy as np
"""


def module_doc(what: str, version: str, key: str) -> str:
    """The docstring of a generated module: fixed text and the (hexadecimal) cache key, nothing else."""
    if not _HEX_KEY.match(key):
        raise GeneratedCodeError(f"not a cache key: {key[:70]!r}")
    return f"{what}, generated by driveobs ({version}). Do not edit.\n\nkey: {key}\n"


def kernel_policy(model: Model, key: str) -> SourcePolicy:
    """The :class:`SourcePolicy` of the kernel module of ``model``: the templates' names, the model's checked
    identifiers (:func:`code_printer`), the fixed docstrings."""
    _, names = code_printer(model.expand_derived())
    fixed = [*_DOCS, "N", "M", "NY", "NP", "KEY", "x", "u", "p", "out", "fout", "jout", "hout"]
    return source_policy(
        [_HEADER, _TEMPLATE],
        identifiers=[*names.values(), *fixed],
        strings=[*_DOCS.values(), module_doc("Kernels of one model", GENERATOR_VERSION, key), key],
    )


def generate_source(model: Model, key: str | None = None) -> str:
    """The Python source of the kernel module for ``model`` (see the module docstring).

    Functions (``x`` state ``(n,)``, ``u`` input ``(m,)``, ``p`` parameters ``(np,)``, ``dt`` in s):
    ``f_into(x, u, p, out)``, ``dfdx_into``, ``dfdu_into``, ``fj_into(x, u, p, fout, jout)`` (f and df/dx
    from one set of common subexpressions), ``h_into(x, p, out)``, ``dhdx_into``, ``hj_into``, the
    allocating ``f``, ``dfdx``, ``dfdu``, ``h``, ``dhdx``, and the sample transitions ``step_euler``,
    ``step_rk4``, ``jac_euler``, ``jac_rk4`` with their in-place forms. numba compiles each function on its
    first call only (no signatures), so a program that uses the Euler step never compiles the RK4 one.

    Names of the model reach the source only as identifiers checked by
    :func:`~driveobs.names.check_identifier`; the result is checked by :func:`kernel_policy` before it is
    returned (:class:`GeneratedCodeError` if anything else got in).
    """
    key = key or model_key(model)
    m = model.expand_derived()
    pr, names = code_printer(m)
    n, nu, ny = m.n, len(m.inputs), len(m.outputs)
    x, u = m.x, m.u
    fx = m.f
    hx = m.h
    J = fx.jacobian(x)
    Ju = fx.jacobian(u) if nu else sp.zeros(n, 0)
    H = hx.jacobian(x)
    ft = [f"out[{i}]" for i in range(n)]
    jt = [f"out[{i}, {j}]" for i in range(n) for j in range(n)]

    lines = [
        '"""' + module_doc("Kernels of one model", GENERATOR_VERSION, key) + '"""',
        _HEADER,
        f"KEY = {key!r}",
        f"N = {n}",
        f"M = {nu}",
        f"NY = {ny}",
        f"NP = {len(m.parameters)}",
        "",
    ]

    def func(name: str, args: str, body: list[str]) -> None:
        lines.extend(["", "", _DECORATOR, f"def {name}({args}):", f'    """{_DOCS[name]}"""', *body])

    func("f_into", "x, u, p, out", _unpack(names, m) + _block(pr, ft, list(fx)))
    func("dfdx_into", "x, u, p, out", _unpack(names, m) + _block(pr, jt, list(J)))
    func(
        "dfdu_into",
        "x, u, p, out",
        _unpack(names, m) + _block(pr, [f"out[{i}, {j}]" for i in range(n) for j in range(nu)], list(Ju)),
    )
    func(
        "fj_into",
        "x, u, p, fout, jout",
        _unpack(names, m) + _block(pr, [f"f{t}" for t in ft] + [f"j{t}" for t in jt], list(fx) + list(J)),
    )
    ht = [f"out[{i}]" for i in range(ny)]
    hjt = [f"out[{i}, {j}]" for i in range(ny) for j in range(n)]
    func("h_into", "x, p, out", _unpack(names, m, inputs=False) + _block(pr, ht, list(hx)))
    func("dhdx_into", "x, p, out", _unpack(names, m, inputs=False) + _block(pr, hjt, list(H)))
    func(
        "hj_into",
        "x, p, hout, jout",
        _unpack(names, m, inputs=False)
        + _block(pr, [f"h{t}" for t in ht] + [f"j{t}" for t in hjt], list(hx) + list(H)),
    )
    source = "\n".join(lines) + "\n" + _TEMPLATE
    kernel_policy(model, key).check(source, f"kernels of model {model.name!r}"[:90])
    return source


# ---------------------------------------------------------------------------------------------- modules
_LOCK = threading.RLock()
_HMAC_PREFIX = b"# driveobs-hmac-sha256: "
_SECRET_FILE = ".driveobs-cache-key"


class _UntrustedCacheError(Exception):
    """The cache folder asked for cannot be trusted (reason in the message)."""


@dataclass(frozen=True)
class _Store:
    """A private folder for generated modules and the secret that signs them."""

    directory: Path
    secret: bytes
    private_temporary: bool


_STORES: dict[str, _Store] = {}


def _store() -> _Store:
    """The store of :func:`cache_dir` if it is private, else a private temporary folder (with a warning)."""
    requested = cache_dir()
    hit = _STORES.get(str(requested))
    if hit is not None:
        return hit
    try:
        store = _open_store(requested)
    except _UntrustedCacheError as exc:
        private = Path(tempfile.mkdtemp(prefix="driveobs-kernels-"))  # 0700, owned by this user
        atexit.register(shutil.rmtree, private, ignore_errors=True)
        warnings.warn(
            f"kernel cache {requested}: {exc}; compiling in the private folder {private} instead "
            "(not kept: the next process compiles again)",
            RuntimeWarning,
            stacklevel=4,
        )
        store = _Store(private, secrets.token_bytes(32), True)
    _STORES[str(requested)] = store
    return store


def _open_store(directory: Path) -> _Store:
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise _UntrustedCacheError(f"cannot be created ({exc.strerror or exc})") from None
    _check_private(directory)
    for above in directory.resolve().parents:
        _check_ancestor(above)
    _private_pycache(directory / "__pycache__")
    return _Store(directory, _secret(directory), False)


def _uid() -> int | None:
    getuid = getattr(os, "getuid", None)
    return getuid() if getuid is not None else None


def _check_private(directory: Path) -> None:
    """Raise :class:`_UntrustedCacheError` unless ``directory`` is a folder of this user that only they can write."""
    try:
        st = os.stat(directory)
    except OSError as exc:
        raise _UntrustedCacheError(f"cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISDIR(st.st_mode):
        raise _UntrustedCacheError(f"{directory} is not a folder")
    uid = _uid()
    if uid is not None and st.st_uid != uid:
        raise _UntrustedCacheError(f"{directory} is owned by another user (uid {st.st_uid})")
    if st.st_mode & 0o022:
        mode = stat.S_IMODE(st.st_mode)
        raise _UntrustedCacheError(f"{directory} is writable by other users (mode {mode:o}; chmod 700 it)")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise _UntrustedCacheError(f"{directory} is not writable")


def _private_pycache(pycache: Path) -> None:
    """numba's cache folder next to the modules: created ``0700`` here (numba would use the umask); one of
    this user's is tightened to ``0700`` (nobody else can reach it inside the private cache folder)."""
    try:
        pycache.mkdir(mode=0o700, exist_ok=True)
        st = os.lstat(pycache)
    except OSError as exc:
        raise _UntrustedCacheError(f"{pycache} cannot be created ({exc.strerror or exc})") from None
    uid = _uid()
    if not stat.S_ISDIR(st.st_mode) or (uid is not None and st.st_uid != uid):
        raise _UntrustedCacheError(f"{pycache} is not a folder of this user")
    if st.st_mode & 0o077:
        os.chmod(pycache, 0o700)


def _check_ancestor(directory: Path) -> None:
    """A folder above the cache: owned by this user or root, and not writable by everyone unless sticky
    (``/tmp``); group-writable is accepted (the user's private group under umask 002)."""
    try:
        st = os.stat(directory)
    except OSError as exc:
        raise _UntrustedCacheError(f"{directory} cannot be read ({exc.strerror or exc})") from None
    uid = _uid()
    if uid is not None and st.st_uid not in (uid, 0):
        raise _UntrustedCacheError(f"the folder {directory} above it is owned by another user (uid {st.st_uid})")
    if st.st_mode & 0o002 and not st.st_mode & stat.S_ISVTX:
        raise _UntrustedCacheError(f"the folder {directory} above it is writable by other users")


def _secret(directory: Path) -> bytes:
    """The per-user secret of the cache (32 random bytes in a ``0600`` file), created on first use."""
    path = directory / _SECRET_FILE
    for _ in range(2):
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        except FileNotFoundError:
            tmp_fd, tmp = tempfile.mkstemp(dir=directory, prefix=f"{_SECRET_FILE}.", suffix=".tmp")  # 0600
            try:
                with os.fdopen(tmp_fd, "wb") as fh:
                    fh.write(secrets.token_bytes(32))
                # link publishes the complete file and never replaces another process's (the race is fine)
                with contextlib.suppress(FileExistsError):
                    os.link(tmp, path)
            finally:
                os.unlink(tmp)
            continue
        except OSError as exc:
            raise _UntrustedCacheError(f"its key file {path} cannot be read ({exc.strerror or exc})") from None
        with os.fdopen(fd, "rb") as fh:
            st = os.fstat(fh.fileno())
            uid = _uid()
            if not stat.S_ISREG(st.st_mode) or (uid is not None and st.st_uid != uid) or st.st_mode & 0o077:
                raise _UntrustedCacheError(f"its key file {path} is not a private file of this user (mode 600)")
            data = fh.read(64)
        if len(data) != 32:
            raise _UntrustedCacheError(f"its key file {path} is damaged (delete it to start a new cache)")
        return data
    raise _UntrustedCacheError(f"its key file {path} cannot be created")


def _signature(secret: bytes, key: str, body: bytes) -> bytes:
    return hmac.new(secret, key.encode("ascii") + b"\n" + body, hashlib.sha256).hexdigest().encode("ascii")


def _verified(path: Path, secret: bytes, key: str) -> bytes | None:
    """The bytes of ``path`` if it is a module driveobs wrote for ``key`` under ``secret`` (HMAC), else None."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            return None
        data = fh.read()
    if not data.endswith(b"\n"):
        return None
    cut = data.rfind(b"\n", 0, len(data) - 1) + 1
    body, trailer = data[:cut], data[cut:-1]
    if not trailer.startswith(_HMAC_PREFIX):
        return None
    if not hmac.compare_digest(trailer[len(_HMAC_PREFIX) :], _signature(secret, key, body)):
        return None
    return data


def load_generated_module(
    module_name: str,
    source: str | Callable[[], str],
    *,
    key: str,
    policy: SourcePolicy | Callable[[], SourcePolicy],
) -> ModuleType:
    """Import the generated module ``module_name`` from the cache, writing it first if needed.

    The file ``<cache>/<module_name>.py`` is used only if its HMAC (last line) verifies under the cache's
    secret for ``key``: then it is what this user's driveobs wrote for ``key``. Otherwise ``source`` (the
    text, or a callable returning it, called only then) is checked against ``policy`` (or the policy a
    callable returns, called only then; :meth:`SourcePolicy.check`), signed and written atomically,
    replacing whatever was there. The
    verified bytes are compiled directly (never a ``.pyc``), under the file's path, so numba's on-disk
    cache (``__pycache__`` next to it) is reused by the next process.

    Used for the kernel modules and by other generators (e.g. the EKF loop) that import a kernel module
    by name.
    """
    if not _IDENT.match(module_name) or len(module_name) > 200:
        raise ValueError(f"not a module name: {module_name[:80]!r}")
    if not _HEX_KEY.match(key):
        raise ValueError(f"not a cache key (sha256 hex digest): {key[:80]!r}")
    with _LOCK:
        if module_name in sys.modules:
            return sys.modules[module_name]
        store = _store()
        path = store.directory / f"{module_name}.py"
        data = _verified(path, store.secret, key)
        if data is None:
            text = source if isinstance(source, str) else source()
            rules = policy if isinstance(policy, SourcePolicy) else policy()
            rules.check(text, f"generated module {module_name}")
            body = text.encode("utf-8")
            if not body.endswith(b"\n"):
                body += b"\n"
            data = body + _HMAC_PREFIX + _signature(store.secret, key, body) + b"\n"
            _write_atomically(path, data)
        return _execute(module_name, path, data)


def _write_atomically(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _execute(module_name: str, path: Path, data: bytes) -> ModuleType:
    """The module made by executing the (verified) ``data`` as the file ``path``."""
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None:  # pragma: no cover - importlib contract
        raise ImportError(f"cannot import generated module {path}")
    module = importlib.util.module_from_spec(spec)
    code = compile(data, str(path), "exec", dont_inherit=True)
    sys.modules[module_name] = module
    try:
        exec(code, module.__dict__)
    except BaseException:
        del sys.modules[module_name]
        raise
    return module


def _module_name(model: Model, key: str) -> str:
    """``driveobs_kernels_<name>_<hash>``: the model name reduced to ASCII letters, digits and ``_``."""
    safe = re.sub(r"[^A-Za-z0-9_]", "_", model.name)[:40]
    return f"driveobs_kernels_{safe}_{key[:20]}"


# ---------------------------------------------------------------------------------------------- API
@dataclass(frozen=True, eq=False)
class Kernels:
    """Compiled numeric functions of one model (see :func:`compile_model`).

    The function attributes are numba dispatchers: callable from Python with float64 NumPy arrays and from
    other numba-compiled code. ``x`` has shape ``(n,)``, ``u`` ``(m,)`` (``(0,)`` for a model without
    inputs), ``p`` ``(np,)`` in the order of ``model.parameters``, ``dt`` is the sample time in s.

    From other compiled code, prefer calling them as *globals* of a module (e.g. a generated module that
    imports ``module_name``, as :mod:`driveobs.estimation.ekf` does): numba can compile a function that
    receives a dispatcher as an argument, but it cannot reuse such a compilation from its disk cache. In
    hot loops use the allocation-free forms of ``module``: ``f_into(x, u, p, out)``,
    ``fj_into(x, u, p, fout, jout)``, ``hj_into(x, p, hout, jout)``, ``step_rk4_into(x, u, p, dt, out, wv)``
    (``wv`` a ``(2, n)`` work array), ``stepjac_rk4_into(x, u, p, dt, out, jout, wv, wm)`` (``wm``
    ``(3, n, n)``) and ``stepjac_euler_into(x, u, p, dt, out, jout, wv)``.

    Attributes
    ----------
    model
        The model the kernels were generated from.
    module
        The generated module (its ``*_into`` functions write into preallocated arrays).
    path
        The generated source file in the cache directory.
    key
        The cache key (sha256).
    params
        The model's parameter values, ``model.parameter_array()``.
    f, dfdx, dfdu, h, dhdx
        ``f(x, u, p) -> (n,)``, ``dfdx(x, u, p) -> (n, n)``, ``dfdu(x, u, p) -> (n, m)``,
        ``h(x, p) -> (ny,)``, ``dhdx(x, p) -> (ny, n)``.
    step_euler, step_rk4
        ``(x, u, p, dt) -> x_next``: one sample with ``u`` held (zero-order hold), forward Euler
        ``x + dt f(x, u)`` or the classical fourth-order Runge-Kutta scheme.
    jac_euler, jac_rk4
        ``(x, u, p, dt) -> (n, n)``: the Jacobian of the step, ``I + dt df/dx`` and the exact
        derivative of the RK4 step (chain rule through its four stages).
    """

    model: Model
    module: ModuleType
    path: Path
    key: str
    params: np.ndarray
    n: int
    m: int
    ny: int
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    parameter_names: tuple[str, ...]
    f: Any
    dfdx: Any
    dfdu: Any
    h: Any
    dhdx: Any
    step_euler: Any
    step_rk4: Any
    jac_euler: Any
    jac_rk4: Any

    @property
    def module_name(self) -> str:
        return self.module.__name__

    def with_model(self, model: Model) -> Kernels:
        """The same compiled code for a model of the same structure (e.g. other parameter values)."""
        return compile_model(model)


_MEMO: dict[str, ModuleType] = {}


def compile_model(model: Model) -> Kernels:
    """Generate, cache and compile the kernels of ``model``.

    The generated module is memoised in-process and cached on disk (see the module docstring); numba
    compiles each function on its first call with given argument types and caches the machine code.
    Models that differ only in parameter values share one module; ``Kernels.params`` holds this model's
    values.
    """
    if not isinstance(model, Model):
        raise TypeError(f"compile_model expects a driveobs Model, got {type(model).__name__}")
    key = model_key(model)
    module = _MEMO.get(key)
    if module is None:
        name = _module_name(model, key)
        module = load_generated_module(
            name, lambda: generate_source(model, key), key=key, policy=lambda: kernel_policy(model, key)
        )
        _MEMO[key] = module
    params = model.parameter_array()
    return Kernels(
        model=model,
        module=module,
        path=Path(str(module.__file__)),
        key=key,
        params=params,
        n=model.n,
        m=len(model.inputs),
        ny=len(model.outputs),
        state_names=model.state_names,
        input_names=model.input_names,
        output_names=model.output_names,
        parameter_names=model.parameter_names,
        f=module.f,
        dfdx=module.dfdx,
        dfdu=module.dfdu,
        h=module.h,
        dhdx=module.dhdx,
        step_euler=module.step_euler,
        step_rk4=module.step_rk4,
        jac_euler=module.jac_euler,
        jac_rk4=module.jac_rk4,
    )


__all__ = [
    "GENERATOR_VERSION",
    "GeneratedCodeError",
    "Kernels",
    "SourcePolicy",
    "cache_dir",
    "code_printer",
    "compile_model",
    "generate_source",
    "kernel_policy",
    "load_generated_module",
    "model_key",
    "module_doc",
    "source_digest",
    "source_policy",
    "structure_text",
]
