"""The indicator engine on a user's own model: a copy of the library IM and WRSM with every state, input,
output and parameter renamed and the states reordered (declared roles in its ``[flux]`` table) gives the
library machine's indicators and flag spans over the same (renamed) recording; nothing is looked up by name.
A model without roles is refused with a reason that names it and the missing ``[flux]`` table."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from driveobs.codegen.monitor_plan import _plan
from driveobs.machines import get_machine
from driveobs.model import Model
from driveobs.modelfile import model_from_toml, model_to_toml
from driveobs.monitor import (
    MonitorConfig,
    MonitorError,
    ObservabilityMonitor,
    induction_indicators,
    machine_kind,
    measuring_output,
    model_signals,
    monitor_recording,
    stator_voltages,
)
from driveobs.recording import Recording
from test_monitor import TS_IM, TS_SM, _im_recording, _wrsm_recording

IM_STATES = {"i_sa": "ia", "i_sb": "ib", "psi_ra": "phia", "psi_rb": "phib", "omega_e": "w", "T_r": "tl"}
IM_INPUTS = {"v_sa": "ua", "v_sb": "ub"}
SM_STATES = {"i_sa": "ia", "i_sb": "ib", "i_f": "ifd", "omega": "w", "theta": "ang"}
SM_INPUTS = {"v_sa": "ua", "v_sb": "ub", "v_f": "uf"}
#: sections whose lines are expressions of the model's names (keys and values renamed)
_EXPRESSIONS = {"dynamics", "derived", "flux", "flux.rotor"}


def _sub(text: str, ren: dict[str, str]) -> str:
    pat = re.compile(r"\b(" + "|".join(sorted(map(re.escape, ren), key=len, reverse=True)) + r")\b")
    return pat.sub(lambda m: ren[m.group(1)], text)


def _renamed(
    model: Model, states: dict[str, str], inputs: dict[str, str]
) -> tuple[Model, dict[str, str], dict[str, str]]:
    """``model`` written out, every name renamed (parameters and derived quantities ``c<j>``, outputs
    ``y_<state>``), the states and inputs listed in reverse order, and read back; returns the maps old -> new
    of the symbols and of the outputs."""
    ren = {**states, **inputs}
    ren.update({p: f"c{j}" for j, p in enumerate(model.parameter_names)})
    ren.update({d.name: f"d{j}x" for j, d in enumerate(model.derived)})
    outs = {o: f"y_{_sub(o, ren)}" for o in model.output_names}
    lines, section = [], ""
    for line in model_to_toml(model).splitlines():
        head = re.fullmatch(r"\[(.+)\]", line)
        if head:
            section = head.group(1)
            if section.startswith("variables."):
                line = f"[variables.{_sub(section[len('variables.') :], ren)}]"
        elif section == "model" and line.startswith(("states =", "inputs =")):
            key, names = line.split(" = ")
            line = f"{key} = {_sub(names, ren).replace('[', '').replace(']', '')}"
            line = line.split(" = ")[0] + " = [" + ", ".join(reversed(line.split(" = ")[1].split(", "))) + "]"
        elif section == "model" and line.startswith("name ="):
            line = f'name = "my_{model.name}"'
        elif section in _EXPRESSIONS:
            line = _sub(line, ren)
        elif section in ("outputs", "output_units") and " = " in line:
            key, value = line.split(" = ", 1)
            line = f"{outs[key]} = {_sub(value, ren) if section == 'outputs' else value}"
        elif section == "parameters" and " = " in line:
            key, value = line.split(" = ", 1)
            line = f"{ren[key]} = {value}"
        lines.append(line)
    return model_from_toml("\n".join(lines) + "\n", source=f"renamed {model.name}"), ren, outs


def _renamed_recording(rec: Recording, ren: dict[str, str], outs: dict[str, str]) -> Recording:
    """The recording's channels renamed, with each output's measurement under the renamed output's name."""
    ch = {ren.get(k, k): rec[k] for k in rec.names}
    for o, new in outs.items():  # the measured outputs (simulated without noise: the currents)
        ch[new] = rec[o]
    return Recording(rec.t.copy(), ch)


