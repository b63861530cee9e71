"""Section 3: synchronous machines, derived by the engine and compared with the print."""

from __future__ import annotations

import pytest
import sympy as sp

from driveobs.machines import get_machine
from driveobs.observability.conditions import observability_vector, wrsm_approximation_factor
from driveobs.paper import derive, reference
from driveobs.paper.compare import compare, is_zero_numeric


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
    assert compare(derive.sm_omega_identity(machine), sp.Integer(0), get_machine(machine)).matched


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
