"""Fixed-step simulation: RK4 with an internal step dividing the control period, zero-order-hold inputs, and
controllers at their own sample time, all in one compiled (numba) loop.

The time grid is ``t_k = k Ts`` for ``k = 0..N`` (``N Ts = t_end``). At each sample the controllers read the
state (the true one, or the noisy measurement, see :class:`~driveobs.simulation.noise.MeasurementNoise`),
compute the inputs ``u_k``, and ``u_k`` is held while the state is integrated from ``t_k`` to ``t_{k+1}``
with ``substeps`` RK4 steps of ``dt = Ts / substeps``. The recording holds ``x(t_k)`` and ``u_k`` for every
sample, including the last (whose input is computed but never applied).

The vector field is the in-place kernel ``f_into(x, u, p, out)`` generated from the symbolic model by
:func:`driveobs.kernels.compile_model`; no machine's equations are written here. The loop itself is written
once, as plain-Python templates below, and compiled per model inside a small generated module placed next to
the kernel modules (``driveobs_loop_<model>_<hash>.py``) that imports the model's kernel by name: the
kernel call is direct (inlined by numba) and numba caches the compiled loop on disk, so a second process
loads it instead of compiling it (a few seconds) again.
"""

from __future__ import annotations

import hashlib
import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Protocol, cast

import numpy as np
import sympy as sp
from numba import njit
from numpy.typing import ArrayLike, NDArray

from ..frames import park
from ..model import Model
from ..recording import Recording
from .control import (
    Controller,
    CurrentPI,
    Driver,
    FieldPI,
    ImposedState,
    Injection,
    InputProfile,
    VoltageSource,
    dq_pi_parameters,
    dq_pi_step,
    scalar_pi_parameters,
    scalar_pi_step,
)
from .noise import MeasurementNoise
from .profiles import Profile, SimulationError

__all__ = ["rk4_integrate", "rk4_step", "simulate"]

FloatArray = NDArray[np.float64]
VectorField = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]
InPlaceField = Callable[[FloatArray, FloatArray, FloatArray, FloatArray], None]

#: layout of the integer index vector of the dq controller
_DQ_ON, _DQ_IA, _DQ_IB, _DQ_TH, _DQ_W, _DQ_VA, _DQ_VB, _DQ_IF = range(8)


# ---------------------------------------------------------------------------------------------- loop templates
# The functions of this section are templates: plain Python, compiled by numba once per model inside a small
# generated module (see :func:`_loop_for_model`) in which ``f_into`` is the model's compiled kernel. The call
# is then direct (numba inlines it) and the generated module is cached on disk by numba, so a second process
# loads the compiled loop instead of compiling it again.


def f_into(x: FloatArray, u: FloatArray, p: FloatArray, out: FloatArray) -> None:
    """Placeholder for the model's in-place vector field ``out = f(x, u, p)`` in the loop templates."""
    raise SimulationError("f_into is a placeholder: the loop templates run only inside a generated loop module")


def _rk4_substep(x: FloatArray, u: FloatArray, p: FloatArray, dt: float, imp: NDArray[np.int64], w_half: FloatArray,
                 w_end: FloatArray, i: int, wk: FloatArray) -> None:  # pragma: no cover - compiled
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


def _rk4_trajectory(x0: FloatArray, u: FloatArray, p: FloatArray, dt: float,
                    n_steps: int) -> FloatArray:  # pragma: no cover - compiled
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


