"""Observability maps: the IM (omega_e, T_m) plane with its unobservability line, the synchronous machines
at speed over (i_sd, i_sq) and under high-frequency injection, and the ``driveobs map`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from driveobs.cli import main
from driveobs.kernels import compile_model
from driveobs.machines import get_machine
from driveobs.observability.conditions import induction_conditions, unobservability_line
from driveobs.studies.maps import (
    Axis,
    MapError,
    im_operating_map,
    im_operating_points,
    im_steady_state,
    sm_dq_map,
    sm_injection_map,
    sm_steady_state,
)

J2 = np.array([[0.0, -1.0], [1.0, 0.0]])


def test_im_steady_state_is_a_rotating_steady_state() -> None:
    """The solved state satisfies dPsi/dt = omega_s J_2 Psi, dI/dt = omega_s J_2 I, domega_e/dt = 0 and gives T_m."""
    model = get_machine("im")
    k = compile_model(model)
    w = np.array([-80.0, 0.0, 35.0, 100.0])
    T = np.array([40.0, -10.0, 0.0, 90.0])
    ss = im_steady_state(model, w, T, 0.03)
    cond = induction_conditions(model).numeric()
    torque = cond({**ss})["T_m"]
    np.testing.assert_allclose(torque, T, atol=1e-9)
    for i in range(w.size):
        x = np.array([ss[s][i] for s in model.state_names])
        u = np.array([ss[s][i] for s in model.input_names])
        f = k.f(x, u, k.params)
        ws = ss["omega_s"][i]
        np.testing.assert_allclose(f[:2], ws * J2 @ x[:2], rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(f[2:4], ws * J2 @ x[2:4], rtol=1e-9, atol=1e-12)
        assert abs(f[4]) < 1e-9 and f[5] == 0


def test_im_indicator_vanishes_on_the_unobservability_line() -> None:
    """Both derivations meet: the map's indicator (eq. cond_obsv_im at the steady state) is zero on the line
    omega_e = -(R_r/p) T_m / psi_rd^2 of section 4.4, and the numeric measure collapses there, not beside it."""
    model = get_machine("im")
    psi = 0.03
    line = unobservability_line(induction_conditions(model))
    T = np.linspace(-100.0, 100.0, 21)
    w_line = line.omega_e(T, psi, model.parameter_values)
    on, _ = im_operating_points(w_line, T, model=model, psi_rd=psi)
    assert np.max(np.abs(on["indicator"])) < 1e-9 * 100.0
    np.testing.assert_allclose(on["omega_e_line"], w_line)
    ratio_on = on["sigma_min"] / on["sigma_max"]
    assert np.all(ratio_on < 1e-12)
    assert np.all(on["rank"] == 5)
    for dw in (-10.0, 10.0):
        off, _ = im_operating_points(w_line + dw, T, model=model, psi_rd=psi)
        np.testing.assert_allclose(off["indicator"], dw, rtol=1e-9)  # the indicator is omega_e - omega_e,line
        assert np.all(off["sigma_min"] / off["sigma_max"] > 1e-6)
        assert np.all(off["rank"] == 6)
    # the line's slope is -R_r / (c p psi^2) with the appendix values: c = 3/2 for the physical torque of "im"
    # (the paper's -R_r / (p psi^2) with its convention, model im_paper)
    assert line.omega_e(1.0, psi, model.parameter_values) == pytest.approx(-1.5e-3 / (1.5 * 4 * psi**2))
    paper = get_machine("im", torque="paper")
    slope_paper = unobservability_line(induction_conditions(paper)).omega_e(1.0, psi, paper.parameter_values)
    assert slope_paper == pytest.approx(-1.5e-3 / (4 * psi**2))


def test_im_map_grid_and_line(tmp_path: Path) -> None:
    mp = im_operating_map(omega_e=Axis("omega_e", -60.0, 60.0, 25, "rad/s"), T_m=Axis("T_m", -50.0, 50.0, 21, "N m"))
    assert mp.shape == (25, 21) and len(mp) == 525
    W, T, ind = mp.grid("omega_e"), mp.grid("T_m"), mp.grid("indicator")
    slope = mp.info["unobservability_line"]["slope"]
    # the indicator changes sign across the line, on every torque
    for j in range(21):
        left = W[:, j] < slope * T[0, j] - 1
        right = W[:, j] > slope * T[0, j] + 1
        assert np.all(ind[left, j] < 0) and np.all(ind[right, j] > 0)
    files = mp.write(tmp_path)
    names = {p.name for p in files}
    assert names == {"map.parquet", "map.json", "map.png"}
    df = pd.read_parquet(tmp_path / "map.parquet")
    assert list(df.columns[:2]) == ["omega_e", "T_m"]
    assert {"indicator", "sigma_min", "condition", "delta_y2"} <= set(df.columns)
    summary = json.loads((tmp_path / "map.json").read_text())
    assert summary["units"]["indicator"] == "rad/s" and summary["axes"][1]["name"] == "T_m"


def test_sm_steady_state_is_steady() -> None:
    for name in ("wrsm", "ipmsm", "syrm", "ipmsm_mech"):
        model = get_machine(name)
        k = compile_model(model)
        kw = {"i_f": 4.0} if "i_f" in model.state_names else {}
        ss = sm_steady_state(model, np.array([2.0, -50.0]), np.array([15.0, 30.0]), np.array([100.0, -40.0]), **kw)
        for i in range(2):
            x = np.array([ss[s][i] for s in model.state_names])
            u = np.array([ss[s][i] for s in model.input_names])
            f = k.f(x, u, k.params)
            w = ss["omega"][i]
            np.testing.assert_allclose(f[:2], w * J2 @ x[:2], rtol=1e-9, atol=1e-8)
            rest = [j for j, s in enumerate(model.state_names) if s not in ("i_sa", "i_sb", "theta")]
            np.testing.assert_allclose(f[rest], 0.0, atol=1e-8)


def test_dq_map_collapses_where_the_observability_vector_vanishes() -> None:
    """IPMSM at speed: Psi_O = 0 at i_sd = psi_r / (L_q - L_d), i_sq = 0; there Delta = 0 and the numeric
    measure collapses; around it both grow."""
    model = get_machine("ipmsm")
    mp = sm_dq_map(
        model, i_sd=Axis("i_sd", 150.0, 250.0, 11, "A"), i_sq=Axis("i_sq", -50.0, 50.0, 11, "A"), omega=100.0
    )
    zero = mp.info["psi_O_zero"]
    assert zero["i_sd"] == pytest.approx(0.06 / (0.5e-3 - 0.2e-3)) and zero["i_sq"] == 0.0
    s = mp.grid("sigma_min") / mp.grid("sigma_max")
    i0 = int(np.argmin(s))
    assert np.unravel_index(i0, mp.shape) == (5, 5)
    assert s.ravel()[i0] < 1e-12 and np.sort(s.ravel())[1] > 1e-3
    assert abs(mp.grid("delta")[5, 5]) < 1e-9 * np.max(np.abs(mp.grid("delta")))
    assert mp.grid("psi_O")[5, 5] == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(mp.grid("indicator"), 100.0)  # omega_O = 0 in steady state


def test_injection_recovers_observability_at_standstill() -> None:
    """WRSM at standstill: no injection, no observability (lambda_min = 0, the position is lost); the field
    injection's Gramian grows with the amplitude (quadratically for small ones), as does omega - omega_O."""
    model = get_machine("wrsm")
    mp = sm_injection_map(
        model,
        amplitude=Axis("I_HF", 0.0, 0.5, 6, "A"),
        frequency=Axis("f_HF", 250.0, 1000.0, 3, "Hz", log=True),
        axes=("f", "q"),
    )
    assert mp.shape == (2, 1, 6, 3)
    df = mp.to_frame()
    f_inj = df[(df["axis"] == "f") & (df["f_HF"] == 1000.0)].sort_values("I_HF")
    lam = f_inj["lambda_min"].to_numpy()
    assert lam[0] < 1e-12 * mp.columns["lambda_max"].max()
    assert f_inj["direction"].iloc[0] == "mostly theta"
    assert np.all(np.diff(lam) > 0)
    assert lam[2] / lam[1] == pytest.approx(4.0, rel=0.2)
    assert np.all(np.diff(f_inj["indicator"].to_numpy()) > 0) and f_inj["indicator"].iloc[0] == 0.0
    # at the paper's 0.5 A, 1 kHz the field injection beats the same q-axis injection
    q_inj = df[(df["axis"] == "q") & (df["f_HF"] == 1000.0)].sort_values("I_HF")
    assert lam[-1] > q_inj["lambda_min"].iloc[-1]


