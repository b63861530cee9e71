"""The paper's analytic results (sections 2-4), derived by the engine from the library models.

Each function derives one result with :mod:`driveobs.observability` and nothing else; the printed
formulas they are compared with are in :mod:`driveobs.studies.paper.reference`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from ...errors import AnalysisError
from ...machines import get_machine
from ...model import Model, make_symbol
from ...observability.conditions import (
    induction_conditions,
    observability_vector,
    unobservability_line,
)
from ...observability.determinant import (
    determinant,
    rotor_frame_determinant,
    singular_set,
)
from ...observability.lie import lie_derivatives
from ...observability.matrix import kalman_criterion, observability_matrix

WRSM_ROWS = "i_sa:0 i_sb:0 i_f:0 i_sa:1 i_sb:1"
WRSM_ROWS_6 = "i_sa:0 i_sb:0 i_f:0 i_sa:1 i_sb:1 i_f:1"
BRUSHLESS_ROWS = "i_sa:0 i_sb:0 i_sa:1 i_sb:1"
IM_Y1_ROWS = "it_sa:0 it_sb:0 omega_e:0 it_sa:1 it_sb:1 omega_e:1"
IM_Y2_ROWS = "it_sa:0 it_sb:0 it_sa:1 it_sb:1 it_sa:2 it_sb:2"


# ------------------------------------------------------------------------------------------- DC
def pm_dc_matrix() -> sp.Matrix:
    return observability_matrix(get_machine("pm_dc")).matrix


def pm_dc_kalman() -> tuple[sp.Matrix, int]:
    """``[C; CA; CA^2]`` and its rank (Kalman criterion; the PM-DC model is linear)."""
    out = kalman_criterion(get_machine("pm_dc"))
    if out is None:
        raise AnalysisError("the PM-DC model is not linear: the Kalman criterion does not apply")
    return out


def pm_dc_kalman_matrix() -> sp.Matrix:
    return pm_dc_kalman()[0]


def pm_dc_determinant() -> sp.Expr:
    return sp.factor(determinant(observability_matrix(get_machine("pm_dc"))))


def series_dc_lie() -> sp.Matrix:
    """h, L_f h, L_f^2 h with the voltage constant, as in the paper."""
    m = get_machine("series_dc")
    return sp.Matrix([d[0] for d in lie_derivatives(m, 2, True)])


def series_dc_matrix() -> sp.Matrix:
    return observability_matrix(get_machine("series_dc")).matrix


def series_dc_determinant() -> sp.Expr:
    return sp.factor(determinant(observability_matrix(get_machine("series_dc"))))


def series_dc_singular() -> tuple[str, ...]:
    m = get_machine("series_dc")
    return singular_set(series_dc_determinant(), m).conditions


# ---------------------------------------------------------------------------------- synchronous
def wrsm_matrix() -> sp.Matrix:
    """The 6x5 first-order matrix of eq. obsv_matrix (currents and their first derivatives)."""
    return observability_matrix(get_machine("wrsm"), WRSM_ROWS_6).matrix


def wrsm_current_derivatives() -> dict[sp.Symbol, sp.Expr]:
    """``di_sa, di_sb, di_f`` -> the model's ``dI/dt``, to evaluate the printed matrix (which uses them)."""
    m = get_machine("wrsm")
    return {make_symbol(f"d{n}", "real"): m.f[m.state_names.index(n)] for n in ("i_sa", "i_sb", "i_f")}


@cache
def sm_delta(machine: str) -> sp.Expr:
    """Determinant of the currents and their first derivatives (stator, plus i_f for wound rotors), in
    the rotor frame as a function of ``i_sd, i_sq, (i_f), di_sd, di_sq, (di_f), omega``."""
    m = get_machine(machine)
    rows = WRSM_ROWS if "i_f" in m.state_names else BRUSHLESS_ROWS
    return rotor_frame_determinant(observability_matrix(m, rows))


@cache
def sm_D_N(machine: str) -> tuple[sp.Expr, sp.Expr]:
    """``Delta = D omega + N``: D the coefficient of omega, N the rest (eq. wrsm_determinant)."""
    m = get_machine(machine)
    delta = sp.expand(sp.numer(sp.together(sm_delta(machine))))
    den = sp.denom(sp.together(sm_delta(machine)))
    omega = m.sym("omega")
    if sp.degree(delta, omega) > 1:
        raise AssertionError("the determinant is not affine in omega")
    D = sp.factor(delta.coeff(omega, 1) / den)
    N = sp.factor(delta.coeff(omega, 0) / den)
    return D, N


def sm_D(machine: str) -> sp.Expr:
    """D of ``Delta = D omega + N`` (eqs. ``wrsm_determinant_d``, ``ipmsm_determinant_d``)."""
    return sm_D_N(machine)[0]


def sm_N(machine: str) -> sp.Expr:
    """N of ``Delta = D omega + N`` (eqs. ``wrsm_determinant_n``, ``ipmsm_determinant_n``)."""
    return sm_D_N(machine)[1]


