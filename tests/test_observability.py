"""The observability engine on models outside the paper: Kalman criterion, known rank deficits, the
agreement of the symbolic Lie derivatives with the Taylor jets, point-wise ranks."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from driveobs import AnalysisError, Model, Parameter
from driveobs.machines import get_machine
from driveobs.modelfile import model_from_toml
from driveobs.observability.lie import input_derivative, lie_derivatives
from driveobs.observability.matrix import kalman_criterion, observability_matrix, parse_rows
from driveobs.observability.rank import generic_rank, rank_at
from driveobs.observability.taylor import program_for, taylor_jets


def _lti(A: np.ndarray, C: np.ndarray, name: str = "lti") -> Model:
    n = A.shape[0]
    xs = [f"x{i}" for i in range(n)]
    dyn = {xs[i]: " + ".join(f"({A[i, j]})*{xs[j]}" for j in range(n)) + " + u" * (i == 0) for i in range(n)}
    outs = {f"y{k}": " + ".join(f"({C[k, j]})*{xs[j]}" for j in range(n)) for k in range(C.shape[0])}
    return model_from_toml(
        '[model]\nname = "' + name + '"\nstates = [' + ", ".join(f'"{x}"' for x in xs) + ']\ninputs = ["u"]\n'
        "[dynamics]\n"
        + "\n".join(f'{k} = "{v}"' for k, v in dyn.items())
        + "\n[outputs]\n"
        + "\n".join(f'{k} = "{v}"' for k, v in outs.items())
        + "\n"
    )


@pytest.mark.parametrize("seed", range(6))
def test_generic_rank_equals_kalman_rank_for_linear_systems(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6))
    A = rng.integers(-3, 4, size=(n, n)).astype(float)
    C = rng.integers(-2, 3, size=(1, n)).astype(float)
    if seed % 2:  # make some of them unobservable: a state that feeds nothing and is not measured
        A[:, -1] = 0
        C[:, -1] = 0
    m = _lti(A, C)
    kal = kalman_criterion(m)
    assert kal is not None
    O, kalman_rank = kal
    assert kalman_rank == np.linalg.matrix_rank(np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(n)]))
    g = generic_rank(m)
    assert g.rank == kalman_rank
    assert g.observable == (kalman_rank == n)
    # the symbolic observability matrix of a linear model is the Kalman matrix
    assert sp.simplify(observability_matrix(m).matrix - O) == sp.zeros(n, n)


def test_known_rank_deficit() -> None:
    """Two parallel integrators measured as a sum: x1 and x2 cannot be told apart; rank 2 of 3."""
    m = Model.build(
        "parallel",
        states=["x1", "x2", "a"],
        dynamics={"x1": "-a*x1", "x2": "-a*x2", "a": "0"},
        outputs={"y": "x1 + x2"},
        parameters=[],
    )
    g = generic_rank(m)
    assert g.rank == 2 and not g.observable
    assert g.profile == (1, 2, 2)


def test_rank_stalls_then_grows_at_a_point() -> None:
    """y = x1, dx1/dt = x2^2, dx2/dt = 1: at x2 = 0 the order-1 row vanishes, the order-2 row does not."""
    m = Model.build(
        "stall", states=["x1", "x2"], dynamics={"x1": "x2**2", "x2": "1"}, outputs={"y": "x1"}, parameters=[]
    )
    at_n_minus_1 = rank_at(m, {"x1": 0.0, "x2": 0.0})
    assert at_n_minus_1.rank == 1 and at_n_minus_1.orders_tried == 1
    further = rank_at(m, {"x1": 0.0, "x2": 0.0}, order=2)
    assert further.rank == 2 and further.order == 2 and further.profile == (1, 1, 2)


@pytest.mark.parametrize("name", ["series_dc", "wrsm", "ipmsm", "im", "im_speed", "wrsm_mech"])
def test_taylor_jets_equal_symbolic_lie_derivatives(name: str) -> None:
    """Two independent engines: the Jacobians of the symbolic L_f^k h equal the jets' gradients."""
    m = get_machine(name)
    K = 2
    rng = np.random.default_rng(3)
    x = {v.name: float(rng.uniform(0.5, 1.5) * v.nominal) for v in m.states}
    u = {v.name: float(rng.uniform(0.5, 1.5) * v.nominal) for v in m.inputs}
    du = {input_derivative(v.symbol, k).name: float(rng.normal()) for v in m.inputs for k in (1, 2)}
    values = {**x, **u, **du}
    ud = np.array([[values[input_derivative(v.symbol, k).name] for k in range(K + 1)] for v in m.inputs])
    jets = taylor_jets(program_for(m), np.array(list(x.values())), ud, m.parameter_array(), K)
    sub = {m.sym(k): v for k, v in {**x, **u}.items()}
    sub.update(
        {input_derivative(v.symbol, k): values[input_derivative(v.symbol, k).name] for v in m.inputs for k in (1, 2)}
    )
    sub.update({s: float(v) for s, v in m.numeric_substitution().items()})
    lies = lie_derivatives(m, K)
    for k in range(K + 1):
        sym = np.array(lies[k].jacobian(m.x).xreplace(sub).evalf(), dtype=float)
        val = np.array(lies[k].xreplace(sub).evalf(), dtype=float).ravel()
        np.testing.assert_allclose(jets.gradients[k], sym, rtol=1e-9, atol=1e-9 * np.abs(sym).max())
        np.testing.assert_allclose(jets.values[k], val, rtol=1e-9, atol=1e-9 * np.abs(val).max())


