"""The compiled time loop: RK4 integration templates, the control loop, and their generation per model and
per set of compiled steps.

The functions of the template section are plain Python, compiled by numba inside a small generated module
(:func:`loop_for_model`, ``driveobs_loop_<model>_<hash>.py`` next to the kernel modules) in which ``f_into``
is the model's compiled kernel and ``_control`` calls the pieces' compiled steps
(:class:`~driveobs.simulation.assembly.LoopStep`) one after the other, each imported by name. Every call is
direct (numba inlines it) and numba caches the generated module on disk, so a second process loads the
compiled loop instead of compiling it (a few seconds) again. Steps that cannot be imported by name (defined
in ``__main__`` or inside a function) and user vector fields are compiled in-process instead, uncached.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Protocol, cast

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..model import Model
from ..structure import StructureCache, structure_key
from .profiles import SimulationError

__all__ = ["Loop", "loop_for_field", "loop_for_model"]

FloatArray = NDArray[np.float64]
VectorField = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]
InPlaceField = Callable[[FloatArray, FloatArray, FloatArray, FloatArray], None]


# ---------------------------------------------------------------------------------------------- templates
def f_into(x: FloatArray, u: FloatArray, p: FloatArray, out: FloatArray) -> None:
    """Placeholder for the model's in-place vector field ``out = f(x, u, p)`` in the loop templates."""
    raise SimulationError("f_into is a placeholder: the loop templates run only inside a generated loop module")


def _rk4_substep(
    x: FloatArray,
    u: FloatArray,
    p: FloatArray,
    dt: float,
    imp: NDArray[np.int64],
    w_half: FloatArray,
    w_end: FloatArray,
    i: int,
    wk: FloatArray,
) -> None:  # pragma: no cover - compiled
    """Integration step ``i``: one classical RK4 step of ``dx/dt = f(x, u, p)`` in place on ``x``; ``wk`` is a
    ``(5, n)`` work array.

    The states ``x[imp[j]]`` are imposed (every stage sees the imposed values): ``w_half[j, 2 i]`` and
    ``w_half[j, 2 i + 1]`` at the start and the middle of the step, and the left limit ``w_end[j, i + 1]`` at
    its end.
    """
    b = 2 * i
    n = x.size
    n_imp = imp.size
    h2 = 0.5 * dt
    xs = wk[0]
    k1 = wk[1]
    k2 = wk[2]
    k3 = wk[3]
    k4 = wk[4]
    for j in range(n_imp):
        x[imp[j]] = w_half[j, b]
    f_into(x, u, p, k1)
    for j in range(n):
        xs[j] = x[j] + h2 * k1[j]
    for j in range(n_imp):
        xs[imp[j]] = w_half[j, b + 1]
    f_into(xs, u, p, k2)
    for j in range(n):
        xs[j] = x[j] + h2 * k2[j]
    for j in range(n_imp):
        xs[imp[j]] = w_half[j, b + 1]
    f_into(xs, u, p, k3)
    for j in range(n):
        xs[j] = x[j] + dt * k3[j]
    for j in range(n_imp):
        xs[imp[j]] = w_end[j, i + 1]
    f_into(xs, u, p, k4)
    h6 = dt / 6.0
    for j in range(n):
        x[j] += h6 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])
    for j in range(n_imp):
        x[imp[j]] = w_end[j, i + 1]


def _rk4_trajectory(
    x0: FloatArray, u: FloatArray, p: FloatArray, dt: float, n_steps: int
) -> FloatArray:  # pragma: no cover - compiled
    out = np.empty((n_steps + 1, x0.size))
    x = x0.copy()
    wk = np.empty((5, x.size))
    imp = np.empty(0, dtype=np.int64)
    w_none = np.empty((0, 1))
    out[0] = x
    for k in range(n_steps):
        _rk4_substep(x, u, p, dt, imp, w_none, w_none, 0, wk)
        out[k + 1] = x
    return out


def _control(
    k: int, x: FloatArray, xm: FloatArray, u: FloatArray, Ts: float, c_idx: Any, c_par: Any, c_ref: Any, c_mem: Any
) -> None:
    """Placeholder for the calls of every compiled step at sample ``k``: the generator replaces the line that
    calls it by one direct call per step, on the step's arrays unpacked once before the time loop (see
    :func:`_template_source`)."""
    raise SimulationError("_control is a placeholder: the loop templates run only inside a generated loop module")


