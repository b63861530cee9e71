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
the generator version, the generator's own source file, and the canonical text :meth:`~driveobs.model.Model.to_toml`
of the expanded model with its parameter values neutralised. A model that differs only in parameter values
reuses the same compiled code.

Cache directory: ``$DRIVEOBS_CACHE`` if set, else ``~/.cache/driveobs/kernels``. Each model gives one
file ``driveobs_kernels_<name>_<hash>.py``; numba keeps its machine code next to it in ``__pycache__``, so
a second process loads the compiled functions instead of compiling them again.

Example
-------
>>> from driveobs.machines import get_machine
>>> k = compile_model(get_machine("pm_dc"))
>>> k.f(np.array([1.0, 10.0, 0.0]), np.array([12.0]), k.params).shape
(3,)
"""

from __future__ import annotations

import builtins
import functools
import getpass
import hashlib
import importlib.util
import keyword
import os
import re
import sys
import tempfile
import threading
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from .model import Model

#: bump when the generated code changes in a way the key would not see
GENERATOR_VERSION = "driveobs-kernels-1"

_ARG_X, _ARG_U, _ARG_P = "x", "u", "p"
_RESERVED = {
    "x", "u", "p", "dt", "out", "fout", "jout", "hout", "wv", "wm", "math", "np", "numba", "njit",
    "N", "M", "NY", "NP", "KEY", "MODEL_NAME", "i", "j", "l", "s", "c", "st",
    # module-level names of the generated EKF modules (driveobs.estimation.ekf)
    "OK", "STATE_NOT_FINITE", "P_NOT_PD", "S_NOT_PD", "chol_ok",
}  # fmt: skip


def cache_dir() -> Path:
    """The kernel cache directory: ``$DRIVEOBS_CACHE`` if set, else ``~/.cache/driveobs/kernels``."""
    env = os.environ.get("DRIVEOBS_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "driveobs" / "kernels"


# ---------------------------------------------------------------------------------------------- printing
class _KernelPrinter(PythonCodePrinter):  # type: ignore[misc]
    """Python printer with ``math`` functions and model names mapped to safe local identifiers."""

    def __init__(self, names: dict[sp.Symbol, str]) -> None:
        super().__init__({"fully_qualified_modules": True, "standard": "python3"})
        self._names = names

    def _print_Symbol(self, expr: sp.Symbol) -> str:
        name = self._names.get(expr)
        if name is None:  # generator temporaries: plain symbols whose names start with "_"
            return str(expr.name)
        return name


def code_printer(model: Model) -> tuple[_KernelPrinter, dict[str, str]]:
    """A printer for the (expanded) model's expressions and the model-name -> identifier map it uses.

    Model symbols print as identifiers that never start with ``_``; any plain ``sympy.Symbol`` (no
    assumptions) prints as its name, so generators use names starting with ``_`` for their temporaries.
    """
    names = _local_names(model)
    return _KernelPrinter({model.sym(n): ident for n, ident in names.items()}), names

    def _print_Rational(self, expr: sp.Rational) -> str:
        return repr(float(expr)) if expr.q != 1 else str(expr.p)


def _local_names(model: Model) -> dict[str, str]:
    """Model symbol name -> Python identifier that cannot collide with the generator's own names."""
    taken = set(_RESERVED)
    out: dict[str, str] = {}
    banned = set(dir(builtins)) | _RESERVED
    for name in (*model.state_names, *model.input_names, *model.parameter_names):
        ident = name
        if keyword.iskeyword(ident) or ident in banned or ident.startswith("_"):
            ident = "m_" + name
        while ident in taken:
            ident += "_"
        taken.add(ident)
        out[name] = ident
    return out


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


def _structure_text(model: Model) -> str:
    """Canonical text of what the generated code depends on: the expanded model without parameter values."""
    expanded = model.expand_derived()
    neutral = expanded.with_parameters(**{n: 1.0 for n in expanded.parameter_names})
    return neutral.to_toml()


