"""DC machines of the paper's section 2.3: permanent-magnet DC and series DC.

State ``x = [i_a, Omega, T_l]`` (armature current, mechanical speed, load torque assumed constant), input
``u = [v]``, output ``y = i_a``. ``Omega`` is the mechanical speed, so the friction ``f_v Omega`` is per
mechanical rad/s as in every machine of the library; ``f_v = 0`` is allowed.
"""

from __future__ import annotations

import sympy as sp

from ..model import Model, Parameter, Variable, make_symbol, symbols
from .mechanics import with_mechanics

__all__ = ["pm_dc", "series_dc"]

#: the electrical states; the mechanics (:func:`~.mechanics.with_mechanics`) add the load torque ``T_l``
_STATES = (
    Variable("i_a", "A", "armature current", nominal=10.0),
    Variable("Omega", "rad/s", "mechanical rotor speed", nominal=100.0),
)
_LOAD = Variable("T_l", "N m", "load torque (constant)", nominal=1.0)
_INPUT = (Variable("v", "V", "armature voltage", nominal=100.0),)


def _with_shaft(electrical: Model, torque: sp.Expr, J: float) -> Model:
    """``electrical`` with the shaft ``J dOmega/dt = T_e - T_l - f_v Omega`` and a constant load torque."""
    return with_mechanics(
        electrical,
        torque,
        J=Parameter("J", J, "kg m^2", "rotor inertia"),
        f_v=Parameter("f_v", 1e-4, "N m s/rad", "viscous friction coefficient (mechanical)", "nonnegative"),
        speed="Omega",
        load=_LOAD,
        name=electrical.name,
    )


def pm_dc() -> Model:
    """Permanent-magnet DC machine (linear model of section 2.3.1).

    ``di_a/dt = (v - R_a i_a - K_e Omega)/L_a``, ``dOmega/dt = (K_e i_a - T_l)/J - f_v Omega/J``,
    ``dT_l/dt = 0``. Default values: a 1 kW class servo motor (documented, plausible values).
    """
    i_a, Omega = symbols("i_a Omega")
    (v,) = symbols("v")
    R_a, L_a, K_e = (make_symbol(n, "positive") for n in ["R_a", "L_a", "K_e"])
    electrical = Model.build(
        "pm_dc",
        states=_STATES,
        inputs=_INPUT,
        dynamics={"i_a": (v - R_a * i_a - K_e * Omega) / L_a, "Omega": 0},
        outputs=["i_a"],
        parameters=[
            Parameter("R_a", 1.0, "ohm", "armature resistance"),
            Parameter("L_a", 5e-3, "H", "armature inductance"),
            Parameter("K_e", 0.5, "V s/rad", "back-EMF (and torque) constant"),
        ],
        description="Permanent-magnet DC machine, speed and load torque estimated from the armature current",
        reference="section 2.3.1 (PM-DCM observability)",
    )
    return _with_shaft(electrical, K_e * i_a, J=2e-3)


def series_dc() -> Model:
    """Series-wound DC machine (nonlinear model of section 2.3.2).

    ``di_a/dt = (v - R i_a - K i_a Omega)/L`` with ``L = L_a + L_f`` and ``R = R_a + R_f``,
    ``dOmega/dt = (K i_a^2 - T_l)/J - f_v Omega/J``, ``dT_l/dt = 0``.
    """
    i_a, Omega = symbols("i_a Omega")
    (v,) = symbols("v")
    K = make_symbol("K", "positive")
    L, R = make_symbol("L", "positive"), make_symbol("R", "positive")
    electrical = Model.build(
        "series_dc",
        states=_STATES,
        inputs=_INPUT,
        dynamics={"i_a": (v - R * i_a - K * i_a * Omega) / L, "Omega": 0},
        outputs=["i_a"],
        parameters=[
            Parameter("R_a", 0.3, "ohm", "armature resistance"),
            Parameter("R_f", 0.2, "ohm", "series field resistance"),
            Parameter("L_a", 4e-3, "H", "armature inductance"),
            Parameter("L_f", 6e-3, "H", "series field inductance"),
            Parameter("K", 0.05, "H", "field-armature mutual inductance (torque K i_a^2)"),
        ],
        derived={"L": "L_a + L_f", "R": "R_a + R_f"},
        description="Series DC machine, speed and load torque estimated from the armature current",
        reference="section 2.3.2 (S-DCM observability)",
    )
    return _with_shaft(electrical, K * i_a**2, J=1e-2)
