"""The observability monitor's update as symbolic assignments, for the generated C (:mod:`driveobs.codegen.monitor`).

A :class:`_Plan` holds the filter inputs, the indicators and the windowed measure's matrix of one update as
sympy expressions of symbols that stand for C lvalues (``x_hat[j]``, ``y[j]``, ``u[j]``, ``cfg->param[j]``,
``st->z1[j]``...), built from the expressions the Python monitor (:mod:`driveobs.monitor`) lambdifies;
:class:`_Constants` moves the parameter-only subexpressions into ``cfg->k[]`` and :func:`_statements` prints
assignments with common subexpressions shared (:class:`~driveobs.codegen.cprint.CPrinter`).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import sympy as sp

from ..errors import AnalysisError, GeneratedCodeError, MonitorError
from ..flux import derivative_name
from ..model import Model
from ..monitor import _monitored_roles, _Roles
from ..observability.conditions import J2, induction_conditions, observability_vector
from .component import OpCount, count_ops
from .cprint import CPrinter, Precision

Derivatives = Literal["filter", "model"]


# ---------------------------------------------------------------------------------------------- printing
#: the C text a symbol of a plan may stand for: an element of the update's arrays or of the structs
_LVALUE = re.compile(r"(x_hat|y|u|cfg->param|cfg->k|st->z1|st->z2)\[[0-9]+\]\Z")
_PARAM = re.compile(r"cfg->(param|k)\[[0-9]+\]\Z")


class _Constants:
    """The subexpressions of the parameters alone, computed once by ``<p>_monitor_config_prepare`` into
    ``cfg->k[]`` instead of at every sample (the parameters are constant while the config is)."""

    def __init__(self) -> None:
        self.exprs: list[sp.Expr] = []
        self._index: dict[sp.Expr, sp.Symbol] = {}

    def symbol(self, expr: sp.Expr) -> sp.Symbol:
        sym = self._index.get(expr)
        if sym is None:
            sym = _c(f"cfg->k[{len(self.exprs)}]")
            self.exprs.append(expr)
            self._index[expr] = sym
        return sym

    def hoist(self, expr: sp.Expr) -> sp.Expr:
        """``expr`` with its largest parameter-only subexpressions replaced by ``cfg->k[j]``."""
        e = sp.sympify(expr)
        if e.is_Atom:
            return e
        if _constant(e):
            return self.symbol(e)
        if isinstance(e, (sp.Add, sp.Mul)):
            const = [a for a in e.args if _constant(a)]
            rest = [self.hoist(a) for a in e.args if not _constant(a)]
            if len(const) > 1 or (const and not const[0].is_Atom):
                folded = e.func(*const)
                const = [folded if folded.is_Number else self.symbol(folded)]
            return e.func(*const, *rest)
        return e.func(*(self.hoist(a) for a in e.args))


def _constant(e: sp.Basic) -> bool:
    """Whether ``e`` depends on the parameters alone (and is no bare number)."""
    free = e.free_symbols
    return bool(free) and all(_PARAM.match(str(s.name)) for s in free)


def _c(name: str) -> sp.Symbol:
    """A symbol standing for the C text ``name`` (an element of an array of the generated code)."""
    if not _LVALUE.match(name):
        raise GeneratedCodeError(f"codegen: internal: {name!r} is not an lvalue of the monitor")
    return sp.Symbol(name, real=True)


def _printer(exprs: Iterable[sp.Expr], precision: Precision) -> CPrinter:
    """The project's C printer for expressions whose symbols all stand for C text (:func:`_c`)."""
    syms = {s for e in exprs for s in sp.sympify(e).free_symbols}
    return CPrinter({s: str(s.name) for s in syms if _LVALUE.match(str(s.name))}, precision)


def _statements(
    precision: Precision, ctype: str, targets: Sequence[str], exprs: Sequence[sp.Expr], tmp: str
) -> tuple[list[str], OpCount]:
    """``target = expr;`` for each pair, common subexpressions shared (``const <ctype> g_<tmp>k``)."""
    reps, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols(f"_{tmp}"), order="none")
    pr = _printer(exprs, precision)
    lines: list[str] = []
    ops = OpCount()
    for sym, e in reps:
        lines.append(f"const {ctype} {pr.symbol(sym)} = {pr.expr(e)};")
        ops = ops + count_ops(e)
    for t, e in zip(targets, reduced, strict=True):
        lines.append(f"{t} = {pr.expr(e)};")
        ops = ops + count_ops(e)
    return lines, ops


