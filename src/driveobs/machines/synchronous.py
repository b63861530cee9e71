"""Synchronous machines, all from one flux-linkage model (the paper's section 3).

The stator currents are in the stationary frame (alpha-beta), the field current in the rotor frame, as in
eq. ``ss_sm``. The flux linkages are ``Phi = L(theta) I + Psi_m(theta)`` with ``L(theta) = T(theta) L_dq
T(theta)^T`` (``T`` the Park rotation of the stator pair), so that the voltage equation
``V = R I + dPhi/dt`` gives::

    dI/dt = L(theta)^-1 (V - R_eq I - omega dPsi_m/dtheta),   R_eq = R + omega dL/dtheta

which is eq. ``ss_sm`` (with ``Psi_m = 0`` for the WRSM). With ``L_0 = (L_d + L_q)/2`` and
``L_2 = (L_d - L_q)/2`` the entries of ``L(theta)`` are the paper's ``L_0 + L_2 cos 2theta`` etc.

Rotor types: ``wound`` (WRSM), ``hybrid`` (HESM: wound rotor and magnets), ``pm`` (IPMSM, or SPMSM when
``L_d = L_q``), ``reluctance`` (SyRM). Speed is either constant (``domega/dt = 0``, the paper's analysis
model) or given by the mechanics ``J dOmega_m/dt = T_e - T_l - f_v Omega_m`` (``Omega_m = omega/p`` the
mechanical speed, ``f_v`` per mechanical rad/s), i.e. ``domega/dt = p/J (T_e - T_l) - f_v/J omega``, with a
constant load-torque state ``T_l``. The torque is the physical one of the amplitude-invariant Clarke
transform, ``T_e = 3/2 p (psi_sd i_sq - psi_sq i_sd)``; ``torque="paper"`` (library names ``*_mech_paper``)
keeps the paper's convention without the 3/2 (that of its IM model, eq. ``ss_IM:3``). With the 3/2, the
symmetric stator-field mutual inductance ``M_f`` of eq. ``ss_sm`` means that the field quantities are referred
to the stator's amplitude-invariant scaling: the field's power is ``3/2 v_f i_f`` like the stator's
``3/2 (v_sa i_sa + v_sb i_sb)`` (the power balance of ``tests/test_torque.py``).

Every machine declares its rotor-frame flux linkages (:class:`~driveobs.flux.SynchronousFlux`); the
inductance matrix and the magnet flux of the equations above are read from them (their Jacobian and their
value at zero current), so the flux linkages are written once.
"""

from __future__ import annotations

from typing import Literal

import sympy as sp

from ..flux import SynchronousFlux, rotor_frame_symbol
from ..model import Model, Parameter, Variable, make_symbol, symbols
from .mechanics import LOAD_TORQUE, with_mechanics

__all__ = [
    "TORQUE_FACTOR",
    "WRSM_APPENDIX",
    "Rotor",
    "Torque",
    "hesm",
    "ipmsm",
    "spmsm",
    "synchronous_machine",
    "syrm",
    "torque_factor",
    "wrsm",
]

Rotor = Literal["wound", "hybrid", "pm", "reluctance"]
Torque = Literal["physical", "paper"]

#: factor of ``p (psi x i)`` in the electromagnetic torque, per convention
TORQUE_FACTOR: dict[str, sp.Rational] = {"physical": sp.Rational(3, 2), "paper": sp.Integer(1)}


def torque_factor(torque: str) -> sp.Rational:
    """``3/2`` for the physical torque of the amplitude-invariant transform, ``1`` for the paper's."""
    if torque not in TORQUE_FACTOR:
        raise ValueError(f"torque convention must be 'physical' or 'paper', got {torque!r}")
    return TORQUE_FACTOR[torque]


#: appendix A of the paper
WRSM_APPENDIX = {
    "R_s": 0.01,
    "L_d": 0.8e-3,
    "L_q": 0.7e-3,
    "R_f": 6.5,
    "L_f": 850e-3,
    "M_f": 5.7e-3,
    "J": 1e-2,
    "p": 2.0,
}

