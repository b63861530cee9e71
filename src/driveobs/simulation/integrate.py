"""Fixed-step simulation: RK4 with an internal step dividing the control period, zero-order-hold inputs, and
controllers at their own sample time, all in one compiled (numba) loop.

The time grid is ``t_k = k Ts`` for ``k = 0..N`` (``N Ts = t_end``). At each sample the controllers read the
state (the true one, or the noisy measurement, see :class:`~driveobs.simulation.noise.MeasurementNoise`),
compute the inputs ``u_k``, and ``u_k`` is held while the state is integrated from ``t_k`` to ``t_{k+1}``
with ``substeps`` RK4 steps of ``dt = Ts / substeps``. The recording holds ``x(t_k)`` and ``u_k`` for every
sample, including the last (whose input is computed but never applied).

:func:`simulate` knows no driver or controller by type: every piece follows the protocol of
:mod:`.assembly` (``bind`` to an :class:`~.assembly.Assembly`); the pieces' compiled steps run in the loop of
:mod:`.loop`, generated per model from the kernel ``f_into(x, u, p, out)`` of
:func:`driveobs.kernels.compile_model` (no machine's equations are written here).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike, NDArray

from ..model import Model
from ..recording import Recording
from .assembly import Assembly, Channel, Piece, Role
from .loop import Loop, loop_for_field, loop_for_model
from .profiles import SimulationError

__all__ = ["rk4_integrate", "rk4_step", "simulate"]

FloatArray = NDArray[np.float64]
VectorField = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]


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
        loop_for_field(f)._rk4_trajectory(_vector("x0", x0), _vector("u", u), _vector("p", p), float(dt), int(n_steps))
    )


# ---------------------------------------------------------------------------------------------- set-up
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


def _initial_state(model: Model, x0: Mapping[str, float] | ArrayLike | None) -> FloatArray:
    names = model.state_names
    if x0 is None:
        return np.zeros(len(names))
    if isinstance(x0, Mapping):
        out = np.zeros(len(names))
        for name, value in x0.items():
            j = Assembly.index(names, name, "state", "x0")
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
    drivers: Sequence[Piece] = (),
    controllers: Sequence[Piece] = (),
    injections: Sequence[Piece] = (),
    noise: Piece | None = None,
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
        :mod:`driveobs.simulation.control`), or any :class:`~.assembly.Piece` of role ``"driver"``; each
        input is driven by exactly one driver or controller.
    controllers
        :class:`CurrentPI` and :class:`FieldPI` controllers, or any piece of role ``"controller"`` (its
        compiled step runs in the loop at every sample, in list order).
    injections
        Signals added to set-points or open-loop inputs (pieces of role ``"injection"``).
    noise
        Measurement noise and quantisation of the outputs (needs ``seed`` or ``rng``); a piece of role
        ``"noise"``.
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
    asm = Assembly(model, n_steps, float(Ts), int(substeps), _initial_state(model, x0), seed=seed, rng=rng)
    p = _vector("params", model.parameter_array() if params is None else params, len(model.parameters))
    _bind_all(asm, drivers, controllers, injections, noise)
    steps = [s.step for s in asm.steps]
    loop = loop_for_model(model, steps) if f is None else loop_for_field(f, steps)
    X, U = _run(asm, loop, p)
    channels = _channels(asm, X, U, p)
    meta = _metadata(model, float(t_end), asm, drivers, controllers, injections, noise, seed)
    meta.update(metadata or {})
    return Recording(asm.t, {c[0]: c[1] for c in channels}, {c[0]: c[2] for c in channels}, meta)


def _metadata(
    model: Model,
    t_end: float,
    asm: Assembly,
    drivers: Sequence[Piece],
    controllers: Sequence[Piece],
    injections: Sequence[Piece],
    noise: Piece | None,
    seed: int | None,
) -> dict[str, Any]:
    """What a simulated recording says about how it was made: the grid, the variables, every piece."""
    return {
        "model": model.name,
        "t_end": t_end,
        "Ts": asm.Ts,
        "substeps": asm.substeps,
        "integrator": "rk4",
        "states": list(asm.states),
        "inputs": list(asm.inputs),
        "outputs": list(asm.outputs),
        "measurements": asm.measurements if asm.measurements is not None else list(asm.outputs),
        "drivers": [d.describe() for d in drivers],
        "controllers": [c.describe() for c in controllers],
        "injections": [j.describe() for j in injections],
        "noise": noise.describe() if noise is not None else None,
        "seed": seed,
    }


def _check_piece(piece: object, role: Role, who: str) -> Piece:
    """``piece`` follows the :class:`~.assembly.Piece` protocol and belongs in the argument ``role``."""
    if not isinstance(piece, Piece):
        raise SimulationError(f"{who}: not a simulation piece (it needs role, bind and describe)")
    if piece.role != role:
        raise SimulationError(f"{who}: a {piece.role}, not a{'n' if role[0] in 'aeiou' else ''} {role}")
    return piece


def _bind_all(
    asm: Assembly,
    drivers: Sequence[Piece],
    controllers: Sequence[Piece],
    injections: Sequence[Piece],
    noise: Piece | None,
) -> None:
    """Bind every piece to ``asm``: drivers, controllers, (every input driven), injections, noise."""
    groups: tuple[tuple[str, Role, Sequence[Piece]], ...] = (
        ("drivers", "driver", drivers),
        ("controllers", "controller", controllers),
    )
    for label, role, pieces in groups:
        for i, piece in enumerate(pieces):
            who = f"{label}[{i}] ({type(piece).__name__})"
            _check_piece(piece, role, who).bind(asm, who)
    asm.check_driven()
    for i, piece in enumerate(injections):
        who = f"injections[{i}]"
        _check_piece(piece, "injection", who).bind(asm, who)
    asm.check_setpoints()
    if noise is not None:
        _check_piece(noise, "noise", "noise").bind(asm, "noise")


def _run(asm: Assembly, loop: Loop, p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Run the compiled loop; the states and inputs at every sample, or an error naming the state and time."""
    n, m, N = len(asm.states), len(asm.inputs), asm.n_steps + 1
    imposed = list(asm.imposed.values())
    imp = np.array(list(asm.imposed), dtype=np.int64)
    w_half = np.ascontiguousarray(np.stack([v for v, _ in imposed])) if imposed else np.zeros((0, 1))
    w_end = np.ascontiguousarray(np.stack([e for _, e in imposed])) if imposed else np.zeros((0, 1))
    fb_noise, fb_q = asm.feedback if asm.feedback is not None else (np.zeros((1, n)), np.zeros(n))
    steps = asm.steps
    # one entry per step (a dummy when there is none, so that the tuples have one type)
    c_idx = tuple(s.idx for s in steps) or (np.zeros(0, dtype=np.int64),)
    c_par = tuple(s.par for s in steps) or (np.zeros(0),)
    c_ref = tuple(asm.references(s) for s in steps) or (np.zeros((0, N)),)
    c_mem = tuple(s.mem.copy() for s in steps) or (np.zeros(0),)
    X = np.empty((N, n))
    U = np.empty((N, m))
    status = loop._simulate_loop(
        p,
        np.ascontiguousarray(asm.x0),
        asm.Ts,
        asm.substeps,
        asm.U_open,
        imp,
        w_half,
        w_end,
        asm.feedback is not None,
        fb_noise,
        fb_q,
        c_idx,
        c_par,
        c_ref,
        c_mem,
        X,
        U,
    )
    if status >= 0:
        t = asm.t
        bad = [asm.states[j] for j in range(n) if not math.isfinite(X[status + 1, j])]
        raise SimulationError(
            f"state {bad[0]!r} became non-finite between t = {t[status]:.6g} s and t = {t[status + 1]:.6g} s "
            f"(sample {status}); check the step (Ts/substeps = {asm.Ts / asm.substeps:g} s), the gains and the "
            "limits"
        )
    asm.final_memories = c_mem if steps else ()
    return X, U


