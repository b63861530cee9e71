"""The paper's printed formulas, transcribed as *references* to compare the engine's derivations with.

Nothing here is used to compute a result: every function returns what the paper prints (misprints
included, marked ``MISPRINT``), written with the symbols of the corresponding library model. The
engine's results are derived in :mod:`driveobs.studies.paper.derive` and compared in
:mod:`driveobs.studies.paper.analysis`.
"""

from __future__ import annotations

import sympy as sp

from ...errors import AnalysisError
from ...model import Model, make_symbol
from ...observability.conditions import ObservabilityVector
from ...observability.determinant import dq_symbols
from ...observability.lie import input_derivative


# ----------------------------------------------------------------------------------- section 2.3
def pm_dc_matrix(m: Model) -> sp.Matrix:
    """O_y^PMDC (section 2.3.1)."""
    R_a, L_a, K_e, J, f_v = m.syms("R_a L_a K_e J f_v")
    return sp.Matrix(
        [
            [1, 0, 0],
            [-R_a / L_a, -K_e / L_a, 0],
            [R_a**2 / L_a**2 - K_e**2 / (J * L_a), K_e / L_a * (R_a / L_a + f_v / J), K_e / (J * L_a)],
        ]
    )


def pm_dc_determinant(m: Model) -> sp.Expr:
    """Delta_y^PMDC (section 2.3.1)."""
    L_a, K_e, J = m.syms("L_a K_e J")
    return -(K_e**2) / (J * L_a**2)


def series_dc_lie(m: Model) -> sp.Matrix:
    """h, L_f h, L_f^2 h of the S-DCM (section 2.3.2)."""
    i_a, Omega, T_l, v = m.syms("i_a Omega T_l v")
    R, L, K, J, f_v = m.syms("R L K J f_v")
    e = v - R * i_a - K * Omega * i_a
    return sp.Matrix(
        [
            i_a,
            e / L,
            -(R + K * Omega) / L**2 * e - K * i_a / (J * L) * (K * i_a**2 - T_l - f_v * Omega),
        ]
    )


def series_dc_matrix(m: Model) -> sp.Matrix:
    """O_y^SDC as printed (section 2.3.2). MISPRINT: entry (3,1) lacks ``- f_v Omega`` in ``3K i_a^2 - T_l``."""
    i_a, Omega, T_l, v = m.syms("i_a Omega T_l v")
    R, L, K, J, f_v = m.syms("R L K J f_v")
    return sp.Matrix(
        [
            [1, 0, 0],
            [-(R + K * Omega) / L, -K * i_a / L, 0],
            [
                (R + K * Omega) ** 2 / L**2 - K * (3 * K * i_a**2 - T_l) / (J * L),
                -K * (v - 2 * i_a * (R + K * Omega)) / L**2 + K * f_v * i_a / (J * L),
                K * i_a / (J * L),
            ],
        ]
    )


def series_dc_determinant(m: Model) -> sp.Expr:
    """Delta_y^SDC (section 2.3.2)."""
    i_a, L, K, J = m.syms("i_a L K J")
    return -(K**2) / (J * L**2) * i_a**2


# ------------------------------------------------------------------------------------- section 3
def wrsm_inductance(m: Model) -> sp.Matrix:
    """The inductance matrix of section 3.1, with L_0 = (L_d + L_q)/2 and L_2 = (L_d - L_q)/2."""
    theta = m.sym("theta")
    L_d, L_q, L_f, M_f = m.syms("L_d L_q L_f M_f")
    L_0, L_2 = (L_d + L_q) / 2, (L_d - L_q) / 2
    c, s, c2, s2 = sp.cos(theta), sp.sin(theta), sp.cos(2 * theta), sp.sin(2 * theta)
    return sp.Matrix(
        [[L_0 + L_2 * c2, L_2 * s2, M_f * c], [L_2 * s2, L_0 - L_2 * c2, M_f * s], [M_f * c, M_f * s, L_f]]
    )


