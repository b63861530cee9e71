"""Ranks of observability matrices: generic (exact, probabilistic) and at a point (numeric).

Both work from Taylor jets (:mod:`driveobs.observability.taylor`), never from the simplified symbolic
matrix, so they scale to full-order tests (orders ``0..n-1``) and to models with parameters augmented
as states.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
import sympy as sp

from ..errors import AnalysisError
from ..model import Model
from .lie import input_derivative_name
from .matrix import Row
from .taylor import FIELDS, P, Program, program_for, rank_profile, taylor_jets


@dataclass(frozen=True)
class _RankProfile:
    """The rank reached by the rows of the orders ``0..orders_tried`` (fields of both ranks below)."""

    rank: int
    n: int
    order: int
    orders_tried: int
    profile: tuple[int, ...]

    @property
    def observable(self) -> bool:
        return self.rank == self.n


def _profile_fields(profile: Sequence[int], n: int, K: int) -> dict[str, Any]:
    """The :class:`_RankProfile` fields of a profile (rank after each order ``0..K``; the rank is the last)."""
    rank = profile[-1]
    order = next(k for k, r in enumerate(profile) if r == rank)
    return {"rank": rank, "n": n, "order": order, "orders_tried": K, "profile": tuple(profile)}


@dataclass(frozen=True)
class GenericRank(_RankProfile):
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
        ``"exact mod P"``, ``"exact rational"`` or ``"float, 100 digits (...)"`` (when the model has constants
        or functions the exact arithmetic cannot represent: then the rank is that of 100-digit floating
        point at random real points, singular values below ``1e-40`` times the largest counting as zero).
    """

    trials: int
    error_probability: float
    degree_bound: int
    method: str
    constant_inputs: bool
    parameters: str


