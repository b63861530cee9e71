"""Determinants of square observability matrices, their rotor-frame form, and the singular set.

Trigonometric functions of angle states are replaced by polynomial symbols ``c = cos(theta)``,
``s = sin(theta)`` and every result is reduced modulo ``c^2 + s^2 - 1``: a canonical form, so that a
theta-free determinant comes out theta-free without any trigsimp (which does not finish on the WRSM
5x5 determinant).

The determinants are cached on the model's structure (:mod:`driveobs.structure`): a model that differs only
in parameter values (they stay symbols in the result) reuses the determinant instead of deriving it again,
and the cache keeps at most :data:`CACHE_SIZE` determinants of each kind.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import sympy as sp
from sympy.polys.matrices import DomainMatrix

from ..errors import AnalysisError
from ..model import Model, make_symbol
from ..structure import StructureCache, structure_key
from .lie import input_derivative
from .matrix import ObservabilityMatrix


# ------------------------------------------------------------------------------------- trig handling
@dataclass(frozen=True)
class _Circle:
    angle: sp.Expr
    c: sp.Symbol
    s: sp.Symbol


def angle_circles(model: Model) -> list[_Circle]:
    """One ``(angle, c, s)`` triple per angle state: ``c``, ``s`` stand for its cosine and sine."""
    return [
        _Circle(v.symbol, sp.Symbol(f"__c_{v.name}", real=True), sp.Symbol(f"__s_{v.name}", real=True))
        for v in model.states
        if v.angle
    ]


def trig_circles(model: Model, exprs: list[sp.Expr]) -> list[_Circle]:
    """The angle states' circles and one more ``(arg, c, s)`` per other argument of ``sin``/``cos`` in
    ``exprs`` (after ``expand_trig``): every such pair is reduced modulo ``c^2 + s^2 = 1``."""
    circles = angle_circles(model)
    known = {cc.angle for cc in circles}
    args: list[sp.Expr] = []
    for e in exprs:
        for f in sp.expand_trig(e).atoms(sp.sin, sp.cos):
            a = f.args[0]
            if a not in known and a not in args:
                args.append(a)
    for i, a in enumerate(sorted(args, key=sp.default_sort_key)):
        circles.append(_Circle(a, sp.Symbol(f"__c{i}", real=True), sp.Symbol(f"__s{i}", real=True)))
    return circles


def to_poly_trig(expr: sp.Expr, circles: list[_Circle]) -> sp.Expr:
    """``expr`` with ``cos``/``sin`` of the angle states as polynomial symbols (after ``expand_trig``)."""
    if not circles:
        return expr
    e = sp.expand_trig(expr)
    sub: dict[sp.Expr, sp.Expr] = {}
    for cc in circles:
        sub[sp.cos(cc.angle)] = cc.c
        sub[sp.sin(cc.angle)] = cc.s
    e = e.xreplace(sub)
    for cc in circles:
        if cc.angle.is_Symbol and e.has(cc.angle) and cc.c.name.startswith("__c_"):
            raise AnalysisError(f"{cc.angle} appears outside sin/cos; cannot reduce the trigonometric form")
    return e


def _reduce_circle(expr: sp.Expr, circles: list[_Circle]) -> sp.Expr:
    """Canonical form of a rational function of (c, s) modulo c^2 + s^2 = 1."""
    if not circles:
        return sp.cancel(expr)
    num, den = sp.fraction(sp.cancel(sp.together(expr)))
    rels = [cc.c**2 + cc.s**2 - 1 for cc in circles]
    gens = [g for cc in circles for g in (cc.s, cc.c)]

    def red(p: sp.Expr) -> sp.Expr:
        if not any(p.has(g) for g in gens):
            return sp.expand(p)
        _, r = sp.reduced(sp.expand(p), rels, *gens, order="lex")
        return sp.expand(r)

    return sp.cancel(red(num) / red(den))


def _from_poly_trig(expr: sp.Expr, circles: list[_Circle]) -> sp.Expr:
    return expr.xreplace({g: f for cc in circles for g, f in ((cc.c, sp.cos(cc.angle)), (cc.s, sp.sin(cc.angle)))})


def _det_poly(obs: ObservabilityMatrix) -> tuple[sp.Expr, list[_Circle]]:
    M = obs.matrix
    if M.rows != M.cols:
        raise AnalysisError(f"the selected matrix is {M.rows}x{M.cols}, not square: no determinant")
    circles = trig_circles(obs.model, list(M))
    Mp = M.applyfunc(lambda e: to_poly_trig(e, circles))
    dM = DomainMatrix.from_Matrix(Mp).to_field()
    return dM.domain.to_sympy(dM.det()), circles


#: most determinants kept per kind (stationary frame, rotor frame), least recently used dropped first
CACHE_SIZE = 32
_DETERMINANTS: StructureCache[tuple[sp.ImmutableMatrix, sp.Expr]] = StructureCache(CACHE_SIZE)
_ROTOR_DETERMINANTS: StructureCache[tuple[sp.ImmutableMatrix, sp.Expr]] = StructureCache(CACHE_SIZE)


def _cached(
    cache: StructureCache[tuple[sp.ImmutableMatrix, sp.Expr]],
    obs: ObservabilityMatrix,
    derive: Callable[[ObservabilityMatrix], sp.Expr],
) -> sp.Expr:
    """``derive(obs)``, cached on the model's structure and the row selection.

    The matrix is stored with the result and compared on a hit, so that a matrix that does not follow from
    the key (built by hand) is derived afresh rather than given another matrix's determinant.
    """
    key = (structure_key(obs.model), obs.rows, obs.constant_inputs)
    matrix, value = cache.get(key, lambda: (sp.ImmutableMatrix(obs.matrix), derive(obs)))
    if matrix == obs.matrix:
        return value
    return derive(obs)


def _determinant(obs: ObservabilityMatrix) -> sp.Expr:
    det, circles = _det_poly(obs)
    return _from_poly_trig(_reduce_circle(det, circles), circles)


def determinant(obs: ObservabilityMatrix) -> sp.Expr:
    """Determinant of a square observability matrix, as a canonical rational function.

    Computed over the field of rational functions (``DomainMatrix``), with ``cos``/``sin`` of angle
    states as polynomial symbols reduced modulo ``c^2 + s^2 = 1``; returned with ``cos``/``sin`` again.
    Cached on the model's structure and the rows (parameters are symbols in the result).
    """
    return _cached(_DETERMINANTS, obs, _determinant)


# ------------------------------------------------------------------------------- output derivatives
def output_derivative_name(name: str) -> str:
    return f"d{name}"


def _input_solution(model: Model, circles: list[_Circle]) -> dict[sp.Symbol, sp.Expr]:
    """``u`` solved from ``dy/dt = a(x) + B(x) u`` (outputs' first derivatives), in poly-trig form."""
    u = model.u
    lf = model.h.jacobian(model.x) * model.f
    B = lf.jacobian(u)
    if B.rows != B.cols:
        raise AnalysisError(
            f"model {model.name!r}: {B.rows} outputs and {B.cols} inputs; "
            "cannot express the inputs by the outputs' derivatives"
        )
    if any(e.free_symbols & set(u) for e in B):
        raise AnalysisError(f"model {model.name!r}: dy/dt is not affine in the inputs")
    a = (lf - B * u).applyfunc(sp.expand)
    dy = sp.Matrix([make_symbol(output_derivative_name(o), "real") for o in model.output_names])
    Bp = B.applyfunc(lambda e: to_poly_trig(e, circles))
    ap = a.applyfunc(lambda e: to_poly_trig(e, circles))
    dB = DomainMatrix.from_Matrix(Bp).to_field()
    if dB.det() == dB.domain.zero:
        raise AnalysisError(f"model {model.name!r}: d(dy/dt)/du is singular; the inputs cannot be eliminated")
    sol = dB.inv().to_Matrix() * (dy - ap)
    return dict(zip(u, sol))


def eliminate_inputs(expr: sp.Expr, model: Model) -> sp.Expr:
    """Rewrite ``expr(x, u)`` with the inputs replaced by the measured outputs' derivatives.

    The first derivatives of the outputs, ``dy/dt = L_f h(x, u)``, must be affine in ``u`` with an
    invertible coefficient matrix (as for the stator/field voltages of the synchronous machines); then
    ``u`` is solved from ``dy/dt = a(x) + B(x) u`` and the result depends on ``x`` and symbols ``d<y>``.
    """
    if not model.u.rows:
        return expr
    circles = angle_circles(model)
    sol = _input_solution(model, circles)
    e = to_poly_trig(expr, circles).xreplace(sol)
    return _from_poly_trig(_reduce_circle(e, circles), circles)


# ------------------------------------------------------------------------------------- rotor frame
def dq_symbols(wound: bool) -> dict[str, sp.Symbol]:
    names = ["i_sd", "i_sq", "di_sd", "di_sq"] + (["i_f", "di_f"] if wound else [])
    return {n: make_symbol(n, "real") for n in names}


#: rational points (cos, sin) on the unit circle used to check theta-independence exactly
_CIRCLE_POINTS = (
    (sp.Rational(3, 5), sp.Rational(4, 5)),
    (sp.Rational(-5, 13), sp.Rational(12, 13)),
    (sp.Rational(-8, 17), sp.Rational(-15, 17)),
    (sp.Rational(20, 29), sp.Rational(-21, 29)),
)


def _measured(model: Model, state: str) -> sp.Symbol:
    """The derivative symbol ``d<output>`` of the output that measures ``state`` directly."""
    for o in model.outputs:
        if o.expr == model.sym(state):
            return make_symbol(output_derivative_name(o.name), "real")
    raise AnalysisError(f"model {model.name!r}: the rotor frame needs the state {state!r} measured as an output")


def _park_poly(expr: sp.Expr, model: Model, circles: list[_Circle]) -> sp.Expr:
    """Substitute the paper's Park rotation, with the roles the model declares (:mod:`driveobs.flux`)."""
    from ..flux import SynchronousFlux

    roles = model.flux
    if not isinstance(roles, SynchronousFlux):
        raise AnalysisError(
            f"model {model.name!r}: the rotor frame needs the machine's roles (a [flux] table of kind "
            "'synchronous': stator currents, angle, speed)"
        )
    omega = model.sym(roles.speed)
    cc = next((c for c in circles if c.angle == model.sym(roles.angle)), None)
    if cc is None:
        raise AnalysisError(
            f"model {model.name!r}: the rotor frame needs the state {roles.angle!r} declared as an angle "
            f"([variables.{roles.angle}] angle = true)"
        )
    rotor = [name for name, _ in roles.rotor]
    d = dq_symbols(bool(rotor))
    R = sp.Matrix([[cc.c, -cc.s], [cc.s, cc.c]])
    J2 = sp.Matrix([[0, -1], [1, 0]])
    idq = sp.Matrix([d["i_sd"], d["i_sq"]])
    didq = sp.Matrix([d["di_sd"], d["di_sq"]])
    iab = R * idq
    diab = R * didq + omega * R * J2 * idq
    a, b = roles.stator
    sub: dict[sp.Expr, sp.Expr] = {
        model.sym(a): iab[0],
        model.sym(b): iab[1],
        _measured(model, a): diab[0],
        _measured(model, b): diab[1],
    }
    for name in rotor:  # rotor circuits are in the rotor frame already
        sub[model.sym(name)] = make_symbol(name, "real")
        sub[_measured(model, name)] = make_symbol(f"d{name}", "real")
    return expr.xreplace(sub)


def _theta_free(e_poly: sp.Expr, circles: list[_Circle], seed: int = 7) -> sp.Expr:
    """The value at theta = 0 of a poly-trig expression, checked to be the same at other angles.

    The check is exact (rational arithmetic) at random rational values of every other symbol and at
    four rational points of the unit circle; if it fails, the canonical reduction modulo
    ``c^2 + s^2 - 1`` decides (slow, but exact) and an error is raised if theta remains.
    """
    import random

    rnd = random.Random(seed)
    gens = {g for cc in circles for g in (cc.c, cc.s)}
    at0 = {g: (1 if g.name.startswith("__c_") else 0) for g in gens}
    e0 = sp.factor(sp.cancel(e_poly.xreplace(at0)))
    others = sorted(e_poly.free_symbols - gens, key=str)
    ok = True
    for cv, sv in _CIRCLE_POINTS:
        vals = {o: sp.Rational(rnd.randint(1, 997), rnd.randint(1, 997)) for o in others}
        ang = {g: (cv if g.name.startswith("__c_") else sv) for g in gens}
        lhs = e_poly.xreplace({**vals, **ang})
        rhs = e0.xreplace(vals)
        if sp.nsimplify(lhs - rhs) != 0:
            ok = False
            break
    if ok:
        return e0
    red = _reduce_circle(e_poly, circles)
    if any(red.has(g) for g in gens):
        raise AnalysisError("the expression is not theta-free in the rotor frame")
    return sp.factor(red)


def rotor_frame(expr: sp.Expr, model: Model) -> sp.Expr:
    """Rewrite ``expr`` of stator-frame currents (and their derivatives ``di_sa``...) in the rotor frame.

    Uses the paper's Park rotation ``[i_sa, i_sb] = R(theta) [i_sd, i_sq]`` and its time derivative
    ``d/dt [i_sa, i_sb] = R(theta) [di_sd, di_sq] + omega R(theta) J_2 [i_sd, i_sq]``. Requires states
    ``i_sa, i_sb, theta, omega``; the result must be theta-free (checked, else an error says so).
    """
    circles = angle_circles(model)
    return _theta_free(_park_poly(to_poly_trig(expr, circles), model, circles), circles)


def rotor_frame_determinant(obs: ObservabilityMatrix) -> sp.Expr:
    """The determinant of a square selection, with the inputs replaced by the outputs' derivatives and
    the currents in the rotor frame: ``Delta(i_sd, i_sq, i_f, di_sd, di_sq, di_f, omega)``.

    Fast path: the determinant, the input elimination and the Park substitution stay in polynomial
    ``cos``/``sin`` form; the result is read at ``theta = 0`` and checked exactly at other angles.
    Cached on the model's structure and the rows (parameters are symbols in the result).
    """
    return _cached(_ROTOR_DETERMINANTS, obs, _rotor_frame_determinant)


def _rotor_frame_determinant(obs: ObservabilityMatrix) -> sp.Expr:
    det, circles = _det_poly(obs)
    extra = [cc for cc in circles if not cc.c.name.startswith("__c_")]
    if extra:  # sin/cos of other arguments than the angle states: back to functions
        det = _from_poly_trig(det, extra)
        circles = [cc for cc in circles if cc.c.name.startswith("__c_")]
    e = det.xreplace(_input_solution(obs.model, circles)) if obs.model.u.rows else det
    return _theta_free(_park_poly(e, obs.model, circles), circles)


# ------------------------------------------------------------------------------------ singular set
@dataclass(frozen=True)
class SingularSet:
    """Where a determinant vanishes.

    Attributes
    ----------
    constant
        The factors that cannot vanish (numbers and sign-definite parameter expressions) and the
        denominator.
    vanishing
        Factors that depend on the state, input or their derivatives, as ``(factor, multiplicity)``.
    parameter_factors
        Factors of parameters only that are not sign-definite (e.g. ``L_d - L_q``: zero for a
        non-salient machine).
    nonvanishing
        Factors that cannot vanish (sign-definite, parameters only).
    conditions
        The vanishing factors written as conditions, e.g. ``"i_a = 0"``.
    parameter_conditions
        The parameter factors written as conditions, e.g. ``"L_d = L_q"``.
    """

    constant: sp.Expr
    vanishing: tuple[tuple[sp.Expr, int], ...]
    parameter_factors: tuple[tuple[sp.Expr, int], ...]
    nonvanishing: tuple[tuple[sp.Expr, int], ...]
    conditions: tuple[str, ...]
    parameter_conditions: tuple[str, ...]


def _sign_definite(f: sp.Expr, model: Model) -> bool:
    if f.is_positive or f.is_negative or f.is_nonzero:
        return True
    e = sp.factor(model.expand(f))
    return bool(e.is_positive or e.is_negative)


def _as_condition(f: sp.Expr, solve_for: list[sp.Symbol]) -> str:
    """``f = 0`` solved for the first symbol it is linear in (when the solution is finite)."""
    if f.is_Symbol:
        return f"{f} = 0"
    for s in solve_for:
        if not f.has(s) or not f.is_polynomial(s) or sp.degree(f, s) != 1:
            continue
        a = f.coeff(s, 1)
        if a.has(s) or a.is_zero:
            continue
        sol = sp.factor(-(f - a * s).expand() / a)
        if sol.has(sp.zoo, sp.nan, sp.oo, -sp.oo) or sol.has(s):
            continue
        return f"{s} = {sp.sstr(sol)}"
    return f"{sp.sstr(f)} = 0"


def singular_set(det: sp.Expr, model: Model) -> SingularSet:
    """Factor ``det`` and sort the factors: those that vary with the operating point (written as
    conditions, solved for a speed, a current or another variable where it enters linearly), those of
    parameters only that may vanish, and those that cannot vanish."""
    params = {p.symbol for p in model.parameters} | {d.symbol for d in model.derived}
    num, den = sp.fraction(sp.factor(sp.cancel(det)))
    const, facs = sp.factor_list(num)
    vanishing: list[tuple[sp.Expr, int]] = []
    pfacs: list[tuple[sp.Expr, int]] = []
    nonvanishing: list[tuple[sp.Expr, int]] = []
    for f, k in facs:
        if isinstance(f, sp.exp):  # exp never vanishes
            nonvanishing.append((f, k))
        elif f.free_symbols - params:
            vanishing.append((f, k))
        elif _sign_definite(f, model):
            nonvanishing.append((f, k))
        else:
            pfacs.append((f, k))
    # conditions read best solved for the speed, when the model declares which state it is
    speed = getattr(model.flux, "speed", None)
    speeds = [model.sym(speed)] if speed else []
    order = speeds + list(model.x) + list(model.u)
    conds = []
    for f, _k in vanishing:
        cand = order + sorted(f.free_symbols - params - set(order), key=str)
        conds.append(_as_condition(f, cand))
    pconds = []
    for f, _k in pfacs:
        syms = sorted(f.free_symbols, key=str)
        pconds.append(_as_condition(f, syms[-1:]))
    rest = sp.Integer(1)
    for f, k in nonvanishing:
        rest *= f**k
    return SingularSet(
        sp.factor(const * rest / den), tuple(vanishing), tuple(pfacs), tuple(nonvanishing), tuple(conds), tuple(pconds)
    )


__all__ = [
    "CACHE_SIZE",
    "SingularSet",
    "determinant",
    "dq_symbols",
    "eliminate_inputs",
    "input_derivative",
    "output_derivative_name",
    "rotor_frame",
    "rotor_frame_determinant",
    "singular_set",
]