@functools.cache
def source_digest(path: str) -> str:
    """sha256 of a generator's own source file, part of the cache keys: editing a generator invalidates."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def model_key(model: Model) -> str:
    """sha256 cache key of the code generated for ``model`` (independent of parameter values)."""
    text = "\n".join([GENERATOR_VERSION, f"sympy {sp.__version__}", source_digest(__file__), _structure_text(model)])
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def generate_source(model: Model, key: str | None = None) -> str:
    """The Python source of the kernel module for ``model`` (see the module docstring).

    Functions (``x`` state ``(n,)``, ``u`` input ``(m,)``, ``p`` parameters ``(np,)``, ``dt`` in s):
    ``f_into(x, u, p, out)``, ``dfdx_into``, ``dfdu_into``, ``fj_into(x, u, p, fout, jout)`` (f and df/dx
    from one set of common subexpressions), ``h_into(x, p, out)``, ``dhdx_into``, ``hj_into``, the
    allocating ``f``, ``dfdx``, ``dfdu``, ``h``, ``dhdx``, and the sample transitions ``step_euler``,
    ``step_rk4``, ``jac_euler``, ``jac_rk4`` with their in-place forms.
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
        f'"""Kernels of the model {m.name!r}, generated by driveobs.kernels ({GENERATOR_VERSION}). Do not edit.',
        "",
        f"key: {key}",
        f"states: {', '.join(m.state_names)}",
        f"inputs: {', '.join(m.input_names) or '(none)'}",
        f"outputs: {', '.join(m.output_names)}",
        f"parameters (p): {', '.join(m.parameter_names) or '(none)'}",
        '"""',
        "import math",
        "",
        "import numba",
        "import numpy as np",
        "",
        f"KEY = {key!r}",
        f"MODEL_NAME = {m.name!r}",
        f"N = {n}",
        f"M = {nu}",
        f"NY = {ny}",
        f"NP = {len(m.parameters)}",
        "",
    ]

    def func(name: str, args: str, body: list[str], doc: str) -> None:
        lines.extend(["", "", _DECORATOR, f"def {name}({args}):", f'    """{doc}"""', *body])

    func("f_into", "x, u, p, out", _unpack(names, m) + _block(pr, ft, list(fx)), "out = f(x, u)")
    func("dfdx_into", "x, u, p, out", _unpack(names, m) + _block(pr, jt, list(J)), "out = df/dx(x, u)")
    func(
        "dfdu_into",
        "x, u, p, out",
        _unpack(names, m) + _block(pr, [f"out[{i}, {j}]" for i in range(n) for j in range(nu)], list(Ju)),
        "out = df/du(x, u)",
    )
    func(
        "fj_into",
        "x, u, p, fout, jout",
        _unpack(names, m) + _block(pr, [f"f{t}" for t in ft] + [f"j{t}" for t in jt], list(fx) + list(J)),
        "fout = f(x, u), jout = df/dx(x, u)",
    )
    ht = [f"out[{i}]" for i in range(ny)]
    hjt = [f"out[{i}, {j}]" for i in range(ny) for j in range(n)]
    func("h_into", "x, p, out", _unpack(names, m, inputs=False) + _block(pr, ht, list(hx)), "out = h(x)")
    func("dhdx_into", "x, p, out", _unpack(names, m, inputs=False) + _block(pr, hjt, list(H)), "out = dh/dx(x)")
    func(
        "hj_into",
        "x, p, hout, jout",
        _unpack(names, m, inputs=False)
        + _block(pr, [f"h{t}" for t in ht] + [f"j{t}" for t in hjt], list(hx) + list(H)),
        "hout = h(x), jout = dh/dx(x)",
    )
    return "\n".join(lines) + "\n" + _TEMPLATE


# ---------------------------------------------------------------------------------------------- modules
_LOCK = threading.RLock()


def load_generated_module(module_name: str, source: str | Callable[[], str], *, key: str) -> ModuleType:
    """Write ``source`` as ``<cache_dir>/<module_name>.py`` (atomically, unless a file with ``key`` in its
    header is already there) and import it under ``module_name``.

    ``source`` may be a callable that returns the text, called only when the file must be written; the
    text must contain ``key: <key>`` in its first 2048 characters.

    Used for the kernel modules and by other generators (e.g. the EKF loop) that import a kernel module
    by name; the file name stays fixed so numba's on-disk cache (``__pycache__`` next to it) is reused.
    """
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", module_name):
        raise ValueError(f"not a module name: {module_name!r}")
    with _LOCK:
        if module_name in sys.modules:
            return sys.modules[module_name]
        directory = _writable(cache_dir())
        path = directory / f"{module_name}.py"
        if not _has_key(path, key):
            fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{module_name}.", suffix=".tmp")
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as fh:
                    fh.write(source if isinstance(source, str) else source())
                os.replace(tmp, path)
            except BaseException:
                if os.path.exists(tmp):
                    os.unlink(tmp)
                raise
        spec = importlib.util.spec_from_file_location(module_name, path)
        if spec is None or spec.loader is None:  # pragma: no cover - importlib contract
            raise ImportError(f"cannot import generated module {path}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[module_name]
            raise
        return module


def _writable(directory: Path) -> Path:
    """``directory``, created if needed; a per-user folder in the temporary directory if it is not writable."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        if os.access(directory, os.W_OK):
            return directory
    except OSError:
        pass
    fallback = Path(tempfile.gettempdir()) / f"driveobs-kernels-{getpass.getuser()}"
    warnings.warn(f"kernel cache {directory} is not writable; using {fallback}", RuntimeWarning, stacklevel=3)
    fallback.mkdir(parents=True, exist_ok=True)
    return fallback


def _has_key(path: Path, key: str) -> bool:
    """True if ``path`` is a complete generated file for ``key`` (its header names the key)."""
    try:
        with path.open(encoding="utf-8") as fh:
            head = fh.read(2048)
    except OSError:
        return False
    return f"key: {key}" in head


def _module_name(model: Model, key: str) -> str:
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
        module = load_generated_module(name, lambda: generate_source(model, key), key=key)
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
    "Kernels",
    "cache_dir",
    "code_printer",
    "compile_model",
    "generate_source",
    "load_generated_module",
    "model_key",
    "source_digest",
]