def wrsm_matrix(m: Model) -> sp.Matrix:
    """Eq. obsv_matrix: the 6x5 first-order matrix, with ``dI/dt`` as symbols ``di_sa, di_sb, di_f``.

    ``[I_3, 0, 0; -L^-1 R_eq, -L^-1 L' I, (L^-1)' L dI/dt - L^-1 L'' omega I]``.
    """
    theta, omega = m.syms("theta omega")
    Lm = wrsm_inductance(m)
    R = sp.diag(*m.syms("R_s R_s R_f"))
    # the inverse as adjugate over the (theta-free) determinant keeps the entries small
    Li = Lm.adjugate().applyfunc(sp.expand) / sp.factor(sp.trigsimp(sp.expand(Lm.det())))
    I = sp.Matrix(m.syms("i_sa i_sb i_f"))
    dI = sp.Matrix([make_symbol(n, "real") for n in ("di_sa", "di_sb", "di_f")])
    Lp, Lpp = Lm.diff(theta), Lm.diff(theta, 2)
    R_eq = R + Lp * omega
    top = sp.Matrix.hstack(sp.eye(3), sp.zeros(3, 1), sp.zeros(3, 1))
    bottom = sp.Matrix.hstack(-Li * R_eq, -Li * Lp * I, Li.diff(theta) * Lm * dI - Li * Lpp * omega * I)
    return sp.Matrix.vstack(top, bottom)


def _wrsm_sigmas(m: Model) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    L_d, L_q, L_f, M_f = m.syms("L_d L_q L_f M_f")
    L_Delta = L_d - L_q
    return L_Delta, 1 - M_f**2 / (L_d * L_f), 1 - M_f**2 / (L_Delta * L_f)


def wrsm_D_N(m: Model) -> tuple[sp.Expr, sp.Expr]:
    """Eqs. wrsm_determinant_d and wrsm_determinant_n (rotor-frame symbols ``i_sd``, ``di_sd``...)."""
    d = dq_symbols(True)
    L_d, L_q, M_f = m.syms("L_d L_q M_f")
    L_Delta, sigma_d, sigma_Delta = _wrsm_sigmas(m)
    psi_sd = L_d * d["i_sd"] + M_f * d["i_f"]
    psi_sq = L_q * d["i_sq"]
    dpsi_sd = L_d * d["di_sd"] + M_f * d["di_f"]
    dpsi_sq = L_q * d["di_sq"]
    D = ((psi_sd - L_q * d["i_sd"]) ** 2 + sigma_Delta * L_Delta**2 * d["i_sq"] ** 2) / (sigma_d * L_d * L_q)
    N = (
        sigma_Delta
        / sigma_d
        * L_Delta
        / (L_d * L_q)
        * (dpsi_sd * d["i_sq"] + dpsi_sq * d["i_sd"] - (d["di_sd"] * psi_sq + d["di_sq"] * psi_sd))
    )
    return D, N


def wrsm_delta(m: Model, psi_r: sp.Expr | None = None) -> sp.Expr:
    """Eq. delta_wrsm (with ``M_f i_f -> M_f i_f + psi_r`` for the HESM remark)."""
    psi_r = sp.Integer(0) if psi_r is None else psi_r
    d = dq_symbols(True)
    L_d, L_q, M_f = m.syms("L_d L_q M_f")
    L_Delta, sigma_d, sigma_Delta = _wrsm_sigmas(m)
    psi_Od = L_Delta * d["i_sd"] + M_f * d["i_f"] + psi_r
    dpsi_Od = L_Delta * d["di_sd"] + M_f * d["di_f"]
    return (psi_Od**2 + sigma_Delta * L_Delta**2 * d["i_sq"] ** 2) / (sigma_d * L_d * L_q) * m.sym("omega") + (
        sigma_Delta / sigma_d * L_Delta / (L_d * L_q) * (dpsi_Od * d["i_sq"] - psi_Od * d["di_sq"])
    )


