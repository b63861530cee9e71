"""Ranks of observability matrices: generic (exact, probabilistic) and at a point (numeric).

Both work from Taylor jets (:mod:`driveobs.observability.taylor`), never from the simplified symbolic
matrix, so they scale to full-order tests (orders ``0..n-1``) and to models with parameters augmented
as states.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from ..errors import AnalysisError
from ..model import Model
from .lie import input_derivative_name
from .matrix import Row
from .taylor import FIELDS, Program, program_for, rank_profile, taylor_jets


@dataclass(frozen=True)
class GenericRank:
    """The generic rank of the observability matrix.

    Attributes
    ----------
    rank
        Rank for generic states, inputs (and input derivatives) and, with ``parameters="generic"``,
        parameters.
    n
        Number of states.
    order
        Smallest Lie-derivative order whose rows reach ``rank``.
    orders_tried
        Highest order evaluated.
    profile
        Rank after the rows of each order ``0..orders_tried``.
    trials
        Independent random points evaluated (the rank is the largest found).
    error_probability
        Upper bound of the probability that ``rank`` is too low (Schwartz-Zippel: each trial fails only at
        a zero of a non-zero minor, of degree at most ``degree_bound``, drawn from ``Z_P``).
    degree_bound
        Estimated degree bound of the minor used in ``error_probability``.
    method
        ``"exact mod P"`` or ``"float"`` (when the model has constants or functions the exact arithmetic
        cannot represent; then the rank is numeric with a tolerance).
    """

    rank: int
    n: int
    order: int
    orders_tried: int
    profile: tuple[int, ...]
    trials: int
    error_probability: float
    degree_bound: int
    method: str
    constant_inputs: bool
    parameters: str

    @property
    def observable(self) -> bool:
        return self.rank == self.n


@dataclass(frozen=True)
class PointRank:
    """Rank of the observability matrix at one point, with numeric measures.

    Attributes
    ----------
    rank
        Numerical rank of the (scaled) matrix with rows of orders ``0..orders_tried``.
    order
        Smallest order whose rows reach ``rank``.
    sigma_min, sigma_max, condition_number
        Singular values of the scaled matrix (``condition_number = inf`` when ``sigma_min = 0``).
    tolerance
        Relative tolerance: singular values below ``tolerance * sigma_max`` count as zero.
    column_scale
        State nominal values multiplying the columns (``x_i = nominal_i z_i``).
    row_scaling
        ``"unit 2-norm"``: each row is divided by its norm (zero rows stay zero).
    singular_values
        All ``n`` singular values (descending).
    """

    rank: int
    n: int
    order: int
    orders_tried: int
    profile: tuple[int, ...]
    sigma_min: float
    sigma_max: float
    condition_number: float
    tolerance: float
    column_scale: tuple[float, ...]
    row_scaling: str
    singular_values: tuple[float, ...] = field(default=())

    @property
    def observable(self) -> bool:
        return self.rank == self.n


def _degree_bound(program: Program, K: int) -> int:
    """A coarse degree estimate of the observability minors (for the error-probability statement)."""
    deg = [0] * len(program.nodes)
    for i, node in enumerate(program.nodes):
        if node.kind in ("state", "input", "param"):
            deg[i] = 1
        elif node.kind == "const":
            deg[i] = 0
        elif node.kind == "add":
            deg[i] = max(deg[a] for a in node.args)
        elif node.kind in ("mul", "div"):
            deg[i] = deg[node.args[0]] + deg[node.args[1]]
        else:
            deg[i] = deg[node.args[0]] + 1
    D = max([deg[i] for i in program.f] + [1])
    dh = max([deg[i] for i in program.h] + [1])
    return 2 * program.n * (dh + K * D)


def generic_rank(
    model: Model,
    *,
    constant_inputs: bool = False,
    parameters: str = "generic",
    max_order: int | None = None,
    trials: int = 2,
    seed: int = 20261212,
    rows: Sequence[Row] | None = None,
    arithmetic: str = "modp",
) -> GenericRank:
    """Generic rank of the observability matrix ``d/dx [h, L_f h, ..., L_f^K h]``.

    The order is raised until the rank reaches ``n`` or stops growing (for generic points the rank of
    the rows up to order ``k`` never grows again once it stalls), at most to ``max_order`` (default
    ``n - 1``).

    Parameters
    ----------
    model
        The model.
    constant_inputs
        Inputs constant (input derivatives zero) instead of arbitrary.
    parameters
        ``"generic"``: parameters drawn at random too (the rank for almost all parameter values);
        ``"model"``: the model's parameter values (exact rationals).
    max_order
        Highest Lie-derivative order (default ``n - 1``).
    trials
        Independent random points.
    rows
        A row selection (partial matrix) instead of the full matrix; the profile then counts the
        selected rows order by order.
    arithmetic
        ``"modp"`` (integers modulo ``P = 2^31 - 1``: fast, the default) or ``"rational"`` (exact fractions
        at random rational points: slower, no modular reduction; used to cross-check).
    """
    if arithmetic not in ("modp", "rational"):
        raise AnalysisError(f"arithmetic must be 'modp' or 'rational', got {arithmetic!r}")
    if parameters not in ("generic", "model"):
        raise AnalysisError(f"parameters must be 'generic' or 'model', got {parameters!r}")
    program = program_for(model)
    n = program.n
    K = n - 1 if max_order is None else max_order
    if rows is not None:
        K = max(r.order for r in rows)
    select = _row_selector(model, rows, K)
    rng = np.random.default_rng(seed)
    field = FIELDS[arithmetic](n + 1, rng)
    base = model.expand_derived()
    exact_params = [sp.Rational(repr(p.value)) for p in base.parameters]
    if not program.exact:
        return _generic_rank_float(model, program, K, constant_inputs, parameters, trials, rng, rows)
    best: list[int] = []
    done = 0
    attempts = 0
    while done < trials:
        attempts += 1
        if attempts > 20 * trials:
            raise AnalysisError(f"model {model.name!r}: denominators vanish at every random point tried")
        draw = field.random
        x0 = [draw() for _ in range(n)]
        if constant_inputs:
            ud = [[draw()] + [0] * K for _ in range(program.m)]
        else:
            ud = [[draw() for _ in range(K + 1)] for _ in range(program.m)]
        pv = [draw() for _ in range(program.n_params)] if parameters == "generic" else exact_params
        try:
            jets = taylor_jets(program, x0, ud, pv, K, field=arithmetic, rng=rng)
        except ZeroDivisionError:
            continue
        profile = _prefix_by_order(rank_profile(jets.matrix()[select], arithmetic), _order_ends(model, rows, K))
        if not best or profile[-1] > best[-1]:
            best = profile
        done += 1
    rank = best[-1]
    order = next(k for k, r in enumerate(best) if r == rank)
    d = _degree_bound(program, K)
    return GenericRank(
        rank=rank,
        n=n,
        order=order,
        orders_tried=K,
        profile=tuple(best),
        trials=trials,
        error_probability=min(1.0, (d / field.support) ** trials),
        degree_bound=d,
        method=field.name,
        constant_inputs=constant_inputs,
        parameters=parameters,
    )


def _row_selector(model: Model, rows: Sequence[Row] | None, K: int) -> np.ndarray:
    """Indices into the stacked matrix (order by order, outputs in model order) of the selected rows,
    sorted by order."""
    ny = len(model.outputs)
    if rows is None:
        return np.arange((K + 1) * ny)
    idx = {o: j for j, o in enumerate(model.output_names)}
    ordered = sorted(rows, key=lambda r: (r.order, idx[r.output]))
    return np.array([r.order * ny + idx[r.output] for r in ordered], dtype=int)


def _order_ends(model: Model, rows: Sequence[Row] | None, K: int) -> list[int]:
    """For each order 0..K, how many selected rows have at most that order."""
    ny = len(model.outputs)
    if rows is None:
        return [(k + 1) * ny for k in range(K + 1)]
    return [sum(1 for r in rows if r.order <= k) for k in range(K + 1)]


def _prefix_by_order(profile: list[int], ends: list[int]) -> list[int]:
    return [profile[e - 1] if e > 0 else 0 for e in ends]


def _generic_rank_float(
    model: Model,
    program: Program,
    K: int,
    constant_inputs: bool,
    parameters: str,
    trials: int,
    rng: np.random.Generator,
    rows: Sequence[Row] | None = None,
) -> GenericRank:
    base = model.expand_derived()
    select = _row_selector(model, rows, K)
    ends = _order_ends(model, rows, K)
    best: list[int] = []
    for _ in range(trials):
        x0 = np.array([v.nominal for v in base.states]) * rng.uniform(0.5, 1.5, size=program.n)
        ud = rng.uniform(-1, 1, size=(program.m, K + 1)) * np.array([v.nominal for v in base.inputs])[:, None]
        if constant_inputs:
            ud[:, 1:] = 0
        pv = base.parameter_array()
        if parameters == "generic":
            pv = pv * rng.uniform(0.8, 1.2, size=pv.shape)
        jets = taylor_jets(program, x0, ud, pv, K)
        full = jets.matrix()[select]
        profile = [_numeric_rank(_scaled(full[:e], base), 1e-9)[0] if e else 0 for e in ends]
        if not best or profile[-1] > best[-1]:
            best = profile
    rank = best[-1]
    return GenericRank(
        rank=rank,
        n=program.n,
        order=next(k for k, r in enumerate(best) if r == rank),
        orders_tried=K,
        profile=tuple(best),
        trials=trials,
        error_probability=float("nan"),
        degree_bound=0,
        method=f"float (exact arithmetic not possible: {program.reason})",
        constant_inputs=constant_inputs,
        parameters=parameters,
    )


def _scaled(O: np.ndarray, model: Model) -> np.ndarray:
    scale = np.array([v.nominal for v in model.states])
    A = O * scale[None, :]
    norms = np.linalg.norm(A, axis=1)
    norms[norms == 0] = 1.0
    return A / norms[:, None]


def _numeric_rank(A: np.ndarray, tol: float) -> tuple[int, np.ndarray]:
    if not np.all(np.isfinite(A)):
        raise AnalysisError("the observability matrix is not finite at this point (a denominator vanishes)")
    s = np.linalg.svd(A, compute_uv=False)
    if s.size == 0 or s[0] == 0:
        return 0, s
    return int(np.sum(s > tol * s[0])), s


def point_values(model: Model, point: Mapping[str, float], order: int) -> tuple[np.ndarray, np.ndarray]:
    """States ``(n,)`` and input derivatives ``(m, order+1)`` from a point given by name.

    Every state and every input must be named; input derivatives (``dv_sa``, ``d2v_sa``, ...) default to 0.
    """
    names = set(point)
    x = np.zeros(model.n)
    for i, v in enumerate(model.states):
        if v.name not in point:
            raise AnalysisError(f"the point does not give the state {v.name!r} (model {model.name!r})")
        x[i] = float(point[v.name])
        names.discard(v.name)
    ud = np.zeros((len(model.inputs), order + 1))
    for j, v in enumerate(model.inputs):
        if v.name not in point:
            raise AnalysisError(f"the point does not give the input {v.name!r} (model {model.name!r})")
        for k in range(order + 1):
            key = input_derivative_name(v.name, k)
            if key in point:
                ud[j, k] = float(point[key])
                names.discard(key)
    # input derivatives of higher order than used are accepted and ignored
    extra = [
        nm
        for nm in names
        if not any(nm == input_derivative_name(v.name, k) for v in model.inputs for k in range(1, 64))
    ]
    if extra:
        raise AnalysisError(f"the point names {sorted(extra)[0]!r}, which is not a state or input of {model.name!r}")
    if not np.all(np.isfinite(x)) or not np.all(np.isfinite(ud)):
        raise AnalysisError("the point has a value that is not finite")
    return x, ud


def rank_at(
    model: Model,
    point: Mapping[str, float],
    *,
    order: int | None = None,
    tol: float = 1e-9,
    params: np.ndarray | None = None,
    rows: Sequence[Row] | None = None,
) -> PointRank:
    """Rank, smallest singular value and condition number of the observability matrix at a point.

    The rows go at least to order ``n - 1`` (at a point the rank can stall at one order and grow at a
    later one). The matrix is scaled before the SVD: columns by the states' nominal values, rows to unit
    norm, so that amps, webers and radians do not mix.

    Parameters
    ----------
    model
        The model (its parameter values are used unless ``params`` is given).
    point
        Values of every state and input by name; input derivatives (``dv_sa``...) default to 0.
    order
        Highest order (at least ``n - 1``).
    tol
        Relative singular-value tolerance of the numerical rank.
    rows
        A row selection (partial matrix); then exactly those rows are used.
    """
    base = model.expand_derived()
    K = max(model.n - 1, order or 0) if rows is None else max(r.order for r in rows)
    x, ud = point_values(model, point, K)
    program = program_for(model)
    pv = base.parameter_array() if params is None else np.asarray(params, dtype=float)
    with np.errstate(all="ignore"):
        jets = taylor_jets(program, x, ud, pv, K)
    full = jets.matrix()[_row_selector(model, rows, K)]
    profile = []
    s_final = np.zeros(0)
    for e in _order_ends(model, rows, K):
        r, s = _numeric_rank(_scaled(full[:e], base), tol) if e else (0, np.zeros(0))
        profile.append(r)
        s_final = s
    rank = profile[-1]
    s_n = np.zeros(model.n)
    s_n[: min(model.n, s_final.size)] = s_final[: model.n]
    smin, smax = float(s_n[-1]), float(s_n[0])
    return PointRank(
        rank=rank,
        n=model.n,
        order=next(k for k, r in enumerate(profile) if r == rank),
        orders_tried=K,
        profile=tuple(profile),
        sigma_min=smin,
        sigma_max=smax,
        condition_number=(smax / smin) if smin > 0 else math.inf,
        tolerance=tol,
        column_scale=tuple(v.nominal for v in base.states),
        row_scaling="unit 2-norm",
        singular_values=tuple(float(v) for v in s_n),
    )
