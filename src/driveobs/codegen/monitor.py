"""Generated C99 for the observability monitor (:mod:`driveobs.monitor`), from the model's own expressions.

:func:`generate_monitor` turns the symbolic indicators that :class:`~driveobs.monitor.ObservabilityMonitor`
evaluates into straight-line C: the rotor-frame currents (Park rotation with the estimated angle), the
observability vector ``Psi_O`` and ``omega_O`` (section 3.4, :func:`~driveobs.observability.conditions.
observability_vector`), the rotor-frame determinant ``Delta``, the induction machine's ``omega_s``,
``d/dt arctan(tau_r omega_e)``, the condition of eq. ``cond_obsv_im`` and ``Delta_y2`` (section 4.4,
:func:`~driveobs.observability.conditions.induction_conditions`). The expressions are the ones the Python
monitor lambdifies (derived quantities expanded, common subexpressions shared by sympy's ``cse``); no
formula is typed per machine. Fixed generic parts: the derivative filter's recursion and its exact
first-order-hold discretisation (:class:`~driveobs.monitor.DerivativeFilter`, computed in
``<p>_monitor_config_prepare`` by a scaled 4x4 matrix exponential), the RMS level and the hysteresis flag
(``_flag_step`` of :mod:`driveobs.monitor`). The symbolic update is built by
:mod:`driveobs.codegen.monitor_plan`, the fixed C is in :mod:`driveobs.codegen.monitor_c`, this module lays out
the structs and writes the component; :mod:`driveobs.codegen.monitor_binding` drives a compiled one from
Python (tests, benchmarks).

C API (``<p>`` is the prefix; ``real`` is ``double`` or ``float``)::

    int  <p>_monitor_config_prepare(<p>_monitor_config *cfg);   /* after setting the settings below */
    void <p>_monitor_init(const <p>_monitor_config *cfg, <p>_monitor_state *st);
    int  <p>_monitor_update(const <p>_monitor_config *cfg, <p>_monitor_state *st,
                            const real x_hat[], const real y[], const real u[]);   /* 0, 1 or 2 */
    real <p>_monitor_indicator(const <p>_monitor_state *st, int which);  /* which: <p>_monitor_ind_<name> */
    real <p>_monitor_get_<name>(const <p>_monitor_state *st);            /* one per indicator */
    int  <p>_monitor_flag(const <p>_monitor_state *st);

``x_hat`` is the observer's estimate (the model's states in order), ``y`` the measured outputs, ``u`` the
inputs. The flag is 0 (lowered), 1 ("observability not guaranteed" raised) or 2 (undefined: every indicator
it watches is undefined, Python's NaN; the hysteresis keeps its state across). Undefined indicators are NaN
(IEEE: ``0/0``), never 0. The config struct (parameters, Ts, the filter bandwidth ``omega_c`` and damping
``zeta``, ``threshold``, ``release``, ``tau``; with the windowed measure the states' ``nominal`` values,
``window_threshold``, ``window_release`` and ``window_samples``) is the caller's and const during updates;
its derived fields (filter coefficients, RMS pole) are filled by ``<p>_monitor_config_prepare``, which
returns a negative code for an invalid setting (the checks of :class:`~driveobs.monitor.MonitorConfig`).
``<p>_monitor_default_params`` (and ``_default_nominal``, and with a configuration ``_default_config``)
fill it with the generation's values. The state struct is the caller's too: no dynamic memory, no global
mutable state, no recursion, only ``math.h``; its size is dominated by the window's ring of Gram matrices
(``window_max * n (n + 1) / 2`` reals: 24 kB for the WRSM's 200-sample window in double).

Indicators: all of the Python monitor's, with the windowed measure when the Python monitor has it for the
model: the rows ``d/dx [h, ..., L_f^K h]`` of :func:`~driveobs.observability.matrix.observability_matrix` (the
ones its numeric engine evaluates; a matrix that depends on the inputs' derivatives, which the Python monitor
takes from its input filter, is refused), columns times the nominal values, rows of unit norm, ``sigma_min =
sqrt(lambda_min(A^T A))`` and ``sigma_window`` from the mean over the last ``window_samples`` samples (a
running sum re-summed from the ring once per window; ``lambda_min`` by cyclic Jacobi rotations, at most
:data:`JACOBI_SWEEPS` sweeps). A model without declared flux linkages (no observability vector) gets the
windowed measure alone, as in Python. Generated with ``windowed=False`` it is the Python monitor with
``MonitorConfig(windowed=False)``; :func:`monitor_config_values` refuses a configuration that does not match
the generated code, so the flag cannot silently differ. One difference: where the Python monitor refuses a
non-finite state or input (an exception), the C monitor's windowed measure is NaN until that sample has left
the window.

Operation count: worst case, every line and every Jacobi sweep (:data:`JACOBI_SWEEPS` per eigenvalue, two
eigenvalues per sample); the Jacobi iteration usually stops after a few sweeps, so the typical count is a
fraction of the printed one (on the WRSM standstill recording: 3.9 sweeps on average, 5 at most, of 16). The
WRSM monitor: 154 flops and 3 sin/cos/atan2 per sample without the windowed measure (about 45 ns on the
development host), 24,669 flops worst case with it (about 2.8 us there; on a microcontroller the windowed
measure belongs in a slower task than the current loop, or is left out).

Precision (measured against the Python monitor on the section-5 recordings, the whole WRSM standstill
scenario, 60001 samples, and the whole IM zero-frequency scenario, 160001 samples; error relative to
``|python| + S``, ``S`` the channel's scale, the windowed measure on its square: see
``tests/test_codegen_monitor.py``):

* double: at most ``1.2e-14`` (WRSM) and ``2.2e-13`` (IM: ``omega_s``, ``omega_s_v``, the condition, which
  divide by the small rotor flux and voltage; ``sigma_window`` ``3e-13``) on every sample, no drift between
  the first and the last tenth of the runs; the flag is identical on every sample.
* float: values (currents, ``Psi_O``, ``omega_r``, ``T_m``, ``sigma_min``) within ``2e-5``, the filtered
  derivatives and what is built on them within ``2.4e-5`` (WRSM ``omega_O``) and ``5.3e-5`` (IM
  ``omega_s``); the flag is identical on both runs; no drift (the filter is stable, the window's sum is
  re-summed once per window).
* where float is not enough: (1) the IM's ``delta_y2`` (about ``6e23`` in SI units) has intermediate
  products beyond float's ``3.4e38``: it overflows (``inf``/NaN); use double for it or generate without the
  determinant. (2) An unwrapped angle: the Park rotation's error grows as ``eps |theta|`` (the WRSM's
  ``i_sd`` error reaches ``1.6e-5`` after the speed ramp); keep ``theta`` within ``[-pi, pi)`` in a float
  build. (3) ``sigma_window`` near zero: its square is known to about ``1e-6`` in float, so ``sigma_window``
  itself to about ``1e-3`` there, a tenth of the default ``window_threshold`` (``0.01``): near that threshold
  the float flag can switch a few samples apart from double's. The conditions themselves have an absolute
  error of about ``5e-5`` of their range (``7e-3`` rad/s on the IM recording), far below the ``2 pi`` rad/s
  threshold. The config's derived fields are computed in double by ``<p>_monitor_config_prepare`` and then
  rounded once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import sympy as sp

from ..errors import DriveObsError, GeneratedCodeError
from ..model import Model
from ..monitor import MonitorConfig
from ..names import check_identifier
from .component import CComponent, OpCount
from .cprint import Precision, check_prefix, literal
from .monitor_c import (
    _PREPARE,
    _WINDOW_CHECKS,
    _WINDOW_INIT,
    JACOBI_SWEEPS,
    _filter_ops,
    _rms_ops,
    _window_functions,
    _window_ops,
)
from .monitor_plan import Derivatives, _Constants, _Plan, _plan, _statements

__all__ = [
    "JACOBI_SWEEPS",
    "WINDOW_MAX",
    "Field",
    "MonitorCode",
    "MonitorLayout",
    "Precision",
    "check_prefix",
    "config_fields",
    "generate_monitor",
    "model_name",
    "monitor_config_values",
    "state_fields",
]


# ---------------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class MonitorLayout:
    """What a generated monitor reads and holds, in the order of its arrays.

    Attributes
    ----------
    states, outputs, inputs, parameters
        The model's names: ``x_hat[]``, ``y[]``, ``u[]`` and ``cfg->param[]`` in this order.
    indicators
        The indicator names, in the order of ``st->ind[]`` (``<p>_monitor_ind_<name>``); ``indicator`` is the
        RMS level of :attr:`watched`.
    filtered
        The signals that pass through the derivative filter (``st->z1[]``, ``st->z2[]``).
    watched
        The instantaneous indicator the flag watches (``omega_minus_omega_O`` or ``condition``), ``None`` for a
        synchronous machine without an observability vector (the flag then watches ``sigma_window`` alone).
    window_rows
        Rows of the windowed measure's observability matrix (0: no windowed measure).
    window_max
        The longest window the state struct holds, samples (``cfg->window_samples`` may be up to it).
    window_reason
        Why there is no windowed measure (``None`` when there is one).
    n_constants
        Parameter-only subexpressions computed once per config (``cfg->k[]``).
    skipped
        ``(indicator, reason)`` of the indicators the model does not have (``delta_y2`` of a five-state IM).
    """

    prefix: str
    precision: Precision
    kind: str
    derivatives: Derivatives
    states: tuple[str, ...]
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    parameters: tuple[str, ...]
    indicators: tuple[str, ...]
    filtered: tuple[str, ...]
    watched: str | None
    window_rows: int = 0
    window_max: int = 0
    window_reason: str | None = None
    n_constants: int = 0
    skipped: tuple[tuple[str, str], ...] = ()

    @property
    def windowed(self) -> bool:
        return self.window_rows > 0

    @property
    def n_gram(self) -> int:
        """Entries of the packed upper triangle of an ``n x n`` Gram matrix."""
        n = len(self.states)
        return n * (n + 1) // 2

    @property
    def real_bytes(self) -> int:
        return 8 if self.precision == "double" else 4

    @property
    def state_bytes(self) -> int:
        """``sizeof(<p>_monitor_state)`` on a target with 32-bit ``int`` and natural alignment."""
        return _struct_bytes(state_fields(self), self.real_bytes)

    @property
    def config_bytes(self) -> int:
        """``sizeof(<p>_monitor_config)``."""
        return _struct_bytes(config_fields(self), self.real_bytes)


@dataclass(frozen=True)
class Field:
    """One member of a generated struct: ``name``, element count (1: a scalar), ``"real"`` or ``"int"``."""

    name: str
    count: int
    kind: str
    comment: str


def config_fields(lay: MonitorLayout) -> tuple[Field, ...]:
    """The members of ``<p>_monitor_config`` in order."""
    p = lay.prefix
    out = [
        Field(
            "param", max(len(lay.parameters), 1), "real", f"the model's parameters, SI, order of {p}_monitor_param_*"
        ),
        Field("Ts", 1, "real", "sample time, s"),
        Field("omega_c", 1, "real", "derivative filter bandwidth, rad/s (below pi/Ts)"),
        Field("zeta", 1, "real", "derivative filter damping"),
        Field("threshold", 1, "real", "the flag is raised when the RMS level falls below it, rad/s"),
        Field("release", 1, "real", "... and lowered when it exceeds it (>= threshold), rad/s"),
        Field("tau", 1, "real", "time constant of the RMS level, s"),
    ]
    if lay.windowed:
        out += [
            Field("nominal", len(lay.states), "real", "the states' nominal values (windowed measure's column scale)"),
            Field("window_threshold", 1, "real", "sigma_window below it: the window does not see the state"),
            Field("window_release", 1, "real", "sigma_window above it: it sees the state (>= window_threshold)"),
        ]
    out += [
        Field("phi", 4, "real", f"derived by {p}_monitor_config_prepare: filter transition, row major"),
        Field("gamma0", 2, "real", "derived: weight of the previous sample (first-order hold)"),
        Field("gamma1", 2, "real", "derived: weight of the present sample"),
        Field("rms_pole", 1, "real", "derived: exp(-Ts/tau)"),
        Field("k", max(lay.n_constants, 1), "real", "derived: the parameters' subexpressions the update uses"),
    ]
    if lay.windowed:
        out.append(Field("window_samples", 1, "int", f"samples of the window, 2 .. {lay.window_max}"))
    return tuple(out)


def state_fields(lay: MonitorLayout) -> tuple[Field, ...]:
    """The members of ``<p>_monitor_state`` in order."""
    nf = max(len(lay.filtered), 1)
    out = [
        Field("z1", nf, "real", f"filtered values: {', '.join(lay.filtered) or '(none)'}"),
        Field("z2", nf, "real", "their filtered derivatives"),
        Field("prev", nf, "real", "the previous sample's filter inputs"),
        Field("m", 1, "real", f"mean square of {lay.watched or 'the watched indicator'} (NaN before it is defined)"),
        Field("ind", len(lay.indicators), "real", f"the indicators, order of {lay.prefix}_monitor_ind_*"),
    ]
    if lay.windowed:
        out += [
            Field("ring", lay.window_max * lay.n_gram, "real", "the window's Gram matrices (packed upper triangles)"),
            Field("gsum", lay.n_gram, "real", "their sum over the window (finite ones)"),
        ]
    out += [
        Field("started", 1, "int", "0 before the first sample"),
        Field("raised", 1, "int", "-1 before the first defined sample, then 0 or 1"),
        Field("flag", 1, "int", "the last flag returned"),
    ]
    if lay.windowed:
        out += [
            Field("ring_bad", lay.window_max, "int", "1 where the ring holds a non-finite matrix"),
            Field("head", 1, "int", "next slot of the ring"),
            Field("count", 1, "int", "matrices in the window"),
            Field("n_bad", 1, "int", "non-finite matrices in the window"),
        ]
    return tuple(out)


def _struct_bytes(fields: Sequence[Field], real_bytes: int) -> int:
    """``sizeof`` of a struct of these members (32-bit ``int``, natural alignment; reals come first)."""
    n = 0
    for f in fields:
        size = real_bytes if f.kind == "real" else 4
        n = _aligned(n, size) + f.count * size
    return _aligned(n, max(real_bytes, 4))


def _struct(name: str, fields: Sequence[Field], real: str) -> list[str]:
    lines = ["typedef struct {"]
    for f in fields:
        ctype = real if f.kind == "real" else "int"
        dim = f"[{f.count}]" if f.count > 1 or f.name in _ARRAYS else ""
        lines.append(f"    {ctype} {f.name}{dim}; /* {f.comment} */")
    return [*lines, f"}} {name};", ""]


#: the struct members that are arrays even with one element
_ARRAYS = ("param", "ind", "z1", "z2", "prev", "nominal", "k")


def _aligned(n: int, a: int) -> int:
    return -(-n // a) * a


# ---------------------------------------------------------------------------------------------- emission
@dataclass(frozen=True)
class MonitorCode:
    """A generated C monitor: the component (``<p>_monitor.h``, ``<p>_monitor.c``, operation count, memory)
    and its layout (what the arrays hold, for a caller that fills them)."""

    component: CComponent
    layout: MonitorLayout


def generate_monitor(
    model: Model,
    *,
    prefix: str,
    precision: Precision = "double",
    derivatives: Derivatives = "filter",
    determinant: bool = True,
    config: MonitorConfig | None = None,
    windowed: bool = True,
    window_max: int | None = None,
) -> MonitorCode:
    """C99 for the observability monitor of ``model`` (see the module docstring for the API).

    Parameters
    ----------
    model
        The observer's model: a synchronous machine with declared flux linkages or an induction machine
        (:func:`driveobs.monitor.machine_kind`).
    prefix
        Prefix of every exported name (:func:`check_prefix`).
    precision
        ``"double"`` or ``"float"`` (the type of every real of the API and of the update).
    derivatives
        ``"filter"`` (the causal derivative filter, the online default) or ``"model"`` (the model's
        ``f(x_hat, u)``), as :class:`~driveobs.monitor.MonitorConfig`'s ``derivatives``.
    determinant
        Also the determinant ``delta`` / ``delta_y2``.
    config
        Settings for ``<p>_monitor_default_config(cfg)`` (the model's parameter values and these settings,
        then ``<p>_monitor_config_prepare``); without it only ``<p>_monitor_default_params(param)`` (the
        model's parameter values) is generated.
    windowed
        Also the windowed measure ``sigma_min``, ``sigma_window`` (when the Python monitor has it for this
        model; the layout's ``window_reason`` says why not otherwise), as ``MonitorConfig.windowed``.
    window_max
        The longest window the state struct holds, samples (default: ``config.window_samples``, else
        :data:`WINDOW_MAX`); it sets the state's size (``window_max * n (n + 1) / 2`` reals).

    Raises
    ------
    GeneratedCodeError
        For a bad prefix or precision, or a model the C monitor cannot serve (the message says why).
    """
    p = check_prefix(prefix)
    model_name(model)
    if precision not in ("double", "float"):
        raise GeneratedCodeError(f"codegen: precision must be 'double' or 'float', got {precision!r}")
    if derivatives not in ("filter", "model"):
        raise GeneratedCodeError(f"codegen: derivatives must be 'filter' or 'model', got {derivatives!r}")
    plan = _plan(model, derivatives, determinant, windowed)
    consts = _Constants()
    plan = dataclasses.replace(
        plan,
        filter_inputs=tuple(consts.hoist(e) for e in plan.filter_inputs),
        indicators=tuple((k, consts.hoist(e)) for k, e in plan.indicators),
        window=tuple(consts.hoist(e) for e in plan.window),
    )
    wmax = 0
    if plan.window_rows:
        wmax = window_max if window_max is not None else (config.window_samples if config else WINDOW_MAX)
        if isinstance(wmax, bool) or not isinstance(wmax, int) or not 2 <= wmax <= 1 << 16:
            raise GeneratedCodeError(f"codegen: window_max must be an integer from 2 to 65536, got {wmax!r}")
    win_names = ("sigma_min", "sigma_window") if plan.window_rows else ()
    layout = MonitorLayout(
        p,
        precision,
        plan.kind,
        derivatives,
        model.state_names,
        model.output_names,
        model.input_names,
        model.parameter_names,
        (*(k for k, _ in plan.indicators), *win_names, "indicator"),
        plan.filtered,
        plan.watched,
        plan.window_rows,
        wmax,
        plan.window_reason,
        len(consts.exprs),
        plan.skipped,
    )
    return MonitorCode(_component(layout, plan, consts.exprs, model, config), layout)


def _component(
    layout: MonitorLayout, plan: _Plan, constants: Sequence[sp.Expr], model: Model, config: MonitorConfig | None
) -> CComponent:
    """The generated header and source of ``layout``'s monitor, with its operation count and sizes."""
    p = layout.prefix
    source, ops = _source(layout, plan, constants)
    dh, ds = _defaults(layout, model, config)
    source += ds
    functions = (
        f"{p}_monitor_config_prepare",
        f"{p}_monitor_init",
        f"{p}_monitor_update",
        f"{p}_monitor_indicator",
        f"{p}_monitor_flag",
        f"{p}_monitor_state_bytes",
        f"{p}_monitor_config_bytes",
        *(f"{p}_monitor_get_{n}" for n in layout.indicators),
        f"{p}_monitor_default_params",
        *([f"{p}_monitor_default_nominal"] if layout.windowed else []),
        *([f"{p}_monitor_default_config"] if config is not None else []),
    )
    header = _header(layout, model) + dh
    guard = f"DRIVEOBS_{p}_monitor_h"
    return CComponent(
        name="monitor",
        prefix=p,
        precision=layout.precision,
        header=f"#ifndef {guard}\n#define {guard}\n\n{header}\n#endif /* {guard} */\n",
        source=f'#include <math.h>\n#include "{p}_monitor.h"\n\n{source}',
        ops=ops,
        state_bytes=layout.state_bytes,
        config_bytes=layout.config_bytes,
        functions=functions,
        header_name=f"{p}_monitor.h",
        source_name=f"{p}_monitor.c",
    )


#: the default longest window of the windowed measure without a configuration, samples
WINDOW_MAX = 512


def model_name(model: Model) -> str:
    """The model's name for the generated comments: a checked identifier (so it cannot end a comment)."""
    try:
        return check_identifier(model.name, "codegen: model name")
    except DriveObsError as exc:
        raise GeneratedCodeError(str(exc)) from None


def _enum(items: Sequence[tuple[str, int]], comment: str) -> str:
    body = ",\n".join(f"    {k} = {v}" for k, v in items)
    return f"/* {comment} */\nenum {{\n{body}\n}};\n"


def _header(lay: MonitorLayout, model: Model) -> str:
    p, r = lay.prefix, f"{lay.prefix}_monitor_real"
    nf, npar, ni = len(lay.filtered), len(lay.parameters), len(lay.indicators)
    watched = lay.indicators.index(lay.watched) if lay.watched is not None else -1
    if lay.windowed:
        window = [
            " * Windowed measure: sigma_min and sigma_window over the last cfg->window_samples samples (at most",
            f" * {lay.window_max}); the flag is raised when every defined indicator is low. */",
        ]
    else:
        window = [
            f" * No windowed measure (sigma_min, sigma_window): {lay.window_reason or 'not generated'}; the flag is",
            " * the Python monitor's with MonitorConfig(windowed=False). */",
        ]
    out = [
        f"/* ---- observability monitor of model {model.name} ({lay.kind} machine; derivatives: "
        f"{lay.derivatives}) ----",
        f" * x_hat[]: {', '.join(lay.states)}",
        f" * y[]:     {', '.join(lay.outputs) or '(none)'}",
        f" * u[]:     {', '.join(lay.inputs) or '(none)'}",
        f" * flag: 0 lowered, 1 raised (observability not guaranteed), 2 undefined; it watches the RMS of "
        f"{lay.watched or '(nothing: no observability vector)'}.",
        *window,
        f"typedef {lay.precision} {r};",
        _enum(
            [(f"{p}_monitor_param_{n}", j) for j, n in enumerate(lay.parameters)] + [(f"{p}_monitor_n_params", npar)],
            "indices of cfg->param[] (SI values of the model's parameters)",
        ),
        _enum(
            [(f"{p}_monitor_ind_{n}", j) for j, n in enumerate(lay.indicators)]
            + [(f"{p}_monitor_n_indicators", ni), (f"{p}_monitor_watched", watched)],
            "indices of the indicators (NaN where undefined)",
        ),
        _enum(
            [
                (f"{p}_monitor_n_states", len(lay.states)),
                (f"{p}_monitor_n_outputs", len(lay.outputs)),
                (f"{p}_monitor_n_inputs", len(lay.inputs)),
                (f"{p}_monitor_n_filtered", nf),
                (f"{p}_monitor_window_max", lay.window_max),
                (f"{p}_monitor_n_rows", lay.window_rows),
                (f"{p}_monitor_n_gram", lay.n_gram),
            ],
            "array sizes",
        ),
        _enum(
            [
                (f"{p}_monitor_ok", 0),
                (f"{p}_monitor_bad_Ts", -1),
                (f"{p}_monitor_bad_omega_c", -2),
                (f"{p}_monitor_bad_zeta", -3),
                (f"{p}_monitor_above_nyquist", -4),
                (f"{p}_monitor_bad_threshold", -5),
                (f"{p}_monitor_bad_release", -6),
                (f"{p}_monitor_bad_tau", -7),
                (f"{p}_monitor_bad_window_samples", -8),
                (f"{p}_monitor_bad_window_threshold", -9),
                (f"{p}_monitor_bad_window_release", -10),
                (f"{p}_monitor_bad_nominal", -11),
            ],
            f"return codes of {p}_monitor_config_prepare",
        ),
        *_struct(f"{p}_monitor_config", config_fields(lay), r),
        *_struct(f"{p}_monitor_state", state_fields(lay), r),
        f"int {p}_monitor_config_prepare({p}_monitor_config *cfg);",
        f"void {p}_monitor_init(const {p}_monitor_config *cfg, {p}_monitor_state *st);",
        f"int {p}_monitor_update(const {p}_monitor_config *cfg, {p}_monitor_state *st, const {r} x_hat[], "
        f"const {r} y[], const {r} u[]);",
        f"{r} {p}_monitor_indicator(const {p}_monitor_state *st, int which);",
        f"int {p}_monitor_flag(const {p}_monitor_state *st);",
        f"unsigned long {p}_monitor_state_bytes(void);",
        f"unsigned long {p}_monitor_config_bytes(void);",
        *(f"{r} {p}_monitor_get_{n}(const {p}_monitor_state *st);" for n in lay.indicators),
        "",
    ]
    return "\n".join(out)


def _source(lay: MonitorLayout, plan: _Plan, constants: Sequence[sp.Expr]) -> tuple[str, OpCount]:
    p, r = lay.prefix, f"{lay.prefix}_monitor_real"
    nf, ni = len(lay.filtered), len(lay.indicators)
    sqrt = "sqrtf" if lay.precision == "float" else "sqrt"
    text = [
        _PREPARE.format(
            p=p,
            r=r,
            nf1=max(nf, 1),
            ni=ni,
            sqrt=sqrt,
            window_checks=(_WINDOW_CHECKS.format(p=p) if lay.windowed else "") + _constant_lines(lay, constants),
            window_init=_WINDOW_INIT.format(p=p, r=r) if lay.windowed else "",
            w_threshold="cfg->window_threshold" if lay.windowed else "0",
            w_release="cfg->window_release" if lay.windowed else "0",
        )
    ]
    if lay.windowed:
        text.append(_window_functions(p, lay.precision, len(lay.states), lay.window_rows))
    ops = OpCount()
    body: list[str] = []
    if nf:
        w = [f"w[{j}]" for j in range(nf)]
        lines, o = _statements(lay.precision, r, w, plan.filter_inputs, "a")
        body += [f"{r} w[{nf}];", "int j;", "{", *(f"    {s}" for s in lines), "}"]
        ops = ops + o + _filter_ops(nf)
        body += [
            "if (!st->started) {",
            f"    for (j = 0; j < {nf}; ++j) {{",
            "        st->z1[j] = w[j];",
            f"        st->z2[j] = ({r})0;",
            "    }",
            "    st->started = 1;",
            "} else {",
            f"    for (j = 0; j < {nf}; ++j) {{",
            f"        const {r} z1 = st->z1[j], z2 = st->z2[j], up = st->prev[j], uk = w[j];",
            "        st->z1[j] = (cfg->phi[0] * z1 + cfg->phi[1] * z2) + (cfg->gamma0[0] * up + cfg->gamma1[0] * uk);",
            "        st->z2[j] = (cfg->phi[2] * z1 + cfg->phi[3] * z2) + (cfg->gamma0[1] * up + cfg->gamma1[1] * uk);",
            "    }",
            "}",
            f"for (j = 0; j < {nf}; ++j) st->prev[j] = w[j];",
        ]
    else:
        body += ["st->started = 1;"]
    names = [k for k, _ in plan.indicators]
    lines, o = _statements(
        lay.precision, r, [f"st->ind[{p}_monitor_ind_{n}]" for n in names], [e for _, e in plan.indicators], "t"
    )
    ops = ops + o + _rms_ops()
    body += ["{", *(f"    {s}" for s in lines), "}"]
    s_value = f"({r})NAN"
    if lay.windowed:
        n_x = len(lay.states)
        a = [f"a[{k}]" for k in range(len(plan.window))]
        lines, o = _statements(lay.precision, r, a, plan.window, "o")
        body += [f"{r} s;", "{", f"    {r} a[{len(a)}]; /* the observability matrix, row major */"]
        body += [*(f"    {x}" for x in lines), f"    s = {p}_monitor_window_step(cfg, st, a);", "}"]
        ops = ops + o + _window_ops(plan.window_rows, n_x)
        s_value = "s"
    q_value = f"st->ind[{p}_monitor_watched]" if lay.watched is not None else f"({r})NAN"
    unused = [f"(void){a};" for a in ("x_hat", "y", "u") if a not in plan.uses]
    body += [f"return {p}_monitor_flag_step(cfg, st, {q_value}, {s_value});"]
    text += [
        f"int {p}_monitor_update(const {p}_monitor_config *cfg, {p}_monitor_state *st, const {r} x_hat[], "
        f"const {r} y[], const {r} u[])",
        "{",
        *(f"    {s}" for s in unused + body),
        "}",
        "",
    ]
    for name in lay.indicators:
        text.append(
            f"{r} {p}_monitor_get_{name}(const {p}_monitor_state *st) {{ return st->ind[{p}_monitor_ind_{name}]; }}"
        )
    text.append("")
    return "\n".join(text), ops


def _constant_lines(lay: MonitorLayout, constants: Sequence[sp.Expr]) -> str:
    """``cfg->k[j] = ...;`` of the parameter-only subexpressions, in order (a later one may use an earlier)."""
    if not constants:
        return ""
    r = f"{lay.prefix}_monitor_real"
    lines, _ = _statements(lay.precision, r, [f"cfg->k[{j}]" for j in range(len(constants))], constants, "c")
    return "    {\n" + "".join(f"        {x}\n" for x in lines) + "    }\n"


def _defaults(lay: MonitorLayout, model: Model, config: MonitorConfig | None) -> tuple[str, str]:
    """Declarations and definitions of the functions that fill a config with the generation's values."""
    p, r = lay.prefix, f"{lay.prefix}_monitor_real"
    values = model.parameter_values
    lit = [f"    param[{p}_monitor_param_{n}] = ({r}){literal(values[n], 'double')};" for n in lay.parameters]
    head = [f"void {p}_monitor_default_params({r} param[]);"]
    if lay.windowed:
        nominal = [
            f"    nominal[{j}] = ({r}){literal(float(v.nominal), 'double')};" for j, v in enumerate(model.states)
        ]
        head.append(f"void {p}_monitor_default_nominal({r} nominal[]);")
    src = [
        f"/* the parameter values of model {model.name} at generation (SI) */",
        f"void {p}_monitor_default_params({r} param[])",
        "{",
        *(lit or ["    (void)param;"]),
        "}",
        "",
    ]
    if lay.windowed:
        src += [
            f"/* the nominal values of the states of model {model.name} (the windowed measure's column scale) */",
            f"void {p}_monitor_default_nominal({r} nominal[])",
            "{",
            *nominal,
            "}",
            "",
        ]
    if config is not None:
        v = monitor_config_values(model, config, lay)
        head.append(f"int {p}_monitor_default_config({p}_monitor_config *cfg);")
        src += [
            "/* the generation's settings (driveobs MonitorConfig), then the derived fields */",
            f"int {p}_monitor_default_config({p}_monitor_config *cfg)",
            "{",
            f"    {p}_monitor_default_params(cfg->param);",
            *(f"    cfg->{k} = ({r}){literal(v[k], 'double')};" for k in _SETTINGS),
            *(
                [
                    *(f"    cfg->nominal[{j}] = ({r}){literal(x, 'double')};" for j, x in enumerate(v["nominal"])),
                    f"    cfg->window_threshold = ({r}){literal(v['window_threshold'], 'double')};",
                    f"    cfg->window_release = ({r}){literal(v['window_release'], 'double')};",
                    f"    cfg->window_samples = {int(v['window_samples'])};",
                ]
                if lay.windowed
                else []
            ),
            f"    return {p}_monitor_config_prepare(cfg);",
            "}",
            "",
        ]
    return "\n".join(head) + "\n", "\n".join(src)


#: the settings of the config struct, in its order
_SETTINGS = ("Ts", "omega_c", "zeta", "threshold", "release", "tau")


# ---------------------------------------------------------------------------------------------- config values
def monitor_config_values(model: Model, config: MonitorConfig, layout: MonitorLayout) -> dict[str, Any]:
    """The settings of a C monitor's config struct for ``model`` (its parameter values) and ``config``:
    ``param`` (in the layout's order), ``Ts``, ``omega_c``, ``zeta``, ``threshold``, ``release``, ``tau``.

    Raises
    ------
    GeneratedCodeError
        If ``config`` asks for what the C monitor does not have (the windowed measure) or for the other
        derivative source than the generated code's, or the model's parameters are not the layout's.
    """
    if config.windowed and not layout.windowed:
        raise GeneratedCodeError(
            f"codegen: this C monitor has no windowed measure (sigma_min, sigma_window: "
            f"{layout.window_reason or 'not generated'}): use MonitorConfig(windowed=False), else its flag "
            "would differ from the Python monitor's"
        )
    if layout.windowed and not config.windowed:
        raise GeneratedCodeError(
            "codegen: this C monitor has the windowed measure: use MonitorConfig(windowed=True) or generate it "
            "without (windowed=False)"
        )
    if layout.windowed and config.window_samples > layout.window_max:
        raise GeneratedCodeError(
            f"codegen: the window of {config.window_samples} samples is longer than the generated monitor holds "
            f"({layout.window_max}; generate it with a larger window_max)"
        )
    if config.derivatives != layout.derivatives:
        raise GeneratedCodeError(
            f"codegen: the C monitor was generated with derivatives = {layout.derivatives!r}, the "
            f"configuration asks for {config.derivatives!r}"
        )
    if model.parameter_names != layout.parameters:
        raise GeneratedCodeError(f"codegen: model {model.name!r} does not have the parameters of the C monitor")
    values = model.parameter_values
    return {
        "param": [float(values[n]) for n in layout.parameters],
        "Ts": float(config.Ts),
        "omega_c": float(config.filter.omega_c),
        "zeta": float(config.zeta),
        "threshold": float(config.threshold),
        "release": float(config.release_level),
        "tau": float(config.tau),
        **(
            {
                "nominal": [float(v.nominal) for v in model.states],
                "window_threshold": float(config.window_threshold),
                "window_release": float(config.window_release_level),
                "window_samples": int(config.window_samples),
            }
            if layout.windowed
            else {}
        ),
    }
