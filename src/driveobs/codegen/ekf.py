"""C99 for the EKF step of any model (issue 11), printed from the plan the numba filter runs.

:func:`generate_ekf` prints :func:`driveobs.estimation.plan.ekf_plan` - the same ordered scalar assignments
and checks that :mod:`driveobs.estimation.ekf` prints as numba code - with
:class:`~driveobs.codegen.cprint.CPrinter`, so the step on the controller is, line for line, the validated
one: prediction (Euler or RK4 with its exact Jacobian), ``P = F P F^T + Q_d``, ``S = H P H^T + R`` and its
Cholesky factor, the gain by substitution, the Joseph update, the NIS, and the status codes of the Python
filter (``1`` state not finite, ``2`` ``P`` not positive definite, ``3`` ``S`` not positive definite).

The C API (``<p>`` the prefix, ``real`` the precision's type)::

    typedef struct <p>_ekf_config { real p[NP]; real Ts; real Q[N][N]; real R[NY][NY]; } <p>_ekf_config;
    typedef struct <p>_ekf_state { real x[N]; real P[N*N]; real innovation[NY]; real nis; long k; int status; }
        <p>_ekf_state;
    int <p>_ekf_init(const <p>_ekf_config *cfg, <p>_ekf_state *st, const real x0[N], const real P0[N*N]);
    int <p>_ekf_step(const <p>_ekf_config *cfg, <p>_ekf_state *st, const real u_prev[NU], const real y[NY]);

``Q`` is the per-sample ``Q_d`` (:attr:`driveobs.estimation.EKFConfig.Q_discrete`); of ``Q``, ``R`` and ``P0``
the upper triangle is read. The first step after ``init`` is the correction of the prior with ``y``
(``u_prev`` is not read), as step 0 of :func:`driveobs.estimation.run_ekf`; every later step predicts with
``u_prev`` (the input held since the previous sample) and corrects with ``y``. A failed step leaves ``x`` and
``P`` at the last good values, records the status and returns it; every later call returns it at once until
``init`` is called again (``st->k`` is then the failed step, as ``where`` of the Python filter).

Precision. In ``double`` the C step is the numba step to the bit on this machine (GCC 12, x86-64: same
expressions, same order, no FMA contraction under ``-std=c99``): over the whole section-5 recordings
(160 001 samples of ``im-zero-frequency``, both filters; 60 001 of ``wrsm-standstill-hf``) the largest
difference of ``x``, ``diag P`` and the NIS is 0. In ``float`` (against the double filter, errors of ``x``
relative to each state's largest magnitude, of ``diag P`` relative to its value):

======================================  ===========  ============  =====================  ==============
recording, filter                       x error      diag P error  diag P, last tenth     cond(P) at end
======================================  ===========  ============  =====================  ==============
IM zero frequency, speed measured       1.9e-5       3.2e-6        2.4e-6                 1.4e7
IM zero frequency, sensorless           1.5e-4       1.3e-3        1.2e-4                 3.0e8
WRSM standstill with HF injection       1.3e-5       6.1e-4        1.2e-4                 8.1e4
======================================  ===========  ============  =====================  ==============

Where float is not enough, measured: the IM filter *without* the speed measured on ``bench_ekf``'s
recording (2 V at 5 Hz from standstill, 1 A of current noise, 200 000 samples): float departs from double
by 0.9 of a state's scale and by a factor of 10 in ``diag P`` with no status raised (``P`` stays positive
definite). That filter is ill-conditioned there - even double-precision implementations that differ only
in rounding (numba and filterpy, ``bench_ekf``) drift apart to order one after some thousand steps - and
float's rounding, 1e9 times larger, shows it at once. ``benchmarks/bench_codegen.py`` reports these
figures (``float_vs_double``) in every run.

No drift of ``P`` over the section-5 runs (the error of its last tenth is below its maximum, which falls in
the transients). Conditioning: the sensorless IM's ``P`` reaches a condition number of 3e8 at
zero frequency (the flux states' variances, ~1e-4 Wb scale, against the currents' and the load torque's),
beyond the ``1/eps = 1.7e7`` of float: its smallest eigen-directions are then rounding noise and the float
estimate of ``T_r`` is the least accurate state (1.5e-4 of its scale, ten times the others). The
generated code guards what it can detect: ``P`` is updated in Joseph form and kept exactly symmetric (only the
upper triangle is computed), and every step checks the LDL^T pivots of ``P`` and returns
``P_NOT_PD`` when float can no longer represent a positive definite ``P`` instead of running on with a
broken covariance; a ``P`` that is positive definite but wrong (the bench case above) passes. It does not
scale the states nor use a square-root/UD form (not done); for a float target, a model in scaled units
(e.g. the library's ``im_scaled``) brings the states' variances to one order (a suggestion: not measured
here).

The step recomputes the few values that depend only on ``cfg`` (parameters, ``Ts``, ``Q_d``, ``R``) each time
(counted in :attr:`CComponent.ops`): the config may change between steps and the state never holds stale
constants. No dynamic memory, no recursion, no global state, only ``math.h``; helpers are ``static inline``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

import sympy as sp

from ..errors import GeneratedCodeError
from ..estimation.plan import STATUS_CODES, Assign, Check, EKFPlan, Op, ekf_plan
from ..model import Model
from ..version import __version__
from .component import CComponent, OpCount, count_ops
from .cprint import PRECISIONS, CPrinter, Precision, c_local_names, check_prefix, checked_name

#: the generator's own identifiers in the step (a model symbol with one of these names is renamed)
FIXED_NAMES = frozenset({"cfg", "st", "u_prev", "y", "x0", "P0", "i", "j", "status"})
#: status of init for an unusable config or prior (not a status of a step)
BAD_INPUT = 4


def _live(plan: EKFPlan) -> set[sp.Symbol]:
    """Symbols whose values the step needs (dead assignments of the plan are not printed in C)."""
    live: set[sp.Symbol] = {*plan.states, *plan.P.values(), plan.nis, *plan.xp, *plan.Pp.values()}
    for value in plan.innovation:
        live |= value.free_symbols
    ops: list[Op] = [*plan.pre, *plan.predict, plan.predicted_finite, *plan.correct]
    for op in reversed(ops):
        if isinstance(op, Check):
            for v in op.values:
                live |= v.free_symbols
        elif op.target in live:
            live |= op.expr.free_symbols
    return live


class _StepPrinter:
    """C lines of a plan's operations: ``const`` declarations of temporaries, assignments of the outer ones."""

    def __init__(self, pr: CPrinter, prefix: str, outer: set[sp.Symbol], live: set[sp.Symbol]) -> None:
        self.pr = pr
        self.prefix = prefix
        self.outer = outer
        self.live = live
        self.ops = OpCount()

    def lines(self, ops: Iterable[Op], indent: str) -> list[str]:
        out: list[str] = []
        for op in ops:
            if isinstance(op, Assign):
                if op.target not in self.live:
                    continue
                self.ops += count_ops(op.expr)
                lhs = self.pr.symbol(op.target)
                decl = "" if op.target in self.outer else f"const {self.pr.ctype} "
                out.append(f"{indent}{decl}{lhs} = {self.pr.expr(op.expr)};")
                continue
            values = [self.pr.expr(v) for v in op.values]
            if op.kind == "positive":
                (d,) = values
                cond = f"{d} > {self._zero()} && {d} < {self._infinity()}"
                self.ops += OpCount(comparisons=2)
            else:
                cond = " && ".join(f"isfinite({v})" for v in values)
                self.ops += OpCount(comparisons=len(values))
            out.append(f"{indent}if (!({cond})) return {self.prefix}_ekf_fail(st, {self.prefix}_EKF_{op.status});")
        return out

    def _zero(self) -> str:
        return "0.0f" if self.pr.precision == "float" else "0.0"

    def _infinity(self) -> str:
        """``+inf`` of the precision's type (IEEE 754, C99 Annex F), so that no operand is promoted."""
        return "HUGE_VALF" if self.pr.precision == "float" else "HUGE_VAL"