def _simulate_loop(
    p: FloatArray,
    x0: FloatArray,
    Ts: float,
    S: int,
    U_open: FloatArray,
    imp: NDArray[np.int64],
    w_half: FloatArray,
    w_end: FloatArray,
    fb_on: bool,
    fb_noise: FloatArray,
    fb_q: FloatArray,
    c_idx: Any,
    c_par: Any,
    c_ref: Any,
    c_mem: Any,
    X: FloatArray,
    U: FloatArray,
) -> int:  # pragma: no cover - compiled
    """Run the whole time loop; fill ``X`` (states) and ``U`` (inputs) at the control samples.

    ``c_idx``, ``c_par``, ``c_ref``, ``c_mem`` are tuples with one entry per compiled step (their internal
    states ``c_mem`` are updated in place). Returns -1 on success, or the sample ``k`` after whose
    integration the state became non-finite (the non-finite state is then in ``X[k + 1]``).
    """
    n = x0.size
    m = U_open.shape[1]
    n_samples = X.shape[0]
    dt = Ts / S
    x = x0.copy()
    xm = np.empty(n)
    wk = np.empty((5, n))
    u = np.empty(m)
    for k in range(n_samples):
        for j in range(imp.size):
            x[imp[j]] = w_half[j, 2 * k * S]
        # what the controllers see
        for j in range(n):
            xm[j] = x[j]
        if fb_on:
            for j in range(n):
                v = x[j] + fb_noise[k, j]
                q = fb_q[j]
                if q > 0.0:
                    v = np.rint(v / q) * q
                xm[j] = v
        for i in range(m):
            u[i] = U_open[k, i]
        _control(k, x, xm, u, Ts, c_idx, c_par, c_ref, c_mem)
        for j in range(n):
            X[k, j] = x[j]
        for i in range(m):
            U[k, i] = u[i]
        if k == n_samples - 1:
            break
        for s in range(S):
            _rk4_substep(x, u, p, dt, imp, w_half, w_end, k * S + s, wk)
        for j in range(n):
            if not math.isfinite(x[j]):
                for jj in range(n):
                    X[k + 1, jj] = x[jj]
                return k
    return -1


# ---------------------------------------------------------------------------------------------- generation
#: fixed head of a generated loop module (the imports of the kernel and of the steps, then the templates follow)
_LOOP_HEADER = """from __future__ import annotations

import math

import numba
import numpy as np
"""
_LOOP_TEMPLATES = (_rk4_substep, _rk4_trajectory, _simulate_loop)
_LOOP_VERSION = "driveobs-simulation-loop-2"
_DECORATOR = '@numba.njit(cache={cache}, error_model="numpy")\n'
_CONTROL_CALL = "        _control(k, x, xm, u, Ts, c_idx, c_par, c_ref, c_mem)\n"
_LOOP_START = "    n = x0.size\n"
_STEP_DATA = ("idx", "par", "ref", "mem")


def _step_names(n_steps: int) -> list[str]:
    """The identifiers the generated calls introduce (``step_<i>`` and the step's unpacked arrays)."""
    return [f"{a}_{i}" for i in range(n_steps) for a in ("step", *_STEP_DATA)]


def _template_source(cache: bool, n_steps: int) -> str:
    """The templates, with the call of ``_control`` in :func:`_simulate_loop` replaced by direct calls of
    ``step_0 .. step_<n_steps - 1>`` on their arrays, unpacked from the tuples once before the time loop (so
    that the loop body holds no tuple access: as fast as a hand-written branch)."""
    decorator = _DECORATOR.format(cache=cache)
    texts = [inspect.getsource(fn) for fn in _LOOP_TEMPLATES]
    loop = texts[-1]
    if loop.count(_CONTROL_CALL) != 1 or loop.count(_LOOP_START) != 1:
        raise SimulationError("the loop template lost its control call or its start (a bug of driveobs)")
    unpack = "".join(f"    {a}_{i} = c_{a}[{i}]\n" for i in range(n_steps) for a in _STEP_DATA)
    calls = "".join(f"        step_{i}(k, x, xm, u, Ts, idx_{i}, par_{i}, ref_{i}, mem_{i})\n" for i in range(n_steps))
    texts[-1] = loop.replace(_LOOP_START, unpack + _LOOP_START).replace(_CONTROL_CALL, calls)
    return "\n\n".join(decorator + text for text in texts)


class Loop(Protocol):
    """A compiled loop module: the templates bound to one vector field and one sequence of steps."""

    def _simulate_loop(self, *args: Any) -> int: ...

    def _rk4_trajectory(self, x0: FloatArray, u: FloatArray, p: FloatArray, dt: float, n_steps: int) -> FloatArray: ...


def _importable(step: Any) -> tuple[str, str] | None:
    """``(module, name)`` under which the compiled ``step`` can be imported, or ``None``."""
    py = getattr(step, "py_func", None)
    module, name = getattr(py, "__module__", None), getattr(py, "__name__", None)
    if not isinstance(module, str) or not isinstance(name, str) or module == "__main__":
        return None
    mod = sys.modules.get(module)
    if mod is None or getattr(mod, name, None) is not step or not getattr(mod, "__file__", None):
        return None
    return module, name


#: loops by (model structure, identities of the steps), bounded: parameter variants of a model share one loop
#: (parameters are an argument of the compiled loop, never baked in); the steps are held with the loop, so
#: their identities cannot be reused while it is kept
_MODEL_LOOPS: StructureCache[tuple[tuple[Any, ...], Any]] = StructureCache(64)
_FIELD_LOOPS: dict[tuple[int, tuple[int, ...]], tuple[tuple[Any, ...], Any]] = {}


