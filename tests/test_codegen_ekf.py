"""Generated C99 EKF (issue 11): compiled with the system compiler under ``-std=c99 -Wall -Wextra -Werror
-pedantic``, loaded with ctypes and run over recordings (the section-5 scenarios, the shipped bench-like WRSM
log, a user's TOML model) against the numba EKF of :mod:`driveobs.estimation.ekf` (the same plan, printed
twice) and, for the full ``P``, an independent numpy EKF.

Agreement in double is checked on every sample to 1e-10 relative (a floor of 1e-12 of the channel's largest
magnitude for values that cross zero); on this machine the two are in fact bit-identical. Float is checked
against the double filter with the bounds measured here (:data:`FLOAT_X_BOUND`, :data:`FLOAT_P_BOUND`).
"""

from __future__ import annotations

import copy
import ctypes
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from driveobs.codegen.build import build, find_compiler
from driveobs.codegen.component import OpCount, count_ops
from driveobs.codegen.cprint import CPrinter, check_prefix
from driveobs.codegen.ekf import generate_ekf
from driveobs.codegen.ekf_binding import CompiledEKF, CRun, harness_source
from driveobs.errors import DriveObsError, GeneratedCodeError
from driveobs.estimation import EKFConfig, run_ekf
from driveobs.estimation.ekf import ekf_module
from driveobs.io import read_recording
from driveobs.kernels import compile_model
from driveobs.machines import MACHINES, get_machine
from driveobs.model import Model
from driveobs.modelfile import model_from_toml
from driveobs.recording import Recording
from driveobs.studies.scenario import load_scenario

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler (cc or gcc) on the PATH")

#: float against the double filter on the two 0.5 s recordings below: the largest |x_float - x_double|
#: relative to the state's largest magnitude over the run (measured 3.4e-5 IM, 3.2e-4 WRSM with load torque),
#: and of diag(P) relative to its value at that sample (measured 3.1e-6, 1.1e-5); the whole section-5 runs
#: are in the docstring of driveobs.codegen.ekf
FLOAT_X_BOUND = 2e-3
FLOAT_P_BOUND = 1e-4


# ---------------------------------------------------------------------------------------------- helpers
def _compiled(model: Model, tmp: Path, *, prefix: str, precision: str = "double", method: str = "euler") -> CompiledEKF:
    c = generate_ekf(model, prefix=prefix, precision=precision, method=method)  # type: ignore[arg-type]
    files = {c.header_name: c.header, c.source_name: c.source, f"{prefix}_ekf_harness.c": harness_source(c)}
    return CompiledEKF(build(files, tmp, name=f"{prefix}_{precision}_{method}"), c, model)


def _run_c(ce: CompiledEKF, model: Model, cfg: EKFConfig, u: np.ndarray, y: np.ndarray) -> CRun:
    params = np.array([p.value for p in model.parameters])
    ccfg = ce.config(params, cfg.Ts, cfg.Q_discrete, cfg.R)
    st, status = ce.init(ccfg, cfg.x0, cfg.P0)
    assert status == 0
    return ce.run(ccfg, st, u, y)


def _simulate(model: Model, u: np.ndarray, x0: list[float], Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """True states by the kernels' RK4 with the inputs held over each sample, and the exact outputs."""
    k = compile_model(model)
    x = np.empty((u.shape[0], k.n))
    x[0] = x0
    for i in range(1, u.shape[0]):
        x[i] = k.step_rk4(x[i - 1], u[i - 1], k.params, Ts)
    return x, np.array([k.h(xi, k.params) for xi in x])


def _assert_rel(c: np.ndarray, py: np.ndarray, rtol: float, what: str) -> None:
    """|c - py| <= rtol |py| on every sample, with a floor of 1e-12 of each channel's largest magnitude."""
    floor = 1e-12 * np.max(np.abs(py), axis=0)
    bad = np.abs(c - py) > rtol * np.maximum(np.abs(py), floor)
    assert not bad.any(), f"{what}: first disagreement at {np.argwhere(bad)[0]}: {c[bad][0]!r} vs {py[bad][0]!r}"


def _scenario(name: str, t_end: float) -> tuple[Recording, object, float]:
    sc = load_scenario(name)
    rec = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, t_end=t_end)).simulate()
    return rec, sc.ekfs[0], sc.plant.Ts