def test_im_second_lie_derivative_contains_the_voltage_derivative() -> None:
    m = get_machine("im")
    L2 = lie_derivatives(m, 2)[2]
    assert L2[0].has(input_derivative(m.sym("v_sa"), 1))
    assert not lie_derivatives(m, 2, constant_inputs=True)[2][0].has(input_derivative(m.sym("v_sa"), 1))


def test_generic_rank_with_unknown_parameters_is_fast_path_and_reports_probability() -> None:
    g = generic_rank(get_machine("im").augment_parameters())
    assert g.n == 13 and g.method == "exact mod P"
    assert g.rank == 11  # stator currents cannot separate every IM parameter (known flux/inductance scaling)
    assert 0 < g.error_probability < 1e-6


@pytest.mark.parametrize(
    "name, point, expect",
    [
        ("series_dc", {"i_a": 0.0, "Omega": 10.0, "T_l": 1.0, "v": 5.0}, 2),
        ("series_dc", {"i_a": 3.0, "Omega": 10.0, "T_l": 1.0, "v": 5.0}, 3),
        ("spmsm", {"i_sa": 3.0, "i_sb": 1.0, "omega": 0.0, "theta": 0.3, "v_sa": 1.0, "v_sb": 0.0}, 3),
        ("spmsm", {"i_sa": 3.0, "i_sb": 1.0, "omega": 50.0, "theta": 0.3, "v_sa": 1.0, "v_sb": 0.0}, 4),
    ],
)
def test_rank_at_points_where_the_determinant_vanishes_or_not(name: str, point: dict[str, float], expect: int) -> None:
    r = rank_at(get_machine(name), point)
    assert r.rank == expect
    if expect < r.n:
        assert r.sigma_min < 1e-10 * r.sigma_max and r.condition_number > 1e10
    else:
        assert r.sigma_min > 1e-6 and np.isfinite(r.condition_number)


def test_point_must_name_every_state_and_input() -> None:
    m = get_machine("series_dc")
    with pytest.raises(AnalysisError, match="state 'T_l'"):
        rank_at(m, {"i_a": 1.0, "Omega": 1.0, "v": 1.0})
    with pytest.raises(AnalysisError, match="input 'v'"):
        rank_at(m, {"i_a": 1.0, "Omega": 1.0, "T_l": 0.0})
    with pytest.raises(AnalysisError, match="'bogus'"):
        rank_at(m, {"i_a": 1.0, "Omega": 1.0, "T_l": 0.0, "v": 1.0, "bogus": 2.0})


