"""Numeric observability measures along trajectories (compiled Taylor jets) and the empirical Gramian.

The compiled interpreter must reproduce the Python reference (:func:`taylor_jets`, :func:`rank_at`); the
measures must collapse exactly where the symbolic determinants vanish (and not elsewhere); at the induction
machine's DC steady state the least observable direction must be the tangent of the family of equilibria,
found here from the model's own equations; the empirical Gramian of a linear system must be its analytic
observability Gramian.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm

from driveobs import AnalysisError, Model, Parameter
from driveobs.kernels import compile_model
from driveobs.machines import get_machine
from driveobs.observability.conditions import induction_conditions
from driveobs.observability.determinant import determinant, rotor_frame_determinant
from driveobs.observability.gramian import empirical_gramian, sliding_gramians
from driveobs.observability.lie import input_derivative_name
from driveobs.observability.matrix import observability_matrix
from driveobs.observability.measures import (
    input_derivatives,
    measures_along,
    measures_at,
    name_direction,
    observability_matrices,
    program_arrays,
    rotating_derivatives,
)
from driveobs.observability.rank import rank_at
from driveobs.observability.taylor import program_for, taylor_jets
from driveobs.recording import Recording

MACHINES = ["im", "im_speed", "im_scaled", "wrsm", "hesm", "ipmsm", "spmsm", "syrm", "wrsm_mech", "series_dc", "pm_dc"]


def _toy() -> Model:
    """Every node kind of the Taylor engine: sin/cos, exp, log, a rational power, a division by a state."""
    return Model.build(
        "toy",
        states=["x1", "x2", "x3"],
        inputs=["u"],
        dynamics={
            "x1": "a*sin(x2) + u/(1 + x1**2)",
            "x2": "exp(-x3)*x1 - log(2 + x2**2)",
            "x3": "sqrt(1 + x1**2) - u*x3",
        },
        outputs={"y": "x1 + x3**2"},
        parameters=[Parameter("a", 0.7)],
    )


def _random_points(model: Model, rng: np.random.Generator, N: int, K: int) -> tuple[np.ndarray, np.ndarray]:
    nominal = np.array([v.nominal for v in model.states])
    X = nominal * rng.uniform(-1.0, 1.0, size=(N, model.n))
    unom = np.array([v.nominal for v in model.inputs]) if model.inputs else np.zeros(0)
    UD = rng.uniform(-1.0, 1.0, size=(N, len(model.inputs), K + 1)) * unom[None, :, None]
    UD *= (50.0 ** np.arange(K + 1))[None, None, :]  # derivatives of a signal of about 50 rad/s
    return X, UD


def _point(model: Model, x: np.ndarray, ud: np.ndarray) -> dict[str, float]:
    pt = {v.name: float(x[i]) for i, v in enumerate(model.states)}
    for j, v in enumerate(model.inputs):
        for k in range(ud.shape[1]):
            pt[input_derivative_name(v.name, k)] = float(ud[j, k])
    return pt


# ---------------------------------------------------------------------------------------------- reference
@pytest.mark.parametrize("name", [*MACHINES, "toy"])
def test_compiled_jets_equal_the_python_reference(name: str) -> None:
    model = _toy() if name == "toy" else get_machine(name)
    rng = np.random.default_rng(7)
    K = model.n - 1
    X, UD = _random_points(model, rng, 40, K)
    if name == "toy":
        X = rng.uniform(0.2, 1.5, size=X.shape)
    O = observability_matrices(model, X, UD)
    program = program_for(model)
    params = model.expand_derived().parameter_array()
    for s in range(X.shape[0]):
        ref = taylor_jets(program, X[s], UD[s], params, K).matrix()
        scale = np.max(np.abs(ref), axis=1, keepdims=True)
        scale[scale == 0] = 1.0
        np.testing.assert_allclose(O[s] / scale, ref / scale, rtol=0, atol=1e-11)


def test_rewriting_folds_the_parameter_scalings() -> None:
    """Only the genuinely nonlinear operations of the induction machine remain state-dependent nodes."""
    arr = program_arrays(program_for(get_machine("im")))
    state_nodes = arr.cls == 2
    muls = np.sum(state_nodes & (arr.kind == 5))
    assert muls == 6  # omega_e psi (2 x 2) and the torque's i psi (2): the bilinear terms of eq. ss_im
    assert arr.n_slots < 25


@pytest.mark.parametrize("name", ["im", "wrsm", "ipmsm", "series_dc", "hesm"])
def test_measures_equal_rank_at_at_random_points(name: str) -> None:
    model = get_machine(name)
    rng = np.random.default_rng(11)
    K = model.n - 1
    X, UD = _random_points(model, rng, 24, K)
    meas = measures_at(model, X, UD)
    for s in range(X.shape[0]):
        ref = rank_at(model, _point(model, X[s], UD[s]))
        sv = np.array(ref.singular_values)
        np.testing.assert_allclose(meas.singular_values[s], sv, rtol=1e-9, atol=1e-13 * sv[0])
        assert meas.rank[s] == ref.rank
        assert meas.column_scale == ref.column_scale
        assert meas.row_scaling == ref.row_scaling
    # one sample at a time, and in one or two threads, the same numbers
    one = measures_at(model, X[3], UD[3])
    np.testing.assert_allclose(one.singular_values[0], meas.singular_values[3], rtol=1e-12)
    two = measures_at(model, np.repeat(X, 20, axis=0), np.repeat(UD, 20, axis=0), threads=2)
    np.testing.assert_allclose(two.singular_values[::20], meas.singular_values, rtol=1e-11, atol=1e-15)


def test_row_selection_matches_rank_at() -> None:
    model = get_machine("wrsm")
    rows = "i_sa:0 i_sb:0 i_f:0 i_sa:1 i_sb:1"
    rng = np.random.default_rng(3)
    X, UD = _random_points(model, rng, 10, 1)
    meas = measures_at(model, X, UD, rows=rows)
    assert meas.rows == tuple(rows.split()) and meas.order == 1
    for s in range(10):
        ref = rank_at(model, _point(model, X[s], UD[s]), rows=observability_matrix(model, rows).rows)
        np.testing.assert_allclose(meas.singular_values[s], ref.singular_values, rtol=1e-9, atol=1e-14)


def test_the_least_observable_direction_is_a_null_vector() -> None:
    """The direction is the right singular vector of sigma_min: the scaled matrix maps it to sigma_min."""
    model = get_machine("im")
    rng = np.random.default_rng(5)
    X, UD = _random_points(model, rng, 8, 5)
    O = observability_matrices(model, X, UD)
    meas = measures_at(model, X, UD)
    D = np.array(meas.column_scale)
    for s in range(8):
        A = O[s] * D
        A = A / np.linalg.norm(A, axis=1, keepdims=True)
        v = meas.direction[s]
        assert np.linalg.norm(v) == pytest.approx(1.0, rel=1e-12)
        assert np.linalg.norm(A @ v) == pytest.approx(meas.sigma_min[s], rel=1e-8, abs=1e-14)


# ---------------------------------------------------------------------------------------------- singular sets
def _ratio(model: Model, X: np.ndarray, UD: np.ndarray) -> np.ndarray:
    m = measures_at(model, X, UD)
    return np.asarray(m.sigma_min / m.sigma_max)


def test_spmsm_collapses_at_standstill_and_not_at_speed() -> None:
    """Delta = psi_r^2 omega / L_0^2 (eq. delta_spmsm): zero at standstill, for any currents and voltages."""
    model = get_machine("spmsm")
    det = rotor_frame_determinant(observability_matrix(model, "i_sa:0 i_sb:0 i_sa:1 i_sb:1"))
    delta = sp.lambdify([model.sym("omega")], model.expand(det).xreplace(model.numeric_substitution()))
    rng = np.random.default_rng(1)
    X, UD = _random_points(model, rng, 200, model.n - 1)
    still = X.copy()
    still[:, model.state_names.index("omega")] = 0.0
    moving = X.copy()
    moving[:, model.state_names.index("omega")] = rng.choice([-1, 1], 200) * rng.uniform(20.0, 200.0, 200)
    assert delta(0.0) == 0 and abs(delta(20.0)) > 0
    assert np.all(_ratio(model, still, UD) < 1e-12)
    assert np.all(measures_at(model, still, UD).rank == model.n - 1)
    assert np.all(_ratio(model, moving, UD) > 1e-4)
    # the direction that is lost at standstill is the position
    d = measures_at(model, still[:5], UD[:5])
    assert all(d.direction_name(k) == "mostly theta" for k in range(5))


def test_series_dc_collapses_at_zero_current_and_not_elsewhere() -> None:
    """Delta = -K^2 i_a^2 / (J L^2) (section 2.3.2): zero at i_a = 0 only."""
    model = get_machine("series_dc")
    det = model.expand(determinant(observability_matrix(model)))
    fn = sp.lambdify([model.sym("i_a")], det.xreplace(model.numeric_substitution()))
    rng = np.random.default_rng(2)
    X, UD = _random_points(model, rng, 200, 2)
    zero = X.copy()
    zero[:, 0] = 0.0
    some = X.copy()
    some[:, 0] = rng.choice([-1, 1], 200) * rng.uniform(1.0, 10.0, 200)
    assert fn(0.0) == 0 and fn(1.0) != 0
    assert np.all(_ratio(model, zero, UD) < 1e-12)
    assert np.all(_ratio(model, some, UD) > 1e-5)


def _im_dc_equilibrium(model: Model, v: np.ndarray, omega_e: float) -> np.ndarray:
    """A DC equilibrium ``f(x, v) = 0`` at the speed ``omega_e``, by Newton on the model's kernels (the row of
    the constant resistant torque, identically zero, is replaced by ``omega_e - omega_e0 = 0``)."""
    k = compile_model(model)
    jr, jw = model.state_names.index("T_r"), model.state_names.index("omega_e")
    x = np.array([v.nominal for v in model.states])
    x[jw] = omega_e
    for _ in range(50):
        F = k.f(x, v, k.params)
        A = k.dfdx(x, v, k.params)
        F[jr], A[jr, :], A[jr, jw] = x[jw] - omega_e, 0.0, 1.0
        dx = np.linalg.solve(A, -F)
        x = x + dx
        if np.max(np.abs(dx) / np.array([s.nominal for s in model.states])) < 1e-15:
            break
    assert np.max(np.abs(k.f(x, v, k.params)[:5] / np.array([1e6, 1e6, 1e2, 1e2, 1e4]))) < 1e-12
    return x


def test_im_collapses_at_zero_stator_frequency_and_not_at_5_hz() -> None:
    model = get_machine("im")
    cond = induction_conditions(model).numeric()
    K = model.n - 1
    # DC voltages (omega_s = 0): equilibria at several speeds
    for v, w in (((0.9, 0.0), -1.5), ((0.5, -0.7), 0.0), ((-0.9, 0.3), 3.0)):
        u = np.array(v)
        x = _im_dc_equilibrium(model, u, w)
        ud = np.zeros((1, 2, K + 1))
        ud[0, :, 0] = u
        r = _ratio(model, x[None], ud)
        res = cond({**dict(zip(model.state_names, x)), "v_sa": u[0], "v_sb": u[1]})
        assert abs(float(res["delta_y2"])) < 1e-9 * 1e23 and abs(float(res["omega_s"])) < 1e-9
        assert r[0] < 1e-12
    # a rotating steady state at 5 Hz (from a simulation), with the exact derivatives of the voltage phasor
    from driveobs.studies.maps import im_steady_state

    ss = im_steady_state(model, np.array([20.0, -40.0, 0.0]), np.array([5.0, 20.0, -10.0]), 0.03)
    X = np.stack([ss[s] for s in model.state_names], axis=1)
    da, db = rotating_derivatives(ss["v_sa"], ss["v_sb"], ss["omega_s"], K)
    assert np.all(np.abs(ss["omega_s"]) > 1.0)
    assert np.all(_ratio(model, X, np.stack([da, db], axis=1)) > 1e-5)


def test_im_dc_least_observable_direction_is_the_tangent_of_the_equilibria() -> None:
    """At a DC steady state every equilibrium with the same currents and voltages is indistinguishable: the
    family ``{x: f(x, v) = 0, h(x) = y}``, whose tangent is the null space of ``[df/dx; dh/dx]``."""
    model = get_machine("im")
    k = compile_model(model)
    u = np.array([0.9, 0.0])
    x = _im_dc_equilibrium(model, u, -1.5)
    D = np.array([v.nominal for v in model.states])
    M = np.vstack([k.dfdx(x, u, k.params), k.dhdx(x, k.params)]) * D  # scaled coordinates z = x / nominal
    norms = np.linalg.norm(M, axis=1)
    _, s, Vt = np.linalg.svd(M[norms > 0] / norms[norms > 0, None])
    assert s[-1] < 1e-14 * s[0] and s[-2] > 1e-3 * s[0]  # a one-parameter family
    tangent = Vt[-1]
    # it is a family of equilibria: moving along it keeps f = 0 and the currents to second order
    step = 1e-4 * tangent * D
    assert np.max(np.abs(k.f(x + step, u, k.params) / np.array([1e6, 1e6, 1e2, 1e2, 1e4, 1]))) < 1e-7
    ud = np.zeros((1, 2, 6))
    ud[0, :, 0] = u
    meas = measures_at(model, x[None], ud)
    assert abs(float(meas.direction[0] @ tangent)) > 1 - 1e-9
    # the empirical Gramian over 0.1 s finds the same direction
    g = empirical_gramian(model, x, np.tile(u, (2001, 1)), 5e-5, epsilon=1e-4)
    assert abs(g.lambda_min) < 1e-12 * g.lambda_max
    assert abs(float(g.direction @ tangent)) > 1 - 1e-6
    assert g.direction_name() == meas.direction_name(0)


# ---------------------------------------------------------------------------------------------- inputs
def test_input_derivatives_are_exact_for_polynomials() -> None:
    t = np.arange(200) * 1e-3
    u = np.stack([1 + 2 * t - 3 * t**2 + 0.5 * t**3, np.cos(0.0 * t)], axis=1)
    ud = input_derivatives(t, u, 3, polyorder=3, window=11)
    np.testing.assert_allclose(ud[:, 0, 1], 2 - 6 * t + 1.5 * t**2, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ud[:, 0, 2], -6 + 3 * t, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(ud[:, 0, 3], 3.0, rtol=1e-6)
    np.testing.assert_allclose(ud[:, 1, 1:], 0.0, atol=1e-6)  # rounding amplified by 1/dt^3
    assert np.all(input_derivatives(t, u, 3, method="zero")[:, :, 1:] == 0)
    with pytest.raises(AnalysisError, match="window"):
        input_derivatives(t, u, 3, window=10)


def test_rotating_derivatives_are_those_of_the_phasor() -> None:
    w, V, phi = 31.4, 2.0, 0.3
    da, db = rotating_derivatives(V * np.cos(phi), V * np.sin(phi), w, 4)
    for k in range(5):
        assert da[k] == pytest.approx(V * w**k * np.cos(phi + k * np.pi / 2), rel=1e-12, abs=1e-9)
        assert db[k] == pytest.approx(V * w**k * np.sin(phi + k * np.pi / 2), rel=1e-12, abs=1e-9)


def test_measures_along_a_recording_see_the_zero_frequency() -> None:
    """A simulated IM whose stator frequency goes 5 Hz -> 0 Hz: the measure collapses during the DC part."""
    from driveobs.simulation import PiecewiseLinear, simulate, v_over_f

    model = get_machine("im")
    f = PiecewiseLinear((0.0, 0.3, 0.4, 1.2), (5.0, 5.0, 0.0, 0.0))
    rec = simulate(model, t_end=1.2, Ts=1e-4, x0={"T_r": 2.0}, drivers=[v_over_f(f, v_per_hz=0.2, v_boost=0.9)])
    meas = measures_along(rec, model)
    ratio = meas.sigma_min / meas.sigma_max
    t = rec.t
    assert np.median(ratio[(t > 0.1) & (t < 0.28)]) > 1e-6
    assert np.median(ratio[t > 1.1]) < 1e-3 * np.median(ratio[(t > 0.1) & (t < 0.28)])
    ch, units = meas.channels()
    assert set(ch) == {"obs_sigma_min", "obs_sigma_max", "obs_condition", "obs_rank"}
    rec2 = rec.with_channels(ch, units)
    assert "obs_sigma_min" in rec2 and meas.scaling["rows"] == "unit 2-norm"


def test_name_direction() -> None:
    names = ("i_sa", "omega_e", "T_r")
    assert name_direction([0.0, 0.1, 0.99], names) == "mostly T_r"
    assert name_direction([0.05, 0.7, 0.7], names) == "omega_e and T_r together (same sign)"
    assert name_direction([0.05, -0.7, 0.7], names) == "omega_e and T_r together (opposite signs)"
    assert name_direction([0.6, 0.55, 0.58], names) == "i_sa, T_r and omega_e together"
    assert name_direction([0.0, 0.0, 0.0], names) == "undefined"


def test_bad_shapes_are_refused() -> None:
    model = get_machine("im")
    with pytest.raises(AnalysisError, match="x must have shape"):
        measures_at(model, np.zeros((3, 5)))
    with pytest.raises(AnalysisError, match="input derivatives must have shape"):
        measures_at(model, np.zeros((3, 6)), np.zeros((3, 3, 6)))
    with pytest.raises(AnalysisError, match="tol"):
        measures_at(model, np.zeros((3, 6)), tol=2.0)


# ---------------------------------------------------------------------------------------------- Gramian
def test_gramian_of_a_linear_system_is_the_analytic_gramian() -> None:
    """W = integral_0^T e^{A^T t} C^T C e^{A t} dt (Van Loan's block exponential), whatever epsilon."""
    model = get_machine("pm_dc")
    k = compile_model(model)
    Ts, N = 1e-5, 3001
    x0 = np.array([2.0, 50.0, 0.3])
    u = (24.0 + np.sin(np.arange(N) * Ts * 300.0))[:, None]
    A, C = k.dfdx(x0, u[0], k.params), k.dhdx(x0, k.params)
    n, T = 3, (N - 1) * Ts
    F = expm(np.block([[-A.T, C.T @ C], [np.zeros((n, n)), A]]) * T)
    W_exact = F[n:, n:].T @ F[:n, n:]
    for eps in (1e-1, 1e-3):
        g = empirical_gramian(model, x0, u, Ts, epsilon=eps)
        W = g.unscaled() * g.output_scale[0] ** 2
        np.testing.assert_allclose(W, W_exact, rtol=1e-6, atol=1e-6 * np.max(np.abs(W_exact)))
    assert g.output_scale == (10.0,) and g.t1 == pytest.approx(T)


def test_sliding_gramians_see_standstill_and_motion() -> None:
    """SPMSM with constant currents: at standstill the position cannot be seen; at speed it can."""
    from driveobs.simulation import CurrentPI, ImposedSpeed, PiecewiseLinear, simulate

    model = get_machine("spmsm")
    cur = CurrentPI.from_bandwidth(2 * math.pi * 200, R_s=0.5, L_d=2e-3, L_q=2e-3, i_d_ref=0.0, i_q_ref=5.0)
    rec = simulate(
        model,
        t_end=0.4,
        Ts=1e-4,
        x0={"i_sb": 5.0},
        drivers=[ImposedSpeed(PiecewiseLinear((0.0, 0.2, 0.25, 0.4), (0.0, 0.0, 100.0, 100.0)))],
        controllers=[cur],
    )
    gs = sliding_gramians(rec, model, window=0.05, step=0.05)
    assert len(gs) == 8 and gs.W.shape == (8, 4, 4) and gs.t1[-1] == pytest.approx(0.4)
    still, moving = gs.lambda_min[:4], gs.lambda_min[-3:]
    assert np.all(still < 1e-9 * gs.lambda_max[:4])
    assert np.all(moving > 1e-6 * gs.lambda_max[-3:])
    assert all(nm == "mostly theta" for nm in gs.direction_names()[:4])
    summary = gs.to_json()
    assert summary["windows"][0]["direction"] == "mostly theta"
    with pytest.raises(AnalysisError, match="longer than the recording"):
        sliding_gramians(rec, model, window=1.0)
    bad = Recording(rec.t, {s: rec[s] for s in rec.names})
    with pytest.raises(AnalysisError, match="epsilon"):
        sliding_gramians(bad, model, window=0.05, epsilon=2.0)
