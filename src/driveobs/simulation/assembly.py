"""The protocol that every piece of a simulation follows, and the assembly the pieces are bound to.

A *piece* is a driver (imposed state, input profile, voltage source), a controller, an injection or the
measurement noise. :func:`~driveobs.simulation.simulate` knows none of them by type: it binds each piece to
one :class:`Assembly` (``piece.bind(assembly, who)``), in the order drivers, controllers, injections, noise,
and the assembly collects what the compiled loop needs:

- open-loop input columns and imposed states, evaluated vectorised on the time grid before the loop runs
  (drivers, injections on open-loop inputs);
- set-points (controllers' references, to which injections add);
- compiled steps (:class:`LoopStep`) that run inside the loop at every control sample, in binding order;
- the measured state the steps see (noise in the feedback);
- recorders that add channels to the recording from the states, inputs and outputs.

A compiled step is a numba function with the fixed signature::

    step(k, x, xm, u, Ts, idx, par, ref, mem) -> None

``k`` the sample, ``x`` the true state, ``xm`` the state as measured (equal to ``x`` without noise in the
feedback), ``u`` the input vector of the sample (pre-filled with the open-loop values; the step writes the
inputs it drives), ``Ts`` the sample time, ``idx`` (int64) and ``par`` (float64) the piece's index and
parameter vectors, ``ref[r, k]`` its set-point ``r`` at sample ``k``, ``mem`` its internal state
(integrators, an observer's estimate), updated in place. A new controller is a new class whose ``bind``
adds such a step; the loop calls it directly (see :mod:`.loop`), so it costs what a hand-written branch
would.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..model import Model
from .profiles import Profile, SimulationError

__all__ = ["Assembly", "Channel", "LoopStep", "Piece", "Role"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Role = Literal["driver", "controller", "injection", "noise"]
#: a channel of the recording: name, values, unit, what it is (for error messages)
Channel = tuple[str, FloatArray, str, str]
#: ``recorder(X, U, Y) -> channels`` with ``X`` the states, ``U`` the inputs, ``Y`` the outputs per sample
Recorder = Callable[[FloatArray, FloatArray, FloatArray], Sequence[Channel]]
#: order of the recorders' channels in the recording
_GROUPS = ("measured", "controller")


@runtime_checkable
class Piece(Protocol):
    """What :func:`~driveobs.simulation.simulate` asks of a driver, controller, injection or noise."""

    #: the argument of ``simulate`` the piece belongs in
    role: ClassVar[Role]

    def bind(self, asm: Assembly, who: str) -> None:
        """Register with ``asm`` what the piece contributes; raise :class:`SimulationError` naming ``who``."""

    def describe(self) -> dict[str, Any]:
        """A JSON-serialisable description (for the recording's metadata)."""


@dataclass(frozen=True)
class LoopStep:
    """A compiled step of the loop and its data (see the module docstring for the signature).

    Attributes
    ----------
    step
        A numba-compiled function ``step(k, x, xm, u, Ts, idx, par, ref, mem)``; importable by its module
        and name for the compiled loop to be cached on disk (otherwise it is compiled in-process).
    idx, par
        Index (int64) and parameter (float64) vectors.
    setpoints
        Names of the set-points, one row of ``ref`` each, resolved after the injections are added.
    mem
        Initial internal state (copied before the run).
    """

    step: Any
    idx: IntArray
    par: FloatArray
    setpoints: tuple[str, ...]
    mem: FloatArray

    def __post_init__(self) -> None:
        if not hasattr(self.step, "py_func"):
            raise SimulationError(f"LoopStep.step: expected a numba-compiled function, got {type(self.step).__name__}")
        object.__setattr__(self, "idx", np.ascontiguousarray(self.idx, dtype=np.int64).reshape(-1))
        object.__setattr__(self, "par", np.ascontiguousarray(self.par, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "mem", np.ascontiguousarray(self.mem, dtype=np.float64).reshape(-1))


class Assembly:
    """A simulation being put together: the model, the time grids and what the pieces registered.

    Parameters
    ----------
    model
        The plant.
    n_steps, Ts, substeps
        ``N`` control periods of ``Ts`` seconds, each integrated in ``substeps`` RK4 steps.
    x0
        Initial state (imposed states overwrite their entry).
    seed, rng
        The source of random numbers (:meth:`generator`).
    """

    def __init__(
        self,
        model: Model,
        n_steps: int,
        Ts: float,
        substeps: int,
        x0: FloatArray,
        *,
        seed: int | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.model = model
        self.states, self.inputs, self.outputs = model.state_names, model.input_names, model.output_names
        self.n_steps, self.Ts, self.substeps = n_steps, Ts, substeps
        self.t = np.arange(n_steps + 1, dtype=np.float64) * Ts
        self.x0 = x0
        self.U_open = np.zeros((n_steps + 1, len(self.inputs)))
        self.owner: dict[str, str] = {}
        self.imposed: dict[int, tuple[FloatArray, FloatArray]] = {}
        self.setpoints: dict[str, FloatArray] = {}
        self.steps: list[LoopStep] = []
        self.recorders: list[tuple[int, Recorder]] = []
        self.feedback: tuple[FloatArray, FloatArray] | None = None
        self.measurements: list[str] | None = None
        self.source_channels: dict[str, tuple[FloatArray, str]] = {}
        #: the steps' internal states at the end of the run, in step order (set by the run, read by recorders)
        self.final_memories: tuple[FloatArray, ...] = ()
        self._seed, self._rng = seed, rng
        self._t_half: FloatArray | None = None

    # -------------------------------------------------------------------------------------- look-ups
    @staticmethod
    def index(names: Sequence[str], name: str, kind: str, where: str) -> int:
        """Position of ``name`` among ``names`` (the model's ``kind``s), or an error naming ``where``."""
        if name not in names:
            article = "an" if kind[0] in "aeiou" else "a"
            raise SimulationError(
                f"{where}: {name!r} is not {article} {kind} of the model ({kind}s: {', '.join(names) or '(none)'})"
            )
        return list(names).index(name)

    def state(self, name: str, where: str) -> int:
        """Index of the state ``name``."""
        return self.index(self.states, name, "state", where)

    @property
    def t_half(self) -> FloatArray:
        """The integration grid and its mid-points, ``j dt / 2`` for ``j = 0..2 N S``."""
        if self._t_half is None:
            self._t_half = np.arange(2 * self.n_steps * self.substeps + 1, dtype=np.float64) * (
                0.5 * self.Ts / self.substeps
            )
        return self._t_half

    def generator(self) -> np.random.Generator:
        """The random generator of the run (from ``rng``, or ``seed``); refused without either."""
        if self._rng is None:
            if self._seed is None:
                raise SimulationError("seed: measurement noise needs a seed (or rng) so that the run is reproducible")
            self._rng = np.random.default_rng(self._seed)
        elif not isinstance(self._rng, np.random.Generator):
            raise SimulationError(f"rng: expected a numpy.random.Generator, got {type(self._rng).__name__}")
        return self._rng

    def is_open_loop(self, name: str) -> bool:
        """Whether the input ``name`` is driven by a driver (open loop)."""
        return self.owner.get(name, "").startswith("drivers")

    # -------------------------------------------------------------------------------------- registration
    def claim(self, name: str, who: str) -> int:
        """Take the input ``name`` for ``who`` (each input has exactly one driver or controller)."""
        i = self.index(self.inputs, name, "input", who)
        if name in self.owner:
            raise SimulationError(f"{who}: input {name!r} is already driven by {self.owner[name]}")
        self.owner[name] = who
        return i

    def impose(self, j: int, profile: Profile, who: str) -> None:
        """Overwrite state ``j`` with ``profile`` at every integrator stage (see :class:`.ImposedState`)."""
        if j in self.imposed:
            raise SimulationError(f"{who}: state {self.states[j]!r} is already imposed by another driver")
        values, ends = profile(self.t_half), profile.left(self.t_half[::2])
        if not (np.isfinite(values).all() and np.isfinite(ends).all()):
            raise SimulationError(f"{who}.profile: non-finite values")
        self.imposed[j] = (values, ends)
        self.x0[j] = values[0]

    def add_setpoint(self, name: str, values: FloatArray, who: str) -> None:
        """A new set-point channel (recorded, in A)."""
        if name in self.setpoints:
            raise SimulationError(f"{who}: set-point {name!r} is already used by another controller")
        self.setpoints[name] = np.asarray(values, dtype=np.float64)

    def add_step(self, step: LoopStep) -> None:
        """A compiled step of the loop (run at every sample, after the steps registered before it)."""
        self.steps.append(step)

    def add_recorder(self, group: str, recorder: Recorder) -> None:
        """Channels for the recording; ``group`` (``measured``, ``controller``) orders them."""
        self.recorders.append((_GROUPS.index(group), recorder))

    def add_source_channel(self, name: str, values: FloatArray, unit: str, who: str) -> None:
        """A signal of an open-loop source, recorded after the controllers' channels."""
        if name in self.source_channels:
            raise SimulationError(f"{who}: only one source can record {name!r}")
        self.source_channels[name] = (values, unit)

    def set_feedback(self, noise: FloatArray, quantum: FloatArray) -> None:
        """The steps see ``quantise(x + noise[k], quantum)`` instead of ``x`` (shapes ``(N + 1, n)``, ``(n,)``)."""
        if self.feedback is not None:
            raise SimulationError("noise: the feedback is already measured by another piece")
        self.feedback = (np.ascontiguousarray(noise), np.ascontiguousarray(quantum))

    # -------------------------------------------------------------------------------------- checks
    def check_driven(self) -> None:
        """Every input has a driver or a controller."""
        undriven = [name for name in self.inputs if name not in self.owner]
        if undriven:
            raise SimulationError(
                f"input {undriven[0]!r} is not driven; add a driver or controller for it "
                f"(e.g. InputProfile({undriven[0]!r}, 0.0))"
            )

    def check_setpoints(self) -> None:
        """Every set-point is finite (after the injections)."""
        for name, values in self.setpoints.items():
            if not np.isfinite(values).all():
                raise SimulationError(f"set-point {name!r}: non-finite values")

    def references(self, step: LoopStep) -> FloatArray:
        """The ``ref`` array of ``step``: its set-points, one row each, shape ``(r, N + 1)``."""
        if not step.setpoints:
            return np.zeros((0, self.n_steps + 1))
        return np.ascontiguousarray(np.stack([self.setpoints[name] for name in step.setpoints]))
