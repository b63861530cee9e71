"""The maps of a user's own model: found through its declared roles and equations, never through symbol names.

A copy of a library machine with every state, input, parameter, derived quantity and output renamed, and its
states and inputs in reverse order, gives the library machine's IM operating map, dq map and injection map
column by column (the steady-state signals under the user's names); a model without roles is refused with a
reason naming the model and the missing ``[flux]`` table.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from driveobs.cli import main
from driveobs.machines import get_machine
from driveobs.model import Model
from driveobs.modelfile import model_from_toml, model_to_toml
from driveobs.studies.maps import (
    Axis,
    MapError,
    ObservabilityMap,
    default_dq_envelope,
    default_im_envelope,
    im_operating_map,
    im_steady_state,
    sm_dq_map,
    sm_injection_map,
)
from driveobs.studies.maps.grid import winding_inputs
from driveobs.studies.maps.injection import default_amplitude

#: relative to the largest value of a column: the maps agree to round-off (the Gramian's simulation and the
#: SVD run over reordered states)
RTOL = 1e-12
RTOL_GRAMIAN = 1e-11


def _renamed(model: Model) -> tuple[Model, dict[str, str]]:
    """The model with opaque names (``s0, s1, ...`` states, ``u*`` inputs, ``k*`` parameters, ``d*`` derived,
    ``y*`` outputs) and its states and inputs in reverse order, through its model file; and the renaming."""
    groups = (
        ("s", model.state_names),
        ("u", model.input_names),
        ("k", model.parameter_names),
        ("d", [d.name for d in model.derived]),
        ("y", model.output_names),
    )
    ren: dict[str, str] = {}
    for prefix, names in groups:
        for n in names:
            ren.setdefault(n, f"{prefix}{len(ren)}")
    text = model_to_toml(model)
    text = re.sub(r"\b(" + "|".join(sorted(ren, key=len, reverse=True)) + r")\b", lambda m: ren[m.group(1)], text)
    for key, names in (("states", model.state_names), ("inputs", model.input_names)):
        listed = ", ".join(f'"{ren[n]}"' for n in reversed(names))
        text = re.sub(rf"^{key} = \[.*\]$", f"{key} = [{listed}]", text, count=1, flags=re.M)
    user = model_from_toml(text.replace(f'name = "{model.name}"', 'name = "users_machine"', 1))
    assert not set(ren) & {*user.state_names, *user.input_names, *user.parameter_names}
    assert user.state_names == tuple(ren[n] for n in reversed(model.state_names))
    return user, ren


def _same_map(lib: ObservabilityMap, user: ObservabilityMap, ren: dict[str, str], rtol: float = RTOL) -> None:
    """Column by column: the map's own columns under their names, the steady state under the user's names."""
    back = {v: k for k, v in ren.items()}
    cols = {back.get(c, c): v for c, v in user.columns.items()}
    assert list(cols) == [c for c in cols if c in lib.columns] and set(cols) == set(lib.columns)
    assert user.shape == lib.shape and user.measures == lib.measures
    assert {back.get(c, c): u for c, u in user.units.items()} == lib.units
    for name, a in lib.columns.items():
        b = cols[name]
        if a.dtype == object:  # the least observable direction, named by the model's states
            assert [str(x) for x in a] == [re.sub(r"\w+", lambda m: back.get(m[0], m[0]), str(y)) for y in b], name
            continue
        assert np.array_equal(np.isfinite(a), np.isfinite(b)), name
        fin = np.isfinite(a)
        scale = float(np.max(np.abs(a[fin]), initial=0.0)) or 1.0
        tol = RTOL_GRAMIAN if name.startswith("lambda") else rtol
        if name == "condition":  # sigma_max / sigma_min: relative, where sigma_min is not round-off
            well = fin & (lib.columns["sigma_min"] > 1e-8 * lib.columns["sigma_max"])
            np.testing.assert_allclose(b[well], a[well], rtol=1e-9, err_msg=name)
            continue
        np.testing.assert_allclose(b[fin], a[fin], rtol=0.0, atol=tol * scale, err_msg=name)


# ---------------------------------------------------------------------------------------------- the same maps
def test_the_renamed_induction_machine_has_the_same_operating_map() -> None:
    lib = get_machine("im")
    user, ren = _renamed(lib)
    assert winding_inputs(user).stator == (ren["v_sa"], ren["v_sb"])  # found by the equations, not the order
    w, T = Axis("omega_e", -60.0, 60.0, 13, "rad/s"), Axis("T_m", -50.0, 50.0, 11, "N m")
    a, b = im_operating_map(lib, omega_e=w, T_m=T), im_operating_map(user, omega_e=w, T_m=T)
    _same_map(a, b, ren)
    assert b.info["unobservability_line"]["slope"] == pytest.approx(a.info["unobservability_line"]["slope"], rel=1e-14)
    assert b.info["psi_rd"] == a.info["psi_rd"] == 0.03  # the nominal of the rotor-flux role
    assert default_im_envelope(user) == default_im_envelope(lib)
    # the line crosses this grid: the indicator changes sign and the measure collapses at (0, 0)
    assert (a.columns["indicator"] < 0).any() and (a.columns["indicator"] > 0).any()
    ss = im_steady_state(user, np.array([20.0]), np.array([15.0]), 0.03)
    assert ss[ren["psi_rb"]][0] == 0.0 and ss[ren["omega_e"]][0] == 20.0


@pytest.mark.parametrize("machine", ["ipmsm", "wrsm", "wrsm_mech"])
def test_the_renamed_synchronous_machine_has_the_same_dq_map(machine: str) -> None:
    lib = get_machine(machine)
    user, ren = _renamed(lib)
    d, q = Axis("i_sd", -50.0, 250.0, 7, "A"), Axis("i_sq", -50.0, 50.0, 5, "A")
    a, b = sm_dq_map(lib, i_sd=d, i_sq=q, omega=100.0), sm_dq_map(user, i_sd=d, i_sq=q, omega=100.0)
    _same_map(a, b, ren)
    assert b.info["psi_O_zero"] == a.info["psi_O_zero"]
    assert ("delta" in b.columns) == (machine != "wrsm_mech")  # Delta: square rows, no speed dynamics
    assert default_dq_envelope(user, 4.0) == default_dq_envelope(lib, 4.0)
    if machine == "ipmsm":  # Psi_O = 0 at i_sd = psi_r / (L_q - L_d) = 200 A, i_sq = 0, a grid point
        assert b.info["psi_O_zero"]["i_sd"] == pytest.approx(200.0)
        at = (b.grid("i_sd") == 200.0) & (b.grid("i_sq") == 0.0)
        assert float((b.grid("sigma_min") / b.grid("sigma_max"))[at][0]) < 1e-12


def test_the_renamed_wound_rotor_machine_has_the_same_injection_map() -> None:
    lib = get_machine("wrsm")
    user, ren = _renamed(lib)
    inputs = winding_inputs(user)
    assert inputs.stator == (ren["v_sa"], ren["v_sb"]) and inputs.rotor == (ren["v_f"],)

    def injection(model: Model) -> ObservabilityMap:
        amp, freq = Axis("I_HF", 0.0, 0.5, 3, "A"), Axis("f_HF", 250.0, 1000.0, 2, "Hz", log=True)
        return sm_injection_map(model, amplitude=amp, frequency=freq, speeds=(0.0, 20.0))

    a, b = injection(lib), injection(user)
    assert b.axes == a.axes and default_amplitude(user) == default_amplitude(lib) == 1.0  # a quarter of i_f
    assert b.info["axes"] == ["d", "q", "f"]  # the field winding found through [flux.rotor] and its voltage
    _same_map(a, b, ren)
    assert b.columns["direction"][0] == f"mostly {ren['theta']}"  # no injection: the angle is lost


def test_a_users_model_file_maps_like_the_library_machine(tmp_path: Path) -> None:
    """``driveobs map --model-file`` of the renamed IM writes the library machine's ``map.parquet``."""
    user, ren = _renamed(get_machine("im"))
    path = tmp_path / "users_machine.toml"
    path.write_text(model_to_toml(user))
    opts = ["--envelope", "omega_e=-40:40:5", "T_m=-30:30:4", "--no-figures"]
    assert main(["map", "im", *opts, "--out", str(tmp_path / "lib")]) == 0
    assert main(["map", "--model-file", str(path), *opts, "--out", str(tmp_path / "user")]) == 0
    a, b = (pd.read_parquet(tmp_path / d / "map.parquet") for d in ("lib", "user"))
    back = {v: k for k, v in ren.items()}
    b = b.rename(columns=back)
    assert set(a.columns) == set(b.columns)
    for c in a.columns:
        np.testing.assert_allclose(b[c], a[c], rtol=1e-9, atol=1e-12 * float(np.abs(a[c]).max()), err_msg=c)