def test_row_selection_errors() -> None:
    m = get_machine("wrsm")
    with pytest.raises(AnalysisError, match="'i_x' is not an output"):
        parse_rows("i_sa:0 i_x:1", m)
    with pytest.raises(AnalysisError, match="not an integer"):
        parse_rows("i_sa:one", m)


def test_exact_engine_handles_transcendental_functions() -> None:
    """A pendulum (sin) measured by its angle: observable; with the exact arithmetic."""
    m = Model.build(
        "pendulum",
        states=["phi", "w"],
        dynamics={"phi": "w", "w": "-g*sin(phi) - b*w"},
        outputs={"y": "phi"},
        parameters=[Parameter("g", 9.81), Parameter("b", 0.1)],
    )
    g = generic_rank(m)
    assert g.method == "exact mod P" and g.rank == 2
    # measured by its speed only, the pendulum is still observable except where cos(phi) = 0 ... generically 2
    assert generic_rank(m.with_outputs({"y": "w"}, replace_all=True)).rank == 2


def test_eliminate_inputs_turns_the_dynamics_into_the_output_derivatives() -> None:
    """With u solved from dy/dt = a(x) + B(x) u, the model's own dI/dt becomes the symbol dI."""
    from driveobs.observability.determinant import eliminate_inputs

    m = get_machine("wrsm")
    for k, name in enumerate(("i_sa", "i_sb", "i_f")):
        assert sp.simplify(eliminate_inputs(m.f[k], m) - sp.Symbol(f"d{name}", real=True)) == 0


def test_rotor_frame_of_a_theta_dependent_expression_is_refused() -> None:
    from driveobs.observability.determinant import rotor_frame

    m = get_machine("spmsm")
    i_sa, i_sb = m.syms("i_sa i_sb")
    # |i|^2 is rotation invariant; i_sa alone is not
    i_sd, i_sq = sp.symbols("i_sd i_sq", real=True)
    assert sp.simplify(rotor_frame(i_sa**2 + i_sb**2, m) - (i_sd**2 + i_sq**2)) == 0
    with pytest.raises(AnalysisError, match="not theta-free"):
        rotor_frame(i_sa, m)


def test_singular_sets_read_like_the_paper() -> None:
    from driveobs.observability.determinant import singular_set
    from driveobs.studies.paper import derive

    sy = get_machine("syrm")
    ss = singular_set(derive.sm_delta("syrm"), sy)
    assert ss.conditions == ("omega = -(di_sd*i_sq - di_sq*i_sd)/(i_sd**2 + i_sq**2)",)
    assert ss.parameter_conditions == ("L_q = L_d",)  # a non-salient rotor has no reluctance torque to see
    spm = get_machine("spmsm")
    ss = singular_set(derive.sm_delta("spmsm"), spm)
    assert ss.conditions == ("omega = 0",) and [str(f) for f, _ in ss.nonvanishing] == ["psi_r"]


@pytest.mark.parametrize(
    "name", ["pm_dc", "series_dc", "wrsm", "hesm_mech", "ipmsm", "spmsm", "syrm", "im", "im_speed"]
)
def test_rational_and_modular_arithmetic_agree(name: str) -> None:
    """Exact fractions at random rational points and integers modulo 2^31-1 give the same rank profile."""
    m = get_machine(name)
    for constant in (False, True):
        a = generic_rank(m, arithmetic="rational", constant_inputs=constant)
        b = generic_rank(m, constant_inputs=constant)
        assert a.profile == b.profile and a.method == "exact rational" and b.method == "exact mod P"
        assert a.error_probability < 1e-6


