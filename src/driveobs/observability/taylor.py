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
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, ClassVar

import numpy as np
import sympy as sp

from ..errors import AnalysisError
from ..model import Model
from ..structure import structure_cached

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


class _Compiler:
    """Builds a :class:`Program` from sympy expressions, node by node (common subexpressions shared)."""

    def __init__(self, states: list[sp.Symbol], inputs: list[sp.Symbol], params: list[sp.Symbol]) -> None:
        self.nodes: list[Node] = []
        self.memo: dict[sp.Basic, int] = {}
        self.index = {s: ("state", i) for i, s in enumerate(states)}
        self.index.update({s: ("input", i) for i, s in enumerate(inputs)})
        self.index.update({s: ("param", i) for i, s in enumerate(params)})
        self.exact = True
        self.reason = ""
        self.related: dict[str, list[sp.Expr]] = {"trig": [], "exp": []}

    def inexact(self, why: str) -> None:
        """Mark the program as needing floating point (the first reason is kept)."""
        if self.exact:
            self.exact = False
            self.reason = why

    def add(self, node: Node) -> int:
        self.nodes.append(node)
        return len(self.nodes) - 1

    def const(self, v: sp.Expr) -> int:
        key = sp.Float(v) if isinstance(v, sp.Float) else v
        if key in self.memo:
            return self.memo[key]
        if not isinstance(v, sp.Rational):
            self.inexact(f"the constant {v} is not rational")
        self.memo[key] = self.add(Node("const", (), v))
        return self.memo[key]

    def reciprocal(self, i: int) -> int:
        return self.add(Node("div", (self.const(sp.Integer(1)), i)))

    def power(self, base: int, k: int) -> int:
        """``base ** k`` for ``k >= 1``, by repeated squaring."""
        result: int | None = None
        sq = base
        while k:
            if k & 1:
                result = sq if result is None else self.add(Node("mul", (result, sq)))
            k >>= 1
            if k:
                sq = self.add(Node("mul", (sq, sq)))
        assert result is not None
        return result

    def product(self, ids: list[int]) -> int:
        if not ids:
            return self.const(sp.Integer(1))
        acc = ids[0]
        for i in ids[1:]:
            acc = self.add(Node("mul", (acc, i)))
        return acc

    def check_related(self, kind: str, arg: sp.Expr) -> None:
        """Arguments of one function that differ by a rational factor are identities the exact field misses."""
        c1, m1 = sp.sympify(arg).as_coeff_Mul()
        for other in self.related[kind]:
            c2, m2 = sp.sympify(other).as_coeff_Mul()
            if m1 == m2 and abs(c1) != abs(c2):
                self.inexact(f"{kind} arguments {arg} and {other} are rationally related")
        self.related[kind].append(arg)

    def build(self, e: sp.Expr) -> int:
        """The node of ``e`` (memoised)."""
        if e in self.memo:
            return self.memo[e]
        if e.is_Number or e is sp.pi or e is sp.E:
            return self.const(e)
        if e.is_Pow and e.exp.is_Integer and int(e.exp) == 0:
            return self.const(sp.Integer(1))
        if e.is_Pow and not (e.exp.is_Rational or e.exp.is_Float):
            return self.build(sp.exp(e.exp * sp.log(e.base)))  # a**b = exp(b log a)
        if isinstance(e, (sp.sin, sp.cos)):
            return self.trig(e)
        if isinstance(e, (sp.tanh, sp.tan)):
            from .canonical import canonical

            return self.build(canonical(e))
        out = self.operation(e)
        self.memo[e] = out
        return out

    def operation(self, e: sp.Expr) -> int:
        """A new node (or nodes) for ``e``: a symbol, a sum, a product, a power or a function."""
        if e.is_Symbol:
            if e not in self.index:
                raise AnalysisError(f"symbol {e} is not a state, input or parameter of the model")
            kind, i = self.index[e]
            return self.add(Node(kind, (), i))
        if e.is_Add:
            return self.add(Node("add", tuple(self.build(a) for a in e.args)))
        if e.is_Mul:
            return self.mul(e)
        if e.is_Pow:
            return self.pow(e)
        if isinstance(e, sp.exp):
            return self.exp(e)
        if isinstance(e, sp.log):
            return self.add(Node("log", (self.build(e.args[0]),)))
        if isinstance(e, sp.Abs):
            # |a| = sign(a) a: locally a constant multiple of a away from a = 0
            return self.add(Node("abs", (self.build(e.args[0]),)))
        if isinstance(e, (sp.atan2, sp.atan)):
            yy, xx = (e.args[0], sp.Integer(1)) if isinstance(e, sp.atan) else e.args
            yi, xi = self.build(yy), self.build(xx)
            r = self.add(Node("add", (self.add(Node("mul", (xi, xi))), self.add(Node("mul", (yi, yi))))))
            return self.add(Node("atan2", (yi, xi, r)))
        raise AnalysisError(f"the Taylor engine cannot evaluate {type(e).__name__} (in {e})")

    def mul(self, e: sp.Expr) -> int:
        """A product: one division by the product of the factors with negative integer exponents."""
        num: list[int] = []
        den: list[int] = []
        for a in e.args:
            if a.is_Pow and a.exp.is_Integer and a.exp < 0:
                den.append(self.build(a.base) if a.exp == -1 else self.build(a.base ** (-a.exp)))
            elif a.is_Rational and not a.is_Integer:
                num.append(self.const(sp.Integer(a.p)))
                den.append(self.const(sp.Integer(a.q)))
            else:
                num.append(self.build(a))
        return self.product(num) if not den else self.add(Node("div", (self.product(num), self.product(den))))

    def pow(self, e: sp.Expr) -> int:
        """A power with a non-zero integer (exact) or a non-integer numeric exponent (floating point only)."""
        base, ex = e.args
        if ex.is_Integer:
            k = int(ex)
            out = self.power(self.build(base), abs(k))
            return self.reciprocal(out) if k < 0 else out
        self.inexact(f"non-integer power in {e}")
        return self.add(Node("rpow", (self.build(base),), float(ex)))

    def trig(self, e: sp.Expr) -> int:
        """``sin`` and ``cos`` of one argument: a pair of nodes, each holding its partner's index."""
        arg = e.args[0]
        key_s, key_c = sp.sin(arg), sp.cos(arg)
        a = self.build(arg)
        self.check_related("trig", arg)
        s_id = self.add(Node("sin", (a,), len(self.nodes) + 1))
        c_id = self.add(Node("cos", (a,), s_id))
        self.memo[key_s], self.memo[key_c] = s_id, c_id
        return self.memo[e]

    def exp(self, e: sp.Expr) -> int:
        """``exp(k a) = exp(a)^k`` for an integer ``k``: one atom per monomial, so that ``exp(2x)`` and
        ``exp(x)`` stay related."""
        c, rest = sp.sympify(e.args[0]).as_coeff_Mul()
        if c.is_Integer and abs(int(c)) > 1 and not rest.is_Number:
            out = self.power(self.build(sp.exp(rest)), abs(int(c)))
            return self.reciprocal(out) if c < 0 else out
        if c == -1 and not rest.is_Number:
            return self.reciprocal(self.build(sp.exp(rest)))
        self.check_related("exp", e.args[0])
        return self.add(Node("exp", (self.build(e.args[0]),)))


