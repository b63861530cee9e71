"""Section 3: synchronous machines, derived by the engine and compared with the print."""

from __future__ import annotations

import dataclasses

import pytest
import sympy as sp

from driveobs.machines import get_machine
from driveobs.observability.conditions import observability_vector, wrsm_approximation_factor
from driveobs.observability.determinant import dq_symbols, rotor_frame_determinant
from driveobs.observability.matrix import observability_matrix
from driveobs.studies.paper import derive, reference
from driveobs.studies.paper.compare import compare, is_zero_numeric


def test_wrsm_partial_matrix_blocks() -> None:
    """eq. obsv_matrix: [I_3 0 0; -L^-1 R_eq, -L^-1 L' I, (L^-1)' L dI/dt - L^-1 L'' omega I]."""
    m = get_machine("wrsm")
    printed = reference.wrsm_matrix(m).xreplace(derive.wrsm_current_derivatives())
    assert compare(derive.wrsm_matrix(), printed, m).matched


def test_wrsm_determinant_is_D_omega_plus_N() -> None:
    """eqs. wrsm_determinant, wrsm_determinant_d, wrsm_determinant_n and delta_wrsm."""
    m = get_machine("wrsm")
    D, N = derive.sm_D_N("wrsm")
    Dp, Np = reference.wrsm_D_N(m)
    assert not D.has(m.sym("omega")) and not N.has(m.sym("omega"))
    assert compare(D, Dp, m).matched and compare(N, Np, m).matched
    assert compare(derive.sm_delta("wrsm"), reference.wrsm_delta(m), m).matched
    assert not derive.sm_delta("wrsm").has(m.sym("theta"))


def test_wrsm_approximation_factor() -> None:
    """eq. approx_wrsm: Delta = 0 <=> omega = k omega_O, k derived as -N/(D omega_O)."""
    m = get_machine("wrsm")
    k = derive.sm_factor("wrsm")
    assert compare(k, reference.wrsm_approximation_factor(m), m).matched
    assert compare(k, wrsm_approximation_factor(observability_vector(m)), m).matched


@pytest.mark.parametrize("machine", ["ipmsm", "spmsm", "syrm"])
def test_brushless_identity(machine: str) -> None:
    """Delta = |Psi_O|^2/(L_d L_q) (omega - d theta_O/dt) exactly for the brushless machines."""
    m = get_machine(machine)
    vec = observability_vector(m)
    identity = derive.sm_delta(machine) - vec.magnitude2 / vec.inductance_det * (m.sym("omega") - vec.omega_O)
    assert compare(identity, sp.Integer(0), m).matched
    assert compare(reference.observability_vector_determinant(vec), derive.sm_delta(machine), m).matched


@pytest.mark.parametrize("machine", ["wrsm", "hesm"])
def test_wound_rotor_identity_needs_the_factor(machine: str) -> None:
    """The vectors are verified through the determinant: for wound rotors Delta = |Psi_O|^2 (omega/k - omega_O)
    / det(L_dq) with k = |Psi_O|^2/(Psi_O . Psi_O') built from the vectors alone, and not without k; a vector
    that is not the machine's (Psi_Oq at fixed rotor currents, the brushless form) fails the identity."""
    m = get_machine(machine)
    vec = observability_vector(m)
    delta = derive.sm_delta(machine)
    assert compare(reference.observability_vector_determinant(vec), delta, m).matched
    without_k = vec.magnitude2 / vec.inductance_det * (m.sym("omega") - vec.omega_O)
    assert not compare(without_k, delta, m).matched
    wrong = dataclasses.replace(vec, psi_Oq=vec.psi_Oq_c)
    assert not compare(reference.observability_vector_determinant(wrong), delta, m).matched