_PARAM_INFO = {
    "R_s": ("ohm", "stator resistance"),
    "R_f": ("ohm", "field winding resistance"),
    "L_d": ("H", "direct-axis stator inductance"),
    "L_q": ("H", "quadrature-axis stator inductance"),
    "L_0": ("H", "stator inductance (non-salient)"),
    "L_f": ("H", "field winding self-inductance"),
    "M_f": ("H", "stator-field mutual inductance"),
    "psi_r": ("Wb", "permanent-magnet flux linkage"),
    "J": ("kg m^2", "rotor and load inertia"),
    "p": ("1", "number of pole pairs"),
    "f_v": ("N m s/rad", "viscous friction coefficient (per mechanical rad/s)"),
}


def _constraint(name: str) -> str:
    """Friction may be zero; every other parameter of the machines is positive."""
    return "nonnegative" if name == "f_v" else "positive"


def _rotation(theta: sp.Expr) -> sp.Matrix:
    """Park rotation ``[i_sa, i_sb] = R(theta) [i_sd, i_sq]`` of the paper."""
    return sp.Matrix([[sp.cos(theta), -sp.sin(theta)], [sp.sin(theta), sp.cos(theta)]])


def synchronous_machine(
    name: str,
    rotor: Rotor,
    *,
    salient: bool = True,
    mechanics: bool = False,
    torque: Torque = "physical",
    values: dict[str, float],
    description: str = "",
    reference: str = "",
) -> Model:
    """Build a synchronous machine model from the flux-linkage equations.

    Parameters
    ----------
    name
        Model name.
    rotor
        ``"wound"``, ``"hybrid"``, ``"pm"`` or ``"reluctance"``.
    salient
        ``L_d != L_q`` (parameters ``L_d``, ``L_q``) or not (parameter ``L_0``).
    mechanics
        Add the speed dynamics and a constant load-torque state ``T_l``; otherwise ``domega/dt = 0``.
    torque
        ``"physical"`` (``T_e = 3/2 p psi x i``) or ``"paper"`` (without the 3/2); used with ``mechanics``.
    values
        Parameter values in SI units (every parameter the model uses).
    """
    wound = rotor in ("wound", "hybrid")
    magnets = rotor in ("hybrid", "pm")
    i_f, omega, theta = symbols("i_f omega theta")
    P = {n: make_symbol(n, _constraint(n)) for n in _PARAM_INFO}
    if salient:
        L_d, L_q = P["L_d"], P["L_q"]
    else:
        L_d = L_q = P["L_0"]

    factor = torque_factor(torque)
    # the rotor-frame flux linkages, written once: the equations take L_dq and the magnet flux from them
    i_sd, i_sq = rotor_frame_symbol("i_sd"), rotor_frame_symbol("i_sq")
    psi_r = P["psi_r"] if magnets else sp.Integer(0)
    if wound:
        flux_dq = [L_d * i_sd + P["M_f"] * i_f + psi_r, L_q * i_sq, P["M_f"] * i_sd + P["L_f"] * i_f]
        dq_currents = [i_sd, i_sq, i_f]
    else:
        flux_dq = [L_d * i_sd + psi_r, L_q * i_sq]
        dq_currents = [i_sd, i_sq]
    flux = SynchronousFlux(
        ("i_sa", "i_sb"), "theta", "omega", flux_dq[0], flux_dq[1], (("i_f", flux_dq[2]),) if wound else ()
    )
    flux_vec = sp.Matrix(flux_dq)
    L_dq = flux_vec.jacobian(dq_currents)
    if L_dq.free_symbols & set(dq_currents):
        raise ValueError(f"{name}: the flux linkages are not linear in the currents")
    psi0 = flux_vec.xreplace({c: 0 for c in dq_currents})
    T, current, voltage, resistance = _windings(wound, theta, P)
    didt, i_rot, psi_rot = _current_derivative(T, L_dq, psi0, resistance, current, voltage, theta, omega)
    states, inputs, outputs = _variables(wound)
    dynamics: dict[str, sp.Expr] = {"i_sa": didt[0], "i_sb": didt[1]}
    if wound:
        dynamics["i_f"] = didt[2]
    dynamics["theta"] = omega
    dynamics["omega"] = sp.Integer(0)  # constant speed; the mechanics are composed below

    used: set[str] = set()
    for e in dynamics.values():
        used |= {str(s) for s in sp.sympify(e).free_symbols}
    params = [_parameter(name, pname, values) for pname in _PARAM_INFO if pname in used]
    electrical = Model.build(
        name,
        states=states,
        inputs=inputs,
        dynamics=dynamics,
        outputs=outputs,
        parameters=params,
        description=description,
        reference=reference,
        flux=flux,
    )
    if not mechanics:
        return electrical
    flux_rot = L_dq * i_rot + psi_rot
    T_e = factor * P["p"] * (flux_rot[0] * i_rot[1] - flux_rot[1] * i_rot[0])
    J, p, f_v = (_parameter(name, pname, values) for pname in ("J", "p", "f_v"))
    return with_mechanics(electrical, T_e, J=J, f_v=f_v, pole_pairs=p, speed="omega", load=LOAD_TORQUE, name=name)