def _simulate_loop(
    p: FloatArray,
    x0: FloatArray,
    Ts: float,
    S: int,
    U_open: FloatArray,
    imp: NDArray[np.int64],
    w_half: FloatArray,
    w_end: FloatArray,
    dq_i: NDArray[np.int64],
    dq_p: FloatArray,
    dq_ref: FloatArray,
    dq_init: FloatArray,
    sc_i: NDArray[np.int64],
    sc_p: FloatArray,
    sc_ref: FloatArray,
    sc_init: FloatArray,
    fb_on: bool,
    fb_noise: FloatArray,
    fb_q: FloatArray,
    X: FloatArray,
    U: FloatArray,
) -> int:  # pragma: no cover - compiled
    """Run the whole time loop; fill ``X`` (states) and ``U`` (inputs) at the control samples.

    Returns -1 on success, or the sample ``k`` after whose integration the state became non-finite (the
    non-finite state is then in ``X[k + 1]``).
    """
    n = x0.size
    m = U_open.shape[1]
    n_samples = X.shape[0]
    n_sc = sc_i.shape[0]
    dt = Ts / S
    x = x0.copy()
    xm = np.empty(n)
    wk = np.empty((5, n))
    u = np.empty(m)
    dq_int = dq_init.copy()
    sc_int = sc_init.copy()
    dq_on = dq_i[_DQ_ON] != 0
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
        if dq_on:
            i_f = xm[dq_i[_DQ_IF]] if dq_i[_DQ_IF] >= 0 else 0.0
            omega = x[dq_i[_DQ_W]] if dq_i[_DQ_W] >= 0 else 0.0
            v_a, v_b = dq_pi_step(xm[dq_i[_DQ_IA]], xm[dq_i[_DQ_IB]], x[dq_i[_DQ_TH]], omega, i_f,
                                  dq_ref[0, k], dq_ref[1, k], dq_int, dq_p, Ts)
            u[dq_i[_DQ_VA]] = v_a
            u[dq_i[_DQ_VB]] = v_b
        for j in range(n_sc):
            u[sc_i[j, 1]] = scalar_pi_step(xm[sc_i[j, 0]], sc_ref[j, k], sc_int, j, sc_p, Ts)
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


#: fixed head of a generated loop module (the templates follow it)
_LOOP_HEADER = """from __future__ import annotations

import math

import numba
import numpy as np

from driveobs.simulation.control import dq_pi_step, scalar_pi_step
from driveobs.simulation.integrate import _DQ_IA, _DQ_IB, _DQ_IF, _DQ_ON, _DQ_TH, _DQ_VA, _DQ_VB, _DQ_W
"""
_LOOP_TEMPLATES = (_rk4_substep, _rk4_trajectory, _simulate_loop)
_LOOP_VERSION = "driveobs-simulation-loop-1"


def _template_source(cache: bool) -> str:
    decorator = f'@numba.njit(cache={cache}, error_model="numpy")\n'
    return "\n\n".join(decorator + inspect.getsource(fn) for fn in _LOOP_TEMPLATES)


class _Loop(Protocol):
    """A compiled loop module: the templates bound to one vector field."""

    def _simulate_loop(self, *args: Any) -> int: ...

    def _rk4_trajectory(self, x0: FloatArray, u: FloatArray, p: FloatArray, dt: float, n_steps: int) -> FloatArray:
        ...


_MODEL_LOOPS: dict[Model, Any] = {}
_FIELD_LOOPS: dict[int, tuple[Any, Any]] = {}


def _loop_for_model(model: Model) -> _Loop:
    """The loop bound to the kernels of ``model`` (:func:`driveobs.kernels.compile_model`), from a generated
    module next to the kernel modules; memoised per model and cached on disk per model structure.

    The module's key covers the kernels' key, the numba version and the source of this module and of
    :mod:`.control` (whose compiled functions numba embeds in the cached loop), so that any change compiles
    the loop again.
    """
    hit = _MODEL_LOOPS.get(model)
    if hit is not None:
        return cast(_Loop, hit)
    import numba

    from .. import kernels
    from . import control

    k = kernels.compile_model(model)
    body = _LOOP_HEADER + f"from {k.module_name} import f_into\n\n\n" + _template_source(cache=True)
    digest = hashlib.sha256()
    for part in (_LOOP_VERSION, numba.__version__, k.key, body):
        digest.update(part.encode())
    for module_file in (__file__, control.__file__):
        digest.update(Path(module_file).read_bytes())
    key = digest.hexdigest()
    name = f"driveobs_loop_{k.module_name.removeprefix('driveobs_kernels_')}_{key[:12]}"
    doc = kernels.module_doc("Simulation loop of one model", _LOOP_VERSION, key)
    modules = [k.module_name, "__future__", "driveobs.simulation.control", "driveobs.simulation.integrate"]
    module = kernels.load_generated_module(
        name,
        f'"""{doc}"""\n' + body,
        key=key,
        policy=lambda: kernels.source_policy([_LOOP_HEADER, _template_source(cache=True)], identifiers=["f_into"],
                                             strings=[doc], modules=modules),
    )  # fmt: skip
    _MODEL_LOOPS[model] = module
    return cast(_Loop, module)