def test_restated_printed_forms_are_the_earlier_ones() -> None:
    """The rows counted as checks of definitions restate a printed result: delta_wrsm and delta_ipmsm are
    D omega + N of eqs. *_determinant_d/n with the flux definitions, delta_spmsm is eq. spmsm_determinant."""
    for mach, delta, d_n in (
        ("wrsm", reference.wrsm_delta, reference.wrsm_D_N),
        ("ipmsm", reference.ipmsm_delta, reference.ipmsm_D_N),
    ):
        m = get_machine(mach)
        D, N = d_n(m)
        assert compare(delta(m), D * m.sym("omega") + N, m).matched
    spm = get_machine("spmsm")
    assert compare(reference.spmsm_delta(spm), reference.spmsm_determinant(spm), spm).matched
    # and they can fail: the WRSM's D alone is not delta_wrsm
    wr = get_machine("wrsm")
    assert not compare(reference.wrsm_delta(wr), reference.wrsm_D_N(wr)[0] * wr.sym("omega"), wr).matched


def test_brushless_determinants() -> None:
    ip, spm, sy = get_machine("ipmsm"), get_machine("spmsm"), get_machine("syrm")
    D, N = derive.sm_D_N("ipmsm")
    Dp, Np = reference.ipmsm_D_N(ip)
    assert compare(D, Dp, ip).matched and compare(N, Np, ip).matched
    assert compare(derive.sm_delta("ipmsm"), reference.ipmsm_delta(ip), ip).matched
    assert compare(derive.sm_delta("spmsm"), reference.spmsm_delta(spm), spm).matched
    assert compare(derive.sm_delta("spmsm"), reference.spmsm_determinant(spm), spm).matched
    assert compare(derive.sm_delta("syrm"), reference.syrm_delta(sy), sy).matched


@pytest.mark.parametrize("machine", ["wrsm", "hesm", "ipmsm", "spmsm", "syrm"])
def test_observability_vectors(machine: str) -> None:
    """The vector derived from the flux linkages is the paper's definition (a check of definitions; the vector
    is verified as a result by the determinant identity, test_brushless_identity and the wound-rotor test)."""
    m = get_machine(machine)
    assert compare(
        sp.Matrix(derive.sm_vector(machine)), sp.Matrix(reference.observability_vectors(m, machine)), m
    ).matched


def test_hesm_determinant_has_the_wrsm_form_with_magnets() -> None:
    """Remark on HESM: Psi_Od = L_Delta i_sd + M_f i_f + psi_r; Delta^HESM is eq. delta_wrsm with it,
    and the condition is omega = k omega_O with the same factor form."""
    he = get_machine("hesm")
    assert compare(derive.sm_delta("hesm"), reference.wrsm_delta(he, he.sym("psi_r")), he).matched
    k = derive.sm_factor("hesm")
    assert is_zero_numeric(k - wrsm_approximation_factor(observability_vector(he)), he)


def test_spmsm_unobservable_at_standstill_and_others_not() -> None:
    """Remark: SPMSM's Delta vanishes with omega; IPMSM and SyRM can be observable at standstill."""
    spm = get_machine("spmsm")
    assert sp.simplify(derive.sm_delta("spmsm").subs(spm.sym("omega"), 0)) == 0
    for mach in ("ipmsm", "syrm", "wrsm"):
        m = get_machine(mach)
        assert sp.simplify(derive.sm_delta(mach).subs(m.sym("omega"), 0)) != 0