def _windings(wound: bool, theta: sp.Symbol, P: dict[str, sp.Symbol]) -> tuple[sp.Matrix, ...]:
    """The stator (and field) windings: the frame change ``T`` (Park for the stator, 1 for the field), the
    stator-frame currents and voltages, and the resistance matrix."""
    i_sa, i_sb, i_f = symbols("i_sa i_sb i_f")
    v_sa, v_sb, v_f = symbols("v_sa v_sb v_f")
    Rot = _rotation(theta)
    if wound:
        T = sp.diag(Rot, sp.Integer(1))
        return T, sp.Matrix([i_sa, i_sb, i_f]), sp.Matrix([v_sa, v_sb, v_f]), sp.diag(P["R_s"], P["R_s"], P["R_f"])
    return Rot, sp.Matrix([i_sa, i_sb]), sp.Matrix([v_sa, v_sb]), sp.diag(P["R_s"], P["R_s"])


def _current_derivative(
    T: sp.Matrix,
    L_dq: sp.Matrix,
    psi0: sp.Matrix,
    resistance: sp.Matrix,
    current: sp.Matrix,
    voltage: sp.Matrix,
    theta: sp.Symbol,
    omega: sp.Symbol,
) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """``dI/dt`` of eq. ``ss_sm`` in the stator frame, with the rotor-frame currents ``T^T I`` and magnet flux.

    Work in the rotor frame, where the inductances are constant: with ``T^T dL/dtheta T`` (theta-free, found
    by trigsimp, not typed in) the stator-frame equation keeps a compact nested form.
    """
    psi_m = T * psi0  # magnet flux in the stator frame (zero for the WRSM and the SyRM)
    inductance = T * L_dq * T.T
    Tt = T.T
    G = (Tt * inductance.diff(theta) * T).applyfunc(sp.trigsimp)
    R_rot = (Tt * resistance * T).applyfunc(sp.trigsimp)
    psi_rot = (Tt * psi_m).applyfunc(sp.trigsimp)
    dpsi_rot = (Tt * psi_m.diff(theta)).applyfunc(sp.trigsimp)
    i_rot = Tt * current
    didt_rot = L_dq.inv() * (Tt * voltage - (R_rot + omega * G) * i_rot - omega * dpsi_rot)
    return T * didt_rot, i_rot, psi_rot


def _variables(wound: bool) -> tuple[list[Variable], list[Variable], list[str]]:
    """States, inputs and measured outputs of a synchronous machine (the field's with a wound rotor)."""
    states = [
        Variable("i_sa", "A", "stator current, alpha axis", nominal=10.0),
        Variable("i_sb", "A", "stator current, beta axis", nominal=10.0),
    ]
    inputs = [
        Variable("v_sa", "V", "stator voltage, alpha axis", nominal=10.0),
        Variable("v_sb", "V", "stator voltage, beta axis", nominal=10.0),
    ]
    outputs = ["i_sa", "i_sb"]
    if wound:
        states.append(Variable("i_f", "A", "field current (rotor frame)", nominal=4.0))
        inputs.append(Variable("v_f", "V", "field voltage", nominal=25.0))
        outputs.append("i_f")
    states += [
        Variable("omega", "rad/s", "electrical rotor speed", nominal=100.0),
        Variable("theta", "rad", "electrical rotor position", nominal=1.0, angle=True),
    ]
    return states, inputs, outputs