@dataclass(frozen=True)
class _Plan:
    """The update as symbolic assignments: filter inputs, then indicators (C text symbols)."""

    kind: str
    filtered: tuple[str, ...]
    filter_inputs: tuple[sp.Expr, ...]
    indicators: tuple[tuple[str, sp.Expr], ...]
    watched: str | None
    uses: frozenset[str]
    skipped: tuple[tuple[str, str], ...] = ()
    window: tuple[sp.Expr, ...] = ()
    window_rows: int = 0
    window_reason: str | None = None


def _symbols(model: Model) -> dict[sp.Symbol, sp.Symbol]:
    """The model's states, inputs and parameters -> the C text of their values."""
    sub: dict[sp.Symbol, sp.Symbol] = {}
    sub.update({s: _c(f"x_hat[{j}]") for j, s in enumerate(model.x)})
    sub.update({s: _c(f"u[{j}]") for j, s in enumerate(model.u)})
    sub.update({p.symbol: _c(f"cfg->param[{j}]") for j, p in enumerate(model.parameters)})
    return sub


def _closed(model: Model, expr: sp.Expr, sub: dict[sp.Symbol, sp.Symbol], what: str) -> sp.Expr:
    """``expr`` with derived quantities expanded and every symbol replaced by its C text; a symbol that is
    neither a signal, a state, an input nor a parameter is refused (never taken as 0)."""
    e = sp.sympify(model.expand(expr))
    free = {s for s in e.free_symbols if s not in sub}
    if free:
        raise GeneratedCodeError(
            f"codegen: model {model.name!r}: {what} depends on {', '.join(sorted(map(str, free)))}, which is "
            "no state, input, parameter or filtered signal"
        )
    return e.xreplace(sub)


def _angle_speed(a: sp.Expr, b: sp.Expr, da: sp.Expr, db: sp.Expr) -> sp.Expr:
    """``d/dt atan2(b, a)``: the expression the Python monitor lambdifies (:mod:`driveobs.monitor`)."""
    from ..monitor import _angle_speed_expression

    syms, expr = _angle_speed_expression()
    return expr.xreplace(dict(zip(syms, (a, b, da, db), strict=True)))


def _filt(j: int) -> tuple[sp.Symbol, sp.Symbol]:
    return _c(f"st->z1[{j}]"), _c(f"st->z2[{j}]")