def _signals(model: Model, rec: Recording, spec: object) -> tuple[np.ndarray, np.ndarray]:
    u = np.stack([rec[n] for n in model.input_names], axis=1)
    y = np.stack([rec[spec.measurement_channel(o, rec)] for o in model.output_names], axis=1)  # type: ignore[attr-defined]
    return u, y


@pytest.fixture(scope="module")
def im_case() -> tuple[Model, Recording, EKFConfig, np.ndarray, np.ndarray]:
    """Section 5.2 (IM through zero frequency), the filter with the speed measured, physical torque."""
    rec, spec, Ts = _scenario("im-zero-frequency", 0.5)
    model = get_machine("im_speed")  # the scenario's im_speed_paper in the physical convention
    cfg = spec.config(Ts)  # type: ignore[attr-defined]
    u, y = _signals(model, rec, spec)
    return model, rec, cfg, u, y


@pytest.fixture(scope="module")
def wrsm_case() -> tuple[Model, Recording, EKFConfig, np.ndarray, np.ndarray]:
    """Section 5.1 (WRSM at standstill), the scenario's filter, and its mechanical variant (physical torque)."""
    rec, spec, Ts = _scenario("wrsm-standstill-hf", 0.5)
    model = get_machine("wrsm_mech")
    base = spec.config(Ts)  # type: ignore[attr-defined]
    n = model.n
    cfg = EKFConfig(
        Q=np.diag([*np.diag(base.Q), 1.0][:n]),
        R=base.R,
        P0=np.diag([*np.diag(base.P0), 1.0][:n]),
        x0=[*base.x0, 0.0][:n],
        Ts=Ts,
        q_kind=base.q_kind,
    )
    u, y = _signals(model, rec, spec)
    return model, rec, cfg, u, y


def _with_method(cfg: EKFConfig, method: str) -> EKFConfig:
    return EKFConfig(Q=cfg.Q, R=cfg.R, P0=cfg.P0, x0=cfg.x0, Ts=cfg.Ts, q_kind=cfg.q_kind, method=method)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------- double
