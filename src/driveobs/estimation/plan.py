"""The EKF step of one model as a language-neutral plan: ordered scalar assignments and checks.

:func:`ekf_plan` builds, from the model's symbolic ``f``, ``h`` and their Jacobians, the whole step of the
paper's figure ``ekf`` (see :mod:`driveobs.estimation.ekf`) as straight-line scalar algebra, once:

* ``pre``: every value that depends only on the parameters, ``Ts``, ``Q`` and ``R`` (computed once, before
  the time loop);
* ``predict``: the forward-Euler or RK4 transition ``x_k|k-1`` and its exact Jacobian ``F``,
  ``P_k|k-1 = F P F^T + Q_d`` (upper triangle);
* ``correct``: ``h`` and ``H`` at ``x_k|k-1``, ``S = H P H^T + R``, its Cholesky factor with reciprocal
  pivots (a pivot that is not in ``(0, inf)`` returns ``S_NOT_PD``), the gain ``K = P H^T S^-1`` by
  substitution, the innovation, the NIS ``|L^-1 nu|^2``, the Joseph update, the finiteness of ``x_k|k``
  (``STATE_NOT_FINITE``) and the LDL^T pivots of ``P_k|k`` (``P_NOT_PD``), then the new state and ``P``.

Common subexpressions are shared (:func:`sympy.cse`) and the structural zeros and ones of the Jacobians
vanish in the sympy products, so only the needed flops remain. The numba printer of
:mod:`driveobs.estimation.ekf` and the C99 printer of :mod:`driveobs.codegen.ekf` print the same plan: the
filter validated offline is, line for line, the one on the controller.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import sympy as sp

from ..model import Model

#: the status codes of a step (as the generated functions return them)
STATUS_CODES: dict[str, int] = {"OK": 0, "STATE_NOT_FINITE": 1, "P_NOT_PD": 2, "S_NOT_PD": 3}


@dataclass(frozen=True)
class Assign:
    """``target = expr`` (``target``: a model state or a generator temporary ``_<name>``)."""

    target: sp.Symbol
    expr: sp.Expr


@dataclass(frozen=True)
class Check:
    """Return ``status`` from the step unless the check holds.

    ``kind == "positive"``: the one value is in ``(0, inf)`` (a pivot); ``"finite"``: every value is finite.
    """

    kind: Literal["positive", "finite"]
    values: tuple[sp.Expr, ...]
    status: str


Op = Assign | Check


@dataclass(frozen=True, eq=False)
class EKFPlan:
    """The EKF step of one (expanded) model and prediction method, as ordered scalar operations.

    Attributes
    ----------
    model
        The model with its derived quantities expanded (the symbols of every expression).
    method
        ``"euler"`` or ``"rk4"``.
    states, inputs, params
        The model's symbols; ``states`` hold ``x_k-1|k-1`` when the step starts and ``x_k|k`` after it.
    dt
        The sample time ``Ts`` (a constant).
    Q, R, P, Pp
        ``(i, j) -> symbol`` of the upper triangles (``i <= j``) of ``Q_d``, ``R``, ``P_k|k`` (before and
        after the step) and ``P_k|k-1``.
    xp, y
        ``x_k|k-1`` and the measurement ``y_k``.
    pre, predict, correct
        The operations (see the module doc). ``predict`` ends by assigning ``xp`` and ``Pp``; ``correct`` by
        assigning ``states`` and ``P``.
    predicted_finite
        The check of ``x_k|k-1`` between prediction and correction (also at ``k = 0``, where ``xp = x0``).
    innovation
        ``nu = y_k - h(x_k|k-1)`` as values of ``correct``.
    nis
        The symbol ``correct`` assigns the normalised innovation squared to.
    """

    model: Model
    method: str
    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    params: tuple[sp.Symbol, ...]
    dt: sp.Symbol
    Q: dict[tuple[int, int], sp.Symbol]
    R: dict[tuple[int, int], sp.Symbol]
    P: dict[tuple[int, int], sp.Symbol]
    Pp: dict[tuple[int, int], sp.Symbol]
    xp: tuple[sp.Symbol, ...]
    y: tuple[sp.Symbol, ...]
    pre: tuple[Op, ...]
    predict: tuple[Op, ...]
    correct: tuple[Op, ...]
    predicted_finite: Check
    innovation: tuple[sp.Expr, ...]
    nis: sp.Symbol

    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.states)

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return len(self.y)

    @property
    def upper(self) -> list[tuple[int, int]]:
        """The ``(i, j)``, ``i <= j``, of an ``n x n`` symmetric matrix, row by row."""
        return [(i, j) for i in range(self.n) for j in range(i, self.n)]


class _Emitter:
    """Straight-line operations from sympy algebra on named scalar locals.

    Every non-atomic value gets a local; values that depend only on constants (parameters, ``dt``, ``Q``,
    ``R`` and earlier constants) go to ``pre``. Structural zeros and ones of the model's Jacobians vanish in
    the sympy products, so the step does only the needed flops.
    """

    def __init__(self, const: set[sp.Symbol]) -> None:
        self.pre: list[Op] = []
        self.out: list[Op] = []
        self.const = set(const)
        self.count = 0

    def fresh(self, prefix: str) -> sp.Symbol:
        self.count += 1
        return sp.Symbol(f"_{prefix}_{self.count}")

    def define(self, sym: sp.Symbol, expr: sp.Expr) -> None:
        if expr.free_symbols <= self.const:
            self.pre.append(Assign(sym, expr))
            self.const.add(sym)
        else:
            self.out.append(Assign(sym, expr))

    def value(self, expr: object, prefix: str) -> sp.Expr:
        e = sp.sympify(expr)
        if e.is_Atom:
            return e
        sym = self.fresh(prefix)
        self.define(sym, e)
        return sym

    def matrix(self, mat: sp.Matrix, prefix: str, symmetric: bool = False) -> sp.Matrix:
        res = sp.zeros(mat.rows, mat.cols)
        for i in range(mat.rows):
            for j in range(mat.cols):
                if symmetric and j < i:
                    res[i, j] = res[j, i]
                else:
                    res[i, j] = self.value(mat[i, j], prefix)
        return res

    def assign(self, target: sp.Symbol, expr: sp.Expr) -> None:
        """``target = expr`` in the current section (never hoisted)."""
        self.out.append(Assign(target, expr))

    def check(self, kind: Literal["positive", "finite"], values: Sequence[sp.Expr], status: str) -> None:
        self.out.append(Check(kind, tuple(values), status))


def _cse_evaluator(
    em: _Emitter, exprs: list[sp.Expr], states: list[sp.Symbol]
) -> Callable[[Sequence[sp.Expr], str], list[sp.Expr]]:
    """``evaluate(point, tag)``: emit ``exprs`` at ``states = point``; constant subexpressions emitted once."""
    repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("_t"), order="none")
    const_sub: dict[sp.Symbol, sp.Expr] = {}
    dependent: list[tuple[sp.Symbol, sp.Expr]] = []
    for sym, rhs in repl:
        rhs = rhs.xreplace(const_sub)
        if rhs.free_symbols <= em.const:
            const_sub[sym] = em.value(rhs, "c")
        else:
            dependent.append((sym, rhs))

    def evaluate(point: Sequence[sp.Expr], tag: str) -> list[sp.Expr]:
        sub: dict[sp.Symbol, sp.Expr] = dict(const_sub)
        sub.update(zip(states, point, strict=True))
        for sym, rhs in dependent:
            new = sp.Symbol(f"{sym.name}{tag}")
            value = rhs.xreplace(sub)
            if value.is_Atom:
                sub[sym] = value
            else:
                em.define(new, value)
                sub[sym] = new
        return [em.value(e.xreplace(sub), "v") for e in reduced]

    return evaluate


def _sym_matrix(name: str, n: int) -> sp.Matrix:
    """The symmetric ``n x n`` matrix of symbols ``_<name><i>_<j>`` (``i <= j``)."""
    return sp.Matrix(n, n, lambda i, j: sp.Symbol(f"_{name}{min(i, j)}_{max(i, j)}"))


def _total(terms: Iterable[sp.Expr]) -> sp.Expr:
    """The sympy sum of ``terms`` (``0`` if there is none)."""
    out: sp.Expr = sp.Integer(0)
    for term in terms:
        out = out + term
    return out


def _predict(em: _Emitter, m: Model, method: str, dt: sp.Symbol, Q: sp.Matrix, P: sp.Matrix) -> None:
    """Emit ``x_k|k-1`` (as ``_xp<i>``) and ``P_k|k-1`` (as ``_Pp<i>_<j>``) into ``em.out``."""
    n = m.n
    xs = [m.sym(v) for v in m.state_names]
    ident = sp.eye(n)
    J = m.f.jacobian(m.x)
    fA = _cse_evaluator(em, list(m.f) + list(J), xs)

    def f_and_A(point: Sequence[sp.Expr], tag: str) -> tuple[sp.Matrix, sp.Matrix]:
        vals = fA(point, tag)
        return sp.Matrix(vals[:n]), sp.Matrix(n, n, vals[n:])

    em.out = []
    x = sp.Matrix(xs)
    if method == "euler":
        fv, A = f_and_A(xs, "")
        xnext = x + dt * fv
        F = em.matrix(ident + dt * A, "F")
    else:
        half = em.value(dt / 2, "c")
        sixth = em.value(dt / 6, "c")
        k1, K1 = f_and_A(xs, "")
        ks, Ks = [k1], [K1]
        for stage, c in enumerate((half, half, dt), start=2):
            point = [em.value(v, "xs") for v in x + c * ks[-1]]
            kv, A = f_and_A(point, f"s{stage}")
            G = em.matrix(ident + c * Ks[-1], "G")
            ks.append(kv)
            Ks.append(em.matrix(A * G, "K"))
        xnext = x + sixth * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3])
        F = em.matrix(ident + sixth * (Ks[0] + 2 * Ks[1] + 2 * Ks[2] + Ks[3]), "F")
    xnext = em.matrix(xnext, "x")
    T = em.matrix(F * P, "T")
    Ppred = em.matrix(T * F.T + Q, "Pp", symmetric=True)
    for i in range(n):
        em.assign(sp.Symbol(f"_xp{i}"), xnext[i])
    for i in range(n):
        for j in range(i, n):
            em.assign(sp.Symbol(f"_Pp{i}_{j}"), Ppred[i, j])


def _cholesky(em: _Emitter, S: sp.Matrix) -> tuple[sp.Matrix, list[sp.Expr]]:
    """``S = L L^T`` with reciprocal pivots ``iL``; a pivot not in ``(0, inf)`` returns ``S_NOT_PD``."""
    ny = S.rows
    L = sp.zeros(ny, ny)
    iL: list[sp.Expr] = [sp.Integer(0)] * ny
    for j in range(ny):
        d = em.value(S[j, j] - _total(L[j, c] ** 2 for c in range(j)), "d")
        em.check("positive", [d], "S_NOT_PD")
        iL[j] = em.value(1 / sp.sqrt(d), "iL")
        for i in range(j + 1, ny):
            L[i, j] = em.value((S[i, j] - _total(L[i, c] * L[j, c] for c in range(j))) * iL[j], "L")
    return L, iL


def _gain(em: _Emitter, PHt: sp.Matrix, L: sp.Matrix, iL: list[sp.Expr]) -> sp.Matrix:
    """``K = P H^T S^-1`` row by row: ``L z = (P H^T)[i]``, ``L^T K[i] = z``."""
    n, ny = PHt.shape
    K = sp.zeros(n, ny)
    for i in range(n):
        z: list[sp.Expr] = [sp.Integer(0)] * ny
        for r in range(ny):
            z[r] = em.value((PHt[i, r] - _total(L[r, c] * z[c] for c in range(r))) * iL[r], "z")
        for r in range(ny - 1, -1, -1):
            K[i, r] = em.value((z[r] - _total(L[c, r] * K[i, c] for c in range(r + 1, ny))) * iL[r], "K")
    return K


def _ldl_check(em: _Emitter, Pnew: sp.Matrix) -> None:
    """Positive definiteness of ``Pnew``: its LDL^T pivots must be in ``(0, inf)`` (else ``P_NOT_PD``)."""
    n = Pnew.rows
    Wl = sp.zeros(n, n)
    Ll = sp.zeros(n, n)
    for j in range(n):
        d = em.value(Pnew[j, j] - _total(Wl[j, c] * Ll[j, c] for c in range(j)), "d")
        em.check("positive", [d], "P_NOT_PD")
        if j < n - 1:
            inv = em.value(1 / d, "id")
            for i in range(j + 1, n):
                Wl[i, j] = em.value(Pnew[i, j] - _total(Wl[i, c] * Ll[j, c] for c in range(j)), "w")
                Ll[i, j] = em.value(Wl[i, j] * inv, "l")


def _correct(em: _Emitter, m: Model, R: sp.Matrix, P: sp.Matrix) -> tuple[sp.Expr, ...]:
    """Emit the correction into ``em.out``; returns the innovation's values."""
    n, ny = m.n, len(m.outputs)
    xs = [m.sym(v) for v in m.state_names]
    Pp = _sym_matrix("Pp", n)
    xp = [sp.Symbol(f"_xp{i}") for i in range(n)]
    yv = [sp.Symbol(f"_y{r}") for r in range(ny)]
    em.out = []
    hH = _cse_evaluator(em, list(m.h) + list(m.h.jacobian(m.x)), xs)
    vals = hH(xp, "h")
    hv, H = sp.Matrix(vals[:ny]), sp.Matrix(ny, n, vals[ny:])
    PHt = em.matrix(Pp * H.T, "PH")
    S = em.matrix(H * PHt + R, "S", symmetric=True)
    L, iL = _cholesky(em, S)
    K = _gain(em, PHt, L, iL)
    e = em.matrix(sp.Matrix(yv) - hv, "e")
    # normalised innovation squared e^T S^-1 e = |L^-1 e|^2 (forward substitution with the same factor)
    wn: list[sp.Expr] = [sp.Integer(0)] * ny
    for r in range(ny):
        wn[r] = em.value((e[r] - _total(L[r, c] * wn[c] for c in range(r))) * iL[r], "wn")
    em.assign(sp.Symbol("_nis"), _total(w * w for w in wn))
    xnew = em.matrix(sp.Matrix(xp) + K * e, "x")
    C = em.matrix(Pp - K * PHt.T, "C")
    D = em.matrix(C * H.T, "D")
    W = em.matrix(K * R - D, "W")
    Pnew = em.matrix(C + W * K.T, "P", symmetric=True)
    em.check("finite", list(xnew), "STATE_NOT_FINITE")
    _ldl_check(em, Pnew)
    for i, v in enumerate(xnew):
        em.assign(xs[i], v)
    for i in range(n):
        for j in range(i, n):
            em.assign(P[i, j], Pnew[i, j])
    return tuple(e)