@dataclass(frozen=True)
class PointRank(_RankProfile):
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

    sigma_min: float
    sigma_max: float
    condition_number: float
    tolerance: float
    column_scale: tuple[float, ...]
    row_scaling: str
    singular_values: tuple[float, ...] = field(default=())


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
    d = _degree_bound(program, K)
    return GenericRank(
        **_profile_fields(best, n, K),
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


#: digits and relative singular-value tolerance of the high-precision floating-point ranks
MP_DIGITS = 100
MP_TOLERANCE = 1e-40
#: largest cost (about (K+1)^2 x program nodes x (n+1) multiprecision operations, about a million per
#: second) of the high-precision cross-check, and of the high-precision rank itself
MP_CROSS_CHECK_COST = 3_000_000
MP_RANK_COST = 30_000_000


def mp_cost(program: Program, K: int) -> int:
    """Estimated multiprecision operations of one evaluation of the jets to order ``K``."""
    return (K + 1) ** 2 * len(program.nodes) * (program.n + 1)


def _mp_scaled(A: np.ndarray, nominal: np.ndarray, rows: int) -> Any:
    """``A`` (``mpf``) with the columns times ``nominal`` and the rows of unit norm (zero rows stay zero), as
    an mpmath matrix of ``rows >= A.shape[0]`` rows (zeros below ``A``)."""
    import mpmath

    M = mpmath.matrix(rows, A.shape[1])
    for i in range(A.shape[0]):
        row = [A[i, j] * nominal[j] for j in range(A.shape[1])]
        norm = mpmath.sqrt(mpmath.fsum(v * v for v in row))
        for j, v in enumerate(row):
            M[i, j] = v / norm if norm else v
    return M


def _mp_rank(A: np.ndarray, nominal: np.ndarray, tolerance: float) -> int:
    """Rank of an ``mpf`` matrix (columns scaled by ``nominal``, rows to unit norm) by its singular values."""
    import mpmath

    if A.shape[0] == 0:
        return 0
    sv = mpmath.svd_r(_mp_scaled(A, nominal, A.shape[0]), compute_uv=False)
    values = [abs(sv[i]) for i in range(len(sv))]
    top = max(values) if values else 0
    return sum(1 for v in values if top and v > tolerance * top)


def _real_point(
    base: Model, K: int, rng: np.random.Generator, spread: tuple[float, float], constant_inputs: bool, parameters: str
) -> tuple[list[float], np.ndarray, list[float]]:
    """A random real point near the nominal values: states times a factor in the interval ``spread``,
    input derivatives ``(m, K + 1)`` in ``[-1, 1]`` times the inputs' nominal values (only the values with
    ``constant_inputs``), the parameters' values (times a factor in ``[0.8, 1.2]`` if ``"generic"``)."""
    nominal = np.array([v.nominal for v in base.states])
    x0 = list(nominal * rng.uniform(spread[0], spread[1], size=base.n))
    ud = rng.uniform(-1, 1, size=(len(base.inputs), K + 1)) * np.array([v.nominal for v in base.inputs])[:, None]
    if constant_inputs:
        ud[:, 1:] = 0
    pv = base.parameter_array()
    if parameters == "generic":
        pv = pv * rng.uniform(0.8, 1.2, size=pv.shape)
    return x0, ud, list(pv)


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
    """The rank at random real points in ``MP_DIGITS``-digit floating point (mpmath), for programs the exact
    arithmetic cannot run (irrational constants, non-integer powers)."""
    import mpmath

    if mp_cost(program, K) > MP_RANK_COST:
        raise AnalysisError(
            f"model {model.name!r}: too large for the floating-point rank that its functions need "
            f"({program.reason}): about {mp_cost(program, K):,} operations, limit {MP_RANK_COST:,}"
        )
    base = model.expand_derived()
    select = _row_selector(model, rows, K)
    ends = _order_ends(model, rows, K)
    nominal = np.array([v.nominal for v in base.states])
    best: list[int] = []
    done = attempts = 0
    why = ""
    with mpmath.workdps(MP_DIGITS):
        while done < trials:
            attempts += 1
            if attempts > 10 * trials:
                raise AnalysisError(f"model {model.name!r}: cannot be evaluated at random real points ({why})")
            x0, ud, pv = _real_point(base, K, rng, (0.5, 1.5), constant_inputs, parameters)
            try:
                jets = taylor_jets(program, x0, ud, pv, K, field="mp", rng=rng)
            except (ZeroDivisionError, ValueError) as exc:
                why = str(exc) or type(exc).__name__
                continue
            done += 1
            full = jets.matrix()[select]
            profile = [_mp_rank(full[:e], nominal, MP_TOLERANCE) if e else 0 for e in ends]
            if not best or profile[-1] > best[-1]:
                best = profile
    return GenericRank(
        **_profile_fields(best, program.n, K),
        trials=trials,
        error_probability=float("nan"),
        degree_bound=0,
        method=f"float, {MP_DIGITS} digits (exact arithmetic not possible: {program.reason})",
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


def _shown(point: Mapping[str, float]) -> str:
    return "at the point " + ", ".join(f"{k}={v:g}" for k, v in point.items())


def _check_domain(base: Model, point: Mapping[str, float], x: np.ndarray, u: np.ndarray, pv: np.ndarray) -> None:
    """Every dynamics row and output must be defined (real, finite) at the point; else name the row."""
    import warnings

    values = {s: float(v) for s, v in zip(base.x, x)}
    values.update({s: float(v) for s, v in zip(base.u, u)})
    values.update({p.symbol: float(v) for p, v in zip(base.parameters, pv)})
    args = list(values)
    rows = [(f"dynamics of {v.name!r}", e) for v, e in zip(base.states, base.dynamics)]
    rows += [(f"output {o.name!r}", o.expr) for o in base.outputs]
    for where, e in rows:
        fn = sp.lambdify(args, e, modules="math")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                val = complex(fn(*values.values()))
        except (ValueError, ArithmeticError) as exc:
            raise AnalysisError(
                f"{_shown(point)}: the {where} ({sp.sstr(e)[:120]}) is not defined there ({exc or type(exc).__name__})"
            ) from None
        if val.imag != 0 or not math.isfinite(val.real):
            raise AnalysisError(f"{_shown(point)}: the {where} ({sp.sstr(e)[:120]}) is not finite and real there")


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
    _check_domain(base, point, x, ud[:, 0] if ud.size else np.zeros(0), pv)
    try:
        with np.errstate(all="ignore"):
            jets = taylor_jets(program, x, ud, pv, K)
    except ZeroDivisionError:
        raise AnalysisError(f"{_shown(point)}: a denominator of a Lie derivative vanishes at this point") from None
    sel = _row_selector(model, rows, K)
    full = jets.matrix()[sel]
    bad = [i for i in range(full.shape[0]) if not np.all(np.isfinite(full[i]))]
    if bad:
        ny = len(model.outputs)
        order_k, out = divmod(int(sel[bad[0]]), ny)
        label = Row(model.output_names[out], order_k).label
        raise AnalysisError(
            f"{_shown(point)}: the row of {label} of the observability matrix is not finite at this point (a "
            "function of the model is not differentiable there, e.g. a denominator, sqrt or abs of zero)"
        )
    profile = []
    s_final = np.zeros(0)
    for e in _order_ends(model, rows, K):
        r, s = _numeric_rank(_scaled(full[:e], base), tol) if e else (0, np.zeros(0))
        profile.append(r)
        s_final = s
    s_n = np.zeros(model.n)
    s_n[: min(model.n, s_final.size)] = s_final[: model.n]
    smin, smax = float(s_n[-1]), float(s_n[0])
    return PointRank(
        **_profile_fields(profile, model.n, K),
        sigma_min=smin,
        sigma_max=smax,
        condition_number=(smax / smin) if smin > 0 else math.inf,
        tolerance=tol,
        column_scale=tuple(v.nominal for v in base.states),
        row_scaling="unit 2-norm",
        singular_values=tuple(float(v) for v in s_n),
    )


# ------------------------------------------------------------------------------------------- kernel
@dataclass(frozen=True)
class GenericKernel:
    """The kernel of the observability matrix at generic points: what the outputs cannot tell apart.

    Attributes
    ----------
    names
        The coordinates (the model's states, including parameters augmented as constant states).
    dimension
        ``n - rank``.
    unobservable
        The coordinates with a nonzero component in some kernel vector (at generic points): neither their
        value nor their initial value can be recovered from the outputs (locally).
    basis
        For each vector of the reduced kernel basis, the coordinates it involves.
    symmetries
        The kernel vectors recognised as scalings ``x_i -> lambda^{c_i} x_i`` (vectors ``c_i x_i`` with
        constant integer ``c``) or constant directions, written out.
    combinations
        Monomials invariant under every recognised scaling (the locally identifiable combinations of the
        unobservable coordinates), when every kernel vector is a scaling.
    """

    names: tuple[str, ...]
    dimension: int
    unobservable: tuple[str, ...]
    basis: tuple[tuple[str, ...], ...]
    symmetries: tuple[str, ...]
    combinations: tuple[str, ...]
    method: str = "exact mod P at two random points"


def _nullspace_modp(M: list[list[int]], n: int) -> list[list[int]]:
    """Reduced basis of ``{v : M v = 0}`` over ``Z_P`` (one vector per free column, 1 there)."""
    rows = [list(r) for r in M]
    pivots: list[int] = []
    r = 0
    for c in range(n):
        piv = next((i for i in range(r, len(rows)) if rows[i][c] % P), None)
        if piv is None:
            continue
        rows[r], rows[piv] = rows[piv], rows[r]
        inv = pow(rows[r][c], P - 2, P)
        rows[r] = [(a * inv) % P for a in rows[r]]
        for i in range(len(rows)):
            if i != r and rows[i][c] % P:
                f = rows[i][c]
                rows[i] = [(a - f * b) % P for a, b in zip(rows[i], rows[r])]
        pivots.append(c)
        r += 1
        if r == len(rows):
            break
    basis = []
    for fcol in (c for c in range(n) if c not in pivots):
        v = [0] * n
        v[fcol] = 1
        for i, pc in enumerate(pivots):
            v[pc] = (-rows[i][fcol]) % P
        basis.append(v)
    return basis


def _rational(a: int, bound: int = 1 << 15) -> Fraction | None:
    """Rational reconstruction of a residue: ``p/q`` with ``|p|, q <= bound`` congruent to ``a`` (or None)."""
    r0, r1 = P, a % P
    s0, s1 = 0, 1
    while r1 > bound:
        q = r0 // r1
        r0, r1 = r1, r0 - q * r1
        s0, s1 = s1, s0 - q * s1
    if s1 == 0 or abs(s1) > bound:
        return None
    fr = Fraction(r1, s1)
    if (fr.numerator - a * fr.denominator) % P:
        return None
    return fr


def _scaling(v1: list[int], x1: list[int], v2: list[int], x2: list[int], fcol: int) -> list[int] | None:
    """Integer exponents ``c`` when ``v = lambda c o x`` at both points (a scaling symmetry), else None."""
    support = [i for i, a in enumerate(v1) if a]
    if any(x1[i] % P == 0 or x2[i] % P == 0 for i in support) or [i for i, a in enumerate(v2) if a] != support:
        return None
    ratios: dict[int, Fraction] = {}
    for i in support:
        # c_i / c_f = (v_i / x_i) / (v_f / x_f)
        r1 = v1[i] * x1[fcol] % P * pow(x1[i] * v1[fcol] % P, P - 2, P) % P
        r2 = v2[i] * x2[fcol] % P * pow(x2[i] * v2[fcol] % P, P - 2, P) % P
        if r1 != r2:
            return None
        fr = _rational(r1)
        if fr is None:
            return None
        ratios[i] = fr
    lcm = math.lcm(*(fr.denominator for fr in ratios.values()))
    c = [0] * len(v1)
    for i, fr in ratios.items():
        c[i] = int(fr * lcm)
    g = math.gcd(*(abs(a) for a in c if a))
    return [a // g for a in c]


def _constant_direction(v1: list[int], v2: list[int]) -> list[Fraction] | None:
    if v1 != v2:
        return None
    out = []
    for a in v1:
        fr = _rational(a)
        if fr is None:
            return None
        out.append(fr)
    return out


def _kernel_at(
    model: Model,
    program: Program,
    K: int,
    constant_inputs: bool,
    parameters: str,
    rows: Sequence[Row] | None,
    rng: np.random.Generator,
) -> tuple[list[list[int]], list[int]]:
    field = FIELDS["modp"](program.n + 1, rng)
    base = model.expand_derived()
    exact_params = [sp.Rational(repr(p.value)) for p in base.parameters]
    for _ in range(20):
        x0 = [field.random() for _ in range(program.n)]
        ud = [
            [field.random()] + ([0] * K if constant_inputs else [field.random() for _ in range(K)])
            for _ in range(program.m)
        ]
        pv = [field.random() for _ in range(program.n_params)] if parameters == "generic" else exact_params
        try:
            jets = taylor_jets(program, x0, ud, pv, K, field="modp", rng=rng)
        except ZeroDivisionError:
            continue
        M = [[int(a) for a in r] for r in jets.matrix()[_row_selector(model, rows, K)]]
        return _nullspace_modp(M, program.n), [int(a) for a in x0]
    raise AnalysisError(f"model {model.name!r}: denominators vanish at every random point tried")


def _monomial(exps: dict[str, int]) -> str:
    num = [f"{k}" if e == 1 else f"{k}**{e}" for k, e in exps.items() if e > 0]
    den = [f"{k}" if e == -1 else f"{k}**{-e}" for k, e in exps.items() if e < 0]
    text = "*".join(num) or "1"
    if den:
        text += "/" + (den[0] if len(den) == 1 else "(" + "*".join(den) + ")")
    return text


def _kernel_float(
    model: Model, program: Program, rank: GenericRank, rows: Sequence[Row] | None, seed: int
) -> GenericKernel:
    """The kernel in ``MP_DIGITS``-digit floating point at a random real point (programs the exact arithmetic
    cannot run): the right singular vectors of the singular values below the tolerance, reduced to echelon
    form; no symmetry recognition."""
    import mpmath

    base = model.expand_derived()
    names = model.state_names
    K = rank.orders_tried
    if mp_cost(program, K) > MP_RANK_COST:
        raise AnalysisError(f"too large for the floating-point kernel: about {mp_cost(program, K):,} operations")
    rng = np.random.default_rng(seed)
    nominal = np.array([v.nominal for v in base.states])
    why = ""
    with mpmath.workdps(MP_DIGITS):
        for _ in range(10):
            x0, ud, pv = _real_point(base, K, rng, (0.6, 1.4), rank.constant_inputs, rank.parameters)
            try:
                jets = taylor_jets(program, x0, ud, pv, K, field="mp", rng=rng)
            except (ZeroDivisionError, ValueError) as exc:
                why = str(exc) or type(exc).__name__
                continue
            A = jets.matrix()[_row_selector(model, rows, K)]
            _, S, V = mpmath.svd_r(_mp_scaled(A, nominal, max(A.shape[0], program.n)))  # zero rows: V is n x n
            top = max(abs(S[i]) for i in range(len(S)))
            null = [
                [V[i, j] for j in range(program.n)] for i in range(len(S)) if not top or abs(S[i]) <= MP_TOLERANCE * top
            ]
            if len(null) != program.n - rank.rank:
                continue
            # reduced echelon form of the null-space basis (columns in model order)
            basis: list[list[Any]] = [list(v) for v in null]
            r = 0
            for c in range(program.n):
                piv = max(range(r, len(basis)), key=lambda i: abs(basis[i][c]), default=None)
                if piv is None or abs(basis[piv][c]) < mpmath.mpf(10) ** (-MP_DIGITS // 3):
                    continue
                basis[r], basis[piv] = basis[piv], basis[r]
                basis[r] = [a / basis[r][c] for a in basis[r]]
                for i in range(len(basis)):
                    if i != r:
                        f = basis[i][c]
                        basis[i] = [a - f * b for a, b in zip(basis[i], basis[r])]
                r += 1
            small = mpmath.mpf(10) ** (-MP_DIGITS // 3)
            support = [tuple(names[j] for j in range(program.n) if abs(v[j]) > small) for v in basis]
            unobs = tuple(nm for nm in names if any(nm in b for b in support))
            return GenericKernel(
                tuple(names),
                program.n - rank.rank,
                unobs,
                tuple(support),
                (),
                (),
                f"float, {MP_DIGITS} digits, at a random real point",
            )
    raise AnalysisError(f"model {model.name!r}: no random real point with the rank {rank.rank} found ({why})")


def generic_kernel(
    model: Model,
    rank: GenericRank,
    *,
    rows: Sequence[Row] | None = None,
    seed: int = 20261213,
) -> GenericKernel:
    """The kernel of the observability matrix (rows of orders ``0..rank.orders_tried``) at generic points.

    Computed exactly modulo :data:`P` at two independent random points (with the arithmetic, inputs and
    parameters of ``rank``); a point whose kernel is larger than ``n - rank`` is rejected (it lies on the
    singular set) and another drawn. The kernel basis is the reduced one (one vector per free coordinate);
    a basis vector whose components are ``c_i x_i`` with the same integers ``c_i`` at both points is a
    scaling symmetry, one that is the same constant vector at both points a translation.
    """
    program = program_for(model)
    names = model.state_names
    n = program.n
    if rank.rank == n:
        return GenericKernel(tuple(names), 0, (), (), (), ())
    if not program.exact:
        return _kernel_float(model, program, rank, rows, seed)
    rng = np.random.default_rng(seed)
    K = rank.orders_tried
    pts: list[tuple[list[list[int]], list[int]]] = []
    for _ in range(10):
        ker, x = _kernel_at(model, program, K, rank.constant_inputs, rank.parameters, rows, rng)
        if len(ker) == n - rank.rank:
            pts.append((ker, x))
        if len(pts) == 2:
            break
    if len(pts) < 2:
        raise AnalysisError(f"model {model.name!r}: no random point with the generic rank {rank.rank} found")
    (k1, x1), (k2, x2) = pts
    support = sorted({i for v in k1 for i, a in enumerate(v) if a} | {i for v in k2 for i, a in enumerate(v) if a})
    basis = tuple(tuple(names[i] for i, a in enumerate(v) if a) for v in k1)
    symmetries: list[str] = []
    scalings: list[list[int]] = []
    all_scalings = bool(k1)
    for v1, v2 in zip(k1, k2):
        fcol = next(i for i, a in enumerate(v1) if a == 1 and not any(w[i] for w in k1 if w is not v1))
        c = _scaling(v1, x1, v2, x2, fcol)
        if c is not None:
            scalings.append(c)
            if sum(1 for a in c if a) == 1:
                continue  # one coordinate alone: the outputs do not depend on it (no combination of it either)
            symmetries.append(
                "scaling "
                + ", ".join(
                    f"{names[i]} -> {names[i]}*lambda" + ("" if a == 1 else f"**{a}") for i, a in enumerate(c) if a
                )
            )
            continue
        all_scalings = False
        d = _constant_direction(v1, v2)
        if d is not None:
            moves = [
                f"{names[i]} -> {names[i]} + ({sp.Rational(a.numerator, a.denominator)})*t"
                for i, a in enumerate(d)
                if a
            ]
            symmetries.append("translation " + ", ".join(moves))
    combinations: list[str] = []
    if all_scalings and scalings:
        C = sp.Matrix([[c[i] for i in support] for c in scalings])
        for vec in C.nullspace():
            den = math.lcm(*(int(sp.fraction(a)[1]) for a in vec))
            ints = [int(a * den) for a in vec]
            g = math.gcd(*(abs(a) for a in ints if a)) or 1
            exps = {names[support[j]]: a // g for j, a in enumerate(ints) if a}
            if exps:
                if sum(1 for e in exps.values() if e < 0) > sum(1 for e in exps.values() if e > 0):
                    exps = {k: -e for k, e in exps.items()}
                combinations.append(_monomial(exps))
    return GenericKernel(
        names=tuple(names),
        dimension=n - rank.rank,
        unobservable=tuple(names[i] for i in support),
        basis=basis,
        symmetries=tuple(symmetries),
        combinations=tuple(combinations),
    )


# ------------------------------------------------------------------------------------- cross-check
@dataclass(frozen=True)
class NumericRank:
    """The rank of the observability matrix at one random real point in high-precision floating point.

    Every function is evaluated at the point itself (``exp(x + p)`` is ``exp(x) exp(p)`` to the working
    precision), so this rank does not depend on how the model writes its functions: it checks that the
    exact engine saw every identity between them. Singular values below ``tolerance`` times the largest
    count as zero; with ``digits`` significant digits, rounding noise is far below it.
    """

    rank: int
    digits: int
    tolerance: float
    method: str = "float (mpmath) at a random real point, columns scaled by nominal values, rows to unit norm"


def numeric_rank(
    model: Model,
    rank: GenericRank,
    *,
    rows: Sequence[Row] | None = None,
    digits: int = MP_DIGITS,
    tolerance: float = MP_TOLERANCE,
    seed: int = 20261214,
) -> NumericRank:
    """The rank of the rows of orders ``0..rank.orders_tried`` at a random real point near the nominal values
    (states and inputs), the parameters' values (times a random factor in [0.8, 1.2] when
    ``rank.parameters == "generic"``) and random input derivatives, in ``digits``-digit arithmetic.

    Raises
    ------
    AnalysisError
        When the model cannot be evaluated at five random points (a logarithm of a negative number...).
    """
    import mpmath

    program = program_for(model)
    base = model.expand_derived()
    K = rank.orders_tried
    if mp_cost(program, K) > MP_CROSS_CHECK_COST:
        raise AnalysisError(
            f"too large for the {digits}-digit evaluation: about {mp_cost(program, K):,} operations, limit "
            f"{MP_CROSS_CHECK_COST:,}"
        )
    rng = np.random.default_rng(seed)
    nominal_x = np.array([v.nominal for v in base.states])
    nominal_u = np.array([v.nominal for v in base.inputs])
    select = _row_selector(model, rows, K)
    why = ""
    with mpmath.workdps(digits):
        for _ in range(5):
            x0 = list(nominal_x * rng.uniform(0.6, 1.4, size=program.n))
            ud = rng.uniform(-1, 1, size=(program.m, K + 1)) * nominal_u[:, None]
            ud[:, 0] = nominal_u * rng.uniform(0.6, 1.4, size=program.m)
            if rank.constant_inputs:
                ud[:, 1:] = 0
            pv = [sp.Rational(repr(p.value)) for p in base.parameters]
            if rank.parameters == "generic":
                pv = [
                    v * sp.Rational(repr(float(rng.uniform(0.8, 1.2))))
                    if v != 0
                    else sp.Rational(repr(float(rng.uniform(0.5, 1.5))))
                    for v in pv
                ]
            try:
                jets = taylor_jets(program, x0, ud, pv, K, field="mp", rng=rng)
            except (ZeroDivisionError, ValueError) as exc:
                why = str(exc) or type(exc).__name__
                continue
            r = _mp_rank(jets.matrix()[select], nominal_x, tolerance)
            return NumericRank(r, digits, tolerance)
    raise AnalysisError(f"model {model.name!r}: cannot be evaluated at random real points ({why})")
