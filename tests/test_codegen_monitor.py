"""The generated C monitor (driveobs.codegen.monitor) against the Python monitor, compiled with the system C
compiler (-std=c99 -Wall -Wextra -Werror -pedantic) and run through ctypes over simulated recordings.

Comparison rule (double): on every sample, |c - python| <= 1e-10 (|python| + S) where S is the channel's
scale: its largest magnitude over the recording and, for a filtered derivative, omega_c times the largest
magnitude of the filtered signal (the derivative filter's output z_2 is a difference of terms of that size,
so its rounding is relative to it, in C as in Python). NaN (undefined) exactly where Python has NaN; the
flag (0 lowered, 1 raised, 2 undefined) identical on every sample. The windowed measure is compared on its
square, the smallest eigenvalue it is the root of: |c^2 - p^2| <= 1e-10 (p^2 + S^2) (an eigenvalue near
zero is known to about 1e-16 of the matrix's norm, by LAPACK as by the C Jacobi iteration; its square root
to about 1e-8: the root amplifies the rounding, not the algorithms' difference).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from driveobs.codegen.build import build, find_compiler
from driveobs.codegen.monitor import generate_monitor, monitor_config_values
from driveobs.codegen.monitor_binding import CMonitor, MonitorRun, python_flag
from driveobs.errors import DriveObsError, GeneratedCodeError
from driveobs.machines import get_machine
from driveobs.model import Model
from driveobs.modelfile import model_from_toml, model_to_toml
from driveobs.monitor import MonitorConfig, ObservabilityMonitor, monitor_recording
from driveobs.recording import Recording
from driveobs.simulation import PiecewiseLinear, simulate, v_over_f
from driveobs.studies.scenario import load_scenario

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler (cc or gcc) on the PATH")

#: float: the largest error relative to the channel's scale S (see the module doc), measured on these
#: recordings (documented in driveobs.codegen.monitor): values and model expressions, filtered derivatives
FLOAT_VALUE_BOUND = 1e-5
FLOAT_DERIVED_BOUND = 2e-4


def _scenario(name: str, t_end: float) -> Recording:
    sc = load_scenario(name)
    return dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, t_end=t_end)).simulate()


@pytest.fixture(scope="module")
def wrsm_standstill() -> Recording:
    """Section 5.1: the WRSM at standstill, without (to 1 s) then with the 1 kHz field injection."""
    return _scenario("wrsm-standstill-hf", 1.5)


@pytest.fixture(scope="module")
def im_zero_frequency() -> Recording:
    """Section 5.2: the IM's V/f voltages from 5 Hz through the ramp to 0 Hz (DC) from 2 s to 3 s, and DC."""
    return _scenario("im-zero-frequency", 3.5)