def hesm_delta(m: Model) -> sp.Expr:
    """Remark on the HESM: eq. delta_wrsm with ``Psi_Od = L_Delta i_sd + M_f i_f + psi_r``."""
    return wrsm_delta(m, m.sym("psi_r"))


def observability_vector_determinant(vec: ObservabilityVector) -> sp.Expr:
    """The determinant as the proof of the proposition (section 3.4) writes it with an observability vector::

        Delta = (|Psi_O|^2 omega / k - (Psi_Od dPsi_Oq/dt - Psi_Oq dPsi_Od/dt)) / det(L_dq)
              = |Psi_O|^2 (omega / k - omega_O) / det(L_dq)

    with ``k = |Psi_O|^2 / (Psi_O . Psi_O')`` the factor of eq. ``approx_wrsm`` (``Psi_O'`` the vector with
    the rotor *currents* held fixed; ``k = 1`` for brushless machines) and ``det(L_dq)`` at fixed rotor flux
    (``sigma_d L_d L_q`` for the WRSM, ``L_d L_q`` for the IPMSM). The vector is the caller's (the engine's,
    derived from the model's flux linkages); only the form is the paper's. Nothing here uses the determinant.
    """
    dot = sp.cancel(vec.psi_Od * vec.psi_Od_c + vec.psi_Oq * vec.psi_Oq_c)
    if dot == 0:
        raise AnalysisError(f"model {vec.model.name!r}: Psi_O . Psi_O' = 0 identically; the factor k is undefined")
    k = vec.magnitude2 / dot
    omega = vec.model.sym(vec.flux.speed)
    return (vec.magnitude2 * omega / k - vec.cross_rate) / vec.inductance_det


def wrsm_approximation_factor(m: Model) -> sp.Expr:
    """Eq. approx_wrsm / cond_wrsm: the ratio taken as 1."""
    d = dq_symbols(True)
    M_f = m.sym("M_f")
    L_Delta, _, sigma_Delta = _wrsm_sigmas(m)
    a = (L_Delta * d["i_sd"] + M_f * d["i_f"]) ** 2
    return (a + sigma_Delta**2 * L_Delta**2 * d["i_sq"] ** 2) / (a + sigma_Delta * L_Delta**2 * d["i_sq"] ** 2)


def ipmsm_D_N(m: Model) -> tuple[sp.Expr, sp.Expr]:
    """Eqs. ipmsm_determinant_d and ipmsm_determinant_n."""
    d = dq_symbols(False)
    L_d, L_q, psi_r = m.syms("L_d L_q psi_r")
    L_Delta = L_d - L_q
    psi_sd, psi_sq = L_d * d["i_sd"] + psi_r, L_q * d["i_sq"]
    dpsi_sd, dpsi_sq = L_d * d["di_sd"], L_q * d["di_sq"]
    D = ((psi_sd - L_q * d["i_sd"]) ** 2 + L_Delta**2 * d["i_sq"] ** 2) / (L_d * L_q)
    N = (
        L_Delta
        / (L_d * L_q)
        * (dpsi_sd * d["i_sq"] + dpsi_sq * d["i_sd"] - (d["di_sd"] * psi_sq + d["di_sq"] * psi_sd))
    )
    return D, N


def ipmsm_delta(m: Model) -> sp.Expr:
    """Eq. delta_ipmsm."""
    d = dq_symbols(False)
    L_d, L_q, psi_r, omega = m.syms("L_d L_q psi_r omega")
    L_Delta = L_d - L_q
    return ((L_Delta * d["i_sd"] + psi_r) ** 2 + L_Delta**2 * d["i_sq"] ** 2) / (L_d * L_q) * omega + L_Delta / (
        L_d * L_q
    ) * (L_Delta * d["i_sq"] * d["di_sd"] - (L_Delta * d["i_sd"] + psi_r) * d["di_sq"])