def _same(ref: dict[str, np.ndarray], got: dict[str, np.ndarray], back: dict[str, str]) -> None:
    """Every indicator of ``ref`` is in ``got`` (rotor-circuit signals under their renamed names), ~1e-12."""
    assert {back.get(k, k) for k in got} == set(ref)
    for k, v in got.items():
        r = ref[back.get(k, k)]
        assert np.array_equal(np.isnan(v), np.isnan(r)), k
        ok = np.isfinite(r)
        if k.startswith("sigma_"):  # sqrt of the smallest eigenvalue of a Gram matrix of unit-norm rows (entries
            # of order 1): compared on the eigenvalue, whose rounding is absolute (~1e-15), not relative
            np.testing.assert_allclose(v[ok] ** 2, r[ok] ** 2, rtol=1e-12, atol=1e-13, err_msg=k)
            continue
        scale = float(np.max(np.abs(r[ok]))) if np.any(ok) else 1.0
        np.testing.assert_allclose(v[ok], r[ok], rtol=1e-12, atol=1e-12 * scale, err_msg=k)


@pytest.fixture(scope="module")
def im_pair() -> tuple[Model, Model, Recording, Recording]:
    lib = get_machine("im")
    mine, ren, outs = _renamed(lib, IM_STATES, IM_INPUTS)
    rec = _im_recording()
    return lib, mine, rec, _renamed_recording(rec, ren, outs)


@pytest.fixture(scope="module")
def sm_pair() -> tuple[Model, Model, Recording, Recording]:
    lib = get_machine("wrsm")
    mine, ren, outs = _renamed(lib, SM_STATES, SM_INPUTS)
    rec = _wrsm_recording()
    return lib, mine, rec, _renamed_recording(rec, ren, outs)


def test_the_renamed_models_share_no_name_with_the_library(im_pair, sm_pair) -> None:
    for lib, mine, _, _ in (im_pair, sm_pair):
        old = {*lib.state_names, *lib.input_names, *lib.output_names, *lib.parameter_names}
        new = {*mine.state_names, *mine.input_names, *mine.output_names, *mine.parameter_names}
        assert not old & new
        assert mine.state_names != tuple(_sub(s, {**IM_STATES, **SM_STATES}) for s in lib.state_names)  # reordered
        assert machine_kind(mine) == machine_kind(lib)
    im = im_pair[1]
    assert im.input_names == ("ub", "ua")  # reversed: the alpha voltage is found from the equations
    assert stator_voltages(im) == ("ua", "ub") and stator_voltages(im_pair[0]) == ("v_sa", "v_sb")
    assert measuring_output(im, "ia") == "y_ia" and measuring_output(im, "phia") is None


@pytest.mark.parametrize("derivatives", ["filter", "model"])
def test_renamed_induction_machine_gives_the_library_indicators(im_pair, derivatives: str) -> None:
    lib, mine, rec, rec2 = im_pair
    cfg = MonitorConfig(Ts=TS_IM, derivatives=derivatives)  # type: ignore[arg-type]
    ref = monitor_recording(rec, lib, cfg)
    got = monitor_recording(rec2, mine, cfg)
    _same(ref.indicators, got.indicators, {})
    assert got.spans == ref.spans and ref.spans  # the DC stretch raises the flag
    assert got.summary["spans"] == ref.summary["spans"] and got.units == ref.units
    # the engine's functions, with the user's names
    sig = {**{IM_STATES[s]: rec[s] for s in IM_STATES}, **{IM_INPUTS[s]: rec[s] for s in IM_INPUTS}}
    _same(induction_indicators(lib, {s: rec[s] for s in (*IM_STATES, *IM_INPUTS)}), induction_indicators(mine, sig), {})


def test_renamed_induction_machine_sample_by_sample(im_pair) -> None:
    lib, mine, rec, rec2 = im_pair
    cfg = MonitorConfig(Ts=TS_IM)
    a, b = ObservabilityMonitor(lib, cfg), ObservabilityMonitor(mine, cfg)
    for k in range(0, 400):
        ra = a.update(float(rec.t[k]), {s: rec[s][k] for s in lib.state_names}, {s: rec[s][k] for s in lib.input_names})
        rb = b.update(
            float(rec.t[k]), {s: rec2[s][k] for s in mine.state_names}, {s: rec2[s][k] for s in mine.input_names}
        )
        assert set(ra) == set(rb)
        for key, v in ra.items():
            assert rb[key] == pytest.approx(v, rel=1e-12, abs=1e-12, nan_ok=True), (k, key)