def test_erratum_wrsm_D_changes_sign_when_sigma_Delta_is_negative() -> None:
    """Erratum 3 (docs/errata.md): D^WRSM = ((L_Delta i_sd + M_f i_f)^2 + sigma_Delta L_Delta^2 i_sq^2)/(sigma_d
    L_d L_q) is not positive when 0 < L_Delta < M_f^2/L_f (sigma_Delta < 0, sigma_d > 0): the engine's own
    coefficient of omega, on a WRSM with L_f = 0.2 H, is negative where Psi_Od = 0 and zero on a cone."""
    m = get_machine("wrsm").with_parameters(L_f=0.2)
    vals = m.numeric_substitution()
    L_d, L_q, L_f, M_f = (vals[m.sym(n)] for n in ("L_d", "L_q", "L_f", "M_f"))
    L_Delta = L_d - L_q
    assert 0 < L_Delta < M_f**2 / L_f and M_f**2 < L_d * L_f  # sigma_Delta < 0 < sigma_d
    delta = rotor_frame_determinant(observability_matrix(m, derive.WRSM_ROWS))
    w = m.sym("omega")
    D = sp.diff(delta, w).xreplace(vals)
    d = dq_symbols(True)
    # Psi_Od = 0: i_f = -L_Delta i_sd / M_f, with a q current
    point = {d["i_sd"]: sp.Integer(10), d["i_sq"]: sp.Integer(10), d["i_f"]: -L_Delta * 10 / M_f}
    assert sp.nsimplify(D.xreplace(point)) < 0
    # and D = 0 where (L_Delta i_sd + M_f i_f)^2 = -sigma_Delta L_Delta^2 i_sq^2
    sigma_Delta = 1 - M_f**2 / (L_Delta * L_f)
    i_f0 = (sp.sqrt(-sigma_Delta) * L_Delta * 10 - L_Delta * 10) / M_f
    assert sp.simplify(D.xreplace({**point, d["i_f"]: i_f0})) == 0
    # with the appendix's L_f = 0.85 H, sigma_Delta > 0 and D > 0 at the same kind of point
    ref = get_machine("wrsm")
    rv = ref.numeric_substitution()
    D_ref = sp.diff(derive.sm_delta("wrsm"), w).xreplace(rv)
    ref_point = {**point, d["i_f"]: -(rv[ref.sym("L_d")] - rv[ref.sym("L_q")]) * 10 / rv[ref.sym("M_f")]}
    assert sp.nsimplify(D_ref.xreplace(ref_point)) > 0


def test_erratum_varying_currents_are_necessary_not_sufficient_at_standstill() -> None:
    """Erratum 4 (docs/errata.md): "the WRSM can be observable at standstill if i_sd, i_sq, i_f are not
    constant at the same time" (section 3.4) gives a necessary condition only. The engine's determinant at
    omega = 0 vanishes with all three currents changing, proportionally (di/dt = lambda i: Psi_O keeps its
    direction), and with only the d-axis currents changing at i_sq = 0; it vanishes for every WRSM, IPMSM and
    SyRM at standstill along such trajectories."""
    for name in ("wrsm", "ipmsm", "syrm"):
        m = get_machine(name)
        delta = derive.sm_delta(name).xreplace({m.sym("omega"): 0})
        d = dq_symbols("i_f" in m.state_names)
        currents = [d["i_sd"], d["i_sq"]] + ([d["i_f"]] if "i_f" in d else [])
        rates = [d["di_sd"], d["di_sq"]] + ([d["di_f"]] if "i_f" in d else [])
        vals = m.numeric_substitution()
        i_now = [sp.Integer(-7), sp.Integer(0), sp.Integer(3)][: len(currents)]
        # d-axis currents ramping, q current zero: no current is constant but i_sq
        ramp = dict(zip(currents, i_now)) | dict(zip(rates, [sp.Integer(50), sp.Integer(0), sp.Integer(-20)]))
        assert sp.simplify(delta.xreplace(vals).xreplace(ramp)) == 0, name
        if name == "ipmsm":
            continue  # the magnet flux is not scaled by the currents: Psi_O turns when i_sq ramps
        # every current changing in proportion: di/dt = 2 i, none constant
        i_pt = [sp.Integer(-7), sp.Integer(4), sp.Integer(3)][: len(currents)]
        prop = dict(zip(currents, i_pt)) | dict(zip(rates, [2 * i for i in i_pt]))
        assert all(v != 0 for v in prop.values())
        assert sp.simplify(delta.xreplace(vals).xreplace(prop)) == 0, name
    # whereas the same currents turning Psi_O (di_sq != 0 with Psi_Od != 0) make it nonzero
    m = get_machine("wrsm")
    d = dq_symbols(True)
    turn = {d["i_sd"]: -7, d["i_sq"]: 4, d["i_f"]: 3, d["di_sd"]: 0, d["di_sq"]: 30, d["di_f"]: 0, m.sym("omega"): 0}
    assert sp.nsimplify(derive.sm_delta("wrsm").xreplace(m.numeric_substitution()).xreplace(turn)) != 0