def spmsm_determinant(m: Model) -> sp.Expr:
    """Eq. spmsm_determinant (with psi_sd = L_0 i_sd + psi_r)."""
    d = dq_symbols(False)
    L_0, psi_r, omega = m.syms("L_0 psi_r omega")
    return ((L_0 * d["i_sd"] + psi_r - L_0 * d["i_sd"]) ** 2) / L_0**2 * omega


def spmsm_delta(m: Model) -> sp.Expr:
    """Eq. delta_spmsm."""
    L_0, psi_r, omega = m.syms("L_0 psi_r omega")
    return psi_r**2 / L_0**2 * omega


def syrm_delta(m: Model) -> sp.Expr:
    """Eq. delta_syrm."""
    d = dq_symbols(False)
    L_d, L_q, omega = m.syms("L_d L_q omega")
    L_Delta = L_d - L_q
    return (
        L_Delta**2
        / (L_d * L_q)
        * ((d["i_sd"] ** 2 + d["i_sq"] ** 2) * omega + d["di_sd"] * d["i_sq"] - d["i_sd"] * d["di_sq"])
    )


def observability_vectors(m: Model, machine: str) -> tuple[sp.Expr, sp.Expr]:
    """The paper's observability vectors (section 3.4 and the HESM remark)."""
    names = set(m.parameter_names)
    d = dq_symbols("i_f" in m.state_names)
    L_Delta = m.sym("L_d") - m.sym("L_q") if "L_d" in names else sp.Integer(0)
    if machine == "wrsm":
        _, _, sigma_Delta = _wrsm_sigmas(m)
        return L_Delta * d["i_sd"] + m.sym("M_f") * d["i_f"], sigma_Delta * L_Delta * d["i_sq"]
    if machine == "hesm":
        _, _, sigma_Delta = _wrsm_sigmas(m)
        return L_Delta * d["i_sd"] + m.sym("M_f") * d["i_f"] + m.sym("psi_r"), sigma_Delta * L_Delta * d["i_sq"]
    if machine == "ipmsm":
        return L_Delta * d["i_sd"] + m.sym("psi_r"), L_Delta * d["i_sq"]
    if machine == "spmsm":
        return m.sym("psi_r"), sp.Integer(0)
    if machine == "syrm":
        return L_Delta * d["i_sd"], L_Delta * d["i_sq"]
    raise KeyError(machine)


# ------------------------------------------------------------------------------------- section 4
def im_scaled_matrix_y1(m: Model) -> sp.Matrix:
    """O_y1^IM (section 4.3), scaled model with speed measured."""
    a, c, tau_r, J, p = m.syms("a c tau_r J p")
    it_a, it_b, pa, pb, w = m.syms("it_sa it_sb psit_ra psit_rb omega_e")
    return sp.Matrix(
        [
            [1, 0, 0, 0, 0, 0],
            [0, 1, 0, 0, 0, 0],
            [0, 0, 0, 0, 1, 0],
            [a, 0, 1 / tau_r, w, pb, 0],
            [0, a, -w, 1 / tau_r, -pa, 0],
            [-c / J * pb, c / J * pa, c / J * it_b, -c / J * it_a, 0, -p / J],
        ]
    )


def im_delta_y1(m: Model) -> sp.Expr:
    """Eq. cond_obsv_im_w."""
    tau_r, J, p, w = m.syms("tau_r J p omega_e")
    return -p / J * (w**2 + 1 / tau_r**2)


def _gamma(m: Model) -> sp.Matrix:
    tau_r, w = m.syms("tau_r omega_e")
    return sp.eye(2) / tau_r - w * sp.Matrix([[0, -1], [1, 0]])


