"""Physical torque by default: T = 3/2 p (psi x i) with the amplitude-invariant Clarke transform, shown by the
power balance of three-phase quantities; the paper's convention (no 3/2) as an explicit option; one friction
convention (per mechanical rad/s, zero allowed) and one load-torque name."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from driveobs.errors import ModelError
from driveobs.frames import inverse_clarke
from driveobs.machines import MACHINES, get_machine, machine_name
from driveobs.model import Model

SM_MECH = ["wrsm_mech", "hesm_mech", "ipmsm_mech", "spmsm_mech", "syrm_mech"]
IM_TORQUE = ["im", "im_speed", "im_plant", "im_scaled", "im_scaled_speed"]
RNG = np.random.default_rng(20261212)


def _values(m: Model) -> dict[sp.Symbol, float]:
    vals: dict[sp.Symbol, float] = {p.symbol: p.value for p in m.parameters}
    for d in m.derived:
        vals[d.symbol] = float(d.expr.xreplace(vals))
    return vals


def _three_phase_power(v_a: float, v_b: float, i_a: float, i_b: float) -> float:
    """sum_k v_k i_k of the phase quantities behind alpha-beta vectors (amplitude-invariant Clarke)."""
    v = np.array(inverse_clarke(v_a, v_b), dtype=float)
    i = np.array(inverse_clarke(i_a, i_b), dtype=float)
    return float(np.sum(v * i))


def _energy_rate(
    psi: sp.Expr, i_k: sp.Symbol, currents: dict[sp.Symbol, float], rates: list[float], vals: dict[sp.Symbol, float]
) -> float:
    """d/dt of 1/2 i_k (psi_k - psi_k(0)) along the current derivatives ``rates`` (in ``currents``' order)."""
    W = sp.Rational(1, 2) * i_k * (psi - psi.xreplace({c: 0 for c in currents}))
    sub = {**vals, **currents}
    return sum(float(sp.diff(W, c).xreplace(sub)) * r for c, r in zip(currents, rates))


@pytest.mark.parametrize("name", SM_MECH)
def test_synchronous_torque_closes_the_three_phase_power_balance(name: str) -> None:
    """sum v_k i_k - losses - d/dt(magnetic energy) = T_e Omega_m, with T_e read from the model's speed
    equation (J/p domega/dt + T_l + f_v omega/p) and the energy from the declared flux linkages (x 3/2 for
    the stator pair, as the phase quantities carry it)."""
    m = get_machine(name)
    flux = m.flux
    assert flux is not None and flux.kind == "synchronous"
    vals = _values(m)
    wound = bool(flux.rotor)
    for _ in range(3):
        x = {s: float(RNG.uniform(-20, 20)) for s in m.x}
        x[m.sym("theta")] = float(RNG.uniform(-np.pi, np.pi))
        u = {s: float(RNG.uniform(-50, 50)) for s in m.u}
        point = {**vals, **x, **u}
        f = [float(e.xreplace(point)) for e in m.f]
        dx = dict(zip(m.state_names, f))
        th, w = x[m.sym("theta")], x[m.sym("omega")]
        c, s = np.cos(th), np.sin(th)
        i_a, i_b = x[m.sym("i_sa")], x[m.sym("i_sb")]
        i_d, i_q = c * i_a + s * i_b, -s * i_a + c * i_b
        # the rotor-frame current derivatives from the model's stationary-frame derivatives
        di_a, di_b = dx["i_sa"], dx["i_sb"]
        di_d = c * di_a + s * di_b + w * i_q
        di_q = -s * di_a + c * di_b - w * i_d
        i_d_s, i_q_s = sp.Symbol("i_sd", real=True), sp.Symbol("i_sq", real=True)
        rotor = {m.sym(n): x[m.sym(n)] for n in flux.rotor_currents}
        currents = {i_d_s: i_d, i_q_s: i_q, **rotor}
        rates = [di_d, di_q, *(dx[n] for n in flux.rotor_currents)]
        # W = 1/2 i^T L i (symmetric L): the sum over the circuits of 1/2 i_k (psi_k - psi_k(0)), x 3/2
        circuits = [(flux.psi_sd, i_d_s), (flux.psi_sq, i_q_s), *((e, m.sym(n)) for n, e in flux.rotor)]
        dW = 1.5 * sum(_energy_rate(e, i, currents, rates, vals) for e, i in circuits)
        p_in = _three_phase_power(u[m.sym("v_sa")], u[m.sym("v_sb")], i_a, i_b)
        loss = 1.5 * vals[m.sym("R_s")] * (i_a**2 + i_b**2)
        if wound:
            # the field in the stator's scaling (symmetric M_f): its power is 3/2 v_f i_f as well
            i_f = x[m.sym(flux.rotor_currents[0])]
            p_in += 1.5 * u[m.sym("v_f")] * i_f
            loss += 1.5 * vals[m.sym("R_f")] * i_f**2
        # the magnet's flux is constant: psi_r i_d is not stored energy, its rate is part of the torque term
        p, J, f_v = vals[m.sym("p")], vals[m.sym("J")], vals[m.sym("f_v")]
        T_e = J / p * dx["omega"] + x[m.sym("T_l")] + f_v * w / p
        assert p_in - loss - dW == pytest.approx(T_e * w / p, rel=1e-9, abs=1e-9 * abs(p_in))


@pytest.mark.parametrize("name", ["im", "im_plant"])
def test_induction_torque_closes_the_three_phase_power_balance(name: str) -> None:
    """The same balance for the IM (eq. ss_im with T_m = 3/2 p k_r I_s^T J_2 Psi_r): stator power minus the
    copper losses of stator and rotor minus d/dt of the magnetic energy is T_m Omega_m."""
    m = get_machine(name)
    vals = _values(m)
    R_s, R_r, L_s, L_r, M = (vals[m.sym(n)] for n in ("R_s", "R_r", "L_s", "L_r", "M"))
    p, J = vals[m.sym("p")], vals[m.sym("J")]
    for _ in range(3):
        x = {s: float(RNG.uniform(-1, 1)) * (100.0 if str(s).startswith("i_") else 0.05) for s in m.x}
        x[m.sym("omega_e")] = float(RNG.uniform(-300, 300))
        u = {s: float(RNG.uniform(-5, 5)) for s in m.u}
        f = dict(zip(m.state_names, (float(e.xreplace({**vals, **x, **u})) for e in m.f)))
        i_s = np.array([x[m.sym("i_sa")], x[m.sym("i_sb")]])
        psi = np.array([x[m.sym("psi_ra")], x[m.sym("psi_rb")]])
        di = np.array([f["i_sa"], f["i_sb"]])
        dpsi = np.array([f["psi_ra"], f["psi_rb"]])
        i_r = (psi - M * i_s) / L_r
        di_r = (dpsi - M * di) / L_r
        # W = 3/2 (1/2 L_s |i_s|^2 + M i_s.i_r + 1/2 L_r |i_r|^2)
        dW = 1.5 * (L_s * i_s @ di + M * (di @ i_r + i_s @ di_r) + L_r * i_r @ di_r)
        p_in = _three_phase_power(u[m.sym("v_sa")], u[m.sym("v_sb")], *i_s)
        loss = 1.5 * (R_s * i_s @ i_s + R_r * i_r @ i_r)
        w = x[m.sym("omega_e")]
        load = x[m.sym("T_r")] if "T_r" in m.state_names else u[m.sym("T_l")] + vals[m.sym("f_v")] * w / p
        T_m = J / p * f["omega_e"] + load
        assert p_in - loss - dW == pytest.approx(T_m * w / p, rel=1e-9, abs=1e-9 * abs(p_in))


@pytest.mark.parametrize("name", [*SM_MECH, *IM_TORQUE])
def test_paper_convention_is_two_thirds_of_the_physical_torque(name: str) -> None:
    """get_machine(name, torque="paper") is the *_paper model; its electromagnetic torque term in the speed
    equation is 2/3 of the physical one, everything else equal."""
    phys, paper = get_machine(name), get_machine(name, torque="paper")
    assert paper.name == f"{name}_paper" == machine_name(name, "paper") and phys.name == name
    speed = "omega" if "omega" in phys.state_names else "omega_e"
    k = phys.state_names.index(speed)
    load = [s for s in ("T_l", "T_r") if s in phys.symbol_map]
    zero = {phys.sym(s): 0 for s in [*load, "f_v"] if s in phys.symbol_map}
    fp = phys.expand(phys.f[k]).xreplace(zero)
    fq = paper.expand(paper.f[k]).xreplace({paper.sym(str(s)): 0 for s in zero})
    assert fp != 0 and sp.simplify(fp - sp.Rational(3, 2) * fq) == 0
    others = [j for j in range(phys.n) if j != k]
    assert all(sp.simplify(phys.f[j] - paper.f[j]) == 0 for j in others)


def test_torque_option_errors_and_machines_without_torque() -> None:
    with pytest.raises(ModelError, match="unknown torque convention 'nope'"):
        get_machine("im", torque="nope")
    with pytest.raises(ModelError, match="is the paper's torque convention"):
        machine_name("im_paper", "physical")
    # a machine at constant speed (or DC) has no torque term: the same model in both conventions
    assert get_machine("wrsm", torque="paper") == get_machine("wrsm")
    assert get_machine("pm_dc", torque="paper") == get_machine("pm_dc")


@pytest.mark.parametrize("name", sorted(n for n in MACHINES if "f_v" in get_machine(n).parameter_names))
def test_friction_per_mechanical_speed_and_zero_allowed(name: str) -> None:
    """J dOmega_m/dt = -f_v Omega_m at zero current and load, Omega_m the mechanical speed: in the electrical
    speed omega = p Omega_m this is domega/dt = -f_v/J omega (and for the DC machines, whose speed state is
    mechanical, dOmega/dt = -f_v/J Omega). f_v = 0 is allowed, f_v < 0 refused."""
    m = get_machine(name)
    speed = next(s for s in ("omega", "omega_e", "Omega") if s in m.state_names)
    k = m.state_names.index(speed)
    zero = {s: 0 for s in m.x if str(s) != speed}
    zero.update({s: 0 for s in m.u})
    rate = sp.diff(m.expand(m.f[k]).xreplace(zero), m.sym(speed))
    assert sp.simplify(rate + m.sym("f_v") / m.sym("J")) == 0
    assert m.parameter("f_v").constraint == "nonnegative"
    m.with_parameters(f_v=0.0)
    with pytest.raises(ModelError, match="f_v"):
        m.with_parameters(f_v=-1e-4)


def test_load_torque_has_one_name() -> None:
    """T_l is the load torque of every machine (state of the DC and synchronous mechanics, input of the IM
    plant); the IM estimation models of eq. ss_im carry the paper's resistant torque T_r (load plus friction),
    a different quantity."""
    for name in MACHINES:
        m = get_machine(name)
        names = set(m.state_names) | set(m.input_names)
        if name.startswith("im") and "plant" not in name:
            assert "T_r" in m.state_names and "T_l" not in names
            assert "resistant" in m.states[m.state_names.index("T_r")].description
        elif {"Omega", "T_l"} & names or name.endswith(("_mech", "_mech_paper")) or "plant" in name:
            assert "T_l" in names and "T_r" not in names, name
