"""Observability matrices evaluated at a point without any symbolic Lie derivative: Taylor jets.

Along a trajectory of ``dx/dt = f(x, u)`` with ``x(0) = x0`` and inputs ``u(t) = sum_k u^(k)(0) t^k/k!``
the output derivatives are the Lie derivatives, ``y^(k)(0) = L_f^k h(x0, u, u', ...)``. We therefore
compute the Taylor series of the solution (``x_{k+1} = [f(x(t), u(t))]_k / (k+1)``) in *dual numbers*
that carry the gradient with respect to ``x0``; the gradients of ``k! y_k`` are exactly the rows of the
observability matrix ``d/dx [h, L_f h, ..., L_f^K h]``. Each node of the expression graph gets its
k-th coefficient from the lower ones (relaxed Taylor arithmetic), so the cost grows as ``K^2`` and never
needs the (exploding) symbolic higher-order Lie derivatives.

Two arithmetics:

* ``"float"``: float64, for the rank, singular values and condition number at a given point;
* ``"modp"``: exact arithmetic modulo the prime ``P = 2^31 - 1`` at random points, for the generic rank
  (the approach of Sedoglavic's probabilistic observability test). Transcendental functions are handled
  by drawing their value at ``t = 0`` at random together with the argument (``sin`` and ``cos`` on the
  unit circle, as a rational point ``((1-s^2)/(1+s^2), 2s/(1+s^2))``): ``theta`` and
  ``(cos theta, sin theta)`` are algebraically independent functions, so a minor that vanishes at such
  points for all draws vanishes identically. Identities between the functions (``exp(a + b) = exp(a)
  exp(b)``, angle additions, ``log(a b)``) are made visible first by the canonical form of
  :mod:`driveobs.observability.canonical`; ``exp(k a)`` with an integer ``k`` is ``exp(a)^k``;
* ``"mp"``: mpmath floating point at the caller's working precision, every function evaluated at the real
  point (the cross-check of the exact rank, and the rank of programs the exact arithmetic cannot run).

Functions: ``sin``, ``cos``, ``tan`` (as ``sin/cos``), ``exp``, ``log``, ``tanh`` (through ``exp``), integer
powers, ``atan`` and ``atan2`` (node ``atan2``: value ``atan2(y, x)``, derivative ``(x y' - y x')/(x^2 + y^2)``),
``abs`` (node ``abs``: ``sign(a) a``, not differentiable where ``a = 0``; the exact fields draw the sign at
random, the region of the point), non-integer powers and irrational constants (floating point only).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from typing import Any

import numpy as np
import sympy as sp

from ..errors import AnalysisError
from ..model import Model

#: the prime of the exact arithmetic
P = 2_147_483_647


@dataclass(frozen=True)
class Node:
    kind: str  # const state input param add mul div sin cos exp log rpow abs atan2
    args: tuple[int, ...] = ()
    value: Any = None  # const: sympy Rational/number; state/input/param: index; rpow: exponent; sin/cos: partner


@dataclass(frozen=True)
class Program:
    """A straight-line program computing ``f`` and ``h`` of a model, shared by both arithmetics."""

    nodes: tuple[Node, ...]
    f: tuple[int, ...]
    h: tuple[int, ...]
    n: int
    m: int
    n_params: int
    exact: bool  # can run in the modular arithmetic
    reason: str  # why not, if not exact


def _compile(
    exprs_f: list[sp.Expr],
    exprs_h: list[sp.Expr],
    states: list[sp.Symbol],
    inputs: list[sp.Symbol],
    params: list[sp.Symbol],
) -> Program:
    nodes: list[Node] = []
    memo: dict[sp.Basic, int] = {}
    index = {s: ("state", i) for i, s in enumerate(states)}
    index.update({s: ("input", i) for i, s in enumerate(inputs)})
    index.update({s: ("param", i) for i, s in enumerate(params)})
    exact = [True]
    reason = [""]
    related: dict[str, list[sp.Expr]] = {"trig": [], "exp": []}

    def inexact(why: str) -> None:
        if exact[0]:
            exact[0] = False
            reason[0] = why

    def add(node: Node) -> int:
        nodes.append(node)
        return len(nodes) - 1

    def const(v: sp.Expr) -> int:
        key = sp.Float(v) if isinstance(v, sp.Float) else v
        if key in memo:
            return memo[key]
        if not isinstance(v, sp.Rational):
            inexact(f"the constant {v} is not rational")
        memo[key] = add(Node("const", (), v))
        return memo[key]

    def power(base: int, k: int) -> int:
        result: int | None = None
        sq = base
        while k:
            if k & 1:
                result = sq if result is None else add(Node("mul", (result, sq)))
            k >>= 1
            if k:
                sq = add(Node("mul", (sq, sq)))
        assert result is not None
        return result

    def product(ids: list[int]) -> int:
        if not ids:
            return const(sp.Integer(1))
        acc = ids[0]
        for i in ids[1:]:
            acc = add(Node("mul", (acc, i)))
        return acc

    def check_related(kind: str, arg: sp.Expr) -> None:
        c1, m1 = sp.sympify(arg).as_coeff_Mul()
        for other in related[kind]:
            c2, m2 = sp.sympify(other).as_coeff_Mul()
            if m1 == m2 and abs(c1) != abs(c2):
                inexact(f"{kind} arguments {arg} and {other} are rationally related")
        related[kind].append(arg)

    def build(e: sp.Expr) -> int:
        if e in memo:
            return memo[e]
        if e.is_Symbol:
            if e not in index:
                raise AnalysisError(f"symbol {e} is not a state, input or parameter of the model")
            kind, i = index[e]
            out = add(Node(kind, (), i))
        elif e.is_Number or e is sp.pi or e is sp.E:
            return const(e)
        elif e.is_Add:
            out = add(Node("add", tuple(build(a) for a in e.args)))
        elif e.is_Mul:
            num: list[int] = []
            den: list[int] = []
            for a in e.args:
                if a.is_Pow and a.exp.is_Integer and a.exp < 0:
                    den.append(build(a.base) if a.exp == -1 else build(a.base ** (-a.exp)))
                elif a.is_Rational and not a.is_Integer:
                    num.append(const(sp.Integer(a.p)))
                    den.append(const(sp.Integer(a.q)))
                else:
                    num.append(build(a))
            out = product(num) if not den else add(Node("div", (product(num), product(den))))
        elif e.is_Pow:
            base, ex = e.args
            if ex.is_Integer:
                k = int(ex)
                if k == 0:
                    return const(sp.Integer(1))
                out = power(build(base), abs(k))
                if k < 0:
                    out = add(Node("div", (const(sp.Integer(1)), out)))
            elif ex.is_Rational or ex.is_Float:
                inexact(f"non-integer power in {e}")
                out = add(Node("rpow", (build(base),), float(ex)))
            else:
                # a**b = exp(b log a)
                return build(sp.exp(ex * sp.log(base)))
        elif isinstance(e, (sp.sin, sp.cos)):
            arg = e.args[0]
            key_s, key_c = sp.sin(arg), sp.cos(arg)
            a = build(arg)
            check_related("trig", arg)
            s_id = add(Node("sin", (a,), len(nodes) + 1))
            c_id = add(Node("cos", (a,), s_id))
            memo[key_s], memo[key_c] = s_id, c_id
            return memo[e]
        elif isinstance(e, sp.exp):
            c, rest = sp.sympify(e.args[0]).as_coeff_Mul()
            if c.is_Integer and abs(int(c)) > 1 and not rest.is_Number:
                # exp(k a) = exp(a)^k: one atom per monomial, so that exp(2x) and exp(x) stay related
                out = power(build(sp.exp(rest)), abs(int(c)))
                if c < 0:
                    out = add(Node("div", (const(sp.Integer(1)), out)))
            elif c == -1 and not rest.is_Number:
                out = add(Node("div", (const(sp.Integer(1)), build(sp.exp(rest)))))
            else:
                check_related("exp", e.args[0])
                out = add(Node("exp", (build(e.args[0]),)))
        elif isinstance(e, sp.log):
            out = add(Node("log", (build(e.args[0]),)))
        elif isinstance(e, sp.Abs):
            # |a| = sign(a) a: locally a constant multiple of a away from a = 0
            out = add(Node("abs", (build(e.args[0]),)))
        elif isinstance(e, (sp.atan2, sp.atan)):
            yy, xx = (e.args[0], sp.Integer(1)) if isinstance(e, sp.atan) else e.args
            yi, xi = build(yy), build(xx)
            r = add(Node("add", (add(Node("mul", (xi, xi))), add(Node("mul", (yi, yi))))))
            out = add(Node("atan2", (yi, xi, r)))
        elif isinstance(e, (sp.tanh, sp.tan)) or (e.is_Pow and e.base is sp.E):
            from .canonical import canonical

            return build(canonical(e))
        else:
            raise AnalysisError(f"the Taylor engine cannot evaluate {type(e).__name__} (in {e})")
        memo[e] = out
        return out

    f_ids = tuple(build(sp.expand_trig(e)) for e in exprs_f)
    h_ids = tuple(build(sp.expand_trig(e)) for e in exprs_h)
    return Program(tuple(nodes), f_ids, h_ids, len(states), len(inputs), len(params), exact[0], reason[0])


@lru_cache(maxsize=64)
def program_for(model: Model, free_parameters: tuple[str, ...] = ()) -> Program:
    """Compile ``model`` (derived quantities expanded); parameters are program inputs."""
    from .canonical import canonical_model

    base = canonical_model(model.expand_derived())
    params = [p.symbol for p in base.parameters]
    return _compile(list(base.f), list(base.h), list(base.x), list(base.u), params)


class Field(ABC):
    """Dual-number Taylor-coefficient arithmetic over one number field.

    A dual row is an array of ``G = n + 1`` elements: a value and its gradient with respect to ``x0``.
    Subclasses: :class:`FloatField` (float64), :class:`ModPField` (integers modulo :data:`P`) and
    :class:`RationalField` (exact fractions).
    """

    name = ""
    dtype: Any = np.float64
    exact = False
    #: how many distinct values :meth:`random` draws from (at least): the Schwartz-Zippel denominator
    support: float = math.nan

    def __init__(self, G: int, rng: np.random.Generator | None = None) -> None:
        self.G = G
        self.rng = rng if rng is not None else np.random.default_rng(0)

    # scalars
    @abstractmethod
    def number(self, v: Any) -> Any:
        """A number (int, float, sympy Rational) as an element."""

    @abstractmethod
    def inv_int(self, k: int) -> Any:
        """``1/k`` for a positive integer ``k``."""

    @abstractmethod
    def random(self) -> Any:
        """A random non-zero element (the value at t = 0 of a transcendental function)."""

    @abstractmethod
    def sin_cos(self, a0: Any) -> tuple[Any, Any]:
        """``(sin, cos)`` at t = 0: of the value (float) or a random point of the unit circle (exact)."""

    def exp_value(self, a0: Any) -> Any:
        return self.random()

    def log_value(self, a0: Any) -> Any:
        return self.random()

    def atan2_value(self, y0: Any, x0: Any) -> Any:
        return self.random()

    def sign_value(self, a0: Any) -> Any:
        """``sign(a)`` at t = 0 (exact fields: a random sign, the region of the point)."""
        return self.number(1 if self.rng.integers(0, 2) else -1)

    # dual rows
    def red(self, a: np.ndarray) -> np.ndarray:
        return a

    def conv(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """``sum_i A_i (x) B_i`` of dual rows ``A``, ``B`` with shape ``(m, G)``."""
        out = np.empty(self.G, dtype=self.dtype)
        out[0] = A[:, 0] @ B[:, 0]
        out[1:] = A[:, 0] @ B[:, 1:] + B[:, 0] @ A[:, 1:]
        return out

    def div(self, r: np.ndarray, b0: np.ndarray) -> np.ndarray:
        """Dual division ``r / b0``."""
        if b0[0] == 0:
            raise ZeroDivisionError
        out = np.empty(self.G, dtype=self.dtype)
        inv = 1 / b0[0]
        c0 = r[0] * inv
        out[0] = c0
        out[1:] = (r[1:] - c0 * b0[1:]) * inv
        return out

    def weighted(self, A: np.ndarray, w: np.ndarray) -> np.ndarray:
        return self.red(A * w[:, None])

    def _inv(self, v: Any) -> Any:
        return 1 / v


class FloatField(Field):
    name = "float"

    def number(self, v: Any) -> float:
        return float(v)

    def inv_int(self, k: int) -> float:
        return 1.0 / k

    def random(self) -> float:
        return float(self.rng.uniform(0.5, 1.5))

    def sin_cos(self, a0: Any) -> tuple[float, float]:
        return math.sin(a0), math.cos(a0)

    def exp_value(self, a0: Any) -> float:
        return math.exp(a0)

    def log_value(self, a0: Any) -> float:
        return math.log(a0) if a0 > 0 else math.nan

    def atan2_value(self, y0: Any, x0: Any) -> float:
        return math.atan2(y0, x0)

    def sign_value(self, a0: Any) -> float:
        return math.nan if a0 == 0 else math.copysign(1.0, a0)


class ModPField(Field):
    name = "exact mod P"
    dtype = np.int64
    exact = True
    support = float(P - 1)

    def number(self, v: Any) -> int:
        r = sp.Rational(v)
        return (int(r.p) % P) * pow(int(r.q) % P, P - 2, P) % P

    def inv_int(self, k: int) -> int:
        return pow(k, P - 2, P)

    def _inv(self, v: Any) -> int:
        if int(v) % P == 0:
            raise ZeroDivisionError
        return pow(int(v), P - 2, P)

    def random(self) -> int:
        return int(self.rng.integers(1, P))

    def sin_cos(self, a0: Any) -> tuple[int, int]:
        t = self.random()
        den = self._inv((1 + t * t) % P)
        return (2 * t * den) % P, ((1 - t * t) * den) % P

    def red(self, a: np.ndarray) -> np.ndarray:
        return a % P

    def conv(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        out = np.empty(self.G, dtype=self.dtype)
        a0 = A[:, 0:1]
        b0 = B[:, 0:1]
        out[0] = int(np.sum((a0[:, 0] * b0[:, 0]) % P) % P)
        out[1:] = (np.sum((a0 * B[:, 1:]) % P, axis=0) + np.sum((A[:, 1:] * b0) % P, axis=0)) % P
        return out

    def div(self, r: np.ndarray, b0: np.ndarray) -> np.ndarray:
        inv = self._inv(b0[0])
        out = np.empty(self.G, dtype=self.dtype)
        c0 = (int(r[0]) * inv) % P
        out[0] = c0
        out[1:] = (((r[1:] - (c0 * b0[1:]) % P) % P) * inv) % P
        return out

    def weighted(self, A: np.ndarray, w: np.ndarray) -> np.ndarray:
        return (A * (w[:, None] % P)) % P


class RationalField(Field):
    """Exact rationals (Python fractions in object arrays): slower, no modular reduction at all."""

    name = "exact rational"
    dtype = object
    exact = True
    support = float(2**20 - 1)  # the numerators alone take that many values

    def number(self, v: Any) -> Fraction:
        r = sp.Rational(v)
        return Fraction(int(r.p), int(r.q))

    def inv_int(self, k: int) -> Fraction:
        return Fraction(1, k)

    def random(self) -> Fraction:
        return Fraction(int(self.rng.integers(1, 2**20)), int(self.rng.integers(1, 2**10)))

    def sin_cos(self, a0: Any) -> tuple[Fraction, Fraction]:
        t = self.random()
        return 2 * t / (1 + t * t), (1 - t * t) / (1 + t * t)


class MpField(Field):
    """High-precision floating point (mpmath ``mpf`` in object arrays, at the working precision of the
    caller's ``mpmath.workdps``): every function is evaluated at the real point itself, so that identities
    between functions hold to the working precision (the cross-check of the exact rank)."""

    name = "float (mpmath)"
    dtype = object

    def number(self, v: Any) -> Any:
        import mpmath

        if isinstance(v, mpmath.mpf):
            return v
        if isinstance(v, (bool, int, np.integer)):
            return mpmath.mpf(int(v))
        if isinstance(v, (float, np.floating)):
            return mpmath.mpf(float(v))
        if isinstance(v, Fraction):
            return mpmath.mpf(v.numerator) / v.denominator
        r = sp.sympify(v)
        if r.is_Rational:
            return mpmath.mpf(int(r.p)) / int(r.q)
        return mpmath.mpf(str(sp.N(r, mpmath.mp.dps + 10)))

    def inv_int(self, k: int) -> Any:
        import mpmath

        return mpmath.mpf(1) / k

    def random(self) -> Any:
        return self.number(float(self.rng.uniform(0.5, 1.5)))

    def sin_cos(self, a0: Any) -> tuple[Any, Any]:
        import mpmath

        return mpmath.sin(a0), mpmath.cos(a0)

    def exp_value(self, a0: Any) -> Any:
        import mpmath

        if abs(a0) > 1e6:
            raise ValueError(f"exp of a number beyond 1e6 in magnitude ({mpmath.nstr(a0, 3)})")
        return mpmath.exp(a0)

    def log_value(self, a0: Any) -> Any:
        import mpmath

        if a0 <= 0:
            raise ValueError("log of a number <= 0")
        return mpmath.log(a0)

    def atan2_value(self, y0: Any, x0: Any) -> Any:
        import mpmath

        return mpmath.atan2(y0, x0)

    def sign_value(self, a0: Any) -> Any:
        if a0 == 0:
            raise ValueError("abs of 0 is not differentiable")
        return self.number(1 if a0 > 0 else -1)


FIELDS: dict[str, type[Field]] = {"float": FloatField, "modp": ModPField, "rational": RationalField, "mp": MpField}


@dataclass(frozen=True)
class Jets:
    """Output derivatives and their gradients at one point.

    Attributes
    ----------
    values
        ``(K+1, ny)``: ``L_f^k h`` at the point (float arithmetic; in modp, residues).
    gradients
        ``(K+1, ny, n)``: ``d L_f^k h / dx``, i.e. the observability matrix rows by order and output.
    """

    values: np.ndarray
    gradients: np.ndarray

    def matrix(self, order: int | None = None) -> np.ndarray:
        """Observability matrix with the rows of orders 0..order stacked (order by order)."""
        g = self.gradients if order is None else self.gradients[: order + 1]
        return g.reshape(-1, g.shape[-1])


def taylor_jets(
    program: Program,
    x0: Any,
    input_derivs: Any,
    params: Any,
    order: int,
    *,
    modp: bool = False,
    field: str | None = None,
    rng: np.random.Generator | None = None,
) -> Jets:
    """Evaluate the observability rows up to ``order`` at one point.

    Parameters
    ----------
    program
        From :func:`program_for`.
    x0
        State (n,).
    input_derivs
        ``(m, order + 1)``: ``input_derivs[j, k]`` is the k-th time derivative of input j (k = 0: value).
    params
        Parameter values in the model's order.
    order
        Highest Lie derivative order ``K``.
    modp
        Shorthand for ``field="modp"``.
    field
        ``"float"`` (default), ``"modp"`` (exact modulo :data:`P`) or ``"rational"`` (exact fractions);
        in the exact fields every number must be an integer or a rational.
    rng
        For the values of transcendental functions at ``t = 0`` in the exact fields.

    Raises
    ------
    ZeroDivisionError
        In an exact field, when a denominator vanishes at the point (draw another point).
    """
    n, K = program.n, order
    G = n + 1
    F = FIELDS[field or ("modp" if modp else "float")](G, rng)
    dt = F.dtype
    nodes = program.nodes
    S = [np.zeros((K + 1, G), dtype=dt) for _ in nodes]
    if dt is object:
        for arr in S:
            arr[...] = F.number(0)
    x0a = list(np.asarray(x0, dtype=object).ravel())
    ud = np.asarray(input_derivs, dtype=object) if program.m else np.zeros((0, K + 1), dtype=object)
    pa = list(np.asarray(params, dtype=object).ravel())
    fact = [math.factorial(k) for k in range(K + 2)]
    # input series coefficients u^(k)/k!
    useries = np.zeros((program.m, K + 1), dtype=dt)
    for j in range(program.m):
        for k in range(K + 1):
            val = ud[j, k] if k < ud.shape[1] else 0
            useries[j, k] = F.number(val) * F.inv_int(fact[k])
    useries = F.red(useries)
    # state series (rows filled as they become known)
    X = np.zeros((n, K + 1, G), dtype=dt)
    if dt is object:
        X[...] = F.number(0)
    for i in range(n):
        X[i, 0, 0] = F.number(x0a[i])
        X[i, 0, 1 + i] = F.number(1)
    w = np.array([F.number(k) for k in range(K + 1)], dtype=dt)
    values_p = [F.number(v) for v in pa]

    aux: dict[int, Any] = {}  # per-node state: sign of abs, derivative series of atan2
    for k in range(K + 1):
        for idx, node in enumerate(nodes):
            row = S[idx]
            kind = node.kind
            if kind == "const":
                if k == 0:
                    row[0, 0] = F.number(node.value)
            elif kind == "state":
                row[k] = X[int(node.value), k]
            elif kind == "input":
                row[k, 0] = useries[int(node.value), k]
            elif kind == "param":
                if k == 0:
                    row[0, 0] = values_p[int(node.value)]
            elif kind == "add":
                acc = S[node.args[0]][k].copy()
                for a in node.args[1:]:
                    acc = acc + S[a][k]
                row[k] = F.red(acc)
            elif kind == "mul":
                A, B = S[node.args[0]], S[node.args[1]]
                row[k] = F.conv(A[: k + 1], B[k::-1])
            elif kind == "div":
                A, B = S[node.args[0]], S[node.args[1]]
                r = A[k].copy()
                if k:
                    r = F.red(r - F.conv(B[1 : k + 1], row[k - 1 :: -1][:k]))
                row[k] = F.div(r, B[0])
            elif kind in ("sin", "cos"):
                if kind == "cos":
                    continue  # computed with its sine partner
                s_row, c_row = row, S[int(node.value)]
                A = S[node.args[0]]
                if k == 0:
                    sv, cv = F.sin_cos(A[0, 0])
                    s_row[0, 0], c_row[0, 0] = sv, cv
                    s_row[0, 1:] = F.red(A[0, 1:] * cv)
                    c_row[0, 1:] = F.red(-A[0, 1:] * sv)
                else:
                    Aw = F.weighted(A[1 : k + 1], w[1 : k + 1])
                    inv_k = F.inv_int(k)
                    s_row[k] = F.red(F.conv(Aw, c_row[k - 1 :: -1][:k]) * inv_k)
                    c_row[k] = F.red(-F.conv(Aw, s_row[k - 1 :: -1][:k]) * inv_k)
            elif kind == "exp":
                A = S[node.args[0]]
                if k == 0:
                    ev = F.exp_value(A[0, 0])
                    row[0, 0] = ev
                    row[0, 1:] = F.red(A[0, 1:] * ev)
                else:
                    Aw = F.weighted(A[1 : k + 1], w[1 : k + 1])
                    row[k] = F.red(F.conv(Aw, row[k - 1 :: -1][:k]) * F.inv_int(k))
            elif kind == "log":
                A = S[node.args[0]]
                if k == 0:
                    row[0, 0] = F.log_value(A[0, 0])
                    grad = np.empty(G, dtype=dt)
                    grad[0] = F.number(0)
                    grad[1:] = A[0, 1:]
                    row[0, 1:] = F.div(grad, A[0])[1:]
                else:
                    r = A[k].copy()
                    if k > 1:
                        Lw = F.weighted(row[1:k], w[1:k])
                        r = F.red(r - F.red(F.conv(Lw, A[k - 1 : 0 : -1]) * F.inv_int(k)))
                    row[k] = F.div(r, A[0])
            elif kind == "abs":
                A = S[node.args[0]]
                if k == 0:
                    aux[idx] = F.sign_value(A[0, 0])
                row[k] = F.red(A[k] * aux[idx])
            elif kind == "atan2":
                Y, Xn, R = (S[a] for a in node.args)
                if k == 0:
                    num = np.empty(G, dtype=dt)
                    num[0] = F.number(0)
                    num[1:] = F.red(Xn[0, 0] * Y[0, 1:] - Y[0, 0] * Xn[0, 1:])
                    row[0, 0] = F.atan2_value(Y[0, 0], Xn[0, 0])
                    row[0, 1:] = F.div(num, R[0])[1:]
                    aux[idx] = np.zeros((K + 1, G), dtype=dt) if dt is not object else _object_zeros(F, K + 1, G)
                else:
                    # a' = q = (x y' - y x') / (x^2 + y^2); a_k = q_{k-1} / k
                    Q = aux[idx]
                    Yw = F.weighted(Y[1 : k + 1], w[1 : k + 1])
                    Xw = F.weighted(Xn[1 : k + 1], w[1 : k + 1])
                    wk = F.red(F.conv(Xn[k - 1 :: -1][:k], Yw) - F.conv(Y[k - 1 :: -1][:k], Xw))
                    if k > 1:
                        wk = F.red(wk - F.conv(R[1:k], Q[k - 2 :: -1][: k - 1]))
                    Q[k - 1] = F.div(wk, R[0])
                    row[k] = F.red(Q[k - 1] * F.inv_int(k))
            elif kind == "rpow":  # float only (the compiler marks such programs inexact)
                A = S[node.args[0]]
                rr = float(node.value)
                if k == 0:
                    row[0, 0] = A[0, 0] ** rr
                    row[0, 1:] = rr * A[0, 0] ** (rr - 1) * A[0, 1:]
                else:
                    jj = np.arange(1, k + 1, dtype=float)
                    Aw = A[1 : k + 1] * (rr * jj - (k - jj))[:, None]
                    num = F.conv(Aw, row[k - 1 :: -1][:k])
                    row[k] = F.div(num, A[0] * k)
            else:  # pragma: no cover - _compile emits no other kinds
                raise AssertionError(kind)
        if k < K:
            inv = F.inv_int(k + 1)
            for i, fid in enumerate(program.f):
                X[i, k + 1] = F.red(S[fid][k] * inv)
    ny = len(program.h)
    values = np.zeros((K + 1, ny), dtype=dt)
    grads = np.zeros((K + 1, ny, n), dtype=dt)
    for k in range(K + 1):
        scale = F.number(fact[k])
        for o, hid in enumerate(program.h):
            row = F.red(S[hid][k] * scale)
            values[k, o] = row[0]
            grads[k, o] = row[1:]
    return Jets(values, grads)


def _object_zeros(F: Field, rows: int, cols: int) -> np.ndarray:
    out = np.empty((rows, cols), dtype=object)
    out[...] = F.number(0)
    return out


def rank_profile(rows: np.ndarray, field: str = "modp") -> list[int]:
    """Rank of each prefix of ``rows`` over an exact field (``"modp"`` or ``"rational"``), by incremental
    Gaussian elimination."""
    if field == "modp":
        return rank_profile_modp(rows)
    basis: list[tuple[int, list[Fraction]]] = []
    profile: list[int] = []
    for r in rows:
        v = [Fraction(a) for a in r]
        for col, b in basis:
            c = v[col]
            if c:
                v = [vi - c * bi for vi, bi in zip(v, b)]
        piv = next((i for i, a in enumerate(v) if a), None)
        if piv is not None:
            v = [a / v[piv] for a in v]
            basis = [(col, [bi - b[piv] * vi for bi, vi in zip(b, v)]) for col, b in basis]
            basis.append((piv, v))
        profile.append(len(basis))
    return profile


def rank_profile_modp(rows: np.ndarray) -> list[int]:
    """Rank of each prefix of ``rows`` (integers mod P), by incremental Gaussian elimination."""
    basis: list[tuple[int, list[int]]] = []  # (pivot column, reduced row with 1 at pivot)
    profile: list[int] = []
    for r in rows:
        v = [int(a) % P for a in r]
        for col, b in basis:
            c = v[col]
            if c:
                v = [(vi - c * bi) % P for vi, bi in zip(v, b)]
        piv = next((i for i, a in enumerate(v) if a), None)
        if piv is not None:
            inv = pow(v[piv], P - 2, P)
            v = [(a * inv) % P for a in v]
            # keep basis rows reduced at the new pivot
            basis = [(col, [(bi - b[piv] * vi) % P for bi, vi in zip(b, v)]) for col, b in basis]
            basis.append((piv, v))
        profile.append(len(basis))
    return profile