def _loop_for_field(f: VectorField) -> _Loop:
    """The loop bound to a user's compiled vector field ``f(x, u, p)`` (compiled in-process, not cached)."""
    field_hit = _FIELD_LOOPS.get(id(f))
    if field_hit is not None and field_hit[0] is f:
        return cast(_Loop, field_hit[1])
    namespace: dict[str, Any] = {"__name__": "driveobs_loop_user", "f_into": _in_place(f)}
    source = _LOOP_HEADER + "\n\n" + _template_source(cache=False)
    exec(compile(source, "<driveobs simulation loop>", "exec"), namespace)
    loop = SimpleNamespace(**namespace)
    _FIELD_LOOPS[id(f)] = (f, loop)
    return cast(_Loop, loop)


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


def _vector(where: str, value: ArrayLike, size: int | None = None) -> FloatArray:
    arr = np.ascontiguousarray(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1 or (size is not None and arr.size != size):
        want = f"({size},)" if size is not None else "1-D"
        raise SimulationError(f"{where}: expected shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise SimulationError(f"{where}: values must be finite")
    return arr


def rk4_step(f: VectorField, x: ArrayLike, u: ArrayLike, p: ArrayLike, dt: float) -> FloatArray:
    """One classical Runge-Kutta step of ``dx/dt = f(x, u, p)`` with ``u`` held constant.

    Parameters
    ----------
    f
        A numba-compiled vector field ``f(x, u, p) -> dx/dt``.
    x, u, p
        State, input and parameter vectors.
    dt
        Step, s.
    """
    return rk4_integrate(f, x, u, p, dt, 1)[1]


def rk4_integrate(f: VectorField, x0: ArrayLike, u: ArrayLike, p: ArrayLike, dt: float, n_steps: int) -> FloatArray:
    """``n_steps`` RK4 steps from ``x0`` with constant input ``u``; returns the trajectory, shape
    ``(n_steps + 1, n)`` (row 0 is ``x0``)."""
    if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 0):
        raise SimulationError(f"n_steps: expected a non-negative integer, got {n_steps!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise SimulationError(f"dt: expected a positive step in s, got {dt!r}")
    return np.asarray(
        _loop_for_field(f)._rk4_trajectory(_vector("x0", x0), _vector("u", u), _vector("p", p), float(dt), int(n_steps))
    )


# ---------------------------------------------------------------------------------------------- set-up
def _time_grid(t_end: float, Ts: float, substeps: int) -> int:
    for name, value in (("t_end", t_end), ("Ts", Ts)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise SimulationError(f"{name}: expected a number of seconds, got {value!r}")
        if not (math.isfinite(float(value)) and float(value) > 0):
            raise SimulationError(f"{name}: must be positive and finite, got {value!r} s")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise SimulationError(f"substeps: expected a positive integer, got {substeps!r}")
    n = round(t_end / Ts)
    if n < 1 or abs(n * Ts - t_end) > 1e-9 * t_end:
        raise SimulationError(f"t_end: {t_end!r} s is not a whole number of control periods Ts = {Ts!r} s")
    return int(n)


def _index(names: Sequence[str], name: str, kind: str, where: str) -> int:
    if name not in names:
        raise SimulationError(f"{where}: {name!r} is not a{'n' if kind[0] in 'aeiou' else ''} {kind} of the model "
                              f"({kind}s: {', '.join(names) or '(none)'})")
    return list(names).index(name)


def _initial_state(model: Model, x0: Mapping[str, float] | ArrayLike | None) -> FloatArray:
    names = model.state_names
    if x0 is None:
        return np.zeros(len(names))
    if isinstance(x0, Mapping):
        out = np.zeros(len(names))
        for name, value in x0.items():
            j = _index(names, name, "state", "x0")
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise SimulationError(f"x0[{name!r}]: expected a number, got {value!r}")
            out[j] = float(value)
        if not np.isfinite(out).all():
            raise SimulationError(f"x0[{names[int(np.argmax(~np.isfinite(out)))]!r}]: must be finite")
        return out
    arr = np.asarray(x0, dtype=np.float64)
    if arr.shape != (len(names),):
        raise SimulationError(f"x0: expected {len(names)} values ({', '.join(names)}), got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise SimulationError(f"x0[{names[int(np.argmax(bad))]!r}]: must be finite, got {arr[bad][0]!r}")
    return arr.copy()


def _output_values(model: Model, X: FloatArray, p: FloatArray) -> FloatArray:
    """``h(x)`` at every sample, ``(N, n_y)``: plain state outputs are copied, others are evaluated from the
    model's symbolic expressions (vectorised)."""
    Y = np.empty((X.shape[0], len(model.outputs)))
    states = {s: j for j, s in enumerate(model.x)}
    for i, out in enumerate(model.outputs):
        if out.expr in states:
            Y[:, i] = X[:, states[out.expr]]
            continue
        expr = model.expand(out.expr)
        params = [q.symbol for q in model.parameters]
        fn = sp.lambdify([list(model.x), params], expr, modules="numpy")
        Y[:, i] = np.broadcast_to(fn(list(X.T), list(p)), (X.shape[0],))
    return Y


def simulate(
    model: Model,
    *,
    t_end: float,
    Ts: float,
    substeps: int = 1,
    x0: Mapping[str, float] | ArrayLike | None = None,
    drivers: Sequence[Driver] = (),
    controllers: Sequence[Controller] = (),
    injections: Sequence[Injection] = (),
    noise: MeasurementNoise | None = None,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    f: VectorField | None = None,
    params: ArrayLike | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> Recording:
    """Simulate ``model`` from ``x0`` over ``[0, t_end]`` and return the recording at the control samples.

    Parameters
    ----------
    model
        The plant.
    t_end
        Duration, s; a whole number of control periods.
    Ts
        Control (and recording) sample time, s. Inputs are held between samples (zero-order hold).
    substeps
        RK4 steps per control period (the integration step is ``Ts / substeps``).
    x0
        Initial state: an array in state order, or a mapping name -> value (missing states start at 0).
    drivers
        :class:`ImposedSpeed` / :class:`ImposedState`, :class:`InputProfile`, :class:`VoltageSource` (see
        :mod:`driveobs.simulation.control`); each input is driven by exactly one driver or controller.
    controllers
        :class:`CurrentPI` (at most one) and :class:`FieldPI` controllers.
    injections
        Signals added to set-points or open-loop inputs.
    noise
        Measurement noise and quantisation of the outputs (needs ``seed`` or ``rng``).
    seed, rng
        Source of the noise: a seed for :func:`numpy.random.default_rng`, or a generator.
    f
        A numba-compiled vector field ``f(x, u, p)`` to use instead of the kernels compiled from ``model`` by
        :func:`driveobs.kernels.compile_model` (for tests and hand-made plants).
    params
        Parameter array in the order of ``model.parameters``; default ``model.parameter_array()``.
    metadata
        Extra metadata for the recording.

    Returns
    -------
    Recording
        ``t``; every state, input and output under its symbol name (an output equal to a state is the state's
        channel); with noise, ``<output>_meas`` for each measured output; set-points (``i_d_ref``,
        ``i_q_ref``, ``<current>_ref``); for a :class:`CurrentPI` the true ``i_d``, ``i_q`` and the commanded
        ``v_d``, ``v_q``; for a :class:`VoltageSource` the stator angular frequency ``omega_s`` and the
        voltage-vector angle ``phi_s``. ``metadata["measurements"]`` names the channels holding the measured
        outputs, in output order.

    Raises
    ------
    SimulationError
        On inconsistent set-up (the message names the field) or a non-finite state (it names the state and
        the time).
    """
    if not isinstance(model, Model):
        raise SimulationError(f"model: expected a driveobs Model, got {type(model).__name__}")
    n_steps = _time_grid(t_end, Ts, substeps)
    Ts = float(Ts)
    S = int(substeps)
    states, inputs, outputs = model.state_names, model.input_names, model.output_names
    n, m = len(states), len(inputs)
    x_init = _initial_state(model, x0)
    t = np.arange(n_steps + 1, dtype=np.float64) * Ts

    loop = _loop_for_model(model) if f is None else _loop_for_field(f)

    p = _vector("params", model.parameter_array() if params is None else params, len(model.parameters))

    owner: dict[str, str] = {}

    def claim(name: str, who: str) -> int:
        i = _index(inputs, name, "input", who)
        if name in owner:
            raise SimulationError(f"{who}: input {name!r} is already driven by {owner[name]}")
        owner[name] = who
        return i

    U_open = np.zeros((n_steps + 1, m))
    extra: dict[str, FloatArray] = {}
    extra_units: dict[str, str] = {}
    imposed: dict[int, tuple[FloatArray, FloatArray]] = {}
    t_half: FloatArray | None = None
    for d_i, drv in enumerate(drivers):
        who = f"drivers[{d_i}] ({type(drv).__name__})"
        if isinstance(drv, ImposedState):
            j = _index(states, drv.state, "state", f"{who}.state")
            if j in imposed:
                raise SimulationError(f"{who}: state {drv.state!r} is already imposed by another driver")
            if t_half is None:  # the integration grid and its mid-points
                t_half = np.arange(2 * n_steps * S + 1, dtype=np.float64) * (0.5 * Ts / S)
            assert isinstance(drv.profile, Profile)
            values, ends = drv.profile(t_half), drv.profile.left(t_half[::2])
            if not (np.isfinite(values).all() and np.isfinite(ends).all()):
                raise SimulationError(f"{who}.profile: non-finite values")
            imposed[j] = (values, ends)
            x_init[j] = values[0]
        elif isinstance(drv, InputProfile):
            i = claim(drv.input, who)
            assert callable(drv.profile)
            U_open[:, i] = drv.profile(t)
        elif isinstance(drv, VoltageSource):
            ia, ib = claim(drv.inputs[0], who), claim(drv.inputs[1], who)
            v_a, v_b, omega_s, phi = drv.evaluate(t)
            U_open[:, ia], U_open[:, ib] = v_a, v_b
            if "omega_s" in extra:
                raise SimulationError(f"{who}: only one VoltageSource can record omega_s and phi_s")
            extra["omega_s"], extra["phi_s"] = omega_s, phi
            extra_units.update(omega_s="rad/s", phi_s="rad")
        else:
            raise SimulationError(f"{who}: not a driver (ImposedSpeed, ImposedState, InputProfile or VoltageSource)")
    imp = np.array(list(imposed), dtype=np.int64)
    w_half = np.ascontiguousarray(np.stack([v for v, _ in imposed.values()])) if imposed else np.zeros((0, 1))
    w_end = np.ascontiguousarray(np.stack([e for _, e in imposed.values()])) if imposed else np.zeros((0, 1))

    setpoints: dict[str, FloatArray] = {}
    dq_i = np.full(8, -1, dtype=np.int64)
    dq_i[_DQ_ON] = 0
    dq_p = np.zeros(13)
    dq_init = np.zeros(2)
    dq_ref = np.zeros((2, n_steps + 1))
    current_pi: CurrentPI | None = None
    scalars: list[FieldPI] = []
    for c_i, ctl in enumerate(controllers):
        who = f"controllers[{c_i}] ({type(ctl).__name__})"
        if isinstance(ctl, CurrentPI):
            if current_pi is not None:
                raise SimulationError(f"{who}: only one CurrentPI per simulation")
            current_pi = ctl
            dq_i[_DQ_ON] = 1
            dq_i[_DQ_IA] = _index(states, ctl.currents[0], "state", f"{who}.currents")
            dq_i[_DQ_IB] = _index(states, ctl.currents[1], "state", f"{who}.currents")
            dq_i[_DQ_TH] = _index(states, ctl.angle, "state", f"{who}.angle")
            if ctl.decoupling:
                dq_i[_DQ_W] = _index(states, ctl.speed, "state", f"{who}.speed")
                if ctl.M_f != 0.0:
                    dq_i[_DQ_IF] = _index(states, ctl.field, "state", f"{who}.field")
            dq_i[_DQ_VA] = claim(ctl.voltages[0], who)
            dq_i[_DQ_VB] = claim(ctl.voltages[1], who)
            dq_p = dq_pi_parameters(ctl)
            dq_init = np.array(ctl.v_init, dtype=np.float64)
            for name, prof in ctl.setpoints.items():
                if name in setpoints:
                    raise SimulationError(f"{who}: set-point {name!r} is already used by another controller")
                setpoints[name] = prof(t)
        elif isinstance(ctl, FieldPI):
            _index(states, ctl.current, "state", f"{who}.current")
            claim(ctl.voltage, who)
            for name, prof in ctl.setpoints.items():
                if name in setpoints:
                    raise SimulationError(f"{who}: set-point {name!r} is already used by another controller")
                setpoints[name] = prof(t)
            scalars.append(ctl)
        else:
            raise SimulationError(f"{who}: not a controller (CurrentPI or FieldPI)")

    undriven = [name for name in inputs if name not in owner]
    if undriven:
        raise SimulationError(
            f"input {undriven[0]!r} is not driven; add a driver or controller for it "
            f"(e.g. InputProfile({undriven[0]!r}, 0.0))"
        )

    for j_i, inj in enumerate(injections):
        who = f"injections[{j_i}]"
        if not isinstance(inj, Injection):
            raise SimulationError(f"{who}: expected an Injection, got {type(inj).__name__}")
        if inj.target in setpoints:
            setpoints[inj.target] = setpoints[inj.target] + inj.signal(t)
        elif inj.target in owner and owner[inj.target].startswith("drivers"):
            i = inputs.index(inj.target)
            U_open[:, i] += inj.signal(t)
        else:
            open_inputs = [nm for nm in inputs if owner.get(nm, "").startswith("drivers")]
            raise SimulationError(
                f"{who}.target: {inj.target!r} is neither a set-point ({', '.join(setpoints) or 'none'}) nor an "
                f"open-loop input ({', '.join(open_inputs) or 'none'})"
            )
    for name, values in setpoints.items():
        if not np.isfinite(values).all():
            raise SimulationError(f"set-point {name!r}: non-finite values")
    if current_pi is not None:
        dq_ref[0] = setpoints["i_d_ref"]
        dq_ref[1] = setpoints["i_q_ref"]
    sc_i = np.zeros((len(scalars), 2), dtype=np.int64)
    sc_p = np.zeros((len(scalars), 6))
    sc_ref = np.zeros((len(scalars), n_steps + 1))
    sc_init = np.zeros(len(scalars))
    for j, ctl in enumerate(scalars):
        sc_i[j, 0] = states.index(ctl.current)
        sc_i[j, 1] = inputs.index(ctl.voltage)
        sc_p[j] = scalar_pi_parameters(ctl)
        sc_ref[j] = setpoints[f"{ctl.current}_ref"]
        sc_init[j] = ctl.v_init

    # measurement noise
    noise_y = np.zeros((1, len(outputs)))
    fb_on = False
    fb_noise = np.zeros((1, n))
    fb_q = np.zeros(n)
    if noise is not None:
        if not isinstance(noise, MeasurementNoise):
            raise SimulationError(f"noise: expected a MeasurementNoise, got {type(noise).__name__}")
        noise.check(outputs)
        if rng is None:
            if seed is None:
                raise SimulationError("seed: measurement noise needs a seed (or rng) so that the run is reproducible")
            rng = np.random.default_rng(seed)
        elif not isinstance(rng, np.random.Generator):
            raise SimulationError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        noise_y = noise.draw(rng, n_steps + 1, outputs)
        if noise.in_feedback:
            fb_on = True
            fb_noise = np.zeros((n_steps + 1, n))
            _, q_y = noise.vectors(outputs)
            state_of = {s: j for j, s in enumerate(model.x)}
            for i, out in enumerate(model.outputs):
                if out.expr in state_of:
                    j = state_of[out.expr]
                    fb_noise[:, j] = noise_y[:, i]
                    fb_q[j] = q_y[i]

    X = np.empty((n_steps + 1, n))
    U = np.empty((n_steps + 1, m))
    status = loop._simulate_loop(
        p, np.ascontiguousarray(x_init), Ts, S, U_open, imp, w_half, w_end, dq_i, dq_p, dq_ref, dq_init,
        sc_i, sc_p, sc_ref, sc_init, fb_on, fb_noise, fb_q, X, U,
    )
    if status >= 0:
        bad = [states[j] for j in range(n) if not math.isfinite(X[status + 1, j])]
        raise SimulationError(
            f"state {bad[0]!r} became non-finite between t = {t[status]:.6g} s and t = {t[status + 1]:.6g} s "
            f"(sample {status}); check the step (Ts/substeps = {Ts / S:g} s), the gains and the limits"
        )

    # ------------------------------------------------------------------ the recording
    channels: dict[str, FloatArray] = {}
    units: dict[str, str] = {}

    def add(name: str, values: FloatArray, unit: str, what: str) -> None:
        if name in channels:
            raise SimulationError(f"channel {name!r} ({what}) clashes with a channel of the same name")
        channels[name] = values
        units[name] = unit

    for j, v in enumerate(model.states):
        add(v.name, X[:, j], v.unit, "state")
    for i, v in enumerate(model.inputs):
        add(v.name, U[:, i], v.unit, "input")
    Y = _output_values(model, X, p)
    measurements: list[str] = []
    state_set = set(states)
    for i, out in enumerate(model.outputs):
        if out.name in state_set:
            if str(out.expr) != out.name:
                raise SimulationError(f"output {out.name!r} has the name of a state but another expression")
        else:
            add(out.name, Y[:, i], out.unit, "output")
    if noise is not None:
        Ym = noise.apply(Y, noise_y, outputs)
        for i, out in enumerate(model.outputs):
            add(f"{out.name}_meas", Ym[:, i], out.unit, "measured output")
            measurements.append(f"{out.name}_meas")
    else:
        measurements = list(outputs)
    for name, values in setpoints.items():
        add(name, values, "A", "set-point")
    if current_pi is not None:
        th = X[:, dq_i[_DQ_TH]]
        i_d, i_q = park(X[:, dq_i[_DQ_IA]], X[:, dq_i[_DQ_IB]], th)
        v_d, v_q = park(U[:, dq_i[_DQ_VA]], U[:, dq_i[_DQ_VB]], th)
        add("i_d", i_d, "A", "dq current")
        add("i_q", i_q, "A", "dq current")
        add("v_d", v_d, "V", "dq voltage")
        add("v_q", v_q, "V", "dq voltage")
    for name, values in extra.items():
        add(name, values, extra_units[name], "source signal")

    meta: dict[str, Any] = {
        "model": model.name,
        "t_end": float(t_end),
        "Ts": Ts,
        "substeps": S,
        "integrator": "rk4",
        "states": list(states),
        "inputs": list(inputs),
        "outputs": list(outputs),
        "measurements": measurements,
        "drivers": [d.describe() for d in drivers],
        "controllers": [c.describe() for c in controllers],
        "injections": [j.describe() for j in injections],
        "noise": noise.describe() if noise is not None else None,
        "seed": seed,
    }
    meta.update(metadata or {})
    return Recording(t, channels, units, meta)