@pytest.mark.parametrize("derivatives", ["filter", "model"])
def test_renamed_wound_rotor_machine_gives_the_library_indicators(sm_pair, derivatives: str) -> None:
    lib, mine, rec, rec2 = sm_pair
    cfg = MonitorConfig(Ts=TS_SM, derivatives=derivatives)  # type: ignore[arg-type]
    ref = monitor_recording(rec, lib, cfg)
    got = monitor_recording(rec2, mine, cfg)
    back = {"ifd": "i_f", "difd": "di_f"}  # a rotor circuit's signals are named after its current
    _same(ref.indicators, got.indicators, back)
    assert "delta" in got.indicators and "omega_minus_omega_O" in got.indicators
    assert got.spans == ref.spans and got.summary["spans"] == ref.summary["spans"]
    assert got.units["ifd"] == "A" and got.units["difd"] == "A/s"
    x = {SM_STATES[s]: rec[s] for s in SM_STATES}
    u = {SM_INPUTS[s]: rec[s] for s in SM_INPUTS}
    ref_sig = model_signals(lib, {s: rec[s] for s in SM_STATES}, {s: rec[s] for s in SM_INPUTS})
    _same(ref_sig, model_signals(mine, x, u), back)


def test_renamed_models_give_the_library_c_plan(im_pair, sm_pair) -> None:
    """The generated C monitor's plan (its indicators and filtered channels) is the library machine's."""
    for (lib, mine, _, _), back in ((im_pair, {}), (sm_pair, {"ifd": "i_f", "difd": "di_f"})):
        p_lib, p_mine = _plan(lib, "filter", True, True), _plan(mine, "filter", True, True)
        assert [back.get(k, k) for k, _ in p_mine.indicators] == [k for k, _ in p_lib.indicators]
        assert p_mine.watched == p_lib.watched and len(p_mine.filter_inputs) == len(p_lib.filter_inputs)


def test_a_model_without_roles_is_refused_with_the_reason(im_pair) -> None:
    bare = dataclasses.replace(im_pair[1], flux=None, name="bare_im")
    rec2 = im_pair[3]
    for call in (
        lambda: machine_kind(bare),
        lambda: ObservabilityMonitor(bare, MonitorConfig(Ts=TS_IM)),
        lambda: monitor_recording(rec2, bare, MonitorConfig(Ts=TS_IM)),
        lambda: induction_indicators(bare, {s: rec2[s] for s in (*bare.state_names, *bare.input_names)}),
        lambda: stator_voltages(bare),
    ):
        with pytest.raises(MonitorError, match=r"'bare_im'.*\[flux\]"):
            call()
    # a machine with a declared angle but no roles: only the windowed measure, refused without it
    sm = dataclasses.replace(get_machine("ipmsm"), flux=None, name="bare_pm")
    with pytest.raises(MonitorError, match=r"'bare_pm'.*\[flux\].*no windowed measure"):
        ObservabilityMonitor(sm, MonitorConfig(Ts=TS_SM, windowed=False))
    with pytest.raises(MonitorError, match=r"'bare_pm'.*\[flux\]"):
        model_signals(sm, {}, {})


def test_stator_voltages_must_be_an_alpha_beta_pair(im_pair) -> None:
    """Inputs that drive the stator currents are found from the equations: not two, or not a pair, is refused."""
    mine = im_pair[1]
    ua, ub = mine.syms("ua ub")

    def changed(state: str, expr, name: str) -> Model:
        dyn = list(mine.dynamics)
        j = mine.state_names.index(state)
        dyn[j] = expr(dyn[j])
        return dataclasses.replace(mine, dynamics=tuple(dyn), name=name)

    lopsided = changed("ia", lambda e: e + ub, "lopsided")  # ub drives ia too, but ua not ib
    with pytest.raises(MonitorError, match=r"'lopsided'.*no alpha-beta voltage pair"):
        stator_voltages(lopsided)
    one = changed("ib", lambda e: e.xreplace({ub: ua}), "one_voltage")  # ua drives both, ub none
    with pytest.raises(MonitorError, match=r"'one_voltage'.*driven by 1 inputs"):
        stator_voltages(one)
