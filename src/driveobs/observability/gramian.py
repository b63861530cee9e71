"""The empirical observability Gramian on sliding windows of a trajectory.

For a window ``[t_0, t_0 + T]`` starting from the state ``x_0`` with the recorded inputs, every state is
perturbed in turn by ``+epsilon`` and ``-epsilon`` *in scaled units* (``x_0 +- epsilon nominal_i e_i``,
the states' nominal values of the model, as for the numeric measures of
:mod:`~driveobs.observability.measures`), the ``2 n`` trajectories are simulated with the model's compiled
RK4 step (inputs held over each sample, ``substeps`` steps per sample), and the output differences
``Delta y_i(t) = y^{+i}(t) - y^{-i}(t)`` (each output divided by its scale) give (Lall, Marsden and Glavaski,
2002; Krener and Ide, 2009)::

    W_ij = 1 / (4 epsilon^2)  integral_{t_0}^{t_0 + T}  Delta y_i(t)^T Delta y_j(t) dt

(trapezoidal rule on the samples). For a linear system ``dx/dt = A x + B u, y = C x`` the differences are
exactly ``2 epsilon C e^{A t} D e_i`` and ``W`` is the observability Gramian
``D (integral e^{A^T t} C^T C e^{A t} dt) D`` (``D`` the diagonal of nominal values), whatever epsilon.

Its smallest eigenvalue says how much output energy the least observable direction produces over the
window (in scaled units: (output scale)^2 s per (nominal)^2); the eigenvector is that direction, named in
states by :func:`~driveobs.observability.measures.name_direction` ("mostly theta", "omega_e and T_r
together"). Unlike the rank condition at a point, the Gramian sees observability that is gained over the
window, e.g. from a high-frequency injection.

The window loop is compiled once per model structure, in a small generated module that imports the
model's kernels by name (so that numba caches it on disk, see :mod:`driveobs.kernels`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import AnalysisError
from ..kernels import compile_model, load_generated_module, module_doc, source_policy
from ..model import Model
from ..structure import StructureCache
from .measures import name_direction

if TYPE_CHECKING:
    from ..estimation.ekf import Estimate
    from ..recording import Recording

FloatArray = NDArray[np.float64]

__all__ = ["Gramian", "GramianSeries", "empirical_gramian", "gramian_batch", "gramian_module", "sliding_gramians"]

GRAMIAN_VERSION = "driveobs-gramian-1"

_TEMPLATE = '''

@numba.njit(cache=True, error_model="numpy", parallel=True)
def gramian_windows(X0, U, starts, length, p, dt, substeps, eps, scale, yscale, weights, out_W):
    """Empirical Gramians of windows w: from X0[w] with inputs U[starts[w] + k] held over sample k."""
    nw = X0.shape[0]
    n = X0.shape[1]
    h = dt / substeps
    inv = 1.0 / (4.0 * eps * eps)
    for w in numba.prange(nw):
        Y = np.empty((2 * n, length + 1, NY))
        x = np.empty(n)
        xn = np.empty(n)
        wv = np.empty((2, n))
        y = np.empty(NY)
        for i in range(n):
            for sgn in range(2):
                for j in range(n):
                    x[j] = X0[w, j]
                x[i] += (eps if sgn == 0 else -eps) * scale[i]
                r = 2 * i + sgn
                for k in range(length + 1):
                    h_into(x, p, y)
                    for o in range(NY):
                        Y[r, k, o] = y[o] / yscale[o]
                    if k == length:
                        break
                    u = U[starts[w] + k]
                    for s in range(substeps):
                        step_rk4_into(x, u, p, h, xn, wv)
                        for j in range(n):
                            x[j] = xn[j]
        for i in range(n):
            for j in range(i, n):
                acc = 0.0
                for k in range(length + 1):
                    d = 0.0
                    for o in range(NY):
                        d += (Y[2 * i, k, o] - Y[2 * i + 1, k, o]) * (Y[2 * j, k, o] - Y[2 * j + 1, k, o])
                    acc += weights[k] * d
                out_W[w, i, j] = acc * inv
                out_W[w, j, i] = acc * inv
'''

#: the loaded window loops by digest (bounded: a sweep over model structures does not hold them all)
_MODULES: StructureCache[ModuleType] = StructureCache(64)


def gramian_module(model: Model) -> ModuleType:
    """The compiled window loop of ``model`` (generated next to its kernels, cached on disk)."""
    k = compile_model(model)
    digest = hashlib.sha256("\n".join([GRAMIAN_VERSION, k.key, _TEMPLATE]).encode()).hexdigest()

    def load() -> ModuleType:
        name = f"driveobs_gramian_{k.module_name.removeprefix('driveobs_kernels_')}_{digest[:12]}"
        doc = module_doc("Empirical-Gramian loop of one model", GRAMIAN_VERSION, digest)
        source = (
            f'"""{doc}"""\nimport numba\nimport numpy as np\n\n'
            f"from {k.module_name} import NY, h_into, step_rk4_into\n" + _TEMPLATE
        )
        return load_generated_module(
            name,
            source,
            key=digest,
            policy=lambda: source_policy(
                [_TEMPLATE], identifiers=["NY", "h_into", "step_rk4_into"], strings=[doc], modules=[k.module_name]
            ),
        )

    return _MODULES.get(digest, load)


@dataclass(frozen=True, eq=False, kw_only=True)
class _GramianScaling:
    """The perturbation and scales of empirical Gramians (keyword fields, after a subclass's own).

    Attributes
    ----------
    epsilon
        The perturbation, in scaled units.
    column_scale, output_scale
        The scales used.
    state_names
        Names of the coordinates.
    """

    epsilon: float
    column_scale: tuple[float, ...]
    output_scale: tuple[float, ...]
    state_names: tuple[str, ...]


def _scaling(model: Model, epsilon: float, output_scale: Sequence[float] | None) -> dict[str, Any]:
    """The :class:`_GramianScaling` fields of Gramians of ``model``."""
    return {
        "epsilon": float(epsilon),
        "column_scale": tuple(v.nominal for v in model.states),
        "output_scale": tuple(float(v) for v in _output_scale(model, output_scale)),
        "state_names": model.state_names,
    }


@dataclass(frozen=True, eq=False)
class Gramian(_GramianScaling):
    """The empirical observability Gramian of one window.

    Attributes
    ----------
    W
        ``(n, n)`` in scaled coordinates ``z_i = x_i / column_scale_i`` and scaled outputs
        ``y_o / output_scale_o``; unit: s.
    eigenvalues
        Ascending.
    eigenvectors
        Columns, unit norm, in scaled coordinates.
    t0, t1
        The window, s.
    epsilon, column_scale, output_scale, state_names
        The perturbation and the scales of the coordinates (see :class:`_GramianScaling`).
    """

    W: FloatArray
    eigenvalues: FloatArray
    eigenvectors: FloatArray
    t0: float
    t1: float

    @property
    def lambda_min(self) -> float:
        """Smallest eigenvalue (s): the output energy of the least observable unit direction."""
        return float(self.eigenvalues[0])

    @property
    def lambda_max(self) -> float:
        return float(self.eigenvalues[-1])

    @property
    def condition_number(self) -> float:
        lo = self.lambda_min
        return self.lambda_max / lo if lo > 0 else math.inf

    @property
    def direction(self) -> FloatArray:
        """The least observable direction (unit, scaled coordinates, largest entry positive)."""
        return _signed(self.eigenvectors[:, 0])

    def direction_name(self, share: float = 0.8) -> str:
        return name_direction(self.direction, self.state_names, share)

    def unscaled(self) -> FloatArray:
        """The Gramian in the model's own units: ``D^-1 W D^-1`` with ``D = diag(column_scale)`` (outputs
        still divided by ``output_scale``)."""
        d = 1.0 / np.asarray(self.column_scale)
        return np.asarray(self.W * d[:, None] * d[None, :])


def _signed(v: FloatArray) -> FloatArray:
    k = int(np.argmax(np.abs(v)))
    return np.asarray(v if v[k] >= 0 else -v, dtype=float)


@dataclass(frozen=True, eq=False)
class GramianSeries(_GramianScaling):
    """Empirical Gramians on sliding windows.

    Attributes
    ----------
    t0, t1
        ``(n_w,)`` window starts and ends, s.
    W
        ``(n_w, n, n)`` scaled Gramians (see :class:`Gramian`).
    eigenvalues
        ``(n_w, n)`` ascending.
    directions
        ``(n_w, n)`` least observable direction of each window (unit, scaled, largest entry positive).
    epsilon, column_scale, output_scale, state_names
        As for :class:`Gramian`.
    """

    t0: FloatArray
    t1: FloatArray
    W: FloatArray
    eigenvalues: FloatArray
    directions: FloatArray

    def __len__(self) -> int:
        return int(self.t0.shape[0])

    @property
    def lambda_min(self) -> FloatArray:
        return self.eigenvalues[:, 0]

    @property
    def lambda_max(self) -> FloatArray:
        return self.eigenvalues[:, -1]

    def direction_names(self, share: float = 0.8) -> list[str]:
        return [name_direction(d, self.state_names, share) for d in self.directions]

    def window(self, w: int) -> Gramian:
        return Gramian(
            self.W[w],
            self.eigenvalues[w],
            np.linalg.eigh(self.W[w])[1],
            float(self.t0[w]),
            float(self.t1[w]),
            epsilon=self.epsilon,
            column_scale=self.column_scale,
            output_scale=self.output_scale,
            state_names=self.state_names,
        )

    def to_json(self) -> dict[str, Any]:
        """A summary for ``summary.json``: per window the start, end, smallest eigenvalue and direction."""
        names = self.direction_names()
        return {
            "epsilon": self.epsilon,
            "column_scale": dict(zip(self.state_names, self.column_scale)),
            "output_scale": list(self.output_scale),
            "windows": [
                {"t0": float(a), "t1": float(b), "lambda_min": float(lm), "direction": nm}
                for a, b, lm, nm in zip(self.t0, self.t1, self.lambda_min, names)
            ],
        }


def _output_scale(model: Model, output_scale: Sequence[float] | None) -> FloatArray:
    if output_scale is not None:
        ys = np.asarray(output_scale, dtype=float)
        if ys.shape != (len(model.outputs),) or not np.all(ys > 0):
            raise AnalysisError(f"output_scale must be {len(model.outputs)} positive numbers, got {output_scale!r}")
        return ys
    nominal = {v.name: v.nominal for v in model.states}
    # an output that is a state is scaled by that state's nominal value, any other by 1
    return np.array([nominal.get(str(o.expr), 1.0) for o in model.outputs], dtype=float)


def gramian_batch(
    model: Model,
    X0: FloatArray,
    U: FloatArray,
    starts: NDArray[np.int64],
    length: int,
    Ts: float,
    *,
    epsilon: float = 1e-3,
    substeps: int = 1,
    params: Any = None,
    output_scale: Sequence[float] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Empirical Gramians of many windows at once (compiled, windows in parallel).

    Parameters
    ----------
    X0
        ``(n_w, n)`` state at the start of each window.
    U
        ``(N, m)`` inputs; window ``w`` uses ``U[starts[w] + k]`` over its sample ``k = 0..length-1``.
    starts
        ``(n_w,)`` first input sample of each window.
    length
        Samples per window (the window spans ``length Ts``).
    Ts
        Sample time, s.

    Returns
    -------
    W, eigenvalues, eigenvectors
        ``(n_w, n, n)`` scaled Gramians (see :class:`Gramian`), their eigenvalues ``(n_w, n)`` (ascending)
        and eigenvectors ``(n_w, n, n)`` (columns).
    """
    if not (isinstance(epsilon, (int, float)) and 0 < epsilon < 1):
        raise AnalysisError(f"epsilon must be in (0, 1) (scaled units), got {epsilon!r}")
    if not (isinstance(substeps, int) and substeps >= 1):
        raise AnalysisError(f"substeps must be a positive integer, got {substeps!r}")
    if length < 1:
        raise AnalysisError("a Gramian window needs at least two samples")
    k = compile_model(model)
    p = k.params if params is None else np.asarray(params, dtype=float)
    if p.shape != k.params.shape:
        raise AnalysisError(f"params must have shape {k.params.shape} (order of model.parameters), got {p.shape}")
    scale = np.array([v.nominal for v in model.states], dtype=float)
    ys = _output_scale(model, output_scale)
    weights = np.full(length + 1, Ts)
    weights[0] = weights[-1] = 0.5 * Ts
    out = np.zeros((X0.shape[0], model.n, model.n))
    mod = gramian_module(model)
    Uc = np.ascontiguousarray(U if U.size else np.zeros((U.shape[0], 0)))
    with np.errstate(all="ignore"):
        mod.gramian_windows(
            np.ascontiguousarray(X0),
            Uc,
            starts.astype(np.int64),
            int(length),
            p,
            float(Ts),
            int(substeps),
            float(epsilon),
            scale,
            ys,
            weights,
            out,
        )
    if not np.all(np.isfinite(out)):
        raise AnalysisError("a perturbed trajectory became non-finite; reduce epsilon or the sample time")
    evals, evecs = np.linalg.eigh(out)
    return out, evals, evecs


