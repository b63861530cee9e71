"""Time profiles for set-points, speeds, torques and frequencies, and the package's error type.

A :class:`Profile` is a function of time evaluated **vectorised** on a time grid (``profile(t)`` with ``t``
an array in s); the arrays are what the compiled simulation loop consumes. Profiles compose with ``+``.

- :class:`Constant` -- a fixed value.
- :class:`PiecewiseLinear` -- linear interpolation between breakpoints ``(t_i, v_i)``, held constant before
  the first and after the last; a repeated time makes a step (right-continuous).
- :class:`Sinusoid` -- ``A sin(2 pi f t + phase)`` (absolute time), optionally only on time windows
  (e.g. the paper's high-frequency injection).
- :class:`Sum` -- the sum of profiles (what ``a + b`` builds).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SimulationError

__all__ = [
    "Constant",
    "PiecewiseLinear",
    "Profile",
    "ProfileLike",
    "Scaled",
    "SimulationError",
    "Sinusoid",
    "Sum",
    "as_profile",
]

FloatArray = NDArray[np.float64]


def _finite(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SimulationError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise SimulationError(f"{where}: must be finite, got {v!r}")
    return v


class Profile(ABC):
    """A signal of time, evaluated vectorised: ``profile(t) -> array of t.shape``."""

    @abstractmethod
    def __call__(self, t: ArrayLike) -> FloatArray:
        """Values at the times ``t`` (s)."""

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """A JSON-serialisable description (for recording metadata)."""

    def left(self, t: ArrayLike) -> FloatArray:
        """Left limits at the times ``t`` (equal to the values except at steps, where a profile takes the
        value after the step). Used at the end of an integration step that ends on a step, so that
        imposing a stepped profile on a state integrates it exactly."""
        return self(t)

    def __add__(self, other: ProfileLike) -> Sum:
        return Sum((self, as_profile(other, "profile")))

    def __radd__(self, other: ProfileLike) -> Sum:
        return Sum((as_profile(other, "profile"), self))


#: a profile, or a number for a constant one (see :func:`as_profile`)
ProfileLike = Union[Profile, float, int]


def as_profile(value: ProfileLike, where: str = "profile") -> Profile:
    """``value`` as a profile: numbers become :class:`Constant`.

    Raises
    ------
    SimulationError
        If ``value`` is neither a profile nor a finite number; the message names ``where``.
    """
    if isinstance(value, Profile):
        return value
    return Constant(_finite(where, value))


@dataclass(frozen=True)
class Constant(Profile):
    """A constant ``value``."""

    value: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", _finite("Constant.value", self.value))

    def __call__(self, t: ArrayLike) -> FloatArray:
        return np.full(np.shape(t), self.value, dtype=np.float64)

    def describe(self) -> dict[str, Any]:
        return {"type": "constant", "value": self.value}


@dataclass(frozen=True)
class PiecewiseLinear(Profile):
    """Linear interpolation between breakpoints.

    Attributes
    ----------
    times
        Breakpoint times, s, non-decreasing; a time may appear twice to make a step (the value after the
        step holds from that time on).
    values
        Values at the breakpoints.

    Examples
    --------
    The WRSM speed profile of the paper's section 5.1 (electrical rad/s)::

        PiecewiseLinear.from_points([(0, 0), (2, 0), (2.5, 100), (3.5, 100), (4, 0), (6, 0)])
    """

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        times = tuple(_finite(f"PiecewiseLinear.times[{i}]", v) for i, v in enumerate(self.times))
        values = tuple(_finite(f"PiecewiseLinear.values[{i}]", v) for i, v in enumerate(self.values))
        if not times:
            raise SimulationError("PiecewiseLinear.times: at least one breakpoint is needed")
        if len(times) != len(values):
            raise SimulationError(
                f"PiecewiseLinear: {len(times)} times but {len(values)} values (one value per breakpoint)"
            )
        for i in range(1, len(times)):
            if times[i] < times[i - 1]:
                raise SimulationError(
                    f"PiecewiseLinear.times[{i}] = {times[i]!r} is before times[{i - 1}] = {times[i - 1]!r}"
                )
            if i >= 2 and times[i] == times[i - 1] == times[i - 2]:
                raise SimulationError(f"PiecewiseLinear.times[{i}]: a time may appear at most twice (a step)")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)

    @classmethod
    def from_points(cls, points: Sequence[tuple[float, float]]) -> PiecewiseLinear:
        """Build from ``[(t_0, v_0), (t_1, v_1), ...]``."""
        try:
            times, values = zip(*points, strict=True) if points else ((), ())
        except (TypeError, ValueError):
            raise SimulationError(f"PiecewiseLinear: points must be (time, value) pairs, got {points!r}") from None
        return cls(tuple(times), tuple(values))

    def __call__(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)
        tp = np.asarray(self.times)
        vp = np.asarray(self.values)
        if tp.size == 1:
            return np.full(tt.shape, vp[0])
        if (np.diff(tp) > 0).all():  # no step: NumPy's interpolation holds the end values outside
            return np.asarray(np.interp(tt, tp, vp), dtype=np.float64)
        # segment j spans [tp[j], tp[j+1]]; side="right" makes steps right-continuous
        j = np.clip(np.searchsorted(tp, tt, side="right") - 1, 0, tp.size - 2)
        t0, t1, v0, v1 = tp[j], tp[j + 1], vp[j], vp[j + 1]
        span = t1 - t0
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(span > 0, (tt - t0) / np.where(span > 0, span, 1.0), 1.0)
        out = v0 + np.clip(w, 0.0, 1.0) * (v1 - v0)
        out = np.where(tt < tp[0], vp[0], out)
        return np.where(tt >= tp[-1], vp[-1], out)

    def left(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)
        tp = np.asarray(self.times)
        if tp.size == 1 or (np.diff(tp) > 0).all():
            return self(tt)
        # mirror time: the left limit at t is the right limit of the reversed profile at -t
        mirrored = PiecewiseLinear(tuple(-tp[::-1]), tuple(np.asarray(self.values)[::-1]))
        return mirrored(-tt)

    def describe(self) -> dict[str, Any]:
        return {"type": "piecewise_linear", "times": list(self.times), "values": list(self.values)}


@dataclass(frozen=True)
class Sinusoid(Profile):
    """``amplitude * sin(2 pi frequency t + phase)`` in absolute time, optionally only on windows.

    Attributes
    ----------
    amplitude
        Peak value, in the unit of the signal it is added to.
    frequency
        Hz.
    phase
        rad, at ``t = 0``.
    windows
        ``((t_start, t_end), ...)`` in s: the signal is on for ``t_start <= t < t_end`` and zero elsewhere;
        empty means always on.
    """

    amplitude: float
    frequency: float
    phase: float = 0.0
    windows: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _finite("Sinusoid.amplitude", self.amplitude))
        object.__setattr__(self, "frequency", _finite("Sinusoid.frequency", self.frequency))
        object.__setattr__(self, "phase", _finite("Sinusoid.phase", self.phase))
        windows = []
        for i, w in enumerate(self.windows):
            try:
                a, b = w
            except (TypeError, ValueError):
                raise SimulationError(f"Sinusoid.windows[{i}]: expected (t_start, t_end), got {w!r}") from None
            a = _finite(f"Sinusoid.windows[{i}][0]", a)
            b = _finite(f"Sinusoid.windows[{i}][1]", b)
            if b <= a:
                raise SimulationError(f"Sinusoid.windows[{i}]: end {b!r} s is not after start {a!r} s")
            windows.append((a, b))
        object.__setattr__(self, "windows", tuple(windows))

    def __call__(self, t: ArrayLike) -> FloatArray:
        return self._evaluate(t, left=False)

    def left(self, t: ArrayLike) -> FloatArray:
        return self._evaluate(t, left=True)

    def _evaluate(self, t: ArrayLike, left: bool) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)
        out = self.amplitude * np.sin(2.0 * math.pi * self.frequency * tt + self.phase)
        if self.windows:
            on = np.zeros(tt.shape, dtype=bool)
            for a, b in self.windows:
                on |= ((tt > a) & (tt <= b)) if left else ((tt >= a) & (tt < b))
            out = np.where(on, out, 0.0)
        return np.asarray(out, dtype=np.float64)

    def describe(self) -> dict[str, Any]:
        return {
            "type": "sinusoid",
            "amplitude": self.amplitude,
            "frequency": self.frequency,
            "phase": self.phase,
            "windows": [list(w) for w in self.windows],
        }


@dataclass(frozen=True)
class Sum(Profile):
    """The sum of several profiles."""

    terms: tuple[Profile, ...]

    def __post_init__(self) -> None:
        terms = tuple(as_profile(p, f"Sum.terms[{i}]") for i, p in enumerate(self.terms))
        if not terms:
            raise SimulationError("Sum.terms: at least one profile is needed")
        object.__setattr__(self, "terms", terms)

    def __call__(self, t: ArrayLike) -> FloatArray:
        out = self.terms[0](t)
        for p in self.terms[1:]:
            out = out + p(t)
        return np.asarray(out, dtype=np.float64)

    def left(self, t: ArrayLike) -> FloatArray:
        out = self.terms[0].left(t)
        for p in self.terms[1:]:
            out = out + p.left(t)
        return np.asarray(out, dtype=np.float64)

    def describe(self) -> dict[str, Any]:
        return {"type": "sum", "terms": [p.describe() for p in self.terms]}


@dataclass(frozen=True)
class Scaled(Profile):
    """``factor * profile(t)`` (e.g. a load written in units of a derived torque, or a reference scaled by a
    sweep's axis)."""

    profile: Profile
    factor: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "profile", as_profile(self.profile, "Scaled.profile"))
        object.__setattr__(self, "factor", _finite("Scaled.factor", self.factor))

    def __call__(self, t: ArrayLike) -> FloatArray:
        return np.asarray(self.factor * self.profile(t), dtype=np.float64)

    def left(self, t: ArrayLike) -> FloatArray:
        return np.asarray(self.factor * self.profile.left(t), dtype=np.float64)

    def describe(self) -> dict[str, Any]:
        return {"type": "scaled", "factor": self.factor, "profile": self.profile.describe()}
