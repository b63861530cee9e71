"""Compiled kernels generated from models: exact values, Jacobians, the RK4 step, parameters, disk cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import sympy as sp

from driveobs import Model
from driveobs.kernels import Kernels, compile_model, generate_source, model_key
from driveobs.machines import get_machine
from driveobs.modelfile import model_from_toml

LIBRARY = ["pm_dc", "series_dc", "im", "im_speed", "im_plant", "wrsm", "hesm_mech", "ipmsm_mech", "spmsm", "syrm"]

# A user's model whose names collide with the generator's own identifiers (x, u, p, dt, out, math, N) and
# that uses every function of the model-file whitelist, so the printer's mapping and math calls are tested.
TOML_MODEL = """
[model]
name = "awkward"
states = ["x", "out", "N"]
inputs = ["u", "dt"]
[dynamics]
x = "-p*x + sin(out)*u + N/(1 + x**2)"
out = "math*sqrt(1 + x**2) - exp(-out**2)*dt + (exp(2*N) - 1)/(exp(2*N) + 1)"
N = "log(2 + cos(x)) - tan(0.1*out)*N + pi*u*dt"
[outputs]
y1 = "x*out"
y2 = "sqrt(1 + N**2)"
[parameters]
p = { value = 1.5, constraint = "positive" }
math = 0.25
"""

NO_INPUT_MODEL = """
[model]
name = "pendulum"
states = ["phi", "w"]
[dynamics]
phi = "w"
w = "-g/l*sin(phi) - d*w"
[outputs]
phi = "phi"
[parameters]
g = 9.81
l = 0.5
d = 0.1
"""


def _model(name: str) -> Model:
    if name == "toml":
        return model_from_toml(TOML_MODEL)
    if name == "no_input":
        return model_from_toml(NO_INPUT_MODEL)
    return get_machine(name)


def _random_point(model: Model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States and inputs at the scale of their nominal values; parameters within +-50 % of their values."""
    x = np.array([v.nominal * rng.uniform(-1.5, 1.5) for v in model.states])
    u = np.array([v.nominal * rng.uniform(-1.5, 1.5) for v in model.inputs])
    p = model.parameter_array() * rng.uniform(0.5, 1.5, len(model.parameters))
    return x, u, p