def test_injection_map_refuses_bad_settings() -> None:
    with pytest.raises(MapError, match="--axis"):
        sm_injection_map(get_machine("ipmsm"), axes=("f",))
    with pytest.raises(MapError, match="speed dynamics"):
        sm_injection_map(get_machine("wrsm_mech"))
    with pytest.raises(MapError, match="upper bound"):
        Axis("I_HF", 1.0, 0.5, 5, "A")


# ---------------------------------------------------------------------------------------------- CLI
def test_cli_maps_the_appendix_im_by_default(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "im"
    assert main(["map", "im", "--out", str(out)]) == 0
    assert "im_operating map of im" in capsys.readouterr().out
    df = pd.read_parquet(out / "map.parquet")
    assert {"omega_e", "T_m", "indicator", "sigma_min"} <= set(df.columns)
    # all four quadrants, with the line crossing the map
    assert df["omega_e"].min() < 0 < df["omega_e"].max() and df["T_m"].min() < 0 < df["T_m"].max()
    assert ((df["indicator"] < 0) & (df["omega_e"] > 0)).any() and ((df["indicator"] > 0) & (df["omega_e"] < 0)).any()
    summary = json.loads((out / "map.json").read_text())
    assert summary["kind"] == "im_operating" and summary["points"] == len(df)
    assert (out / "map.png").stat().st_size > 10_000


def test_cli_synchronous_maps(tmp_path: Path) -> None:
    assert main(["map", "spmsm", "--envelope", "I_HF=0:1:3", "f_HF=100:400:2", "--out", str(tmp_path / "a")]) == 0
    df = pd.read_parquet(tmp_path / "a" / "map.parquet")
    assert list(df.columns[:4]) == ["axis", "omega", "I_HF", "f_HF"] and len(df) == 2 * 3 * 2
    assert (
        main(
            [
                "map",
                "syrm",
                "--kind",
                "dq",
                "--envelope",
                "i_sd=-20:20:5",
                "i_sq=-20:20:5",
                "--speed",
                "50",
                "--out",
                str(tmp_path / "b"),
                "--no-figures",
            ]
        )
        == 0
    )
    df = pd.read_parquet(tmp_path / "b" / "map.parquet")
    assert list(df.columns[:2]) == ["i_sd", "i_sq"] and not (tmp_path / "b" / "map.png").exists()
    # the SyRM loses observability at zero current (Psi_O = L_Delta i = 0)
    at0 = df[(df["i_sd"] == 0) & (df["i_sq"] == 0)]
    assert float((at0["sigma_min"] / at0["sigma_max"]).iloc[0]) < 1e-12


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["map", "im", "--envelope", "omega_e=-1"], "--envelope 'omega_e=-1': expected NAME=LO:HI"),
        (["map", "im", "--envelope", "speed=-1:1"], "'speed' is not an axis of this map"),
        (["map", "im", "--envelope", "T_m=a:1"], "the bounds must be numbers"),
        (["map", "im", "--envelope", "T_m=5:1"], "--envelope 'T_m=5:1'"),
        (["map", "im", "--envelope", "T_m=-1:1:1"], "number of points"),
        (["map", "im", "--psi-rd", "-0.1"], "--psi-rd"),
        (["map", "im", "--points", "1"], "--points"),
        (["map", "im", "--axis", "d"], "--speed, --axis and --at"),
        (["map", "series_dc"], "neither an induction machine nor a synchronous machine"),
        (["map", "ipmsm", "--axis", "f"], "--axis: 'f' is not an injection axis"),
        (["map", "im", "--kind", "dq"], "--kind dq"),
        (["map", "ipmsm", "--at", "i_f=2"], "--at i_f"),
        (["map", "nosuchmachine"], "unknown machine"),
    ],
)
def test_cli_bad_options_name_the_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("driveobs: error:") and message in err
    assert not (tmp_path / "x" / "map.parquet").exists()
