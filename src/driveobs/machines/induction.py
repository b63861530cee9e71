"""Induction machine of the paper's section 4, eq. ``ss_im`` and its scaled form eq. ``ss_im_2``.

State ``x = [i_sa, i_sb, psi_ra, psi_rb, omega_e, T_r]`` (stator currents and rotor fluxes in the
stationary frame, electrical speed, resistant torque assumed constant), input ``u = [v_sa, v_sb]``,
output the stator currents (and the speed, in the variants with speed measurement).

The electrical equations are written once (:func:`_im_equations`); the scaled model applies the paper's
change of variables ``I~ = L_sigma I_s``, ``Psi~ = k_r Psi_r`` to them symbolically, and the simulation
plant adds viscous friction and a load-torque input to the same equations.

Torque: physical by default, ``T_m = 3/2 p k_r I_s^T J_2 Psi_r`` (amplitude-invariant Clarke transform);
``torque="paper"`` (library names ``*_paper``) is the paper's eq. ``ss_IM:3`` without the 3/2, with which
its section-5 and section-6 numbers were computed.

Load torque: ``T_l`` is the load torque of every machine of the library (the plant's input here). The
estimation models of eq. ``ss_im`` have no friction term; their constant torque state is the paper's
*resistant torque* ``T_r = T_l + f_v Omega_m`` (load plus friction, ``Omega_m = omega_e/p``), a different
quantity and therefore a different name. Friction is per mechanical rad/s (``f_v Omega_m``), as in the
DC and synchronous machines, and may be zero.
"""

from __future__ import annotations

import sympy as sp

from ..flux import InductionRoles
from ..model import Model, Parameter, Variable, make_symbol, symbols
from .synchronous import Torque, torque_factor

__all__ = ["IM_APPENDIX", "im", "im_plant", "im_scaled"]

#: appendix A of the paper
IM_APPENDIX = {
    "R_s": 2.8e-3,
    "L_s": 9.865e-5,
    "R_r": 1.5e-3,
    "L_r": 1.033e-4,
    "M": 9.395e-5,
    "p": 4.0,
    "J": 1e-2,
    "f_v": 1e-4,
}

_PARAMS = {
    "R_s": ("ohm", "stator resistance"),
    "R_r": ("ohm", "rotor resistance"),
    "L_s": ("H", "stator self-inductance"),
    "L_r": ("H", "rotor self-inductance"),
    "M": ("H", "mutual inductance"),
    "p": ("1", "number of pole pairs"),
    "J": ("kg m^2", "rotor and load inertia"),
    "f_v": ("N m s/rad", "viscous friction coefficient (per mechanical rad/s)"),
}

#: derived quantities of eq. ss_im, in the order they are defined
_DERIVED = {
    "k_r": "M/L_r",
    "k_s": "M/L_s",
    "tau_r": "L_r/R_r",
    "sigma": "1 - k_r*k_s",
    "L_sigma": "sigma*L_s",
    "R_sigma": "R_s + k_r**2*R_r",
}
_SCALED = {"a": "-R_sigma/L_sigma", "b": "-R_s/L_sigma", "c": "p**2/L_sigma"}

J2 = sp.Matrix([[0, -1], [1, 0]])


def _constraint(name: str) -> str:
    return "nonnegative" if name == "f_v" else "positive"


def _parameters(names: list[str]) -> list[Parameter]:
    return [Parameter(n, IM_APPENDIX[n], *_PARAMS[n], constraint=_constraint(n)) for n in names]


def _suffix(torque: str) -> str:
    return "_paper" if torque == "paper" else ""


_ROLE_NAMES = ("i_sa", "i_sb", "psi_ra", "psi_rb")


def _roles(torque_expr: sp.Expr, names: tuple[str, str, str, str] = _ROLE_NAMES) -> InductionRoles:
    """The roles of the states (stator currents, rotor fluxes, speed) and the torque, for the conditions."""
    return InductionRoles((names[0], names[1]), (names[2], names[3]), "omega_e", torque_expr)


