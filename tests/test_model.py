"""The Model: validation at construction, immutability and variants."""

from __future__ import annotations

import dataclasses

import pytest
import sympy as sp

from driveobs import Model, ModelError, Parameter, Variable
from driveobs.machines import MACHINES, get_machine


def _dc(**over: object) -> Model:
    kw: dict[str, object] = dict(
        states=["i_a", "Omega", "T_l"],
        inputs=["v"],
        dynamics={"i_a": "(v - R*i_a - K*i_a*Omega)/L", "Omega": "(K*i_a**2 - T_l - f_v*Omega)/J", "T_l": "0"},
        outputs=["i_a"],
        parameters=[Parameter(n, v) for n, v in [("R", 0.5), ("L", 0.01), ("K", 0.05), ("J", 0.01), ("f_v", 1e-4)]],
    )
    kw.update(over)
    return Model.build("series_dc", **kw)  # type: ignore[arg-type]


def test_unknown_symbol_is_named_with_its_equation() -> None:
    with pytest.raises(ModelError, match=r"dynamics of 'Omega'.*unknown symbol 'B'"):
        _dc(dynamics={"i_a": "v/L", "Omega": "B*Omega", "T_l": "0"})


def test_state_without_dynamics_is_refused() -> None:
    with pytest.raises(ModelError, match="state 'T_l' has no dynamics"):
        _dc(dynamics={"i_a": "v/L", "Omega": "0"})


def test_duplicate_names_are_refused() -> None:
    with pytest.raises(ModelError, match="duplicate name 'R'"):
        _dc(inputs=["v", "R"])


def test_output_may_not_use_inputs() -> None:
    with pytest.raises(ModelError, match=r"output 'y'.*input 'v'"):
        _dc(outputs={"y": "i_a + v"})


@pytest.mark.parametrize("value", ["0.5", None, [1.0], float("nan"), True])
def test_non_numeric_parameter_is_refused(value: object) -> None:
    with pytest.raises(ModelError, match="parameter 'R'"):
        Parameter("R", value)  # type: ignore[arg-type]


def test_constraint_is_checked_and_carried_as_assumption() -> None:
    with pytest.raises(ModelError, match="not positive"):
        Parameter("R", -1.0, constraint="positive")
    p = Parameter("R", 1.0, constraint="positive")
    assert p.symbol.is_positive


def test_model_is_immutable_and_variants_are_new_models() -> None:
    m = _dc()
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.name = "x"  # type: ignore[misc]
    m2 = m.with_parameters(R=2.0)
    assert m.parameter("R").value == 0.5 and m2.parameter("R").value == 2.0
    with pytest.raises(ModelError, match="not positive"):
        get_machine("pm_dc").with_parameters(R_a=-1.0)
    m3 = m.with_outputs(["Omega"])
    assert m3.output_names == ("i_a", "Omega") and m.output_names == ("i_a",)


def test_substitute_removes_the_parameter() -> None:
    ip = get_machine("ipmsm")
    sym = ip.substitute({"L_q": ip.sym("L_d")}, name="ipmsm_nonsalient")
    assert "L_q" not in sym.parameter_names
    assert all(not e.has(ip.sym("L_q")) for e in sym.f)
    with pytest.raises(ModelError, match="cannot substitute the state"):
        ip.substitute({"theta": 0})


def test_augment_parameters_makes_constant_states() -> None:
    m = get_machine("series_dc").augment_parameters(["K", "J"])
    assert m.state_names[-2:] == ("K", "J")
    assert m.f[-1] == 0 and m.f[-2] == 0
    # derived quantities were expanded: L and R are gone, L_a etc. remain parameters
    assert not m.derived and "L_a" in m.parameter_names


@pytest.mark.parametrize("name", list(MACHINES))
def test_library_models_validate_and_use_only_declared_symbols(name: str) -> None:
    m = get_machine(name)
    declared = set(m.symbol_map.values())
    for e in list(m.f) + list(m.h):
        assert e.free_symbols <= declared
    assert len(m.f) == m.n
    assert all(isinstance(v, Variable) for v in m.states)


def test_scaled_im_is_the_change_of_variables_of_ss_im() -> None:
    from driveobs.studies.paper.derive import im_scaled_model_check

    assert im_scaled_model_check() == sp.zeros(6, 1)


def test_wrsm_stationary_frame_equations_are_the_inductance_form() -> None:
    """ss_sm: L(theta) dI/dt = V - R_eq I with the paper's L(theta) (L_0 + L_2 cos 2theta ...)."""
    from driveobs.studies.paper.compare import is_zero_numeric
    from driveobs.studies.paper.reference import wrsm_inductance

    m = get_machine("wrsm")
    L = wrsm_inductance(m)
    theta, omega = m.syms("theta omega")
    I = sp.Matrix(m.syms("i_sa i_sb i_f"))
    V = sp.Matrix(m.syms("v_sa v_sb v_f"))
    R_eq = sp.diag(*m.syms("R_s R_s R_f")) + L.diff(theta) * omega
    residual = L * sp.Matrix(m.f[:3]) - (V - R_eq * I)
    assert all(is_zero_numeric(e, m) for e in residual)
