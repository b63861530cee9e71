"""The compiled interpreter of the numeric measures evaluates atan2, atan and abs as sympy differentiates them.

Every function of the model-file whitelist must be supported by every analysis. Here the observability matrix
of the numeric measures (:func:`observability_matrices`, Taylor jets of the compiled program) is compared at
random points with the symbolic matrix ``d/dx L_f^k h`` of :func:`observability_matrix` evaluated by sympy, with
the Python reference :func:`taylor_jets`, and its scaled singular values with :func:`rank_at`. The models use
atan2 in the outputs and in the dynamics, of state-dependent, time-only (through the inputs) and constant
arguments, in every quadrant (the value of atan2 enters the matrix through products and powers, so a
principal-value atan(y/x) would be seen), atan of states and of inputs, and abs.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from driveobs import Model, Parameter
from driveobs.modelfile import model_from_toml
from driveobs.observability.lie import input_derivative_name
from driveobs.observability.matrix import observability_matrix
from driveobs.observability.measures import measures_at, observability_matrices
from driveobs.observability.rank import rank_at
from driveobs.observability.taylor import program_for, taylor_jets

ROTATING_TOML = """
[model]
name = "rotating_vector"
states = ["x1", "x2", "w"]
inputs = ["u"]
[dynamics]
x1 = "-a*x1 - w*x2 + u + c*atan2(x2, u + 3)"
x2 = "w*x1 - a*x2 + c*atan2(u, x1 + 2)"
w = "-b*w + c*atan(u) + c*atan2(x2, x1)**2 + c*x1*atan2(u, u - 3)"
[outputs]
theta = "atan2(x2, x1)"
q = "x1*atan2(q0, x2) + w**2"
[parameters]
a = 0.4
b = 0.3
c = 0.7
q0 = { value = 1.5, constraint = "positive" }
"""


def _rotating() -> Model:
    """A rotating vector seen through its angle: atan2 of states (output, dynamics), of a constant and a state,
    of an input and a state (both ways round), of inputs only and atan of an input (functions of time)."""
    return model_from_toml(ROTATING_TOML)


def _atan_dynamics() -> Model:
    """atan of a state, of a product of states, of a shifted state, and atan2 of parameters (a constant)."""
    x1, x2, x3, u, k, p, q = sp.symbols("x1 x2 x3 u k p q", real=True)
    return Model.build(
        "atan_dynamics",
        states=["x1", "x2", "x3"],
        inputs=["u"],
        dynamics={
            "x1": x2 - sp.atan(x1),
            "x2": -k * x2 + sp.atan(x1 * x3) + u * x3,
            "x3": -x3 + sp.atan(2 * x2 + p) + sp.atan2(p, -q) * x1,
        },
        outputs={"y": x1},
        parameters=[Parameter("k", 0.8), Parameter("p", 0.3), Parameter("q", 1.1)],
    )


def _abs_model() -> Model:
    """abs of states (the interpreter's real power of a square), beside an atan."""
    return Model.build(
        "abs_model",
        states=["x1", "x2"],
        inputs=["u"],
        dynamics={"x1": "-abs(x1 - x2)*x1 + u", "x2": "x1 - abs(x2) + atan(x1)"},
        outputs={"y": "x1 + abs(x2)"},
        parameters=[],
    )


MODELS = {"rotating": _rotating, "atan_dynamics": _atan_dynamics, "abs": _abs_model}


def _points(model: Model, seed: int, N: int, K: int) -> tuple[np.ndarray, np.ndarray]:
    """Random states in all quadrants, away from the zeros of the atan2 and abs arguments, and random inputs
    with their derivatives up to order ``K``."""
    rng = np.random.default_rng(seed)
    mag = rng.uniform(0.3, 1.5, size=(N, model.n))
    X = mag * rng.choice([-1.0, 1.0], size=(N, model.n))
    X[::5, 0] = -np.abs(X[::5, 0])  # x1 < 0: atan2 beyond the principal value of atan(x2/x1)
    UD = rng.uniform(-1.5, 1.5, size=(N, len(model.inputs), K + 1))
    return X, UD


def _symbolic(model: Model, K: int) -> tuple[sp.Matrix, list[sp.Symbol]]:
    """The symbolic observability matrix (orders 0..K) with the parameters substituted, and its free symbols."""
    M = observability_matrix(model, order=K).matrix.xreplace(model.numeric_substitution())
    return M, sorted(M.free_symbols, key=lambda s: s.name)


def _evaluate(M: sp.Matrix, free: list[sp.Symbol], model: Model, x: np.ndarray, ud: np.ndarray) -> np.ndarray:
    values = {v.name: float(x[i]) for i, v in enumerate(model.states)}
    for j, v in enumerate(model.inputs):
        for k in range(ud.shape[1]):
            values[input_derivative_name(v.name, k)] = float(ud[j, k])
    sub = {s: sp.Float(values[s.name], 30) for s in free}  # every free symbol is a state or input derivative
    return np.array(M.xreplace(sub).evalf(30), dtype=float)


@pytest.mark.parametrize("name", list(MODELS))
def test_matrix_equals_the_symbolic_observability_matrix(name: str) -> None:
    model = MODELS[name]()
    K = model.n - 1
    X, UD = _points(model, 3, 12, K)
    O = observability_matrices(model, X, UD)
    M, free = _symbolic(model, K)
    assert O.shape == (X.shape[0], M.rows, model.n)
    for s in range(X.shape[0]):
        ref = _evaluate(M, free, model, X[s], UD[s])
        assert np.all(np.isfinite(ref))
        np.testing.assert_allclose(O[s], ref, rtol=1e-9, atol=1e-12 * np.max(np.abs(ref)))


@pytest.mark.parametrize("name", list(MODELS))
def test_higher_orders_equal_the_python_reference(name: str) -> None:
    """Beyond n - 1 (orders to 6), against the Python Taylor engine of the generic and point ranks (the
    interpreter's abs is the real power of a square, the engine's a sign times its argument: their
    rounding differs by about 1e-11 of a row at order 6)."""
    model = MODELS[name]()
    K = 6
    X, UD = _points(model, 5, 30, K)
    O = observability_matrices(model, X, UD, order=K)
    program = program_for(model)
    params = model.expand_derived().parameter_array()
    for s in range(X.shape[0]):
        ref = taylor_jets(program, X[s], UD[s], params, K).matrix()
        scale = np.max(np.abs(ref), axis=1, keepdims=True)
        scale[scale == 0] = 1.0
        np.testing.assert_allclose(O[s] / scale, ref / scale, rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", list(MODELS))
def test_measures_equal_rank_at(name: str) -> None:
    model = MODELS[name]()
    K = model.n - 1
    X, UD = _points(model, 9, 16, K)
    meas = measures_at(model, X, UD)
    for s in range(X.shape[0]):
        point = {v.name: float(X[s, i]) for i, v in enumerate(model.states)}
        for j, v in enumerate(model.inputs):
            for k in range(K + 1):
                point[input_derivative_name(v.name, k)] = float(UD[s, j, k])
        ref = rank_at(model, point)
        sv = np.array(ref.singular_values)
        np.testing.assert_allclose(meas.singular_values[s], sv, rtol=1e-9, atol=1e-13 * sv[0])
        assert meas.rank[s] == ref.rank


def test_angle_output_sees_the_rotation_and_not_the_radius() -> None:
    """y = atan2(x2, x1) of a vector rotating at a speed w that relaxes to c/b: the radius is unobservable,
    the angle and the speed are. The rank is 2 at every point (theta' = w, theta'' = c - b w) and the least
    observable direction is the radial one (x1, x2, 0)/r."""
    model = Model.build(
        "free_rotation",
        states=["x1", "x2", "w"],
        dynamics={"x1": "-w*x2", "x2": "w*x1", "w": "c - b*w"},
        outputs={"theta": "atan2(x2, x1)"},
        parameters=[Parameter("b", 0.5), Parameter("c", 2.0)],
    )
    X, _ = _points(model, 13, 40, 2)
    meas = measures_at(model, X, None)
    assert np.all(meas.rank == 2)
    assert np.all(meas.singular_values[:, 1] > 1e-3 * meas.singular_values[:, 0])
    radial = X.copy()
    radial[:, 2] = 0.0
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    cos = np.abs(np.sum(meas.direction * radial, axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)