def _sm_plan(model: Model, derivatives: Derivatives, determinant: bool) -> _Plan:
    from ..monitor import _roles, _synchronous_parts

    ro = _roles(model)  # the states through the model's declared roles, never by their names
    sm = _synchronous_parts(model, determinant)
    try:
        vec = observability_vector(model)
    except AnalysisError:  # no usable flux linkages: the Python monitor watches sigma_window alone
        vec = None
    sub = _symbols(model)
    theta, omega = model.sym(ro.angle), model.sym(ro.speed)
    rotor = sm.rotor
    ya, yb = (_c(f"y[{_measured_index(model, ro, n, 'measured stator current')}]") for n in ro.stator)
    # the paper's Park rotation: [x_d, x_q] = R(theta)^T [x_a, x_b], R = cos I + sin J_2 (driveobs.frames)
    R = sp.cos(theta) * sp.eye(2) + sp.sin(theta) * J2
    i_dq = (R.T * sp.Matrix([ya, yb])).xreplace(sub)
    rot_y = [_c(f"y[{_measured_index(model, ro, n, 'measured rotor current')}]") for n in rotor]
    names = ("i_sd", "i_sq", *rotor)
    sig: dict[str, sp.Expr] = {}  # rotor-frame signal name -> its value
    if derivatives == "filter":
        filtered: tuple[str, ...] = (*names, "omega")
        inputs: tuple[sp.Expr, ...] = (i_dq[0], i_dq[1], *rot_y, sub[omega])
        for j, n in enumerate(names):
            sig[n], sig[derivative_name(n)] = _filt(j)
        w_sig: sp.Expr = _filt(len(filtered) - 1)[0]
    else:
        filtered, inputs = (), ()
        f = {n: _closed(model, e, sub, f"d{n}/dt") for n, e in zip(model.state_names, model.f)}
        d_ab = R.T * sp.Matrix([f[ro.stator[0]], f[ro.stator[1]]])
        w_sig = sub[omega]
        i_d, i_q = i_dq[0], i_dq[1]
        sig.update(i_sd=i_d, i_sq=i_q, di_sd=d_ab[0].xreplace(sub) + w_sig * i_q)
        sig["di_sq"] = d_ab[1].xreplace(sub) - w_sig * i_d
        for j, n in enumerate(rotor):
            sig[n], sig[derivative_name(n)] = rot_y[j], f[n]
    ind: list[tuple[str, sp.Expr]] = [(n, sig[n]) for n in (*names, *(derivative_name(n) for n in names))]
    if vec is None:
        return _Plan("synchronous", filtered, inputs, tuple(ind), None, _uses(ind, inputs))
    full = {**sub, **{vec.symbols[n]: e for n, e in sig.items()}}
    psi_d = _closed(model, vec.psi_Od, full, "psi_Od")
    psi_q = _closed(model, vec.psi_Oq, full, "psi_Oq")
    omega_O = _closed(model, vec.omega_O, full, "omega_O")
    ind += [("psi_Od", psi_d), ("psi_Oq", psi_q), ("theta_O", sp.atan2(psi_q, psi_d)), ("omega_O", omega_O)]
    ind.append(("omega_minus_omega_O", w_sig - omega_O))
    if determinant and sm.delta_expr is not None:  # the Python monitor's determinant (roles' column order)
        ind.append(("delta", _closed(model, sm.delta_expr, {**full, omega: w_sig}, "delta")))
    return _Plan("synchronous", filtered, inputs, tuple(ind), "omega_minus_omega_O", _uses(ind, inputs))


def _measured_index(model: Model, ro: _Roles, state: str, why: str) -> int:
    """The index of the output that measures the current ``state`` (found from the outputs' expressions)."""
    o = ro.output(state)
    if o is None:
        raise GeneratedCodeError(
            f"codegen: model {model.name!r}: the monitor needs the state {state!r} measured as an output ({why})"
        )
    return model.output_names.index(o)


def _im_plan(model: Model, derivatives: Derivatives, determinant: bool) -> _Plan:
    from ..monitor import _darctan_gain, _delta_y2, _roles

    try:
        cond = induction_conditions(model)
    except AnalysisError as exc:
        raise GeneratedCodeError(f"codegen: model {model.name!r}: {exc}") from None
    ro = _roles(model)  # the states through the declared roles, the stator voltages through the equations
    sub = _symbols(model)
    volt = [sub[model.sym(n)] for n in ro.voltages]
    ind: list[tuple[str, sp.Expr]] = []
    if derivatives == "filter":
        filtered: tuple[str, ...] = ("psi_ra", "psi_rb", "omega_e", "v_sa", "v_sb")  # the filter's channels (labels)
        inputs = tuple(sub[model.sym(n)] for n in (*ro.rotor_flux, ro.speed)) + tuple(volt)
        (pa, dpa), (pb, dpb), (w, dw), (va, dva), (vb, dvb) = (_filt(j) for j in range(5))
        # d/domega_e arctan(tau_r omega_e), as the Python monitor separates it: darctan = gain domega_e/dt
        g = _closed(model, _darctan_gain(model).expr, {**sub, model.sym(ro.speed): w}, "d/domega_e arctan")
        omega_s = _angle_speed(pa, pb, dpa, dpb)
        darctan = g * dw
        ind += [("omega_s_v", _angle_speed(va, vb, dva, dvb)), ("omega_s", omega_s), ("darctan", darctan)]
        ind.append(("condition", darctan + omega_s))
    else:
        filtered = ("v_sa", "v_sb")
        inputs = tuple(volt)
        (va, dva), (vb, dvb) = _filt(0), _filt(1)
        omega_s = _closed(model, cond.omega_s, sub, "omega_s")
        darctan = _closed(model, cond.darctan, sub, "darctan")
        ind += [("omega_s", omega_s), ("darctan", darctan), ("condition", darctan + omega_s)]
        ind.append(("omega_s_v", _angle_speed(va, vb, dva, dvb)))
    ind.append(("omega_r", _closed(model, cond.omega_r, sub, "omega_r")))
    ind.append(("T_m", _closed(model, cond.T_m, sub, "T_m")))
    skipped: tuple[tuple[str, str], ...] = ()
    if determinant:
        try:
            ind.append(("delta_y2", _closed(model, _delta_y2(model), sub, "delta_y2")))
        except AnalysisError as exc:  # e.g. five states: no square matrix (the Python monitor refuses it)
            skipped = (("delta_y2", str(exc)),)
    return _Plan("induction", filtered, inputs, tuple(ind), "condition", _uses(ind, inputs), skipped=skipped)