def ekf_plan(model: Model, method: str) -> EKFPlan:
    """The EKF step of ``model`` with the ``method`` (``"euler"``/``"rk4"``) prediction, as a plan.

    Parameters
    ----------
    model
        The filter's model (derived quantities are expanded here).
    method
        The discretisation of the prediction.

    Returns
    -------
    EKFPlan
    """
    if method not in ("euler", "rk4"):
        raise ValueError(f"method must be 'euler' or 'rk4', got {method!r}")
    m = model.expand_derived()
    n, ny = m.n, len(m.outputs)
    dt = sp.Symbol("_dt")
    Q, R, P = _sym_matrix("Q", n), _sym_matrix("R", ny), _sym_matrix("P", n)
    ps = [m.sym(v) for v in m.parameter_names]
    em = _Emitter({*ps, dt, *Q.free_symbols, *R.free_symbols})
    _predict(em, m, method, dt, Q, P)
    predict = tuple(em.out)
    innovation = _correct(em, m, R, P)
    correct = tuple(em.out)
    xp = tuple(sp.Symbol(f"_xp{i}") for i in range(n))
    return EKFPlan(
        model=m,
        method=method,
        states=tuple(m.sym(v) for v in m.state_names),
        inputs=tuple(m.sym(v) for v in m.input_names),
        params=tuple(ps),
        dt=dt,
        Q={(i, j): Q[i, j] for i in range(n) for j in range(i, n)},
        R={(i, j): R[i, j] for i in range(ny) for j in range(i, ny)},
        P={(i, j): P[i, j] for i in range(n) for j in range(i, n)},
        Pp={(i, j): sp.Symbol(f"_Pp{i}_{j}") for i in range(n) for j in range(i, n)},
        xp=xp,
        y=tuple(sp.Symbol(f"_y{r}") for r in range(ny)),
        pre=tuple(em.pre),
        predict=predict,
        correct=correct,
        predicted_finite=Check("finite", xp, "STATE_NOT_FINITE"),
        innovation=innovation,
        nis=sp.Symbol("_nis"),
    )


__all__ = ["STATUS_CODES", "Assign", "Check", "EKFPlan", "Op", "ekf_plan"]