def _arrays(model: Model, rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    def stack(names: tuple[str, ...]) -> np.ndarray:
        return np.stack([rec[n] for n in names], axis=1) if names else np.zeros((len(rec), 0))

    return stack(model.state_names), stack(model.output_names), stack(model.input_names)


def _c_monitor(
    tmp_path, model: Model, cfg: MonitorConfig, *, precision: str = "double", determinant: bool = True, prefix="m"
) -> CMonitor:
    code = generate_monitor(
        model,
        prefix=prefix,
        precision=precision,
        derivatives=cfg.derivatives,
        determinant=determinant,
        windowed=cfg.windowed,
        window_max=cfg.window_samples,
    )
    c = code.component
    b = build({c.header_name: c.header, c.source_name: c.source}, tmp_path, name=f"{prefix}_{precision}")
    return CMonitor(b.load(), code.layout, monitor_config_values(model, cfg, code.layout))


def _scales(model: Model, rec: Recording, cfg: MonitorConfig, py: dict[str, np.ndarray]) -> dict[str, float]:
    """S of every indicator (see the module doc)."""
    out = {k: float(np.nanmax(np.abs(v))) if np.any(np.isfinite(v)) else 0.0 for k, v in py.items()}
    if cfg.derivatives == "filter":
        for k in [k for k in out if k.startswith("d") and k[1:] in out]:
            out[k] = max(out[k], cfg.filter.omega_c * out[k[1:]])
    return out


def _compare(
    run: MonitorRun, py: dict[str, np.ndarray], scales: dict[str, float], tol: float, skip: tuple[str, ...] = ()
) -> dict[str, float]:
    """The largest error relative to ``|python| + S`` per indicator; asserts NaN where Python has NaN."""
    worst = {}
    for k, c in run.indicators.items():
        if k in skip:
            continue
        p = py[k]
        assert np.array_equal(np.isnan(c), np.isnan(p)), f"{k}: undefined at other samples than in Python"
        ok = ~np.isnan(p)
        if k.startswith("sigma_"):  # compared on the eigenvalue (see the module doc)
            err = np.abs(c[ok] ** 2 - p[ok] ** 2) / (p[ok] ** 2 + scales[k] ** 2 + 1e-300)
        else:
            err = np.abs(c[ok] - p[ok]) / (np.abs(p[ok]) + scales[k] + 1e-300)
        worst[k] = float(np.max(err)) if err.size else 0.0
        assert worst[k] <= tol, f"{k}: relative error {worst[k]:.3g} > {tol:g}"
    return worst


def _check_double(tmp_path, model: Model, rec: Recording, cfg: MonitorConfig, determinant: bool = True) -> np.ndarray:
    cm = _c_monitor(tmp_path, model, cfg, determinant=determinant)
    run = cm.run(*_arrays(model, rec))
    py = monitor_recording(rec, model, cfg, determinant=determinant).indicators
    assert set(run.indicators) <= set(py)
    _compare(run, py, _scales(model, rec, cfg, py), 1e-10)
    flag = python_flag(py["flag"])
    assert np.array_equal(run.flag, flag)
    return flag


# ---------------------------------------------------------------------------------------------- double
@pytest.mark.parametrize(("derivatives", "windowed"), [("filter", True), ("model", True), ("filter", False)])
def test_double_is_the_python_monitor_on_the_wrsm_standstill_recording(
    tmp_path, wrsm_standstill: Recording, derivatives: str, windowed: bool
) -> None:
    cfg = MonitorConfig(Ts=1e-4, derivatives=derivatives, windowed=windowed)  # type: ignore[arg-type]
    flag = _check_double(tmp_path, get_machine("wrsm"), wrsm_standstill, cfg)
    assert 0 < np.count_nonzero(flag == 1) < len(flag)  # raised at standstill, lowered by the injection


@pytest.mark.parametrize(("derivatives", "windowed"), [("filter", True), ("model", True), ("filter", False)])
def test_double_is_the_python_monitor_on_the_im_zero_frequency_recording(
    tmp_path, im_zero_frequency: Recording, derivatives: str, windowed: bool
) -> None:
    """The scenario's plant (eq. ss_im with the load torque as an input) watched by its own model; its five
    states give no square delta_y2 matrix, so the determinant is left out on both sides."""
    model = load_scenario("im-zero-frequency").plant.model
    cfg = MonitorConfig(Ts=5e-5, derivatives=derivatives, windowed=windowed)  # type: ignore[arg-type]
    flag = _check_double(tmp_path, model, im_zero_frequency, cfg, determinant=False)
    # the condition alone is raised at zero frequency; the window sees the state (the speed is measured)
    assert (np.count_nonzero(flag == 1) > 0) == (not windowed)
    skipped = dict(generate_monitor(model, prefix="m").layout.skipped)
    assert "not square" in skipped["delta_y2"]  # said, not generated


def test_double_is_the_python_monitor_for_the_im_with_delta_y2(tmp_path) -> None:
    """The library IM (with T_r as a state): delta_y2 of eq. delta_im too, V/f through 0 Hz."""
    f = PiecewiseLinear((0.0, 0.2, 0.4, 0.6), (5.0, 5.0, 0.0, 0.0))
    rec = simulate(
        get_machine("im"),
        t_end=0.6,
        Ts=5e-5,
        x0={"T_r": 2.0, "psi_ra": 0.03},
        drivers=[v_over_f(f, v_per_hz=0.2, v_boost=0.9)],
    )
    _check_double(tmp_path, get_machine("im"), rec, MonitorConfig(Ts=5e-5))


def test_the_online_python_monitor_gives_the_same_numbers(tmp_path, wrsm_standstill: Recording) -> None:
    """ObservabilityMonitor fed sample by sample over the start of the injection (0.95 s to 1.1 s)."""
    model = get_machine("wrsm")
    cfg = MonitorConfig(Ts=1e-4)
    a, b = 9500, 11000
    rec = Recording(wrsm_standstill.t[a:b], {n: wrsm_standstill[n][a:b] for n in wrsm_standstill.names})
    mon = ObservabilityMonitor(model, cfg)
    rows = [
        mon.update(
            float(rec.t[k]), {s: rec[s][k] for s in model.state_names}, {s: rec[s][k] for s in model.input_names}
        )
        for k in range(len(rec))
    ]
    py = {key: np.array([r[key] for r in rows]) for key in rows[0]}
    run = _c_monitor(tmp_path, model, cfg).run(*_arrays(model, rec))
    _compare(run, py, _scales(model, rec, cfg, py), 1e-10)
    assert np.array_equal(run.flag, python_flag(py["flag"]))


def test_undefined_indicators_are_nan_and_the_flag_undefined(tmp_path) -> None:
    """Zero currents: Psi_O = 0, omega_O = 0/0 is undefined in C as in Python, the flag is 2 (not 0)."""
    model = get_machine("wrsm")
    N = 50
    rec = Recording(
        np.arange(N) * 1e-4,
        {n: np.zeros(N) for n in (*model.state_names, *model.input_names)},
    )
    cfg = MonitorConfig(Ts=1e-4, windowed=False)
    run = _c_monitor(tmp_path, model, cfg).run(*_arrays(model, rec))
    py = monitor_recording(rec, model, cfg).indicators
    assert np.all(np.isnan(run.indicators["omega_O"])) and np.all(np.isnan(py["omega_O"]))
    assert np.all(run.flag == 2)
    assert np.array_equal(run.flag, python_flag(py["flag"]))


def test_a_model_without_flux_linkages_watches_the_windowed_measure_alone(tmp_path) -> None:
    """No observability vector: the flag watches sigma_window alone, in C as in Python (a PMSM at standstill
    with and without a square-wave injection at half the sample rate)."""
    from test_monitor import F_INJ, TS_INJ, _standstill

    model = dataclasses.replace(get_machine("ipmsm"), flux=None, name="ipmsm_without_flux")
    with pytest.raises(GeneratedCodeError, match="windowed"):
        generate_monitor(model, prefix="m", windowed=False)
    for injection in (True, False):
        rec = _standstill("ipmsm", injection=injection, t_end=0.2)
        cfg = MonitorConfig(Ts=TS_INJ, injection_frequency=F_INJ if injection else None)
        cm = _c_monitor(tmp_path, model, cfg, prefix=f"n{int(injection)}")
        assert cm.layout.watched is None and "omega_O" not in cm.layout.indicators
        run = cm.run(*_arrays(model, rec))
        py = monitor_recording(rec, model, cfg).indicators
        _compare(run, py, _scales(model, rec, cfg, py), 1e-10)
        assert np.array_equal(run.flag, python_flag(py["flag"]))
        if injection:  # the window sees the state through the injection
            assert not np.any(run.flag[rec.t > 0.03] == 1)
        else:  # constant currents at standstill: nothing sees the angle
            assert np.all(run.flag[rec.t > 0.15] == 1)


# ---------------------------------------------------------------------------------------------- config
def test_config_prepare_is_the_derivative_filter_and_checks_the_settings(tmp_path) -> None:
    model = get_machine("spmsm")
    cfg = MonitorConfig(Ts=1e-4, injection_frequency=1000.0)
    cm = _c_monitor(tmp_path, model, cfg)
    assert cm.status == 0
    co = cm.coefficients()
    f = cfg.filter
    for got, want in ((co["phi"], f.Phi), (co["gamma0"], f.Gamma0), (co["gamma1"], f.Gamma1)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    assert float(co["rms_pole"]) == pytest.approx(cfg.rms_pole, rel=1e-15)
    values = monitor_config_values(model, cfg, cm.layout)
    # each setting MonitorConfig / DerivativeFilter refuses gives a negative code
    for key, bad, code in (
        ("Ts", -1.0, -1),
        ("omega_c", 0.0, -2),
        ("zeta", math.nan, -3),
        ("omega_c", 1.01 * math.pi / 1e-4, -4),
        ("threshold", 0.0, -5),
        ("release", 0.5 * values["threshold"], -6),
        ("tau", math.inf, -7),
        ("window_samples", 1, -8),
        ("window_samples", cm.layout.window_max + 1, -8),
        ("window_threshold", -0.1, -9),
        ("window_release", 0.5 * values["window_threshold"], -10),
        ("nominal", [math.nan] * len(model.state_names), -11),
    ):
        bad_cm = CMonitor(cm.lib, cm.layout, {**values, key: bad})
        assert bad_cm.status == code, key
    with pytest.raises(GeneratedCodeError, match="windowed"):
        monitor_config_values(model, MonitorConfig(Ts=1e-4, windowed=False), cm.layout)
    with pytest.raises(GeneratedCodeError, match="window_max"):
        monitor_config_values(model, MonitorConfig(Ts=1e-4, window=1.0), cm.layout)
    with pytest.raises(GeneratedCodeError, match="derivatives"):
        monitor_config_values(model, MonitorConfig(Ts=1e-4, derivatives="model"), cm.layout)


# ---------------------------------------------------------------------------------------------- float
def test_float_is_within_the_documented_bound(tmp_path, wrsm_standstill: Recording, im_zero_frequency) -> None:
    """Single precision against the Python monitor (double); the bounds are the module's documented ones."""
    cases = (
        (get_machine("wrsm"), wrsm_standstill, MonitorConfig(Ts=1e-4), True),
        (
            load_scenario("im-zero-frequency").plant.model,
            im_zero_frequency,
            MonitorConfig(Ts=5e-5),
            False,
        ),
    )
    for j, (model, rec, cfg, det) in enumerate(cases):
        cm = _c_monitor(tmp_path, model, cfg, precision="float", determinant=det, prefix=f"f{j}")
        run = cm.run(*_arrays(model, rec))
        py = monitor_recording(rec, model, cfg, determinant=det).indicators
        scales = _scales(model, rec, cfg, py)
        values = [
            k for k in run.indicators if k in ("i_sd", "i_sq", "i_f", "psi_Od", "psi_Oq", "omega_r", "T_m", "sigma_min")
        ]
        _compare(run, py, scales, FLOAT_VALUE_BOUND, skip=tuple(k for k in run.indicators if k not in values))
        _compare(run, py, scales, FLOAT_DERIVED_BOUND, skip=tuple(values))
        flag = python_flag(py["flag"])
        assert np.count_nonzero(run.flag != flag) <= 1e-3 * len(rec)


def test_float_delta_y2_overflows_and_is_documented(tmp_path) -> None:
    """The IM's delta_y2 (about 6e23 in SI) has intermediate products beyond float's 3.4e38: not finite in
    single precision, as the module says."""
    import driveobs.codegen.monitor as mod

    assert "delta_y2" in (mod.__doc__ or "") and "overflow" in (mod.__doc__ or "")
    f = PiecewiseLinear((0.0, 0.1), (5.0, 5.0))
    rec = simulate(
        get_machine("im"),
        t_end=0.1,
        Ts=5e-5,
        x0={"T_r": 2.0, "psi_ra": 0.03},
        drivers=[v_over_f(f, v_per_hz=0.2, v_boost=0.9)],
    )
    cm = _c_monitor(tmp_path, get_machine("im"), MonitorConfig(Ts=5e-5, windowed=False), precision="float")
    run = cm.run(*_arrays(get_machine("im"), rec))
    assert not np.all(np.isfinite(run.indicators["delta_y2"][1:]))
    assert np.all(np.isfinite(run.indicators["condition"][1:]))


# ---------------------------------------------------------------------------------------------- names
def test_prefixes_that_are_no_c_identifier_are_refused() -> None:
    model = get_machine("wrsm")
    for bad in ("a;b", "_x", "x y", "int", "", "a" * 40, "a}\n#include <stdio.h>", 3):
        with pytest.raises(DriveObsError):
            generate_monitor(model, prefix=bad)  # type: ignore[arg-type]


def test_hostile_parameter_names_stay_inside_the_generated_code(tmp_path) -> None:
    """A user model whose parameters are named like C keywords and math.h functions (and the generated code's
    own locals) compiles and gives the library model's numbers: names never reach C as identifiers."""
    text = model_to_toml(get_machine("spmsm"))
    renames = {"R_s": "double", "L_0": "cfg", "psi_r": "st"}
    for old, new in renames.items():
        assert re.search(rf"\b{old}\b", text), old
        text = re.sub(rf"\b{old}\b", new, text)
    text = re.sub(r'name = "spmsm"', 'name = "int"', text, count=1)
    try:
        model = model_from_toml(text, source="hostile.toml")
    except DriveObsError as exc:  # a keyword refused where it is read is fine too
        pytest.skip(f"the model file refuses the names already: {exc}")
    cfg = MonitorConfig(Ts=1e-4, derivatives="model")
    t = np.arange(400) * 1e-4
    theta = 50.0 * t
    rec = Recording(
        t,
        {
            "i_sa": -5 * np.sin(theta) + 0.1,
            "i_sb": 5 * np.cos(theta),
            "omega": np.full_like(t, 50.0),
            "theta": theta,
            "v_sa": np.cos(theta),
            "v_sb": np.sin(theta),
        },
    )
    run = _c_monitor(tmp_path, model, cfg).run(*_arrays(model, rec))
    py = monitor_recording(rec, model, cfg).indicators
    _compare(run, py, _scales(model, rec, cfg, py), 1e-10)


def test_a_model_name_that_could_end_a_comment_is_refused() -> None:
    """The model's name goes into comments of the generated code: only a checked identifier does (the model
    refuses it already; the generator checks it again)."""
    for bad in ("x */ int evil; /*", "a\nb", ""):
        with pytest.raises(DriveObsError, match="model name"):
            generate_monitor(dataclasses.replace(get_machine("spmsm"), name=bad), prefix="m")


def test_two_models_link_into_one_program(tmp_path) -> None:
    """The WRSM's and the IM's monitors (prefixes wr and im) in one shared object, both callable."""
    files = {}
    codes = {}
    for prefix, name in (("wr", "wrsm"), ("im", "im")):
        code = generate_monitor(get_machine(name), prefix=prefix)
        files[code.component.header_name] = code.component.header
        files[code.component.source_name] = code.component.source
        codes[prefix] = code
    files["both.c"] = (
        '#include "wr_monitor.h"\n#include "im_monitor.h"\n'
        "unsigned long both_bytes(void) { return wr_monitor_state_bytes() + im_monitor_state_bytes(); }\n"
    )
    lib = build(files, tmp_path, name="both").load()
    lib.both_bytes.restype = __import__("ctypes").c_ulong
    assert lib.both_bytes() == codes["wr"].layout.state_bytes + codes["im"].layout.state_bytes


def test_the_generated_source_is_self_contained() -> None:
    """Only math.h, no dynamic memory, no mutable global, no recursion (no function calls itself)."""
    for name in ("wrsm", "im", "spmsm", "ipmsm", "syrm", "hesm"):
        c = generate_monitor(get_machine(name), prefix="p", precision="float").component
        includes = re.findall(r"#include\s*(\S+)", c.source)
        assert includes == ["<math.h>", '"p_monitor.h"'], name
        assert not re.search(
            r"\b(malloc|calloc|realloc|free|printf|static\s+(?!int|void|p_monitor_real\s+\w+\())", c.source
        )
        for fn, body in _functions(c.source).items():
            assert not re.search(rf"\b{fn}\(", body), f"{fn} calls itself"
        assert c.ops.flops > 0 and c.state_bytes > 0 and c.config_bytes > 0


def _functions(source: str) -> dict[str, str]:
    """Function name -> body text of every definition in a generated source (definitions start at column 0;
    a body ends at the next line that is a lone ``}``, or on the definition's line for a one-liner)."""
    out: dict[str, str] = {}
    lines = source.splitlines()
    for j, line in enumerate(lines):
        m = re.match(r"[A-Za-z_][\w \*]*?\b(\w+)\((.*)$", line)
        if not m or line.rstrip().endswith(";"):
            continue
        rest = m.group(2)
        if rest.rstrip().endswith("}"):
            out[m.group(1)] = rest.split("{", 1)[1]
            continue
        k = j + 1
        while k < len(lines) and lines[k] != "}":
            k += 1
        out[m.group(1)] = "\n".join(lines[j + 1 : k])
    return out
