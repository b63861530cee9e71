"""Section 4: the induction machine, derived by the engine and compared with the print."""

from __future__ import annotations

import numpy as np
import sympy as sp

from driveobs.machines import get_machine
from driveobs.observability.conditions import induction_conditions, unobservability_line
from driveobs.studies.paper import derive, reference
from driveobs.studies.paper.compare import compare


def test_matrix_and_determinant_with_speed() -> None:
    m = get_machine(derive.IM_SCALED_SPEED)
    assert compare(derive.im_matrix_y1(), reference.im_scaled_matrix_y1(m), m).matched
    assert compare(derive.im_delta_y1(), reference.im_delta_y1(m), m).matched


def test_lie_derivatives_without_speed() -> None:
    m = get_machine(derive.IM_SCALED)
    assert compare(derive.im_scaled_lie(), reference.im_scaled_lie(m, derive.im_domega(m)), m).matched


def test_matrix_without_speed_misprint_and_correct_form() -> None:
    """Erratum 2 (docs/errata.md): f21 = 2 omega psi~_rb + (a-b) i~_sa - (a - 2/tau_r) psi~_ra."""
    m = get_machine(derive.IM_SCALED)
    derived = derive.im_matrix_y2()
    printed = reference.im_scaled_matrix_y2(m, derive.im_domega(m))
    assert compare(derived, printed, m).mismatches == ((6, 5),)
    a, b, tau_r = m.syms("a b tau_r")
    ia, pa, pb, w = m.syms("it_sa psit_ra psit_rb omega_e")
    f21 = 2 * w * pb + (a - b) * ia - (a - 2 / tau_r) * pa
    assert sp.simplify(m.expand(derived[5, 4] - f21)) == 0
    corrected = printed.copy()
    corrected[5, 4] = f21
    assert compare(derived, corrected, m).matched


def test_delta_im_and_arctan_condition() -> None:
    """eq. delta_im, and Delta_y2 = p k_r^2/(J tau_r^2) (1 + tau_r^2 omega_e^2)|Psi_r|^2 (arctan condition)."""
    m = get_machine(derive.IM_SCALED)
    k_r = m.sym("k_r")
    f = dict(zip(m.state_names, m.f))
    psi = sp.Matrix([m.sym("psit_ra") / k_r, m.sym("psit_rb") / k_r])
    dpsi = sp.Matrix([f["psit_ra"] / k_r, f["psit_rb"] / k_r])
    assert compare(derive.im_delta_y2(), reference.im_delta_y2(m, psi, dpsi, derive.im_domega(m)), m).matched
    im = get_machine(derive.IM)
    ratio = derive.im_arctan_ratio()
    tau_r, J, p = im.syms("tau_r J p")
    assert compare(ratio, p * im.sym("k_r") ** 2 / (J * tau_r**2), im).matched
    assert not ratio.free_symbols & (set(im.x) | set(im.u))


def test_unobservability_line() -> None:
    """The paper's slope -R_r/(p psi_rd^2) with its torque (model im_paper); with the physical torque
    T_m = 3/2 p k_r (psi x i) (model im) the same slip gives the slope -2/3 R_r/(p psi_rd^2)."""
    im = get_machine(derive.IM)
    line = derive.im_line()
    assert compare(line.slope, reference.im_unobservability_slope(im, line.psi_rd), im).matched
    # numerically, on the appendix machine: a generator-mode line in quadrants II and IV
    ul = unobservability_line(induction_conditions(im))
    w = ul.omega_e(np.array([-10.0, 10.0]), 0.03, im.parameter_values)
    assert w[0] > 0 > w[1]
    np.testing.assert_allclose(w, -im.parameter("R_r").value / 4.0 * np.array([-10.0, 10.0]) / 0.03**2)
    phys = get_machine("im")
    ul_phys = unobservability_line(induction_conditions(phys))
    T = np.array([-10.0, 10.0])
    np.testing.assert_allclose(ul_phys.omega_e(1.5 * T, 0.03, phys.parameter_values), w, rtol=1e-12)
    assert compare(derive.im_line("im").slope, sp.Rational(2, 3) * line.slope, phys).matched


def test_line_is_where_the_flux_stands_still_in_both_conventions() -> None:
    """On the line the rotor flux does not turn (omega_s = 0), at any point of it and in both conventions:
    pick a torque, put the speed on the line, solve the q current from the model's own torque."""
    for name in ("im", "im_paper"):
        m = get_machine(name)
        cond = induction_conditions(m)
        line = unobservability_line(cond)
        vals = m.parameter_values
        psi_rd, T_m = 0.03, 7.0
        w = float(line.omega_e(T_m, psi_rd, vals))
        i_sb = sp.Symbol("i_sb", real=True)
        torque = m.expand(cond.T_m).xreplace(m.numeric_substitution())
        sol = sp.solve(
            sp.Eq(
                torque.xreplace(
                    {m.sym("psi_ra"): psi_rd, m.sym("psi_rb"): 0, m.sym("i_sa"): 300.0, m.sym("i_sb"): i_sb}
                ),
                T_m,
            ),
            i_sb,
        )
        out = cond.numeric()(
            {
                "i_sa": 300.0,
                "i_sb": float(sol[0]),
                "psi_ra": psi_rd,
                "psi_rb": 0.0,
                "omega_e": w,
                "T_r": 0.0,
                "v_sa": 0.0,
                "v_sb": 0.0,
            }
        )
        assert abs(out["omega_s"]) < 1e-9 * abs(w), name


def test_indicator_vanishes_on_the_dc_steady_state_at_the_line() -> None:
    """At a DC (zero-frequency) steady state the flux is still, so omega_s = 0, and with a constant
    speed the arctan term is 0: the condition and the determinant vanish together."""
    im = get_machine("im")  # the physical torque: the DC steady state does not depend on the convention
    cond = induction_conditions(im).numeric()
    # DC steady state: psi = M i (flux at rest in the stator frame only if omega_e*tau_r... pick omega_e = 0)
    M = im.parameter("M").value
    sig = {
        "i_sa": 100.0,
        "i_sb": 0.0,
        "psi_ra": M * 100.0,
        "psi_rb": 0.0,
        "omega_e": 0.0,
        "T_r": 0.0,
        "v_sa": im.parameter("R_s").value * 100.0,
        "v_sb": 0.0,
    }
    out = cond(sig)
    assert abs(out["omega_s"]) < 1e-9 and abs(out["condition"]) < 1e-9 and abs(out["delta_y2"]) < 1e-6 * 1e22