def _parameter(model: str, pname: str, values: dict[str, float]) -> Parameter:
    """The library parameter ``pname`` with its value from ``values``."""
    if pname not in values:
        raise KeyError(f"{model}: no value for parameter {pname}")
    unit, desc = _PARAM_INFO[pname]
    return Parameter(pname, values[pname], unit, desc, constraint=_constraint(pname))


_MECH_DEFAULTS = {"f_v": 1e-4}


def _variant_name(base: str, mechanics: bool, torque: str) -> str:
    """``wrsm``, ``wrsm_mech`` (physical torque) or ``wrsm_mech_paper`` (the paper's torque convention)."""
    if not mechanics:
        return base
    return f"{base}_mech" + ("_paper" if torque == "paper" else "")


def wrsm(mechanics: bool = False, torque: Torque = "physical") -> Model:
    """Salient wound-rotor synchronous machine, eq. ``ss_sm``; parameters of the paper's appendix."""
    return synchronous_machine(
        _variant_name("wrsm", mechanics, torque),
        "wound",
        mechanics=mechanics,
        torque=torque,
        values={**WRSM_APPENDIX, **_MECH_DEFAULTS},
        description="Salient wound-rotor synchronous machine (appendix parameters)",
        reference="eq. ss_sm; appendix A",
    )


def hesm(mechanics: bool = False, torque: Torque = "physical") -> Model:
    """Hybrid-excited SM: the appendix WRSM with magnets adding ``psi_r = 0.01 Wb`` on the d axis."""
    return synchronous_machine(
        _variant_name("hesm", mechanics, torque),
        "hybrid",
        mechanics=mechanics,
        torque=torque,
        values={**WRSM_APPENDIX, "psi_r": 0.01, **_MECH_DEFAULTS},
        description="Hybrid-excited synchronous machine (appendix WRSM plus 0.01 Wb of magnet flux)",
        reference="section 3.4, remark on HESM",
    )


def ipmsm(mechanics: bool = False, torque: Torque = "physical") -> Model:
    """Interior PMSM: a 60 kW class traction machine (L_q > L_d), documented plausible values."""
    return synchronous_machine(
        _variant_name("ipmsm", mechanics, torque),
        "pm",
        mechanics=mechanics,
        torque=torque,
        values={"R_s": 0.02, "L_d": 0.2e-3, "L_q": 0.5e-3, "psi_r": 0.06, "J": 0.02, "p": 4.0, **_MECH_DEFAULTS},
        description="Interior permanent-magnet synchronous machine (traction class)",
        reference="section 3.3, eqs. cond_pmsm_1, cond_pmsm_2",
    )


def spmsm(mechanics: bool = False, torque: Torque = "physical") -> Model:
    """Surface PMSM: a 1 kW class servo motor, documented plausible values."""
    return synchronous_machine(
        _variant_name("spmsm", mechanics, torque),
        "pm",
        salient=False,
        mechanics=mechanics,
        torque=torque,
        values={"R_s": 0.5, "L_0": 2e-3, "psi_r": 0.08, "J": 5e-4, "p": 4.0, **_MECH_DEFAULTS},
        description="Surface permanent-magnet synchronous machine (servo class)",
        reference="section 3.3, eq. non_salient",
    )


def syrm(mechanics: bool = False, torque: Torque = "physical") -> Model:
    """Synchronous reluctance machine: a 5 kW class industrial machine (L_d > L_q)."""
    return synchronous_machine(
        _variant_name("syrm", mechanics, torque),
        "reluctance",
        mechanics=mechanics,
        torque=torque,
        values={"R_s": 0.3, "L_d": 30e-3, "L_q": 6e-3, "J": 0.02, "p": 2.0, **_MECH_DEFAULTS},
        description="Synchronous reluctance machine (industrial class)",
        reference="section 3.3, eq. cond_syrm",
    )