def im_scaled_lie(m: Model, domega: sp.Expr) -> sp.Matrix:
    """h, L_f h, L_f^2 h of the scaled IM without speed (section 4.4); ``domega`` stands for d omega_e/dt."""
    a, b = m.syms("a b")
    It = sp.Matrix(m.syms("it_sa it_sb"))
    Pt = sp.Matrix(m.syms("psit_ra psit_rb"))
    V = sp.Matrix(m.syms("v_sa v_sb"))
    dV = sp.Matrix([input_derivative(s, 1) for s in m.syms("v_sa v_sb")])
    g = _gamma(m)
    dg = -domega * sp.Matrix([[0, -1], [1, 0]])
    L1 = V + a * It + g * Pt
    L2 = dV + a * V + (a**2 * sp.eye(2) - (a - b) * g) * It + (dg + a * g - g * g) * Pt
    return sp.Matrix.vstack(It, L1, L2)


def im_scaled_matrix_y2(m: Model, domega: sp.Expr) -> sp.Matrix:
    """Eq. IM_obsv_matrix with the entries d11..f22 as printed. MISPRINT: f21 has ``-(a + 2/tau_r)``."""
    a, b, c, tau_r, J, p = m.syms("a b c tau_r J p")
    ia, ib, pa, pb, w = m.syms("it_sa it_sb psit_ra psit_rb omega_e")
    d11 = a**2 - (a - b) / tau_r - c / J * pb**2
    d12 = -(a - b) * w + c / J * pa * pb
    d21 = (a - b) * w + c / J * pa * pb
    d22 = a**2 - (a - b) / tau_r - c / J * pa**2
    e11 = a / tau_r - 1 / tau_r**2 + w**2 + c / J * ib * pb
    e12 = a * w - 2 * w / tau_r + domega - c / J * ia * pb
    e21 = -a * w + 2 * w / tau_r - domega - c / J * ib * pa
    e22 = a / tau_r - 1 / tau_r**2 + w**2 + c / J * ia * pa
    f11 = 2 * w * pa - (a - b) * ib + (a - 2 / tau_r) * pb
    f12 = -p / J * pb
    f21 = 2 * w * pb + (a - b) * ia - (a + 2 / tau_r) * pa
    f22 = p / J * pa
    return sp.Matrix(
        [
            [1, 0, 0, 0, 0, 0],
            [0, 1, 0, 0, 0, 0],
            [a, 0, 1 / tau_r, w, pb, 0],
            [0, a, -w, 1 / tau_r, -pa, 0],
            [d11, d12, e11, e12, f11, f12],
            [d21, d22, e21, e22, f21, f22],
        ]
    )


def im_delta_y2(m: Model, psi: sp.Matrix, dpsi: sp.Matrix, domega: sp.Expr) -> sp.Expr:
    """Eq. delta_im in the unscaled fluxes ``psi`` and their derivatives ``dpsi``."""
    k_r, tau_r, J, p, w = m.syms("k_r tau_r J p omega_e")
    return (
        p
        / J
        * k_r**2
        / tau_r**2
        * (tau_r * domega * (psi[0] ** 2 + psi[1] ** 2) - (1 + tau_r**2 * w**2) * (dpsi[0] * psi[1] - dpsi[1] * psi[0]))
    )


def im_arctan_ratio(m: Model) -> sp.Expr:
    """The factor ``p k_r^2 / (J tau_r^2)`` of eq. ``delta_im`` in its vector form, which the paper divides by to
    reach eq. ``cond_obsv_im``: ``Delta_y2 = p k_r^2/(J tau_r^2) (1 + tau_r^2 omega_e^2) |Psi_r|^2
    (d/dt arctan(tau_r omega_e) + omega_s)``."""
    k_r, tau_r, J, p = m.syms("k_r tau_r J p")
    return p * k_r**2 / (J * tau_r**2)


def im_unobservability_slope(m: Model, psi_rd: sp.Symbol) -> sp.Expr:
    """omega_e = -(R_r/p) T_m / psi_rd^2 (section 4.4): the slope d omega_e / d T_m."""
    R_r, p = m.syms("R_r p")
    return -R_r / p / psi_rd**2