def _names(plan: EKFPlan, prefix: str) -> dict[str, str]:
    m = plan.model
    where = f"model {m.name!r}"[:90]
    for name in m.output_names:
        checked_name(name, f"{where}: output")
    return c_local_names(
        [*m.state_names, *m.input_names, *m.parameter_names],
        where,
        taken=FIXED_NAMES,
        exported=(f"{prefix}_ekf_", f"{prefix}_EKF_"),
    )


def _header(plan: EKFPlan, prefix: str, real: str, model_name: str) -> str:
    m = plan.model
    n, ny, nu, npar = plan.n, plan.ny, len(plan.inputs), len(plan.params)
    p = prefix
    guard = f"DRIVEOBS_{p}_EKF_H"
    lines = [
        f"/* {p}_ekf.h: the EKF of the paper's figure ekf for the model {model_name}, generated by driveobs",
        f" * {__version__} from the model's expressions ({plan.method} prediction, {real} precision). Do not edit:",
        " * generate again from the model. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        f"#define {p}_EKF_N {n} /* states */",
        f"#define {p}_EKF_NY {ny} /* measured outputs */",
        f"#define {p}_EKF_NU {nu} /* inputs */",
        f"#define {p}_EKF_NP {npar} /* parameters */",
    ]
    lines += [f"#define {p}_EKF_{name} {code}" for name, code in STATUS_CODES.items()]
    lines += [f"#define {p}_EKF_BAD_INPUT {BAD_INPUT} /* init: Ts not > 0, or x0, P0 not finite */", ""]
    for tag, group in (("X", m.state_names), ("U", m.input_names), ("PARAM", m.parameter_names), ("Y", m.output_names)):
        lines += [f"#define {p}_EKF_{tag}_{name} {i}" for i, name in enumerate(group)]
    lines += [
        "",
        f"typedef {real} {p}_ekf_real;",
        "",
        "/* Caller-owned, read-only for the filter: one build serves many drives. */",
        f"typedef struct {p}_ekf_config {{",
        f"    {real} p[{max(npar, 1)}]; /* parameters, SI, index {p}_EKF_PARAM_<name> */",
        f"    {real} Ts; /* sample time, s */",
        f"    {real} Q[{n}][{n}]; /* per-sample process noise covariance Q_d (upper triangle read) */",
        f"    {real} R[{ny}][{ny}]; /* measurement noise covariance (upper triangle read) */",
        f"}} {p}_ekf_config;",
        "",
        "/* Caller-owned filter state, written by init and step only. */",
        f"typedef struct {p}_ekf_state {{",
        f"    {real} x[{n}]; /* x_k|k, index {p}_EKF_X_<name> */",
        f"    {real} P[{n * n}]; /* P_k|k row-major (P[i * {n} + j]), exactly symmetric */",
        f"    {real} innovation[{ny}]; /* y_k - h(x_k|k-1) */",
        f"    {real} nis; /* normalised innovation squared */",
        "    long k; /* steps done (after a failure: the failed step) */",
        f"    int status; /* {p}_EKF_OK or the failure of step k */",
        f"}} {p}_ekf_state;",
        "",
        f"int {p}_ekf_init(const {p}_ekf_config *cfg, {p}_ekf_state *st, const {real} x0[], const {real} P0[]);",
        f"int {p}_ekf_step(const {p}_ekf_config *cfg, {p}_ekf_state *st, const {real} u_prev[], const {real} y[]);",
        f"const {real} *{p}_ekf_x(const {p}_ekf_state *st);",
        f"const {real} *{p}_ekf_P(const {p}_ekf_state *st);",
        f"const {real} *{p}_ekf_innovation(const {p}_ekf_state *st);",
        f"{real} {p}_ekf_nis(const {p}_ekf_state *st);",
        f"int {p}_ekf_status(const {p}_ekf_state *st);",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        f"#endif /* {guard} */",
        "",
    ]
    return "\n".join(lines)