def _im_equations(torque: str = "physical") -> tuple[sp.Matrix, sp.Matrix, sp.Expr, sp.Expr]:
    """``dI_s/dt``, ``dPsi_r/dt``, electromagnetic torque ``T_m`` and ``domega_e/dt`` before the load.

    Eqs. ``ss_IM:1``-``ss_IM:3``: ``T_m = c p k_r I_s^T J_2 Psi_r`` (``c = 3/2`` for the physical torque,
    ``1`` in the paper's convention) and ``domega_e/dt = p/J (T_m - T_r)``.
    """
    i_sa, i_sb, psi_ra, psi_rb, omega_e = symbols("i_sa i_sb psi_ra psi_rb omega_e")
    v_sa, v_sb = symbols("v_sa v_sb")
    k_r, tau_r, L_sigma, R_sigma, M, p = (
        make_symbol(n, "positive") for n in ["k_r", "tau_r", "L_sigma", "R_sigma", "M", "p"]
    )
    I = sp.Matrix([i_sa, i_sb])
    Psi = sp.Matrix([psi_ra, psi_rb])
    V = sp.Matrix([v_sa, v_sb])
    gamma = sp.eye(2) / tau_r - omega_e * J2
    dI = -R_sigma / L_sigma * I + k_r / L_sigma * gamma * Psi + V / L_sigma
    dPsi = -gamma * Psi + M / tau_r * I
    T_m = torque_factor(torque) * p * k_r * (I.T * J2 * Psi)[0, 0]
    return dI, dPsi, T_m, sp.Integer(0)


_STATE_INFO = [
    Variable("i_sa", "A", "stator current, alpha axis", nominal=100.0),
    Variable("i_sb", "A", "stator current, beta axis", nominal=100.0),
    Variable("psi_ra", "Wb", "rotor flux, alpha axis", nominal=0.03),
    Variable("psi_rb", "Wb", "rotor flux, beta axis", nominal=0.03),
    Variable("omega_e", "rad/s", "electrical rotor speed", nominal=100.0),
]
_INPUTS = [
    Variable("v_sa", "V", "stator voltage, alpha axis", nominal=1.0),
    Variable("v_sb", "V", "stator voltage, beta axis", nominal=1.0),
]


def im(speed_measured: bool = False, torque: Torque = "physical") -> Model:
    """Induction machine, eq. ``ss_im``, appendix parameters; outputs ``i_sa, i_sb`` (and ``omega_e``).

    ``torque="physical"``: ``T_m = 3/2 p k_r I_s^T J_2 Psi_r``; ``"paper"``: the paper's, without 3/2.
    """
    dI, dPsi, T_m, _ = _im_equations(torque)
    J, p = make_symbol("J", "positive"), make_symbol("p", "positive")
    (T_r,) = symbols("T_r")
    outputs = ["i_sa", "i_sb"] + (["omega_e"] if speed_measured else [])
    return Model.build(
        ("im_speed" if speed_measured else "im") + _suffix(torque),
        states=[*_STATE_INFO, Variable("T_r", "N m", "resistant torque (load and friction, constant)", nominal=10.0)],
        inputs=_INPUTS,
        dynamics={
            "i_sa": dI[0],
            "i_sb": dI[1],
            "psi_ra": dPsi[0],
            "psi_rb": dPsi[1],
            "omega_e": p / J * (T_m - T_r),
            "T_r": 0,
        },
        outputs=outputs,
        parameters=_parameters(["R_s", "R_r", "L_s", "L_r", "M", "p", "J"]),
        derived=_DERIVED,
        description="Induction machine in the stationary frame"
        + (", speed measured" if speed_measured else "")
        + (", the paper's torque convention (no 3/2)" if torque == "paper" else ""),
        reference="eq. ss_im; appendix A",
        flux=_roles(T_m),
    )