def _uses(ind: Iterable[tuple[str, sp.Expr]], inputs: Iterable[sp.Expr]) -> frozenset[str]:
    names = {str(s.name) for _, e in ind for s in sp.sympify(e).free_symbols}
    names |= {str(s.name) for e in inputs for s in sp.sympify(e).free_symbols}
    return frozenset(n.split("[")[0] for n in names)


def _plan(model: Model, derivatives: Derivatives, determinant: bool, windowed: bool) -> _Plan:
    try:
        ro = _monitored_roles(model)
    except MonitorError as exc:
        raise GeneratedCodeError(f"codegen: {exc}") from None
    if ro is None:  # no [flux] table: as the Python monitor, the windowed measure alone
        plan = _Plan("generic", (), (), (), None, frozenset())
    else:
        plan = (_sm_plan if ro.kind == "synchronous" else _im_plan)(model, derivatives, determinant)
    if windowed:
        plan = _with_window(model, plan)
    elif plan.watched is None:
        raise GeneratedCodeError(
            f"codegen: model {model.name!r} has no observability vector (no declared flux linkages): its monitor "
            "watches the windowed measure alone; generate it with the windowed measure"
        )
    names = [k for k, _ in plan.indicators]
    dup = sorted({n for n in names if names.count(n) > 1} | ({"indicator"} & set(names)))
    if dup:
        raise GeneratedCodeError(f"codegen: model {model.name!r}: indicator name {dup[0]!r} is used twice")
    return plan


def _with_window(model: Model, plan: _Plan) -> _Plan:
    """``plan`` with the windowed measure: the rows of the model's observability matrix ``d/dx [h, ...,
    L_f^K h]`` (:func:`driveobs.observability.matrix.observability_matrix`, the rows the Python monitor's
    numeric engine evaluates), or the reason why there is none (the Python monitor's reason)."""
    from ..monitor import _windowed
    from ..observability.lie import input_derivatives
    from ..observability.matrix import observability_matrix

    w = _windowed(model)
    if isinstance(w, str):
        if plan.watched is None:
            raise GeneratedCodeError(
                f"codegen: model {model.name!r}: no observability vector and no windowed measure: {w}"
            )
        return dataclasses.replace(plan, window_reason=w)
    O = observability_matrix(model, w.rows).matrix
    sub = _symbols(model)
    derivs = set(input_derivatives(model, w.order + 1).values())
    used = {s for e in O for s in e.free_symbols} & derivs
    if used:  # the Python monitor feeds them from its input filter; not generated (no library machine has them)
        raise GeneratedCodeError(
            f"codegen: model {model.name!r}: the windowed measure's matrix depends on input derivatives "
            f"({', '.join(sorted(map(str, used)))}), which the C monitor does not generate; use windowed=False"
        )
    entries = tuple(_closed(model, e, sub, "the observability matrix") for e in O)
    return dataclasses.replace(
        plan,
        uses=plan.uses | _uses((("", e) for e in entries), ()),
        window=entries,
        window_rows=O.rows,
    )