def _step_inputs(plan: EKFPlan, pr: CPrinter, used: set[sp.Symbol]) -> list[str]:
    """Declarations of the config's values the step reads (an unused one would be an unused variable)."""
    real = pr.ctype
    lines = [f"    const {real} {pr.symbol(s)} = cfg->p[{i}];" for i, s in enumerate(plan.params) if s in used]
    if plan.dt in used:
        lines.append(f"    const {real} {pr.symbol(plan.dt)} = cfg->Ts;")
    lines += [f"    const {real} {pr.symbol(s)} = cfg->Q[{i}][{j}];" for (i, j), s in plan.Q.items() if s in used]
    lines += [f"    const {real} {pr.symbol(s)} = cfg->R[{i}][{j}];" for (i, j), s in plan.R.items() if s in used]
    return lines


def _step(plan: EKFPlan, pr: CPrinter, prefix: str) -> tuple[list[str], OpCount]:
    """The lines of ``<p>_ekf_step`` and its worst-case operation count."""
    p, real = prefix, pr.ctype
    live = _live(plan)
    used = live  # the config's values, inputs and outputs the printed operations read are live
    outer = {*plan.states, *plan.P.values(), *plan.xp, *plan.Pp.values(), plan.nis}
    sp_ = _StepPrinter(pr, p, outer, live)
    lines = [
        f"int {p}_ekf_step(const {p}_ekf_config *cfg, {p}_ekf_state *st, const {real} u_prev[], const {real} y[])",
        "{",
    ]
    lines += _step_inputs(plan, pr, used)
    lines += sp_.lines(plan.pre, "    ")
    lines += [f"    {real} {pr.symbol(s)} = st->x[{i}];" for i, s in enumerate(plan.states)]
    lines += [f"    {real} {pr.symbol(s)} = st->P[{i * plan.n + j}];" for (i, j), s in plan.P.items()]
    lines += [f"    {real} {pr.symbol(s)};" for s in [*plan.xp, *plan.Pp.values(), plan.nis]]
    if not plan.inputs or not any(s in used for s in plan.inputs):
        lines.append("    (void)u_prev;")
    lines += [f"    if (st->status != {p}_EKF_OK) return st->status;", "    if (st->k == 0) {"]
    lines += [f"        {pr.symbol(xp)} = {pr.symbol(x)};" for xp, x in zip(plan.xp, plan.states, strict=True)]
    lines += [f"        {pr.symbol(plan.Pp[ij])} = {pr.symbol(plan.P[ij])};" for ij in plan.P]
    lines += ["    } else {"]
    lines += [f"        const {real} {pr.symbol(s)} = u_prev[{i}];" for i, s in enumerate(plan.inputs) if s in used]
    lines += sp_.lines(plan.predict, "        ")
    lines += ["    }"]
    lines += sp_.lines([plan.predicted_finite], "    ")
    lines += [f"    const {real} {pr.symbol(s)} = y[{r}];" for r, s in enumerate(plan.y) if s in used]
    lines += sp_.lines(plan.correct, "    ")
    lines += [f"    st->x[{i}] = {pr.symbol(s)};" for i, s in enumerate(plan.states)]
    for (i, j), s in plan.P.items():
        target = f"st->P[{i * plan.n + j}]" if i == j else f"st->P[{i * plan.n + j}] = st->P[{j * plan.n + i}]"
        lines.append(f"    {target} = {pr.symbol(s)};")
    lines += [f"    st->innovation[{r}] = {pr.expr(v)};" for r, v in enumerate(plan.innovation)]
    lines += [f"    st->nis = {pr.symbol(plan.nis)};", "    st->k += 1;", f"    return {p}_EKF_OK;", "}"]
    return lines, sp_.ops