# ---------------------------------------------------------------------------------------------- refusals
def test_a_model_without_roles_is_refused_with_the_reason() -> None:
    im, pm = (dataclasses.replace(get_machine(n), flux=None) for n in ("im", "ipmsm"))
    with pytest.raises(MapError, match=r"model 'im' declares no \[flux\] table.*\"induction\""):
        im_operating_map(im)
    with pytest.raises(MapError, match=r"model 'ipmsm' declares no \[flux\] table.*\"synchronous\""):
        sm_dq_map(pm)
    with pytest.raises(MapError, match=r"model 'ipmsm' declares no \[flux\] table"):
        sm_injection_map(pm)
    with pytest.raises(MapError, match=r"model 'ipmsm' declares a \[flux\] table of kind 'synchronous'"):
        im_operating_map(get_machine("ipmsm"))


def test_the_command_refuses_a_model_file_without_roles(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = model_to_toml(_renamed(get_machine("im"))[0])
    path = tmp_path / "no_roles.toml"
    path.write_text(text[: text.index("[flux]")])
    assert main(["map", "--model-file", str(path), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "'users_machine' is neither an induction machine nor a synchronous machine" in err
    assert "declares no [flux] table" in err and not (tmp_path / "x" / "map.parquet").exists()


def test_a_model_symbol_with_the_name_of_a_map_column_is_refused() -> None:
    """The map's axes are its own names: a load-torque state called ``T_m`` is not silently replaced by the axis."""
    text = re.sub(r"\bT_r\b", "T_m", model_to_toml(get_machine("im")))
    with pytest.raises(MapError, match=r"its symbol 'T_m' has the name of the map's column 'T_m'"):
        im_operating_map(model_from_toml(text), omega_e=Axis("omega_e", -1, 1, 2), T_m=Axis("T_m", -1, 1, 2))


def test_a_stator_without_its_own_voltage_is_refused() -> None:
    """The stator voltages are found from the equations: a model whose alpha current is driven by both inputs
    has no (alpha, beta) voltage pair, and the map says so."""
    text = model_to_toml(get_machine("im")).replace('i_sa = "v_sa/L_sigma', 'i_sa = "(v_sa + v_sb)/L_sigma', 1)
    with pytest.raises(MapError, match=r"the stator winding 'i_sa' is driven by \['v_sa', 'v_sb'\]"):
        im_operating_map(model_from_toml(text))