def empirical_gramian(
    model: Model,
    x0: Sequence[float] | FloatArray | Mapping[str, float],
    u: Any,
    Ts: float,
    *,
    epsilon: float = 1e-3,
    substeps: int = 1,
    params: Any = None,
    output_scale: Sequence[float] | None = None,
    t0: float = 0.0,
) -> Gramian:
    """The empirical observability Gramian of one window.

    Parameters
    ----------
    model
        The model (its compiled kernels simulate the perturbed trajectories).
    x0
        State at the window start (array in state order, or a mapping by name).
    u
        Inputs ``(N, m)`` at the samples, held over each sample (the window has ``N`` samples and spans
        ``(N - 1) Ts``).
    Ts
        Sample time, s.
    epsilon
        Perturbation in scaled units (a fraction of each state's nominal value).
    substeps
        RK4 steps per sample.
    params
        Parameter values (default: the model's).
    output_scale
        Divisors of the outputs (default: the nominal value of the state an output measures, else 1).
    t0
        Time of the window start (for the record).
    """
    x = np.array([float(x0[s]) for s in model.state_names]) if isinstance(x0, Mapping) else np.asarray(x0, dtype=float)
    if x.shape != (model.n,):
        raise AnalysisError(f"x0 must have {model.n} entries ({', '.join(model.state_names)}), got {x.shape}")
    U = np.asarray(u, dtype=float)
    m = len(model.inputs)
    if U.ndim == 1 and m == 1:
        U = U[:, None]
    if U.ndim != 2 or U.shape[1] != m or U.shape[0] < 2:
        raise AnalysisError(f"u must have shape (N >= 2, {m}), got {U.shape}")
    if not (math.isfinite(Ts) and Ts > 0):
        raise AnalysisError(f"Ts must be a positive number of seconds, got {Ts!r}")
    length = U.shape[0] - 1
    W, ev, vec = gramian_batch(
        model,
        x[None, :],
        U,
        np.zeros(1, dtype=np.int64),
        length,
        Ts,
        epsilon=epsilon,
        substeps=substeps,
        params=params,
        output_scale=output_scale,
    )
    return Gramian(
        W[0],
        ev[0],
        vec[0],
        float(t0),
        float(t0 + length * Ts),
        **_scaling(model, epsilon, output_scale),
    )