@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("case", ["im_case", "wrsm_case"])
def test_double_agrees_with_the_python_filter_on_every_sample(
    case: str, method: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    model, _rec, cfg0, u, y = request.getfixturevalue(case)
    cfg = _with_method(cfg0, method)
    py = run_ekf(model, np.arange(y.shape[0]) * cfg.Ts, u, y, cfg)
    c = _run_c(_compiled(model, tmp_path, prefix="f", method=method), model, cfg, u, y)
    assert (c.status, c.step) == (0, y.shape[0])
    _assert_rel(c.x, py.x_hat, 1e-10, "x")
    _assert_rel(np.einsum("kii->ki", c.P), py.P_diag, 1e-10, "diag P")
    _assert_rel(c.nis[:, None], py.nis[:, None], 1e-10, "NIS")
    np.testing.assert_array_equal(c.P, np.transpose(c.P, (0, 2, 1)))  # kept exactly symmetric
    assert np.all(np.linalg.eigvalsh(c.P[-1]) > 0)


def test_double_agrees_on_the_bench_like_wrsm_log(tmp_path: Path) -> None:
    """The shipped section-6.1 log (examples/recordings/wrsm_bench.parquet through its mapping: mA, counts,
    jittered stamps), first 2 s on the nominal sample grid, with the tuning of examples/configs/wrsm-6.1.toml."""
    root = Path(__file__).resolve().parent.parent / "examples"
    rec = read_recording(root / "recordings" / "wrsm_bench.parquet", mapping=root / "recordings" / "wrsm_bench.toml")
    model = get_machine("wrsm")
    n_t, Ts = 20_000, 1e-4
    u = np.stack([rec[n][:n_t] for n in model.input_names], axis=1)
    y = np.stack([rec[n][:n_t] for n in model.output_names], axis=1)
    x0 = [rec["i_sa"][0], rec["i_sb"][0], rec["i_f"][0], rec["omega"][0], 0.0]
    cfg = EKFConfig(Q=[1.0, 1.0, 1.0, 200.0, 5.0], R=[1.0, 1.0, 1.0], P0=[1.0, 1.0, 1.0, 100.0, 10.0], x0=x0, Ts=Ts)
    py = run_ekf(model, np.arange(n_t) * Ts, u, y, cfg)
    c = _run_c(_compiled(model, tmp_path, prefix="bench"), model, cfg, u, y)
    assert (c.status, c.step) == (0, n_t)
    _assert_rel(c.x, py.x_hat, 1e-10, "x")
    _assert_rel(np.einsum("kii->ki", c.P), py.P_diag, 1e-10, "diag P")


def _reference_P(model: Model, cfg: EKFConfig, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Full ``P_k|k`` of a plain numpy EKF (the kernels' Euler step and Jacobians, Joseph form)."""
    k = compile_model(model)
    p, Ts = k.params, cfg.Ts
    x, P = cfg.x0.copy(), cfg.P0.copy()
    out = np.empty((y.shape[0], k.n, k.n))
    for i in range(y.shape[0]):
        if i:
            F = k.jac_euler(x, u[i - 1], p, Ts)
            x = k.step_euler(x, u[i - 1], p, Ts)
            P = F @ P @ F.T + cfg.Q_discrete
        H = k.dhdx(x, p)
        S = H @ P @ H.T + cfg.R
        K = np.linalg.solve(S, H @ P).T
        x = x + K @ (y[i] - k.h(x, p))
        A = np.eye(k.n) - K @ H
        P = A @ P @ A.T + K @ cfg.R @ K.T
        out[i] = 0.5 * (P + P.T)
    return out


def test_full_covariance_agrees_with_a_plain_numpy_filter(im_case: tuple, tmp_path: Path) -> None:  # type: ignore[type-arg]
    """Every entry of P (not only the diagonal that run_ekf returns), against an independent numpy EKF:
    each entry relative to sqrt(P_ii P_jj), on every one of the first 400 samples."""
    model, _rec, cfg, u, y = im_case
    n_t = 400
    ref = _reference_P(model, cfg, u[:n_t], y[:n_t])
    c = _run_c(_compiled(model, tmp_path, prefix="full"), model, cfg, u[:n_t], y[:n_t])
    d = np.sqrt(np.einsum("kii->ki", ref))
    scaled = np.abs(c.P - ref) / (d[:, :, None] * d[:, None, :])
    assert scaled.max() < 1e-10, scaled.max()
    assert np.max(np.abs(ref - np.transpose(ref, (0, 2, 1)))) == 0.0 and scaled.max() > 0.0  # two computations


USER_MODEL = """
[model]
name = "user_dc_drive"
states = ["double", "static", "y0"]   # names that are C keywords or math.h functions
inputs = ["cfg"]                      # one of the generator's own C names
[dynamics]
double = "(cfg - R_a*double - k_e*static)/L_a"
static = "(k_e*double - y0 - b*static)/J"
y0 = "0"
[outputs]
double = "double"
[parameters]
R_a = 0.4
L_a = 2e-3
k_e = 0.08
J = 5e-4
b = 1e-4
"""


def test_user_model_with_hostile_names_agrees_and_tracks(tmp_path: Path) -> None:
    """A user's TOML model whose symbols are C keywords, a math.h function and the generator's own names:
    they stay identifiers (renamed in C), the C filter agrees with Python and estimates the load."""
    model = model_from_toml(USER_MODEL, source="user.toml")
    k = compile_model(model)
    Ts = 1e-4
    n_t = 4000
    t = np.arange(n_t) * Ts
    u = (12.0 + 6.0 * np.sin(2 * np.pi * 5 * t))[:, None]
    x, y = _simulate(model, u, [0.0, 0.0, 0.02], Ts)
    y += np.random.default_rng(3).normal(size=(n_t, 1)) * 0.05
    cfg = EKFConfig(Q=[1e-2, 1.0, 1e-6], R=[0.05**2], P0=[1.0, 1e2, 1e-2], x0=[0.0, 0.0, 0.0], Ts=Ts, method="rk4")
    py = run_ekf(k, t, u, y, cfg)
    ce = _compiled(model, tmp_path, prefix="user", method="rk4")
    c = _run_c(ce, model, cfg, u, y)
    _assert_rel(c.x, py.x_hat, 1e-10, "x")
    _assert_rel(np.einsum("kii->ki", c.P), py.P_diag, 1e-10, "diag P")
    prior_error = abs(cfg.x0[2] - x[-1, 2])
    assert abs(c.x[-1, 2] - x[-1, 2]) < 0.5 * prior_error  # the unmeasured load: half the prior's error gone
    source = generate_ekf(model, prefix="user").source
    assert "m_double" in source and "m_static" in source and "m_y0" in source and "m_cfg" in source


# ---------------------------------------------------------------------------------------------- float
@pytest.mark.parametrize("case", ["im_case", "wrsm_case"])
def test_float_stays_within_the_documented_bound(case: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    model, _rec, cfg, u, y = request.getfixturevalue(case)
    py = run_ekf(model, np.arange(y.shape[0]) * cfg.Ts, u, y, cfg)
    ce = _compiled(model, tmp_path, prefix="s", precision="float")
    c = _run_c(ce, model, cfg, u, y)
    assert (c.status, c.step) == (0, y.shape[0])
    x_err = np.max(np.abs(c.x - py.x_hat) / np.max(np.abs(py.x_hat), axis=0))
    p_err = np.max(np.abs(np.einsum("kii->ki", c.P) - py.P_diag) / py.P_diag)
    assert x_err < FLOAT_X_BOUND, x_err
    assert p_err < FLOAT_P_BOUND, p_err
    assert x_err > 1e-9  # it is float: a bound that cannot fail would be no check


#: warnings beyond the issue's: no promotion to double, no shadowing, no implicit conversion
STRICTER = ["-Wdouble-promotion", "-Wshadow", "-Wconversion", "-Wstrict-prototypes", "-Wmissing-prototypes", "-Wundef"]


@pytest.mark.parametrize("precision", ["double", "float"])
def test_builds_are_clean_under_stricter_warnings(precision: str, tmp_path: Path) -> None:
    """Every literal and function of the float build is float (and of the double build double)."""
    c = generate_ekf(get_machine("wrsm_mech"), prefix="w", precision=precision, method="rk4")  # type: ignore[arg-type]
    build({c.header_name: c.header, c.source_name: c.source}, tmp_path, flags=STRICTER)
    if precision == "float":
        assert "sinf(" in c.source and "cos(" not in c.source.replace("cosf(", "")


@pytest.mark.parametrize("name", [name for name in MACHINES if not name.endswith("_paper")])
def test_every_library_machine_compiles_in_float_without_promotion(name: str, tmp_path: Path) -> None:
    """``codegen`` for every machine of the library (the *_paper variants differ by a constant factor)."""
    model = get_machine(name)
    c = generate_ekf(model, prefix="lib", precision="float")
    build({c.header_name: c.header, c.source_name: c.source}, tmp_path, flags=STRICTER)
    assert c.ops.multiplications > model.n**2 and c.state_bytes > 4 * (model.n + model.n**2)


# ---------------------------------------------------------------------------------------------- faults
BLOWUP = """
[model]
name = "blowup"
states = ["x1", "x2"]
[dynamics]
x1 = "-x1"
x2 = "a*x2"
[outputs]
x1 = "x1"
[parameters]
a = 1e53
"""
CUSP = """
[model]
name = "cusp"
states = ["x1", "x2"]
[dynamics]
x1 = "-sqrt(x2)"
x2 = "0"
[outputs]
x1 = "x1"
"""


def _python_status(model: Model, cfg: EKFConfig, u: np.ndarray, y: np.ndarray) -> tuple[int, int]:
    k = compile_model(model)
    n_t = y.shape[0]
    fn = getattr(ekf_module(k), f"ekf_filter_{cfg.method}")
    outputs = (np.empty((n_t, k.n)), np.empty((n_t, k.n)), np.empty(n_t))
    matrices = (cfg.x0.copy(), cfg.P0.copy(), cfg.Q_discrete.copy(), cfg.R.copy(), k.params.copy())
    status, step = fn(u, y, *matrices, cfg.Ts, 1, *outputs)
    return int(status), int(step)


@pytest.mark.parametrize(
    ("text", "expected"),
    [(BLOWUP, 2), (CUSP, 3)],
    ids=["P-not-positive-definite", "S-not-positive-definite"],
)
def test_failure_has_the_same_status_at_the_same_step(text: str, expected: int, tmp_path: Path) -> None:
    """An unobserved state whose variance overflows (P loses positive definiteness) and an infinite Jacobian
    (S not positive definite): same status, same step as the Python filter; x, P stay at the last good step."""
    model = model_from_toml(text)
    n_t = 20
    u = np.zeros((n_t, 0))
    y = np.ones((n_t, 1))
    cfg = EKFConfig(Q=[1e-3, 1e-3], R=[1e-2], P0=[1.0, 1.0], x0=[1.0, 0.0], Ts=1e-3)
    status, step = _python_status(model, cfg, u, y)
    assert status == expected and 0 < step < n_t
    ce = _compiled(model, tmp_path, prefix="fault")
    params = np.array([p.value for p in model.parameters])
    ccfg = ce.config(params, cfg.Ts, cfg.Q_discrete, cfg.R)
    st, _ = ce.init(ccfg, cfg.x0, cfg.P0)
    c = ce.run(ccfg, st, u, y)
    assert (c.status, c.step) == (status, step)
    assert st.k == step and st.status == status
    assert np.array_equal(np.array(st.x[:]), c.x[step - 1])  # the last good estimate is kept
    assert ce.step(ccfg, st, u[0], y[0]) == status  # and the failure sticks until init


def test_state_overflow_has_the_same_status_at_the_same_step(tmp_path: Path) -> None:
    model = get_machine("pm_dc")
    Ts = 1e-4
    t = np.arange(500) * Ts
    u = (24.0 + 12.0 * np.sin(2 * np.pi * 3 * t))[:, None]
    _x, y = _simulate(model, u, [0.0, 0.0, 0.4], Ts)
    u[300] = 1e308  # di/dt overflows: the prediction at step 301 is infinite
    cfg = EKFConfig(Q=[1e-2, 1.0, 1e-3], R=[0.05**2], P0=[1.0, 1e4, 1.0], x0=[0.0, 50.0, 0.0], Ts=Ts)
    status, step = _python_status(model, cfg, u, y)
    assert (status, step) == (1, 301)
    c = _run_c(_compiled(model, tmp_path, prefix="dc"), model, cfg, u, y)
    assert (c.status, c.step) == (status, step)


def test_init_refuses_an_unusable_prior(tmp_path: Path) -> None:
    model = get_machine("pm_dc")
    ce = _compiled(model, tmp_path, prefix="dc")
    params = np.array([p.value for p in model.parameters])
    good = ce.config(params, 1e-4, np.eye(3), np.eye(1))
    assert ce.init(good, [0.0, 0.0, 0.0], np.eye(3))[1] == 0
    assert ce.init(good, [0.0, np.nan, 0.0], np.eye(3))[1] == 4
    assert ce.init(ce.config(params, 0.0, np.eye(3), np.eye(1)), [0.0, 0.0, 0.0], np.eye(3))[1] == 4


# ---------------------------------------------------------------------------------------------- names, linking
@pytest.mark.parametrize("prefix", ["a;b", "x*/", "_a", "int", "a__b", "", "9a", "a" * 17, "été", 3])
def test_a_prefix_that_is_not_a_safe_c_name_is_refused(prefix: object) -> None:
    with pytest.raises(GeneratedCodeError, match="codegen prefix"):
        check_prefix(prefix)
    with pytest.raises(GeneratedCodeError):
        generate_ekf(get_machine("pm_dc"), prefix=prefix)  # type: ignore[arg-type]


def test_a_hostile_model_name_or_undeclared_symbol_never_becomes_code() -> None:
    model = get_machine("pm_dc")
    hostile = "x */ int evil(void); /*"
    with pytest.raises(DriveObsError, match="not an ASCII identifier"):
        dataclasses.replace(model, name=hostile)  # the model refuses it
    forced = copy.copy(model)
    object.__setattr__(forced, "name", hostile)  # and the generator too, if a model got it anyway
    with pytest.raises(GeneratedCodeError, match="model name"):
        generate_ekf(forced, prefix="ok")
    x = sp.Symbol("x")
    with pytest.raises(GeneratedCodeError, match="not a declared name"):
        CPrinter({x: "x"}, "double").expr(x + sp.Symbol('evil); system("rm'))
    with pytest.raises(GeneratedCodeError, match="cannot be printed as C"):
        CPrinter({x: "x"}, "double").expr(sp.floor(x))


CLASH = """
[model]
name = "clash"
states = ["user_ekf_fail", "user_EKF_OK"]   # a generated function's and a generated macro's names
inputs = ["HUGE_VAL"]
[dynamics]
user_ekf_fail = "-NOT_PD*user_ekf_fail + HUGE_VAL"
user_EKF_OK = "user_ekf_fail - user_EKF_OK"
[outputs]
user_EKF_OK = "user_EKF_OK"
[parameters]
NOT_PD = 3.0    # user_EKF_P_NOT_PD would be a status macro; the index macro is user_EKF_PARAM_NOT_PD
"""


def test_symbols_named_like_the_generated_code_stay_apart(tmp_path: Path) -> None:
    """Symbols spelled like the generated function, macros and math.h's HUGE_VAL: renamed, compiled, equal."""
    model = model_from_toml(CLASH, source="clash.toml")
    Ts, n_t = 1e-3, 300
    u = np.cos(np.arange(n_t) * Ts * 20.0)[:, None]
    _x, y = _simulate(model, u, [1.0, 0.0], Ts)
    cfg = EKFConfig(Q=[1e-4, 1e-4], R=[1e-2], P0=[1.0, 1.0], x0=[0.0, 0.0], Ts=Ts)
    c = _run_c(_compiled(model, tmp_path, prefix="user"), model, cfg, u, y)
    py = run_ekf(model, np.arange(n_t) * Ts, u, y, cfg)
    _assert_rel(c.x, py.x_hat, 1e-10, "x")
    header = generate_ekf(model, prefix="user").header
    assert "#define user_EKF_PARAM_NOT_PD 0" in header and "#define user_EKF_P_NOT_PD 2" in header
    # with the prefix m the renamed locals (m_...) meet the exported names (m_ekf_..., m_EKF_...): still apart
    _compiled(model_from_toml(CLASH.replace("user_", "m_")), tmp_path, prefix="m")


def test_two_models_link_into_one_library(tmp_path: Path, im_case: tuple, wrsm_case: tuple) -> None:  # type: ignore[type-arg]
    """IM and WRSM filters with distinct prefixes in one shared object: both run and agree with their own
    single builds (no symbol of one replaces the other's)."""
    files: dict[str, str] = {}
    comps = {}
    for prefix, case in (("im", im_case), ("ws", wrsm_case)):
        c = generate_ekf(case[0], prefix=prefix)
        comps[prefix] = c
        files.update({c.header_name: c.header, c.source_name: c.source, f"{prefix}_h.c": harness_source(c)})
    joint = build(files, tmp_path, name="both")
    for prefix, case in (("im", im_case), ("ws", wrsm_case)):
        model, _rec, cfg, u, y = case
        ce = CompiledEKF(joint, comps[prefix], model)
        c = _run_c(ce, model, cfg, u[:2000], y[:2000])
        py = run_ekf(model, np.arange(2000) * cfg.Ts, u[:2000], y[:2000], cfg)
        _assert_rel(c.x, py.x_hat, 1e-10, f"{prefix}: x")


def test_struct_sizes_are_the_reported_bytes(tmp_path: Path) -> None:
    for precision in ("double", "float"):
        model = get_machine("im_speed")
        ce = _compiled(model, tmp_path, prefix=f"sz{precision[0]}", precision=precision)
        c = generate_ekf(model, prefix="x", precision=precision)  # type: ignore[arg-type]
        assert ctypes.sizeof(ce.State) == c.state_bytes
        assert ctypes.sizeof(ce.Config) == c.config_bytes


# ---------------------------------------------------------------------------------------------- op count
def test_operation_count_is_that_of_the_printed_expressions() -> None:
    x, y, z = sp.symbols("x y z")
    pr = CPrinter({x: "x", y: "y", z: "z"}, "double")
    cases = [
        (x + y - z, OpCount(additions=2)),
        (-x * y / (z * x**2), OpCount(multiplications=1, divisions=1)),  # -y/(x*z) after sympy: x cancels
        (x**3 + 1 / x**2, OpCount(additions=1, multiplications=3, divisions=1)),
        (sp.sin(x) * sp.cos(y) + sp.Rational(2, 3) * x, OpCount(additions=1, multiplications=2, trig=2)),
        (1 / sp.sqrt(x * y), OpCount(multiplications=1, divisions=1, sqrt=1)),
    ]
    for expr, expected in cases:
        got = count_ops(expr)
        text = pr.expr(expr)
        assert got == expected, (text, got)
        assert len(re.findall(r"/(?!\d)", text)) == got.divisions  # literal rationals (2.0/3.0) fold
    # a whole step: RK4 costs more than Euler, and the WRSM's rotor angle costs trigonometric calls
    im_e, im_r = (generate_ekf(get_machine("im"), prefix="p", method=m).ops for m in ("euler", "rk4"))
    assert im_r.multiplications > 2 * im_e.multiplications and im_e.trig == 0
    ws = generate_ekf(get_machine("wrsm_mech"), prefix="p", method="rk4").ops
    assert ws.trig == 8  # sin and cos of theta at each of the four stages
    assert im_e.sqrt == 2 and im_e.divisions > 0  # 1/sqrt of the two Cholesky pivots of S (2 outputs)