def _exact(model: Model, mat: sp.Matrix, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``mat`` evaluated with exact rationals of the float inputs, rounded once at 30 digits."""
    sub = {s: sp.Rational(float(v)) for s, v in zip(model.x, x, strict=True)}
    sub.update({s: sp.Rational(float(v)) for s, v in zip(model.u, u, strict=True)})
    sub.update({prm.symbol: sp.Rational(float(v)) for prm, v in zip(model.parameters, p, strict=True)})
    vals = [sp.N(e.xreplace(sub), 30) for e in mat]
    return np.array([float(v) for v in vals]).reshape(mat.shape)


def _assert_rel(actual: np.ndarray, expected: np.ndarray, rtol: float, what: str) -> None:
    actual = np.asarray(actual, dtype=float).reshape(expected.shape)
    err = np.abs(actual - expected)
    bad = err > rtol * np.abs(expected)
    assert not bad.any(), f"{what}: max relative error {np.max(err / np.maximum(np.abs(expected), 1e-300)):.3g}"


@pytest.mark.parametrize("name", [*LIBRARY, "toml", "no_input"])
def test_kernels_equal_the_sympy_expressions(name: str) -> None:
    model = _model(name)
    k = compile_model(model)
    m = model.expand_derived()
    J, Ju, H = m.f.jacobian(m.x), m.f.jacobian(m.u) if m.inputs else None, m.h.jacobian(m.x)
    rng = np.random.default_rng(7)
    for _ in range(3):
        x, u, p = _random_point(model, rng)
        _assert_rel(k.f(x, u, p), _exact(m, m.f, x, u, p), 1e-12, f"{name}: f")
        _assert_rel(k.dfdx(x, u, p), _exact(m, J, x, u, p), 1e-12, f"{name}: df/dx")
        _assert_rel(k.h(x, p), _exact(m, m.h, x, u, p), 1e-12, f"{name}: h")
        _assert_rel(k.dhdx(x, p), _exact(m, H, x, u, p), 1e-12, f"{name}: dh/dx")
        if Ju is not None:
            _assert_rel(k.dfdu(x, u, p), _exact(m, Ju, x, u, p), 1e-12, f"{name}: df/du")
        else:
            assert k.dfdu(x, u, p).shape == (model.n, 0)


def _fd(fun, z: np.ndarray, scale: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Central finite differences of ``fun`` at ``z``, columns by component of ``z``."""
    cols = []
    for j in range(z.shape[0]):
        step = 1e-6 * scale[j]
        zp, zm = z.copy(), z.copy()
        zp[j] += step
        zm[j] -= step
        cols.append((fun(zp) - fun(zm)) / (2 * step))
    return np.array(cols).T


def _assert_fd(analytic: np.ndarray, numeric: np.ndarray, what: str) -> None:
    # truncation O(step^2) and rounding O(eps/step): 1e-6 of each row's magnitude is ample and still tight
    scale = np.maximum(np.max(np.abs(numeric), axis=1, keepdims=True), 1e-300)
    assert np.max(np.abs(analytic - numeric) / scale) < 2e-6, what


@pytest.mark.parametrize("name", ["series_dc", "im", "wrsm", "ipmsm_mech", "toml"])
def test_jacobians_equal_finite_differences(name: str) -> None:
    model = _model(name)
    k = compile_model(model)
    rng = np.random.default_rng(3)
    xs = np.array([v.nominal for v in model.states])
    us = np.array([v.nominal for v in model.inputs])
    x, u, p = _random_point(model, rng)
    _assert_fd(k.dfdx(x, u, p), _fd(lambda z: k.f(z, u, p), x, xs), f"{name}: df/dx")
    _assert_fd(k.dfdu(x, u, p), _fd(lambda z: k.f(x, z, p), u, us), f"{name}: df/du")
    _assert_fd(k.dhdx(x, p), _fd(lambda z: k.h(z, p), x, xs), f"{name}: dh/dx")


@pytest.mark.parametrize("name", ["im", "wrsm", "ipmsm_mech", "toml", "no_input"])
def test_step_jacobians(name: str) -> None:
    """jac_rk4 is the derivative of step_rk4 (finite differences); jac_euler is I + dt df/dx."""
    model = _model(name)
    k = compile_model(model)
    rng = np.random.default_rng(11)
    x, u, p = _random_point(model, rng)
    # a sample short against the model's fastest time constant, long enough for a nonlinear step
    dt = 0.2 / max(1.0, float(np.max(np.abs(np.linalg.eigvals(k.dfdx(x, u, p))))))
    xs = np.array([v.nominal for v in model.states])
    F = k.jac_rk4(x, u, p, dt)
    _assert_fd(F, _fd(lambda z: k.step_rk4(z, u, p, dt), x, xs), f"{name}: jac_rk4")
    # (f and df/dx share common subexpressions in the step: equal to rounding)
    np.testing.assert_allclose(k.jac_euler(x, u, p, dt), np.eye(model.n) + dt * k.dfdx(x, u, p), rtol=1e-14)
    np.testing.assert_array_equal(k.step_euler(x, u, p, dt), x + dt * k.f(x, u, p))
    # the RK4 Jacobian is not the Euler one: the check above has something to find
    assert np.max(np.abs(F - k.jac_euler(x, u, p, dt))) > 1e-3 * np.max(np.abs(F - np.eye(model.n)))


def test_rk4_step_is_fourth_order_on_the_linear_dc_machine() -> None:
    """On the linear PM-DC machine the exact sample map is expm; RK4's one-step error scales as dt^5."""
    model = get_machine("pm_dc")
    k = compile_model(model)
    x0 = np.array([2.0, 30.0, 0.1])
    u = np.array([24.0])
    A = k.dfdx(x0, u, k.params)
    B = k.dfdu(x0, u, k.params)
    # augmented system [x; u] with du/dt = 0 gives the zero-order-hold discretisation exactly
    aug = np.zeros((4, 4))
    aug[:3, :3], aug[:3, 3:] = A, B
    errors = []
    for dt in (2e-4, 1e-4):
        exact = (scipy.linalg.expm(aug * dt) @ np.concatenate([x0, u]))[:3]
        errors.append(np.max(np.abs(k.step_rk4(x0, u, k.params, dt) - exact) / np.abs(exact)))
    ratio = errors[0] / errors[1]
    assert 20 < ratio < 45, f"RK4 local error ratio for dt/2 is {ratio:.1f}, expected about 2^5 = 32"
    assert errors[1] < 1e-9


def test_parameters_are_an_argument_not_compiled_in() -> None:
    base = get_machine("im")
    k = compile_model(base)
    x = np.array([10.0, -5.0, 0.02, 0.01, 50.0, 3.0])
    u = np.array([1.0, 0.5])
    changed = base.with_parameters(R_s=2 * base.parameter("R_s").value, J=0.5)
    k2 = compile_model(changed)
    # same generated code (no new module, no recompilation), other values
    assert k2.module is k.module and k2.key == k.key
    assert np.array_equal(k2.params, changed.parameter_array())
    a, b = k.f(x, u, k.params), k.f(x, u, k2.params)
    assert not np.allclose(a, b)
    _assert_rel(b, _exact(changed.expand_derived(), changed.expand_derived().f, x, u, k2.params), 1e-12, "f")
    source = k.path.read_text()
    for prm in base.parameters:
        assert repr(prm.value) not in source, f"value of {prm.name} compiled into the kernels"


def test_kernels_metadata_and_errors() -> None:
    model = get_machine("wrsm")
    k = compile_model(model)
    assert isinstance(k, Kernels)
    assert (k.n, k.m, k.ny) == (5, 3, 3)
    assert k.state_names == ("i_sa", "i_sb", "i_f", "omega", "theta")
    assert k.input_names == ("v_sa", "v_sb", "v_f") and k.output_names == ("i_sa", "i_sb", "i_f")
    assert compile_model(model) is not k and compile_model(model).module is k.module
    assert model_key(model) == k.key and len(k.key) == 64
    assert f"key: {k.key}" in generate_source(model)
    with pytest.raises(TypeError, match="Model"):
        compile_model("wrsm")  # type: ignore[arg-type]


def test_zero_input_model_steps() -> None:
    model = _model("no_input")
    k = compile_model(model)
    assert k.m == 0
    x = np.array([0.3, 0.0])
    u = np.zeros(0)
    # energy of the undamped pendulum is kept by RK4 over one period to high accuracy
    undamped = model.with_parameters(d=1e-300)
    p = undamped.parameter_array()
    g, length = p[0], p[1]
    energy0 = 0.5 * x[1] ** 2 - g / length * np.cos(x[0])
    for _ in range(1000):
        x = k.step_rk4(x, u, p, 1e-3)
    energy = 0.5 * x[1] ** 2 - g / length * np.cos(x[0])
    assert abs(energy - energy0) < 1e-9 * abs(energy0)
    assert abs(x[0]) > 0.01  # it moved


_CHILD = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from driveobs.kernels import compile_model
    from driveobs.machines import get_machine
    k = compile_model(get_machine("series_dc"))
    x, u = np.array([5.0, 20.0, 0.1]), np.array([48.0])
    out = k.step_rk4(x, u, k.params, 1e-4).tolist() + k.jac_rk4(x, u, k.params, 1e-4).ravel().tolist()
    out += k.h(x, k.params).tolist()
    hits = sum(sum(d.stats.cache_hits.values()) for d in (k.step_rk4, k.jac_rk4, k.h))
    misses = sum(sum(d.stats.cache_misses.values()) for d in (k.step_rk4, k.jac_rk4, k.h))
    print(json.dumps({"path": str(k.path), "out": out, "hits": hits, "misses": misses}))
    """
)


def test_disk_cache_is_reused_by_a_second_process(tmp_path: Path) -> None:
    env = {**os.environ, "DRIVEOBS_CACHE": str(tmp_path / "kernels")}

    def child() -> dict[str, object]:
        res = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
        return dict(json.loads(res.stdout.strip().splitlines()[-1]))

    first = child()
    path = Path(str(first["path"]))
    assert path.parent == tmp_path / "kernels" and path.suffix == ".py"
    assert first["misses"] == 3 and first["hits"] == 0
    index = sorted(p.name for p in (path.parent / "__pycache__").glob("*.nbi"))
    for fn in ("step_rk4", "jac_rk4", "h", "f_into", "fj_into"):
        assert any(f".{fn}-" in name for name in index), f"no numba cache index for {fn}: {index}"
    assert not list(path.parent.glob(".*.tmp")), "temporary file left behind"
    stamp = path.stat().st_mtime_ns
    second = child()
    assert second["path"] == first["path"] and second["out"] == first["out"]
    assert second["misses"] == 0 and second["hits"] == 3, "the second process compiled again"
    assert path.stat().st_mtime_ns == stamp, "the cached source was rewritten"