def _init_and_accessors(plan: EKFPlan, prefix: str, real: str) -> list[str]:
    p, n, ny = prefix, plan.n, plan.ny
    zero = "0.0f" if real == "float" else "0.0"
    return [
        f"int {p}_ekf_init(const {p}_ekf_config *cfg, {p}_ekf_state *st, const {real} x0[], const {real} P0[])",
        "{",
        "    int i, j;",
        f"    if (!(cfg->Ts > {zero} && isfinite(cfg->Ts))) return {p}_ekf_fail(st, {p}_EKF_BAD_INPUT);",
        f"    for (i = 0; i < {n}; ++i) {{",
        f"        if (!isfinite(x0[i])) return {p}_ekf_fail(st, {p}_EKF_BAD_INPUT);",
        "        st->x[i] = x0[i];",
        f"        for (j = i; j < {n}; ++j) {{",
        f"            if (!isfinite(P0[i * {n} + j])) return {p}_ekf_fail(st, {p}_EKF_BAD_INPUT);",
        f"            st->P[i * {n} + j] = st->P[j * {n} + i] = P0[i * {n} + j];",
        "        }",
        "    }",
        f"    for (i = 0; i < {ny}; ++i) st->innovation[i] = {zero};",
        f"    st->nis = {zero};",
        "    st->k = 0;",
        f"    st->status = {p}_EKF_OK;",
        f"    return {p}_EKF_OK;",
        "}",
        "",
        f"const {real} *{p}_ekf_x(const {p}_ekf_state *st) {{ return st->x; }}",
        f"const {real} *{p}_ekf_P(const {p}_ekf_state *st) {{ return st->P; }}",
        f"const {real} *{p}_ekf_innovation(const {p}_ekf_state *st) {{ return st->innovation; }}",
        f"{real} {p}_ekf_nis(const {p}_ekf_state *st) {{ return st->nis; }}",
        f"int {p}_ekf_status(const {p}_ekf_state *st) {{ return st->status; }}",
    ]


