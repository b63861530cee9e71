"""Measurement noise and quantisation of the model outputs, from a seeded :class:`numpy.random.Generator`.

A measured output is ``y_meas = quantise(h(x) + sigma * n, q)`` with ``n`` standard normal, ``sigma`` the
standard deviation and ``q`` the quantisation step (LSB) of that output; ``quantise(v, q) = q * round(v/q)``
(no quantisation when ``q = 0``). The normal samples are drawn once for the whole run, for every output
in output order, shape ``(N, n_y)``, so that the same seed always gives the same noise whatever the
standard deviations are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .assembly import Assembly, Channel, Role
from .profiles import SimulationError

__all__ = ["MeasurementNoise", "quantise"]

FloatArray = NDArray[np.float64]


def quantise(values: ArrayLike, step: ArrayLike) -> FloatArray:
    """Round ``values`` to multiples of ``step`` (element-wise; ``step = 0`` leaves a value unchanged)."""
    v = np.asarray(values, dtype=np.float64)
    q = np.asarray(step, dtype=np.float64)
    safe = np.where(q > 0, q, 1.0)
    return np.asarray(np.where(q > 0, np.round(v / safe) * safe, v), dtype=np.float64)


@dataclass(frozen=True)
class MeasurementNoise:
    """White Gaussian noise and quantisation on the measured outputs.

    Attributes
    ----------
    std
        Output name -> standard deviation, in the output's unit (e.g. ``{"i_sa": 0.05}`` A).
    quantum
        Output name -> quantisation step, in the output's unit (e.g. 10 A / 2**11 for a 12-bit ADC on
        +-10 A).
    in_feedback
        When true, the controllers see the noisy, quantised measurement of every output that is a state
        (the same samples that are recorded); otherwise they see the true state.
    """

    role: ClassVar[Role] = "noise"
    std: Mapping[str, float] = field(default_factory=dict)
    quantum: Mapping[str, float] = field(default_factory=dict)
    in_feedback: bool = False

    def __post_init__(self) -> None:
        for label, table in (("std", self.std), ("quantum", self.quantum)):
            if not isinstance(table, Mapping):
                raise SimulationError(f"MeasurementNoise.{label}: expected a mapping output -> value")
            for name, value in table.items():
                if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                    raise SimulationError(f"MeasurementNoise.{label}[{name!r}]: expected a number, got {value!r}")
                if not (math.isfinite(float(value)) and float(value) >= 0):
                    raise SimulationError(
                        f"MeasurementNoise.{label}[{name!r}]: must be finite and non-negative, got {value!r}"
                    )
        object.__setattr__(self, "std", {k: float(v) for k, v in self.std.items()})
        object.__setattr__(self, "quantum", {k: float(v) for k, v in self.quantum.items()})

    def check(self, outputs: Sequence[str]) -> None:
        """Raise :class:`SimulationError` if a name is not one of ``outputs``."""
        for label, table in (("std", self.std), ("quantum", self.quantum)):
            for name in table:
                if name not in outputs:
                    raise SimulationError(
                        f"MeasurementNoise.{label}: {name!r} is not an output of the model "
                        f"(outputs: {', '.join(outputs)})"
                    )

    def vectors(self, outputs: Sequence[str]) -> tuple[FloatArray, FloatArray]:
        """Standard deviations and quantisation steps in output order."""
        self.check(outputs)
        std = np.array([self.std.get(n, 0.0) for n in outputs], dtype=np.float64)
        q = np.array([self.quantum.get(n, 0.0) for n in outputs], dtype=np.float64)
        return std, q

    def draw(self, rng: np.random.Generator, n_samples: int, outputs: Sequence[str]) -> FloatArray:
        """The additive noise, shape ``(n_samples, len(outputs))`` (standard normal times ``std``)."""
        std, _ = self.vectors(outputs)
        return rng.standard_normal((n_samples, len(outputs))) * std

    def apply(self, y: FloatArray, noise: FloatArray, outputs: Sequence[str]) -> FloatArray:
        """``quantise(y + noise, quantum)`` for ``y`` of shape ``(N, len(outputs))``."""
        _, q = self.vectors(outputs)
        return quantise(y + noise, q)

    def bind(self, asm: Assembly, who: str) -> None:
        """Draw the noise of the run from ``asm.generator()``; with ``in_feedback``, the steps see the measured
        value of every output that is a state; record ``<output>_meas`` for every output."""
        outputs = asm.outputs
        self.check(outputs)
        noise_y = self.draw(asm.generator(), asm.n_steps + 1, outputs)
        model = asm.model
        if self.in_feedback:
            fb_noise = np.zeros((asm.n_steps + 1, model.n))
            fb_q = np.zeros(model.n)
            _, q_y = self.vectors(outputs)
            state_of = {s: j for j, s in enumerate(model.x)}
            for i, out in enumerate(model.outputs):
                if out.expr in state_of:
                    j = state_of[out.expr]
                    fb_noise[:, j] = noise_y[:, i]
                    fb_q[j] = q_y[i]
            asm.set_feedback(fb_noise, fb_q)
        asm.measurements = [f"{name}_meas" for name in outputs]

        def measured(X: FloatArray, U: FloatArray, Y: FloatArray) -> list[Channel]:
            Ym = self.apply(Y, noise_y, outputs)
            return [(f"{out.name}_meas", Ym[:, i], out.unit, "measured output") for i, out in enumerate(model.outputs)]

        asm.add_recorder("measured", measured)

    def describe(self) -> dict[str, Any]:
        return {"std": dict(self.std), "quantum": dict(self.quantum), "in_feedback": self.in_feedback}
