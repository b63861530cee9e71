"""Section 2.3: DC machines, derived by the engine and compared with the print."""

from __future__ import annotations

import sympy as sp

from driveobs.machines import get_machine
from driveobs.studies.paper import derive, reference
from driveobs.studies.paper.compare import compare


def test_pm_dc_matrix_kalman_and_determinant() -> None:
    m = get_machine("pm_dc")
    assert compare(derive.pm_dc_matrix(), reference.pm_dc_matrix(m), m).matched
    O, rank = derive.pm_dc_kalman()
    assert rank == 3 and compare(O, reference.pm_dc_matrix(m), m).matched
    assert compare(derive.pm_dc_determinant(), reference.pm_dc_determinant(m), m).matched


def test_series_dc_lie_derivatives_and_determinant() -> None:
    m = get_machine("series_dc")
    assert compare(derive.series_dc_lie(), reference.series_dc_lie(m), m).matched
    assert compare(derive.series_dc_determinant(), reference.series_dc_determinant(m), m).matched
    assert derive.series_dc_singular() == ("i_a = 0",)


def test_series_dc_matrix_misprint_and_correct_form() -> None:
    """Erratum 1 (docs/errata.md): entry (3,1) of O_y^SDC drops the friction term."""
    m = get_machine("series_dc")
    derived = derive.series_dc_matrix()
    printed = reference.series_dc_matrix(m)
    comp = compare(derived, printed, m)
    assert comp.mismatches == ((3, 1),)
    i_a, Omega, T_l = m.syms("i_a Omega T_l")
    R, L, K, J, f_v = m.syms("R L K J f_v")
    correct = (R + K * Omega) ** 2 / L**2 - K * (3 * K * i_a**2 - T_l - f_v * Omega) / (J * L)
    assert sp.simplify(m.expand(derived[2, 0] - correct)) == 0
    corrected = printed.copy()
    corrected[2, 0] = correct
    assert compare(derived, corrected, m).matched