def _struct_bytes(plan: EKFPlan, real_size: int) -> tuple[int, int]:
    """``sizeof`` the state and config structs on an LP64 host (``long`` 8 bytes, ``int`` 4)."""
    n, ny = plan.n, plan.ny
    config = (max(len(plan.params), 1) + 1 + n * n + ny * ny) * real_size
    offset = (n + n * n + ny + 1) * real_size
    offset = -(-offset // 8) * 8 + 8 + 4  # long k (aligned to 8), int status
    state = -(-offset // 8) * 8
    return state, config


def generate_ekf(
    model: Model,
    *,
    prefix: str,
    precision: Precision = "double",
    method: Literal["euler", "rk4"] = "euler",
) -> CComponent:
    """The C99 EKF of ``model``: header, source, worst-case operations per step and struct sizes.

    Parameters
    ----------
    model
        The filter's model (library machine or a user's model file); its names are checked and never
        become anything but identifiers.
    prefix
        Starts every exported name (``<prefix>_ekf_step``); checked by
        :func:`~driveobs.codegen.cprint.check_prefix`.
    precision
        ``"double"`` or ``"float"``.
    method
        The prediction's discretisation, as :attr:`driveobs.estimation.EKFConfig.method`.

    Returns
    -------
    CComponent

    Raises
    ------
    GeneratedCodeError
        For a bad prefix, precision or method, or a model name that is not an identifier.
    """
    p = check_prefix(prefix)
    if precision not in PRECISIONS:
        raise GeneratedCodeError(f"precision must be 'double' or 'float', got {precision!r}")
    if method not in ("euler", "rk4"):
        raise GeneratedCodeError(f"method must be 'euler' or 'rk4', got {method!r}")
    model_name = checked_name(model.name, "model name") if model.name else "(unnamed)"
    plan = ekf_plan(model, method)
    names = _names(plan, p)
    m = plan.model
    pr = CPrinter({m.sym(name): ident for name, ident in names.items()}, precision)
    real = precision
    step, ops = _step(plan, pr, p)
    source = [
        f"/* {p}_ekf.c: generated by driveobs {__version__} for the model {model_name}; see {p}_ekf.h. */",
        f'#include "{p}_ekf.h"',
        "",
        "#include <math.h>",
        "",
        f"static inline int {p}_ekf_fail({p}_ekf_state *st, int status)",
        "{",
        "    st->status = status;",
        "    return status;",
        "}",
        "",
        *_init_and_accessors(plan, p, real),
        "",
        *step,
        "",
    ]
    state_bytes, config_bytes = _struct_bytes(plan, 8 if precision == "double" else 4)
    functions = tuple(f"{p}_ekf_{f}" for f in ("init", "step", "x", "P", "innovation", "nis", "status"))
    return CComponent(
        name="ekf",
        prefix=p,
        precision=precision,
        header=_header(plan, p, real, model_name),
        source="\n".join(source),
        ops=ops,
        state_bytes=state_bytes,
        config_bytes=config_bytes,
        functions=functions,
        header_name=f"{p}_ekf.h",
        source_name=f"{p}_ekf.c",
    )


__all__ = ["BAD_INPUT", "FIXED_NAMES", "generate_ekf"]