def test_jets_of_tanh_atan2_abs_equal_the_symbolic_lie_derivatives() -> None:
    """Every function the engine accepts is evaluated by the jets as sympy differentiates it."""
    x1, x2, x3 = sp.symbols("x1 x2 x3", real=True)
    m = Model.build(
        "functions",
        states=["x1", "x2", "x3"],
        dynamics={
            "x1": sp.tanh(x2) + sp.atan2(x3, x1),
            "x2": sp.Abs(x1 - x3) * x2 + sp.exp(2 * x3) + sp.tan(x1),
            "x3": x1 * sp.atan(x2) - sp.exp(-x1) + sp.log(1 + x2**2),
        },
        outputs={"y": x1 + sp.Abs(x2)},
        parameters=[],
    )
    K = 3
    x = np.array([0.7, -1.3, 0.4])
    jets = taylor_jets(program_for(m), x, np.zeros((0, K + 1)), np.zeros(0), K)
    sub = dict(zip(m.x, x))
    for k, L in enumerate(lie_derivatives(m, K)):
        sym = np.array(L.jacobian(m.x).xreplace(sub).evalf(), dtype=float)
        val = np.array(L.xreplace(sub).evalf(), dtype=float).ravel()
        np.testing.assert_allclose(jets.gradients[k], sym, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(jets.values[k], val, rtol=1e-10, atol=1e-12)
    assert program_for(m).exact and generic_rank(m).rank == 3


def test_canonical_form_makes_identities_visible() -> None:
    from driveobs.observability.canonical import canonical

    x, p, k = sp.symbols("x p k", real=True)
    assert canonical(-k * x + sp.exp(x + p) - sp.exp(x) * sp.exp(p)) == -k * x
    assert canonical(sp.sin(x + p) - sp.sin(x) * sp.cos(p) - sp.cos(x) * sp.sin(p)) == 0
    assert canonical(x * (sp.log(x * p) - sp.log(x) - sp.log(p))) == 0
    t = canonical(sp.tanh(x))
    assert not t.has(sp.tanh) and sp.simplify(t - sp.tanh(x).rewrite(sp.exp)) == 0


def test_kernel_names_the_symmetry_of_two_parallel_integrators() -> None:
    from driveobs.observability.rank import generic_kernel

    m = Model.build(
        "parallel",
        states=["x1", "x2", "a"],
        dynamics={"x1": "-a*x1", "x2": "-a*x2", "a": "0"},
        outputs={"y": "x1 + x2"},
        parameters=[],
    )
    ker = generic_kernel(m, generic_rank(m))
    # the kernel is d/dx1 - d/dx2: a translation of x1 against x2 (constant direction)
    assert ker.dimension == 1 and ker.unobservable == ("x1", "x2") and ker.basis == (("x1", "x2"),)
    assert ker.symmetries == ("translation x1 -> x1 + (-1)*t, x2 -> x2 + (1)*t",) or ker.symmetries == (
        "translation x1 -> x1 + (1)*t, x2 -> x2 + (-1)*t",
    )


def test_models_outside_the_exact_arithmetic_get_a_high_precision_rank_and_kernel() -> None:
    """sqrt is not a function of the exact engine: the rank and the kernel come from 100-digit floating
    point; x2' = 0, y' = -k y + p sqrt(x2): the scaling x2 -> lambda^2 x2, p -> p/lambda is invisible."""
    from driveobs.observability.rank import generic_kernel

    m = Model.build(
        "sqrt",
        states=["x1", "x2"],
        dynamics={"x1": "-k*x1 + p*sqrt(x2)", "x2": "0"},
        outputs={"y": "x1"},
        parameters=[Parameter("p", 1.3), Parameter("k", 0.5)],
    ).augment_parameters()
    g = generic_rank(m)
    assert g.method.startswith("float, 100 digits") and "sqrt" in g.method and g.rank == 3
    ker = generic_kernel(m, g)
    assert ker.method.startswith("float") and ker.unobservable == ("x2", "p")