def sliding_gramians(
    recording: Recording,
    model: Model,
    *,
    window: float,
    step: float | None = None,
    estimate: Estimate | None = None,
    epsilon: float = 1e-3,
    substeps: int = 1,
    params: Any = None,
    output_scale: Sequence[float] | None = None,
    states: Mapping[str, str] | None = None,
) -> GramianSeries:
    """Empirical Gramians on sliding windows along a recording.

    Each window starts at a sample, from the recording's state there (or the estimate's), and is simulated
    with the recorded inputs.

    Parameters
    ----------
    recording
        Uniformly sampled; holds the model's inputs and (unless ``estimate``) its states.
    window
        Window length, s (rounded to whole samples).
    step
        Hop between window starts, s (default: ``window``, i.e. adjacent windows).
    estimate
        Start the windows from an EKF estimate of the same model instead.
    states
        Channel name of a state, where it is not the state's own name.
    """
    t = recording.t
    if len(t) < 2:
        raise AnalysisError("the recording needs at least two samples")
    Ts = float(t[1] - t[0])
    if np.max(np.abs(np.diff(t) - Ts)) > 1e-6 * Ts:
        raise AnalysisError("sliding Gramians need a uniformly sampled recording")
    length = round(window / Ts)
    hop = length if step is None else round(step / Ts)
    if length < 1 or hop < 1:
        raise AnalysisError(f"window ({window!r} s) and step ({step!r} s) must span at least one sample of {Ts:g} s")
    if length >= len(t):
        raise AnalysisError(f"the window of {window!r} s is longer than the recording ({t[-1] - t[0]:g} s)")
    chan = dict(states or {})
    if estimate is not None:
        if tuple(estimate.state_names) != model.state_names:
            raise AnalysisError(f"the estimate's states {estimate.state_names} are not those of {model.name!r}")
        X = np.asarray(estimate.x_hat, dtype=float)
    else:
        X = np.stack([recording.channel(chan.get(s, s)) for s in model.state_names], axis=1)
    U = (
        np.stack([recording.channel(nm) for nm in model.input_names], axis=1)
        if model.input_names
        else np.zeros((len(t), 0))
    )
    starts = np.arange(0, len(t) - length, hop, dtype=np.int64)
    W, ev, vec = gramian_batch(
        model,
        X[starts],
        U,
        starts,
        length,
        Ts,
        epsilon=epsilon,
        substeps=substeps,
        params=params,
        output_scale=output_scale,
    )
    dirs = np.stack([_signed(vec[w][:, 0]) for w in range(len(starts))]) if len(starts) else np.zeros((0, model.n))
    return GramianSeries(
        t0=t[starts].astype(float),
        t1=t[starts + length].astype(float),
        W=W,
        eigenvalues=ev,
        directions=dirs,
        **_scaling(model, epsilon, output_scale),
    )
