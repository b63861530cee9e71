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
  points for all draws vanishes identically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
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
    kind: str  # const state input param add mul div sin cos exp log rpow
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
        for other in related[kind]:
            ratio = sp.simplify(arg / other)
            if ratio.is_Rational and ratio not in (1, -1):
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
        elif isinstance(e, sp.tan):
            return build(sp.sin(e.args[0]) / sp.cos(e.args[0]))
        elif isinstance(e, sp.exp):
            check_related("exp", e.args[0])
            out = add(Node("exp", (build(e.args[0]),)))
        elif isinstance(e, sp.log):
            out = add(Node("log", (build(e.args[0]),)))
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
    base = model.expand_derived()
    params = [p.symbol for p in base.parameters]
    return _compile(list(base.f), list(base.h), list(base.x), list(base.u), params)


class _Arith:
    """Dual-number Taylor coefficient arithmetic, float64 or modulo P."""

    def __init__(self, modp: bool, G: int) -> None:
        self.modp = modp
        self.G = G
        self.dtype = np.int64 if modp else np.float64

    def red(self, a: np.ndarray) -> np.ndarray:
        return a % P if self.modp else a

    def scal(self, c: int | float) -> int | float:
        """A scalar (an integer weight or 1/k) in this arithmetic."""
        return c % P if self.modp else c

    def inv_scalar(self, k: int) -> int | float:
        return pow(k, P - 2, P) if self.modp else 1.0 / k

    def conv(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """sum_i A_i (x) B_i of dual rows A, B with shape (m, G)."""
        out = np.empty(self.G, dtype=self.dtype)
        if self.modp:
            a0 = A[:, 0:1]
            b0 = B[:, 0:1]
            out[0] = int(np.sum((a0[:, 0] * b0[:, 0]) % P) % P)
            out[1:] = (np.sum((a0 * B[:, 1:]) % P, axis=0) + np.sum((A[:, 1:] * b0) % P, axis=0)) % P
        else:
            out[0] = A[:, 0] @ B[:, 0]
            out[1:] = A[:, 0] @ B[:, 1:] + B[:, 0] @ A[:, 1:]
        return out

    def div(self, r: np.ndarray, b0: np.ndarray) -> np.ndarray:
        """Dual division r / b0."""
        out = np.empty(self.G, dtype=self.dtype)
        if self.modp:
            bv = int(b0[0])
            if bv == 0:
                raise ZeroDivisionError
            inv = pow(bv, P - 2, P)
            c0 = (int(r[0]) * inv) % P
            out[0] = c0
            out[1:] = (((r[1:] - (c0 * b0[1:]) % P) % P) * inv) % P
        else:
            inv = 1.0 / b0[0]
            c0 = r[0] * inv
            out[0] = c0
            out[1:] = (r[1:] - c0 * b0[1:]) * inv
        return out

    def weighted(self, A: np.ndarray, w: np.ndarray) -> np.ndarray:
        if self.modp:
            return (A * (w[:, None] % P)) % P
        return A * w[:, None]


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
    x0: np.ndarray | list[int],
    input_derivs: np.ndarray | list[list[int]],
    params: np.ndarray | list[int],
    order: int,
    *,
    modp: bool = False,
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
        ``(m, order)``: ``input_derivs[j, k]`` is the k-th time derivative of input j (k = 0: value).
    params
        Parameter values in the model's order.
    order
        Highest Lie derivative order ``K``.
    modp
        Exact arithmetic modulo :data:`P` (all numbers must then be integers mod P).
    rng
        For the values of transcendental functions at ``t = 0`` in the modular arithmetic.

    Raises
    ------
    ZeroDivisionError
        In modular arithmetic, when a denominator vanishes at the point (draw another point).
    """
    n, K = program.n, order
    G = n + 1
    ar = _Arith(modp, G)
    dt = ar.dtype
    nodes = program.nodes
    S = [np.zeros((K + 1, G), dtype=dt) for _ in nodes]
    x0a = np.asarray(x0)
    ud = np.asarray(input_derivs) if program.m else np.zeros((0, K + 1))
    pa = np.asarray(params)
    fact = [math.factorial(k) for k in range(K + 2)]
    # input series coefficients u^(k)/k!
    useries = np.zeros((program.m, K + 1), dtype=dt)
    for j in range(program.m):
        for k in range(K + 1):
            val = ud[j, k] if k < ud.shape[1] else 0
            if modp:
                useries[j, k] = (int(val) * pow(fact[k], P - 2, P)) % P
            else:
                useries[j, k] = float(val) / fact[k]
    # state series (rows filled as they become known)
    X = np.zeros((n, K + 1, G), dtype=dt)
    for i in range(n):
        X[i, 0, 0] = int(x0a[i]) % P if modp else float(x0a[i])
        X[i, 0, 1 + i] = 1
    w = np.arange(K + 1, dtype=np.int64 if modp else np.float64)
    if rng is None:
        rng = np.random.default_rng(0)

    def const_value(v: Any) -> int | float:
        if modp:
            r = sp.Rational(v)
            return (int(r.p) % P) * pow(int(r.q) % P, P - 2, P) % P
        return float(v)

    for k in range(K + 1):
        for idx, node in enumerate(nodes):
            row = S[idx]
            kind = node.kind
            if kind == "const":
                if k == 0:
                    row[0, 0] = const_value(node.value)
            elif kind == "state":
                row[k] = X[int(node.value), k]
            elif kind == "input":
                row[k, 0] = useries[int(node.value), k]
            elif kind == "param":
                if k == 0:
                    row[0, 0] = int(pa[int(node.value)]) % P if modp else float(pa[int(node.value)])
            elif kind == "add":
                acc = S[node.args[0]][k].copy()
                for a in node.args[1:]:
                    acc = acc + S[a][k]
                row[k] = ar.red(acc)
            elif kind == "mul":
                A, B = S[node.args[0]], S[node.args[1]]
                row[k] = ar.conv(A[: k + 1], B[k::-1])
            elif kind == "div":
                A, B = S[node.args[0]], S[node.args[1]]
                r = A[k].copy()
                if k:
                    r = ar.red(r - ar.conv(B[1 : k + 1], row[k - 1 :: -1][:k]))
                row[k] = ar.div(r, B[0])
            elif kind in ("sin", "cos"):
                if kind == "cos":
                    continue  # computed with its sine partner
                s_row, c_row = row, S[int(node.value)]
                A = S[node.args[0]]
                if k == 0:
                    sv: float
                    cv: float
                    if modp:
                        tau = int(rng.integers(1, P))
                        den = pow((1 + tau * tau) % P, P - 2, P)
                        sv, cv = (2 * tau * den) % P, ((1 - tau * tau) * den) % P
                    else:
                        sv, cv = math.sin(A[0, 0]), math.cos(A[0, 0])
                    s_row[0, 0], c_row[0, 0] = sv, cv
                    s_row[0, 1:] = ar.red(A[0, 1:] * cv)
                    c_row[0, 1:] = ar.red(-A[0, 1:] * sv)
                else:
                    Aw = ar.weighted(A[1 : k + 1], w[1 : k + 1])
                    inv_k = ar.inv_scalar(k)
                    s_new = ar.conv(Aw, c_row[k - 1 :: -1][:k])
                    c_new = ar.conv(Aw, s_row[k - 1 :: -1][:k])
                    s_row[k] = ar.red(s_new * inv_k)
                    c_row[k] = ar.red(-c_new * inv_k)
            elif kind == "exp":
                A = S[node.args[0]]
                if k == 0:
                    ev = int(rng.integers(1, P)) if modp else math.exp(A[0, 0])
                    row[0, 0] = ev
                    row[0, 1:] = ar.red(A[0, 1:] * ev)
                else:
                    Aw = ar.weighted(A[1 : k + 1], w[1 : k + 1])
                    row[k] = ar.red(ar.conv(Aw, row[k - 1 :: -1][:k]) * ar.inv_scalar(k))
            elif kind == "log":
                A = S[node.args[0]]
                if k == 0:
                    lv = int(rng.integers(1, P)) if modp else math.log(A[0, 0])
                    row[0, 0] = lv
                    grad = ar.div(np.concatenate([[0], A[0, 1:]]).astype(dt), A[0])
                    row[0, 1:] = grad[1:]
                else:
                    r = A[k].copy()
                    if k > 1:
                        Lw = ar.weighted(row[1:k], w[1:k])
                        r = ar.red(r - ar.red(ar.conv(Lw, A[k - 1 : 0 : -1]) * ar.inv_scalar(k)))
                    row[k] = ar.div(r, A[0])
            elif kind == "rpow":
                A = S[node.args[0]]
                rr = float(node.value)
                if k == 0:
                    row[0, 0] = A[0, 0] ** rr
                    row[0, 1:] = rr * A[0, 0] ** (rr - 1) * A[0, 1:]
                else:
                    jj = np.arange(1, k + 1, dtype=float)
                    Aw = A[1 : k + 1] * (rr * jj - (k - jj))[:, None]
                    num = ar.conv(Aw, row[k - 1 :: -1][:k])
                    row[k] = ar.div(num, A[0] * k)
            else:  # pragma: no cover - _compile emits no other kinds
                raise AssertionError(kind)
        if k < K:
            inv = ar.inv_scalar(k + 1)
            for i, fid in enumerate(program.f):
                X[i, k + 1] = ar.red(S[fid][k] * inv)
    ny = len(program.h)
    values = np.zeros((K + 1, ny), dtype=dt)
    grads = np.zeros((K + 1, ny, n), dtype=dt)
    for k in range(K + 1):
        scale = fact[k] % P if modp else float(fact[k])
        for o, hid in enumerate(program.h):
            row = ar.red(S[hid][k] * scale)
            values[k, o] = row[0]
            grads[k, o] = row[1:]
    return Jets(values, grads)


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
