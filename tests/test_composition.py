"""Composable simulation and composed mechanics.

- A new controller is a new class that follows the piece protocol (:mod:`driveobs.simulation.assembly`):
  its compiled step runs in the loop without any change to ``simulate``; its closed loop reaches the
  equilibrium that the algebra predicts, set-point injections reach it, and a step that cannot be imported
  by name (compiled in-process) gives the same run as one that can (cached loop).
- The ``*_mech`` machines are their electrical model composed with one shaft
  (:func:`driveobs.machines.mechanics.with_mechanics`): the same electrical rows, and the torque balance with
  the torque written here from the flux linkages; the composed DC machines keep the printed expressions.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

import numpy as np
import pytest
import sympy as sp
from numba import njit

from driveobs.errors import ModelError
from driveobs.machines import get_machine
from driveobs.machines.mechanics import LOAD_TORQUE, with_mechanics
from driveobs.model import Model, Parameter, make_symbol, symbols
from driveobs.simulation import (
    Constant,
    CurrentPI,
    ImposedState,
    Injection,
    InputProfile,
    SimulationError,
    simulate,
)
from driveobs.simulation.assembly import Assembly, LoopStep, Role

TS = 1e-4


@njit(cache=True)
def armature_pi_step(
    k: int, x: Any, xm: Any, u: Any, Ts: float, idx: Any, par: Any, ref: Any, mem: Any
) -> None:  # pragma: no cover - compiled
    """``v = kp e + I``, ``I += Ts ki e`` on the measured current ``xm[idx[0]]``; writes ``u[idx[1]]``."""
    e = ref[0, k] - xm[idx[0]]
    u[idx[1]] = par[0] * e + mem[0]
    mem[0] += Ts * par[1] * e


class ArmaturePI:
    """A controller written outside the library: a PI on one current, set-point ``<current>_ref``."""

    role: ClassVar[Role] = "controller"

    def __init__(self, i_ref: float, kp: float, ki: float, step: Any = armature_pi_step) -> None:
        self.i_ref, self.kp, self.ki, self.step = i_ref, kp, ki, step

    def bind(self, asm: Assembly, who: str) -> None:
        j = asm.state("i_a", f"{who}.current")
        i = asm.claim("v", who)
        asm.add_setpoint("i_a_ref", np.full(asm.t.shape, self.i_ref), who)
        asm.add_step(LoopStep(self.step, np.array([j, i]), np.array([self.kp, self.ki]), ("i_a_ref",), np.zeros(1)))

    def describe(self) -> dict[str, Any]:
        return {"type": "armature_pi", "i_ref": self.i_ref, "kp": self.kp, "ki": self.ki}


def locked_dc(controller: Any, **kw: Any) -> Any:
    """The PM DC machine with its rotor locked (``Omega = 0``) under ``controller``."""
    return simulate(
        get_machine("pm_dc"), t_end=0.1, Ts=TS, drivers=[ImposedState("Omega", 0.0)], controllers=[controller], **kw
    )


def test_a_new_controller_class_closes_the_loop_without_touching_simulate() -> None:
    R_a = get_machine("pm_dc").parameter("R_a").value
    kp = 2.0
    # proportional only: the equilibrium of R i = kp (i_ref - i) is i = kp / (R + kp) i_ref (exact for RK4)
    rec = locked_dc(ArmaturePI(3.0, kp, 0.0))
    assert rec["i_a"][-1] == pytest.approx(kp / (R_a + kp) * 3.0, rel=1e-9)
    assert rec["v"][-1] == pytest.approx(R_a * rec["i_a"][-1], rel=1e-9)
    # with the integrator (the piece's own state) the error vanishes; an injection adds to its set-point
    rec = locked_dc(ArmaturePI(3.0, kp, 400.0), injections=[Injection("i_a_ref", Constant(1.0))])
    assert rec["i_a"][-1] == pytest.approx(4.0, rel=1e-6)
    np.testing.assert_array_equal(rec["i_a_ref"], np.full(len(rec), 4.0))
    assert rec.metadata["controllers"] == [{"type": "armature_pi", "i_ref": 3.0, "kp": kp, "ki": 400.0}]
    # the internal state starts from the piece's initial value in every run
    again = locked_dc(ArmaturePI(3.0, kp, 400.0), injections=[Injection("i_a_ref", Constant(1.0))])
    np.testing.assert_array_equal(again["i_a"], rec["i_a"])


def test_a_step_compiled_in_process_gives_the_same_run() -> None:
    @njit
    def local_step(
        k: int, x: Any, xm: Any, u: Any, Ts: float, idx: Any, par: Any, ref: Any, mem: Any
    ) -> None:  # pragma: no cover - compiled
        e = ref[0, k] - xm[idx[0]]
        u[idx[1]] = par[0] * e + mem[0]
        mem[0] += Ts * par[1] * e

    cached = locked_dc(ArmaturePI(2.0, 1.5, 300.0))
    local = locked_dc(ArmaturePI(2.0, 1.5, 300.0, step=local_step))
    np.testing.assert_array_equal(local["i_a"], cached["i_a"])
    np.testing.assert_array_equal(local["v"], cached["v"])


def test_pieces_are_checked_for_the_protocol_and_their_place() -> None:
    cur = CurrentPI(0.0, 0.0, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(SimulationError, match=r"drivers\[0\] \(CurrentPI\): a controller, not a driver"):
        simulate(get_machine("ipmsm"), t_end=0.01, Ts=TS, drivers=[cur])
    with pytest.raises(SimulationError, match=r"controllers\[0\] \(str\): not a simulation piece"):
        simulate(get_machine("pm_dc"), t_end=0.01, Ts=TS, controllers=["PI"])  # type: ignore[list-item]
    with pytest.raises(SimulationError, match=r"LoopStep.step: expected a numba-compiled function"):
        locked_dc(ArmaturePI(1.0, 1.0, 0.0, step=lambda *a: None))
    with pytest.raises(SimulationError, match=r"controllers\[0\] \(ArmaturePI\): input 'v' is already driven"):
        simulate(
            get_machine("pm_dc"),
            t_end=0.01,
            Ts=TS,
            drivers=[InputProfile("v", 1.0)],
            controllers=[ArmaturePI(1.0, 1.0, 0.0)],
        )


# ---------------------------------------------------------------------------------------------- mechanics
@pytest.mark.parametrize("base", ["wrsm", "hesm", "ipmsm", "spmsm", "syrm"])
@pytest.mark.parametrize("torque", ["physical", "paper"])
def test_mech_variants_are_the_electrical_model_and_one_shaft(base: str, torque: str) -> None:
    elec = get_machine(base)
    mech = get_machine(f"{base}_mech", torque)
    assert mech.states[:-1] == elec.states and mech.state_names[-1] == "T_l"
    assert mech.parameters[: len(elec.parameters)] == elec.parameters
    j = elec.state_names.index("omega")
    for r in range(elec.n):
        if r != j:
            assert mech.dynamics[r] == elec.dynamics[r]
    assert mech.dynamics[-1] == 0
    # the torque from the rotor-frame flux linkages, written here (not read from the library)
    S = {s.name: s for s in mech.f.free_symbols | set(mech.x)}
    P = {p.name: p.symbol for p in mech.parameters}
    th = S["theta"]
    i_d = sp.cos(th) * S["i_sa"] + sp.sin(th) * S["i_sb"]
    i_q = -sp.sin(th) * S["i_sa"] + sp.cos(th) * S["i_sb"]
    L_d, L_q = (P["L_d"], P["L_q"]) if "L_d" in P else (P["L_0"], P["L_0"])
    psi_d = L_d * i_d + (P["M_f"] * S["i_f"] if "i_f" in S else 0) + P.get("psi_r", 0)
    psi_q = L_q * i_q
    k = sp.Rational(3, 2) if torque == "physical" else 1
    T_e = k * P["p"] * (psi_d * i_q - psi_q * i_d)
    want = P["p"] / P["J"] * (T_e - S["T_l"]) - P["f_v"] / P["J"] * S["omega"]
    assert sp.expand(mech.dynamics[j] - want) == 0
    # and the composer applied to the electrical model with that torque gives the same row
    again = with_mechanics(elec, T_e, J=mech.parameter("J"), f_v=mech.parameter("f_v"), pole_pairs=mech.parameter("p"))
    assert sp.expand(again.dynamics[j] - mech.dynamics[j]) == 0
    assert again.state_names == mech.state_names and again.parameters == mech.parameters


def test_dc_machines_keep_the_printed_torque_balance() -> None:
    i_a, Omega, T_l = symbols("i_a Omega T_l")
    J, K_e, K = (make_symbol(n, "positive") for n in ("J", "K_e", "K"))
    f_v = make_symbol("f_v", "nonnegative")
    pm, series = get_machine("pm_dc"), get_machine("series_dc")
    assert pm.state_names == series.state_names == ("i_a", "Omega", "T_l")
    assert pm.dynamics[1] == (K_e * i_a - T_l) / J - f_v / J * Omega
    assert series.dynamics[1] == (K * i_a**2 - T_l) / J - f_v / J * Omega
    assert pm.dynamics[2] == 0 and series.dynamics[2] == 0
    assert [p.name for p in pm.parameters] == ["R_a", "L_a", "K_e", "J", "f_v"]


def rl_emf() -> Model:
    """A hand-made electrical model at constant speed: ``L di/dt = v - R i - k w``, ``dw/dt = 0``."""
    i, w, v = symbols("i w v")
    R, L, k = (make_symbol(n, "positive") for n in ("R", "L", "k"))
    return Model.build(
        "rl_emf",
        states=["i", "w"],
        inputs=["v"],
        dynamics={"i": (v - R * i - k * w) / L, "w": 0},
        outputs=["i"],
        parameters=[Parameter("R", 0.5), Parameter("L", 2e-3), Parameter("k", 0.1)],
    )


def test_composed_shaft_reaches_the_torque_and_voltage_balance() -> None:
    k = make_symbol("k", "positive")
    (i,) = symbols("i")
    J, f_v = Parameter("J", 1e-3), Parameter("f_v", 2e-3, constraint="nonnegative")
    m = with_mechanics(rl_emf(), k * i, J=J, f_v=f_v, speed="w", load_as="input")
    assert m.input_names == ("v", "T_l") and m.state_names == ("i", "w") and m.name == "rl_emf_mech"
    v, T_l, R, kv, fv = 12.0, 0.3, 0.5, 0.1, 2e-3
    rec = simulate(m, t_end=2.0, Ts=1e-3, substeps=4, drivers=[InputProfile("v", v), InputProfile("T_l", T_l)])
    # steady state: v = R i + k w and k i = T_l + f_v w
    A = np.array([[R, kv], [kv, -fv]])
    i_ss, w_ss = np.linalg.solve(A, [v, T_l])
    assert rec["i"][-1] == pytest.approx(i_ss, rel=1e-8)
    assert rec["w"][-1] == pytest.approx(w_ss, rel=1e-8)


def test_with_mechanics_refuses_what_it_cannot_compose() -> None:
    k = make_symbol("k", "positive")
    (i,) = symbols("i")
    J, f_v = Parameter("J", 1e-3), Parameter("f_v", 0.0, constraint="nonnegative")
    with pytest.raises(ModelError, match="speed 'omega' is not a state"):
        with_mechanics(rl_emf(), k * i, J=J, f_v=f_v)
    with pytest.raises(ModelError, match="di/dt is already"):
        with_mechanics(rl_emf(), k * i, J=J, f_v=f_v, speed="i")
    with pytest.raises(ModelError, match="parameter 'k' differs"):
        with_mechanics(rl_emf(), k * i, J=J, f_v=f_v, pole_pairs=Parameter("k", 2.0), speed="w")
    with pytest.raises(ModelError, match="load torque 'R' is already a name"):
        with_mechanics(rl_emf(), k * i, J=J, f_v=f_v, speed="w", load=replace(LOAD_TORQUE, name="R"))


def test_without_friction_the_load_is_the_resistant_torque() -> None:
    k, J = make_symbol("k", "positive"), make_symbol("J", "positive")
    i, T_r = symbols("i T_r")
    load = replace(LOAD_TORQUE, name="T_r", description="resistant torque (load and friction)")
    m = with_mechanics(rl_emf(), k * i, J=Parameter("J", 1e-3), f_v=None, speed="w", load=load)
    assert m.state_names == ("i", "w", "T_r") and [p.name for p in m.parameters] == ["R", "L", "k", "J"]
    assert m.dynamics[1] == (k * i - T_r) / J