def _channels(asm: Assembly, X: FloatArray, U: FloatArray, p: FloatArray) -> list[Channel]:
    """The recording's channels: states, inputs, outputs (an output equal to a state is the state's channel),
    measured outputs, set-points, the controllers' channels and the sources' signals; names unique."""
    model = asm.model
    out: list[Channel] = [(v.name, X[:, j], v.unit, "state") for j, v in enumerate(model.states)]
    out += [(v.name, U[:, i], v.unit, "input") for i, v in enumerate(model.inputs)]
    Y = _output_values(model, X, p)
    state_set = set(asm.states)
    for i, o in enumerate(model.outputs):
        if o.name in state_set:
            if str(o.expr) != o.name:
                raise SimulationError(f"output {o.name!r} has the name of a state but another expression")
        else:
            out.append((o.name, Y[:, i], o.unit, "output"))
    recorders = sorted(asm.recorders, key=lambda r: r[0])
    for group, recorder in recorders:
        if group == 0:
            out += recorder(X, U, Y)
    out += [(name, values, "A", "set-point") for name, values in asm.setpoints.items()]
    for group, recorder in recorders:
        if group != 0:
            out += recorder(X, U, Y)
    out += [(name, values, unit, "source signal") for name, (values, unit) in asm.source_channels.items()]
    seen: set[str] = set()
    for name, _, _, what in out:
        if name in seen:
            raise SimulationError(f"channel {name!r} ({what}) clashes with a channel of the same name")
        seen.add(name)
    return out