def _compile(
    exprs_f: list[sp.Expr],
    exprs_h: list[sp.Expr],
    states: list[sp.Symbol],
    inputs: list[sp.Symbol],
    params: list[sp.Symbol],
) -> Program:
    c = _Compiler(states, inputs, params)
    f_ids = tuple(c.build(sp.expand_trig(e)) for e in exprs_f)
    h_ids = tuple(c.build(sp.expand_trig(e)) for e in exprs_h)
    return Program(tuple(c.nodes), f_ids, h_ids, len(states), len(inputs), len(params), c.exact, c.reason)


@structure_cached(maxsize=64)
def program_for(model: Model) -> Program:
    """Compile ``model`` (derived quantities expanded); parameters are program inputs.

    The program does not depend on the parameter values (they are its inputs), so it is cached on the
    model's structure (:func:`~driveobs.structure.structure_cached`): the parameter variants of a model
    share one program.
    """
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
    F = FIELDS[field or ("modp" if modp else "float")](program.n + 1, rng)
    return _JetEvaluator(program, F, x0, input_derivs, params, order).run()


class _JetEvaluator:
    """The working state of :func:`taylor_jets`: the Taylor series (dual rows) of every node and state.

    ``S[i][k]`` is the k-th Taylor coefficient of node ``i`` (value and gradient), ``X[i, k]`` that of state
    ``i``; order ``k`` of every node is computed from the lower orders (relaxed arithmetic), then the states'
    order ``k + 1`` from ``f``: ``x_{k+1} = [f]_k / (k + 1)``.
    """

    def __init__(self, program: Program, F: Field, x0: Any, input_derivs: Any, params: Any, K: int) -> None:
        n = program.n
        G = n + 1
        dt = F.dtype
        self.program, self.F, self.K, self.G, self.dt = program, F, K, G, dt
        self.S = [self.zeros(K + 1, G) for _ in program.nodes]
        x0a = list(np.asarray(x0, dtype=object).ravel())
        ud = np.asarray(input_derivs, dtype=object) if program.m else np.zeros((0, K + 1), dtype=object)
        self.fact = [math.factorial(k) for k in range(K + 2)]
        # input series coefficients u^(k)/k!
        useries = np.zeros((program.m, K + 1), dtype=dt)
        for j in range(program.m):
            for k in range(K + 1):
                val = ud[j, k] if k < ud.shape[1] else 0
                useries[j, k] = F.number(val) * F.inv_int(self.fact[k])
        self.useries = F.red(useries)
        # state series (rows filled as they become known)
        self.X = np.zeros((n, K + 1, G), dtype=dt)
        if dt is object:
            self.X[...] = F.number(0)
        for i in range(n):
            self.X[i, 0, 0] = F.number(x0a[i])
            self.X[i, 0, 1 + i] = F.number(1)
        self.w = np.array([F.number(k) for k in range(K + 1)], dtype=dt)
        self.values_p = [F.number(v) for v in np.asarray(params, dtype=object).ravel()]
        self.aux: dict[int, Any] = {}  # per-node state: sign of abs, derivative series of atan2

    def zeros(self, rows: int, cols: int) -> np.ndarray:
        """A zero array of the field (object arrays hold the field's own zero)."""
        if self.dt is object:
            return _object_zeros(self.F, rows, cols)
        return np.zeros((rows, cols), dtype=self.dt)

    def run(self) -> Jets:
        F, K, program = self.F, self.K, self.program
        steps = []
        for node in program.nodes:
            step = self._STEPS.get(node.kind)
            if step is None:  # pragma: no cover - _compile emits no other kinds
                raise AssertionError(node.kind)
            steps.append(step)
        for k in range(K + 1):
            for idx, (node, step) in enumerate(zip(program.nodes, steps)):
                step(self, idx, node, k)
            if k < K:
                inv = F.inv_int(k + 1)
                for i, fid in enumerate(program.f):
                    self.X[i, k + 1] = F.red(self.S[fid][k] * inv)
        ny = len(program.h)
        values = np.zeros((K + 1, ny), dtype=self.dt)
        grads = np.zeros((K + 1, ny, program.n), dtype=self.dt)
        for k in range(K + 1):
            scale = F.number(self.fact[k])
            for o, hid in enumerate(program.h):
                row = F.red(self.S[hid][k] * scale)
                values[k, o] = row[0]
                grads[k, o] = row[1:]
        return Jets(values, grads)

    def lagged(self, row: np.ndarray, k: int) -> np.ndarray:
        """Orders ``k - 1, ..., 0`` of ``row`` (the second factor of a convolution)."""
        return row[k - 1 :: -1][:k]

    def weighted(self, A: np.ndarray, k: int) -> np.ndarray:
        """Orders ``1..k`` of ``A``, each times its order (the series of ``t a'``)."""
        return self.F.weighted(A[1 : k + 1], self.w[1 : k + 1])

    # one method per node kind: order k of node idx
    def step_const(self, idx: int, node: Node, k: int) -> None:
        if k == 0:
            self.S[idx][0, 0] = self.F.number(node.value)

    def step_state(self, idx: int, node: Node, k: int) -> None:
        self.S[idx][k] = self.X[int(node.value), k]

    def step_input(self, idx: int, node: Node, k: int) -> None:
        self.S[idx][k, 0] = self.useries[int(node.value), k]

    def step_param(self, idx: int, node: Node, k: int) -> None:
        if k == 0:
            self.S[idx][0, 0] = self.values_p[int(node.value)]

    def step_add(self, idx: int, node: Node, k: int) -> None:
        S = self.S
        acc = S[node.args[0]][k].copy()
        for a in node.args[1:]:
            acc = acc + S[a][k]
        S[idx][k] = self.F.red(acc)

    def step_mul(self, idx: int, node: Node, k: int) -> None:
        A, B = self.S[node.args[0]], self.S[node.args[1]]
        self.S[idx][k] = self.F.conv(A[: k + 1], B[k::-1])

    def step_div(self, idx: int, node: Node, k: int) -> None:
        F, row = self.F, self.S[idx]
        A, B = self.S[node.args[0]], self.S[node.args[1]]
        r = A[k].copy()
        if k:
            r = F.red(r - F.conv(B[1 : k + 1], self.lagged(row, k)))
        row[k] = F.div(r, B[0])

    def step_sin(self, idx: int, node: Node, k: int) -> None:
        """The sine and its cosine partner together."""
        F = self.F
        s_row, c_row = self.S[idx], self.S[int(node.value)]
        A = self.S[node.args[0]]
        if k == 0:
            sv, cv = F.sin_cos(A[0, 0])
            s_row[0, 0], c_row[0, 0] = sv, cv
            s_row[0, 1:] = F.red(A[0, 1:] * cv)
            c_row[0, 1:] = F.red(-A[0, 1:] * sv)
        else:
            Aw = self.weighted(A, k)
            inv_k = F.inv_int(k)
            s_row[k] = F.red(F.conv(Aw, self.lagged(c_row, k)) * inv_k)
            c_row[k] = F.red(-F.conv(Aw, self.lagged(s_row, k)) * inv_k)

    def step_cos(self, idx: int, node: Node, k: int) -> None:
        """Computed with its sine partner."""

    def step_exp(self, idx: int, node: Node, k: int) -> None:
        F, row = self.F, self.S[idx]
        A = self.S[node.args[0]]
        if k == 0:
            ev = F.exp_value(A[0, 0])
            row[0, 0] = ev
            row[0, 1:] = F.red(A[0, 1:] * ev)
        else:
            row[k] = F.red(F.conv(self.weighted(A, k), self.lagged(row, k)) * F.inv_int(k))

    def step_log(self, idx: int, node: Node, k: int) -> None:
        F, row = self.F, self.S[idx]
        A = self.S[node.args[0]]
        if k == 0:
            row[0, 0] = F.log_value(A[0, 0])
            grad = np.empty(self.G, dtype=self.dt)
            grad[0] = F.number(0)
            grad[1:] = A[0, 1:]
            row[0, 1:] = F.div(grad, A[0])[1:]
        else:
            r = A[k].copy()
            if k > 1:
                Lw = F.weighted(row[1:k], self.w[1:k])
                r = F.red(r - F.red(F.conv(Lw, A[k - 1 : 0 : -1]) * F.inv_int(k)))
            row[k] = F.div(r, A[0])

    def step_abs(self, idx: int, node: Node, k: int) -> None:
        A = self.S[node.args[0]]
        if k == 0:
            self.aux[idx] = self.F.sign_value(A[0, 0])
        self.S[idx][k] = self.F.red(A[k] * self.aux[idx])

    def step_atan2(self, idx: int, node: Node, k: int) -> None:
        F, row = self.F, self.S[idx]
        Y, Xn, R = (self.S[a] for a in node.args)
        if k == 0:
            num = np.empty(self.G, dtype=self.dt)
            num[0] = F.number(0)
            num[1:] = F.red(Xn[0, 0] * Y[0, 1:] - Y[0, 0] * Xn[0, 1:])
            row[0, 0] = F.atan2_value(Y[0, 0], Xn[0, 0])
            row[0, 1:] = F.div(num, R[0])[1:]
            self.aux[idx] = self.zeros(self.K + 1, self.G)
        else:
            # a' = q = (x y' - y x') / (x^2 + y^2); a_k = q_{k-1} / k
            Q = self.aux[idx]
            wk = F.red(
                F.conv(self.lagged(Xn, k), self.weighted(Y, k)) - F.conv(self.lagged(Y, k), self.weighted(Xn, k))
            )
            if k > 1:
                wk = F.red(wk - F.conv(R[1:k], self.lagged(Q, k - 1)))
            Q[k - 1] = F.div(wk, R[0])
            row[k] = F.red(Q[k - 1] * F.inv_int(k))

    def step_rpow(self, idx: int, node: Node, k: int) -> None:
        """Float only (the compiler marks such programs inexact)."""
        F, row = self.F, self.S[idx]
        A = self.S[node.args[0]]
        rr = float(node.value)
        if k == 0:
            row[0, 0] = A[0, 0] ** rr
            row[0, 1:] = rr * A[0, 0] ** (rr - 1) * A[0, 1:]
        else:
            jj = np.arange(1, k + 1, dtype=float)
            Aw = A[1 : k + 1] * (rr * jj - (k - jj))[:, None]
            num = F.conv(Aw, self.lagged(row, k))
            row[k] = F.div(num, A[0] * k)

    _STEPS: ClassVar[dict[str, Callable[[_JetEvaluator, int, Node, int], None]]] = {
        "const": step_const,
        "state": step_state,
        "input": step_input,
        "param": step_param,
        "add": step_add,
        "mul": step_mul,
        "div": step_div,
        "sin": step_sin,
        "cos": step_cos,
        "exp": step_exp,
        "log": step_log,
        "abs": step_abs,
        "atan2": step_atan2,
        "rpow": step_rpow,
    }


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