def sm_factor(machine: str) -> sp.Expr:
    """The factor k with ``Delta = 0  <=>  omega = k omega_O`` derived as ``-N / (D omega_O)``."""
    m = get_machine(machine)
    D, N = sm_D_N(machine)
    return sp.factor(sp.cancel(-N / (D * observability_vector(m).omega_O)))


def sm_vector(machine: str) -> tuple[sp.Expr, sp.Expr]:
    """``(Psi_Od, Psi_Oq)`` derived from the model's declared flux linkages (the position sensitivity of the
    stator flux, :func:`driveobs.observability.conditions.observability_vector`)."""
    v = observability_vector(get_machine(machine))
    return v.psi_Od, v.psi_Oq


def sm_vector_matrix(machine: str) -> sp.Matrix:
    return sp.Matrix(sm_vector(machine))


# ------------------------------------------------------------------------------------ induction
#: the paper's IM results are printed with its torque convention (eq. ss_IM:3 without the 3/2)
IM = "im_paper"
IM_SCALED = "im_scaled_paper"
IM_SCALED_SPEED = "im_scaled_speed_paper"


def im_scaled_model_check() -> sp.Matrix:
    """eq. ss_im_2 minus the change of variables applied to eq. ss_im (all derived quantities expanded)."""
    base, scaled = get_machine(IM), get_machine(IM_SCALED)
    L_sigma, k_r = base.sym("L_sigma"), base.sym("k_r")
    it = scaled.syms("it_sa it_sb psit_ra psit_rb")
    sub = dict(zip(base.syms("i_sa i_sb psi_ra psi_rb"), [it[0] / L_sigma, it[1] / L_sigma, it[2] / k_r, it[3] / k_r]))
    scale = [L_sigma, L_sigma, k_r, k_r, 1, 1]
    transformed = sp.Matrix([s * e.xreplace(sub) for s, e in zip(scale, base.f)])
    return (scaled.expand(scaled.f) - base.expand(transformed)).applyfunc(sp.cancel)


def im_matrix_y1() -> sp.Matrix:
    return observability_matrix(get_machine(IM_SCALED_SPEED), IM_Y1_ROWS).matrix


def im_delta_y1() -> sp.Expr:
    return sp.factor(determinant(observability_matrix(get_machine(IM_SCALED_SPEED), IM_Y1_ROWS)))


def im_scaled_lie() -> sp.Matrix:
    m = get_machine(IM_SCALED)
    return sp.Matrix.vstack(*lie_derivatives(m, 2))


def im_domega(m: Model) -> sp.Expr:
    """d omega_e/dt of the model (what the paper writes as a symbol)."""
    return m.f[m.state_names.index("omega_e")]


def im_matrix_y2() -> sp.Matrix:
    return observability_matrix(get_machine(IM_SCALED), IM_Y2_ROWS).matrix


def im_delta_y2() -> sp.Expr:
    return determinant(observability_matrix(get_machine(IM_SCALED), IM_Y2_ROWS))


def im_unscaled(expr: sp.Expr) -> sp.Expr:
    """Rewrite an expression of the scaled IM states in the unscaled ones (``it = L_sigma i``...)."""
    base, scaled = get_machine(IM), get_machine(IM_SCALED)
    L_sigma, k_r = base.sym("L_sigma"), base.sym("k_r")
    ia, ib, pa, pb = base.syms("i_sa i_sb psi_ra psi_rb")
    sub = dict(zip(scaled.syms("it_sa it_sb psit_ra psit_rb"), [L_sigma * ia, L_sigma * ib, k_r * pa, k_r * pb]))
    return expr.xreplace(sub)


def im_arctan_ratio() -> sp.Expr:
    """``Delta_y2 / ((1 + tau_r^2 omega_e^2) |Psi_r|^2 (d/dt arctan(tau_r omega_e) + omega_s))``.

    A constant of the parameters only (``p k_r^2 / (J tau_r^2)``): the determinant vanishes exactly on
    the arctan condition of eq. cond_obsv_im.
    """
    base = get_machine(IM)
    cond = induction_conditions(base)
    tau_r, w = base.syms("tau_r omega_e")
    pa, pb = base.syms("psi_ra psi_rb")
    scaled = get_machine(IM_SCALED)
    delta = base.expand(im_unscaled(scaled.expand(im_delta_y2())))
    denom = base.expand((1 + tau_r**2 * w**2) * (pa**2 + pb**2) * cond.condition)
    return sp.factor(sp.cancel(delta / denom))


@dataclass(frozen=True)
class LineResult:
    slope: sp.Expr
    psi_rd: sp.Symbol


def im_line(machine: str = IM) -> LineResult:
    """The unobservability line of ``machine``: the paper's torque convention by default (``im_paper``);
    ``im_line("im")`` gives the physical torque's slope, ``2/3`` of it."""
    line = unobservability_line(induction_conditions(get_machine(machine)))
    return LineResult(line.slope, line.psi_rd)


def im_line_slope(machine: str = IM) -> sp.Expr:
    """``d omega_e / d T_m`` on the unobservability line of ``machine`` (:func:`im_line`)."""
    return im_line(machine).slope


def rotor_flux_symbol() -> sp.Symbol:
    return make_symbol("psi_rd", "positive")