def loop_for_model(model: Model, steps: Sequence[Any] = ()) -> Loop:
    """The loop bound to the kernels of ``model`` (:func:`driveobs.kernels.compile_model`) and to the compiled
    ``steps``; memoised per model structure and steps, cached on disk per model structure and steps when every
    step is importable by name.

    The module's key covers the kernels' key, the numba version, the source of this module and of the
    steps' modules (whose compiled functions numba embeds in the cached loop), so that any change compiles
    the loop again.
    """
    memo = (structure_key(model), tuple(id(s) for s in steps))
    held, loop = _MODEL_LOOPS.get(memo, lambda: (tuple(steps), _build_loop(model, steps)))
    if all(a is b for a, b in zip(held, steps, strict=True)):
        return cast(Loop, loop)
    return cast(Loop, _build_loop(model, steps))


def _build_loop(model: Model, steps: Sequence[Any]) -> Any:
    """The loop of ``model``'s kernels and the compiled ``steps`` (see :func:`loop_for_model`)."""
    from .. import kernels

    k = kernels.compile_model(model)
    refs = [_importable(s) for s in steps]
    if any(r is None for r in refs):
        return _in_process(k.module.f_into, steps)
    return _generated(k, [r for r in refs if r is not None])


def _generated(k: Any, refs: Sequence[tuple[str, str]]) -> Any:
    """The loop module of kernels ``k`` and the importable steps ``refs``, loaded from (or written to) the
    kernel cache."""
    import numba

    from .. import kernels

    imports = "".join(f"from {mod} import {name} as step_{i}\n" for i, (mod, name) in enumerate(refs))
    templates = _template_source(cache=True, n_steps=len(refs))
    body = _LOOP_HEADER + f"from {k.module_name} import f_into\n" + imports + "\n\n" + templates
    digest = hashlib.sha256()
    for part in (_LOOP_VERSION, numba.__version__, k.key, body):
        digest.update(part.encode())
    for module_file in sorted({__file__, *(str(sys.modules[mod].__file__) for mod, _ in refs)}):
        digest.update(Path(module_file).read_bytes())
    key = digest.hexdigest()
    name = f"driveobs_loop_{k.module_name.removeprefix('driveobs_kernels_')}_{key[:12]}"
    doc = kernels.module_doc("Simulation loop of one model", _LOOP_VERSION, key)
    modules = [k.module_name, "__future__", *(mod for mod, _ in refs)]
    identifiers = ["f_into", *(n for _, n in refs), *_step_names(len(refs))]
    return kernels.load_generated_module(
        name,
        f'"""{doc}"""\n' + body,
        key=key,
        policy=lambda: kernels.source_policy(
            [_LOOP_HEADER, _template_source(cache=True, n_steps=0)],
            identifiers=identifiers,
            strings=[doc],
            modules=modules,
        ),
    )


def _in_process(f_into: Any, steps: Sequence[Any]) -> Any:
    """The loop compiled in this process (not cached) for an in-place field ``f_into`` and ``steps``."""
    namespace: dict[str, Any] = {"__name__": "driveobs_loop_user", "f_into": f_into}
    namespace.update({f"step_{i}": s for i, s in enumerate(steps)})
    source = _LOOP_HEADER + "\n\n" + _template_source(cache=False, n_steps=len(steps))
    exec(compile(source, "<driveobs simulation loop>", "exec"), namespace)
    return SimpleNamespace(**namespace)


def loop_for_field(f: VectorField, steps: Sequence[Any] = ()) -> Loop:
    """The loop bound to a user's compiled vector field ``f(x, u, p)`` (compiled in-process, not cached)."""
    memo = (id(f), tuple(id(s) for s in steps))
    hit = _FIELD_LOOPS.get(memo)
    if hit is not None and all(a is b for a, b in zip(hit[0], (f, *steps), strict=True)):
        return cast(Loop, hit[1])
    loop = _in_process(_in_place(f), steps)
    _FIELD_LOOPS[memo] = ((f, *steps), loop)
    return cast(Loop, loop)


_IN_PLACE: dict[int, tuple[Any, Any]] = {}


def _in_place(f: VectorField) -> InPlaceField:
    """An in-place form ``f_into(x, u, p, out)`` of a compiled vector field ``f(x, u, p) -> dx/dt``.

    Memoised per ``f``, so that the compiled loop is not compiled again for the same field.
    """
    hit = _IN_PLACE.get(id(f))
    if hit is not None and hit[0] is f:
        return cast(InPlaceField, hit[1])
    if not hasattr(f, "py_func"):
        raise SimulationError(f"f: expected a numba-compiled function f(x, u, p), got {type(f).__name__}")

    @njit
    def wrapped(x: FloatArray, u: FloatArray, p: FloatArray, out: FloatArray) -> None:  # pragma: no cover
        r = f(x, u, p)
        for j in range(out.size):
            out[j] = r[j]

    _IN_PLACE[id(f)] = (f, wrapped)
    return cast(InPlaceField, wrapped)