def im_scaled(speed_measured: bool = False, torque: Torque = "physical") -> Model:
    """The scaled induction machine model, eq. ``ss_im_2``: states ``it_sa = L_sigma i_sa``,
    ``psit_ra = k_r psi_ra`` (``t`` for the paper's tilde), ``omega_e``, ``T_r``.

    Derived by substituting ``I_s = I~/L_sigma``, ``Psi_r = Psi~/k_r`` into eq. ``ss_im`` and scaling
    the derivatives; the result is written with the paper's ``a``, ``b``, ``c`` and ``tau_r``.
    """
    base = im(torque=torque)
    it_sa, it_sb, pt_ra, pt_rb = symbols("it_sa it_sb psit_ra psit_rb")
    L_sigma, k_r = base.sym("L_sigma"), base.sym("k_r")
    names = ["i_sa", "i_sb", "psi_ra", "psi_rb"]
    old = [base.sym(n) for n in names]
    new = [it_sa / L_sigma, it_sb / L_sigma, pt_ra / k_r, pt_rb / k_r]
    scale = [L_sigma, L_sigma, k_r, k_r]
    sub = dict(zip(old, new))
    # the paper's a, b, c, written back into the scaled equations
    a_, b_, c_ = (make_symbol(n, "real") for n in ["a", "b", "c"])
    R_sigma, R_s, p = base.sym("R_sigma"), base.sym("R_s"), base.sym("p")
    M, R_r, tau_r = base.syms("M R_r tau_r")
    # eq. ss_im_2 in the paper's symbols: k_r M / tau_r = k_r^2 R_r = R_sigma - R_s, then a, b, c
    rewrite = [
        {M: k_r * tau_r * R_r},
        {R_r: (R_sigma - R_s) / k_r**2},
        {R_sigma: -a_ * L_sigma, R_s: -b_ * L_sigma, p**2: c_ * L_sigma},
    ]
    dyn: dict[str, sp.Expr] = {}
    tilde = ["it_sa", "it_sb", "psit_ra", "psit_rb", "omega_e", "T_r"]
    for k, (name, e) in enumerate(zip(tilde, base.dynamics)):
        e = sp.expand(e.xreplace(sub) * (scale[k] if k < 4 else 1))
        for step in rewrite:
            e = sp.expand(e.xreplace(step))
        dyn[name] = sp.collect(e, [it_sa, it_sb, pt_ra, pt_rb])
    outputs = ["it_sa", "it_sb"] + (["omega_e"] if speed_measured else [])
    states = [
        Variable("it_sa", "V s", "scaled stator current L_sigma i_sa", nominal=100.0 * 5e-6),
        Variable("it_sb", "V s", "scaled stator current L_sigma i_sb", nominal=100.0 * 5e-6),
        Variable("psit_ra", "Wb", "scaled rotor flux k_r psi_ra", nominal=0.03),
        Variable("psit_rb", "Wb", "scaled rotor flux k_r psi_rb", nominal=0.03),
        _STATE_INFO[4],
        Variable("T_r", "N m", "resistant torque (constant)", nominal=10.0),
    ]
    return Model.build(
        ("im_scaled_speed" if speed_measured else "im_scaled") + _suffix(torque),
        states=states,
        inputs=_INPUTS,
        dynamics=dyn,
        outputs=outputs,
        parameters=_parameters(["R_s", "R_r", "L_s", "L_r", "M", "p", "J"]),
        derived={**_DERIVED, **_SCALED},
        description="Scaled induction machine model"
        + (", speed measured" if speed_measured else "")
        + (", the paper's torque convention (no 3/2)" if torque == "paper" else ""),
        reference="eq. ss_im_2",
        flux=_roles(base.flux.torque.xreplace(sub), ("it_sa", "it_sb", "psit_ra", "psit_rb"))
        if isinstance(base.flux, InductionRoles)
        else None,
    )


def im_plant(torque: Torque = "physical") -> Model:
    """The induction machine as a simulation plant: eq. ``ss_im`` with viscous friction and the load
    torque ``T_l`` as an input, ``domega_e/dt = p/J (T_m - T_l) - f_v/J omega_e`` (``f_v`` of the
    appendix, per mechanical rad/s: ``f_v Omega_m = f_v omega_e / p``)."""
    dI, dPsi, T_m, _ = _im_equations(torque)
    J, p = (make_symbol(n, "positive") for n in ["J", "p"])
    f_v = make_symbol("f_v", "nonnegative")
    omega_e, T_l = symbols("omega_e T_l")
    return Model.build(
        "im_plant" + _suffix(torque),
        states=list(_STATE_INFO),
        inputs=[*_INPUTS, Variable("T_l", "N m", "load torque", nominal=10.0)],
        dynamics={
            "i_sa": dI[0],
            "i_sb": dI[1],
            "psi_ra": dPsi[0],
            "psi_rb": dPsi[1],
            "omega_e": p / J * (T_m - T_l) - f_v / J * omega_e,
        },
        outputs=["i_sa", "i_sb", "omega_e"],
        parameters=_parameters(["R_s", "R_r", "L_s", "L_r", "M", "p", "J", "f_v"]),
        derived=_DERIVED,
        description="Induction machine plant with friction and load-torque input (simulation)"
        + (", the paper's torque convention (no 3/2)" if torque == "paper" else ""),
        reference="eq. ss_im with the appendix friction",
        flux=_roles(T_m),
    )
