"""Mechanics composed with an electrical model: the shaft's torque balance written once.

An *electrical model* has the rotor speed as a state with ``d(speed)/dt = 0`` (the paper's analysis model at
constant speed). :func:`with_mechanics` replaces that row by the torque balance of a rigid shaft::

    J dOmega_m/dt = T_e - T_l - f_v Omega_m

with ``Omega_m`` the mechanical speed (``f_v`` per mechanical rad/s, as everywhere in the library). When the
speed state is the electrical speed ``omega = p Omega_m`` (``pole_pairs`` given), the row is
``domega/dt = p/J (T_e - T_l) - f_v/J omega``; when it is the mechanical speed itself, ``dOmega/dt =
(T_e - T_l)/J - f_v/J Omega``. The load torque ``T_l`` is either a constant unknown state
(``dT_l/dt = 0``, estimated by an observer) or an input.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

import sympy as sp

from ..errors import ModelError
from ..model import Model, Parameter, Variable

__all__ = ["LOAD_TORQUE", "with_mechanics"]

#: the default load-torque variable (a state or an input of the composed model)
LOAD_TORQUE = Variable("T_l", "N m", "load torque (constant)", nominal=10.0)


def with_mechanics(
    electrical: Model,
    torque: sp.Expr,
    *,
    J: Parameter,
    f_v: Parameter | None,
    pole_pairs: Parameter | None = None,
    speed: str = "omega",
    load: Variable = LOAD_TORQUE,
    load_as: Literal["state", "input"] = "state",
    name: str | None = None,
) -> Model:
    """``electrical`` with its speed driven by the torque balance of a rigid shaft.

    Parameters
    ----------
    electrical
        A model whose state ``speed`` has ``d(speed)/dt = 0``.
    torque
        The electromagnetic torque ``T_e``, N m, in the model's symbols (e.g. ``3/2 p (psi_d i_q - psi_q i_d)``
        of a synchronous machine, ``K_e i_a`` of a PM DC machine).
    J, f_v
        Inertia (kg m^2) and viscous friction (N m s/rad, per mechanical rad/s); appended to the parameters
        unless the model has them (then the model's own are used and must match). ``f_v=None`` leaves the
        friction out: the load is then a *resistant* torque that includes it (``T_r = T_l + f_v Omega_m``,
        as in the paper's IM model).
    pole_pairs
        ``p`` when ``speed`` is the electrical speed ``p Omega_m``; ``None`` when it is the mechanical speed.
    speed
        Name of the speed state.
    load
        The load-torque variable.
    load_as
        ``"state"``: a constant unknown state appended after the model's states; ``"input"``: an input
        appended after the model's inputs.
    name
        Name of the composed model (default ``<electrical>_mech``).

    Raises
    ------
    ModelError
        If ``speed`` is not a state with zero dynamics, the load's name is taken, or a parameter given here
        differs from the model's parameter of the same name.
    """
    where = f"with_mechanics({electrical.name!r})"
    names = electrical.state_names
    if speed not in names:
        raise ModelError(f"{where}: speed {speed!r} is not a state (states: {', '.join(names)})")
    j = names.index(speed)
    if electrical.dynamics[j] != 0:
        raise ModelError(f"{where}: d{speed}/dt is already {electrical.dynamics[j]}, not 0 (constant speed)")
    taken = {*names, *electrical.input_names, *(p.name for p in electrical.parameters)}
    if load.name in taken:
        raise ModelError(f"{where}: the load torque {load.name!r} is already a name of the model")
    if load_as not in ("state", "input"):
        raise ModelError(f"{where}: load_as must be 'state' or 'input', got {load_as!r}")
    parameters = list(electrical.parameters)
    for par in (J, pole_pairs, f_v):
        if par is None:
            continue
        own = next((p for p in parameters if p.name == par.name), None)
        if own is None:
            parameters.append(par)
        elif own != par:
            raise ModelError(f"{where}: parameter {par.name!r} differs from the model's ({own} != {par})")
    T_l = load.symbol
    factor: sp.Expr = pole_pairs.symbol if pole_pairs is not None else sp.Integer(1)
    omega = electrical.states[j].symbol
    dynamics = list(electrical.dynamics)
    dynamics[j] = factor / J.symbol * (sp.sympify(torque) - T_l)
    if f_v is not None:
        dynamics[j] -= f_v.symbol / J.symbol * omega
    states, inputs = electrical.states, electrical.inputs
    if load_as == "state":
        states = (*states, load)
        dynamics.append(sp.Integer(0))
    else:
        inputs = (*inputs, load)
    return replace(
        electrical,
        name=name or f"{electrical.name}_mech",
        states=states,
        inputs=inputs,
        dynamics=tuple(dynamics),
        parameters=tuple(parameters),
    )
