"""What the states of a machine model *are*: the roles a model declares so that the machine-specific
conditions (paper, sections 3.4 and 4.4) are derived from it instead of guessed from symbol names.

A synchronous machine declares its rotor-frame flux linkages (:class:`SynchronousFlux`): which states are
the stationary-frame stator currents (alpha, beta), the electrical rotor angle and speed, the rotor-circuit
currents (rotor frame, e.g. the field current ``i_f``), and the flux linkages ``psi_sd``, ``psi_sq`` (and
``psi_<circuit>`` for every rotor circuit) as expressions of the rotor-frame stator currents ``i_sd``,
``i_sq``, the rotor-circuit currents and the parameters. Linear or not: a saturated machine writes its
saturated flux linkages, and every derived quantity (the observability vector, its WRSM factor) follows
from the Jacobians of these expressions.

An induction machine declares its roles (:class:`InductionRoles`): the stator-current states, the
rotor-flux states (stationary frame), the electrical speed and the electromagnetic torque expression.

In a model file (:mod:`driveobs.modelfile`)::

    [flux]                                  # synchronous machine
    kind = "synchronous"
    stator = ["i_sa", "i_sb"]
    angle = "theta"
    speed = "omega"
    psi_sd = "L_d*i_sd + psi_m"
    psi_sq = "L_q*i_sq"
    [flux.rotor]                            # rotor circuits, if any: current state = its flux linkage
    i_f = "M_f*i_sd + L_f*i_f"

    [flux]                                  # induction machine
    kind = "induction"
    stator = ["i_sa", "i_sb"]
    rotor_flux = ["psi_ra", "psi_rb"]
    speed = "omega_e"
    torque = "3/2*p*M/L_r*(psi_ra*i_sb - psi_rb*i_sa)"
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Union

import sympy as sp

from .errors import ModelError

#: the names of the rotor-frame stator currents in flux expressions (not model symbols)
ROTOR_FRAME_CURRENTS = ("i_sd", "i_sq")


def rotor_frame_symbol(name: str) -> sp.Symbol:
    """The real symbol used for a rotor-frame signal (``i_sd``, ``di_sd``, a rotor current...)."""
    return sp.Symbol(name, real=True)


def derivative_name(name: str) -> str:
    """Name of the time derivative of a signal: ``i_sd -> di_sd``."""
    return f"d{name}"


@dataclass(frozen=True)
class SynchronousFlux:
    """Rotor-frame flux linkages of a synchronous machine model.

    Attributes
    ----------
    stator
        Names of the stator-current states in the stationary frame ``(alpha, beta)``; the rotor-frame
        currents are ``[i_sd, i_sq] = R(theta)^T [i_alpha, i_beta]`` (the paper's Park rotation).
    angle, speed
        Names of the electrical rotor angle and speed states.
    psi_sd, psi_sq
        Stator flux linkages in the rotor frame, in ``i_sd``, ``i_sq``, the rotor currents and parameters.
    rotor
        Rotor circuits as ``(current state name, flux linkage expression)``; the current is in the rotor
        frame, e.g. ``("i_f", M_f*i_sd + L_f*i_f)``.
    """

    stator: tuple[str, str]
    angle: str
    speed: str
    psi_sd: sp.Expr
    psi_sq: sp.Expr
    rotor: tuple[tuple[str, sp.Expr], ...] = ()

    kind = "synchronous"

    @property
    def rotor_currents(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.rotor)

    @property
    def role_names(self) -> tuple[str, ...]:
        """Every state name the declaration refers to."""
        return (*self.stator, self.angle, self.speed, *self.rotor_currents)

    def expressions(self) -> dict[str, sp.Expr]:
        """``psi_sd``, ``psi_sq`` and ``psi_<circuit>`` by name."""
        out = {"psi_sd": self.psi_sd, "psi_sq": self.psi_sq}
        for n, e in self.rotor:
            out[f"psi_{n}"] = e
        return out

    def substitute(self, sub: Mapping[sp.Basic, sp.Basic]) -> SynchronousFlux:
        return SynchronousFlux(
            self.stator,
            self.angle,
            self.speed,
            sp.sympify(self.psi_sd.xreplace(sub)),
            sp.sympify(self.psi_sq.xreplace(sub)),
            tuple((n, sp.sympify(e.xreplace(sub))) for n, e in self.rotor),
        )

    def to_table(self) -> dict[str, Any]:
        """The ``[flux]`` table (expressions as text)."""
        from .expressions import format_expression

        tab: dict[str, Any] = {
            "kind": self.kind,
            "stator": list(self.stator),
            "angle": self.angle,
            "speed": self.speed,
            "psi_sd": format_expression(self.psi_sd),
            "psi_sq": format_expression(self.psi_sq),
        }
        if self.rotor:
            tab["rotor"] = {n: format_expression(e) for n, e in self.rotor}
        return tab


@dataclass(frozen=True)
class InductionRoles:
    """The roles of an induction machine model's states.

    Attributes
    ----------
    stator
        Stator-current states ``(alpha, beta)``, stationary frame.
    rotor_flux
        Rotor-flux states ``(alpha, beta)``, stationary frame.
    speed
        Electrical rotor speed state.
    torque
        Electromagnetic torque in states and parameters (e.g. eq. ``ss_IM:3``, with the 3/2 of the
        amplitude-invariant transform for the physical torque).
    """

    stator: tuple[str, str]
    rotor_flux: tuple[str, str]
    speed: str
    torque: sp.Expr

    kind = "induction"

    @property
    def role_names(self) -> tuple[str, ...]:
        return (*self.stator, *self.rotor_flux, self.speed)

    def expressions(self) -> dict[str, sp.Expr]:
        return {"torque": self.torque}

    def substitute(self, sub: Mapping[sp.Basic, sp.Basic]) -> InductionRoles:
        return InductionRoles(self.stator, self.rotor_flux, self.speed, sp.sympify(self.torque.xreplace(sub)))

    def to_table(self) -> dict[str, Any]:
        from .expressions import format_expression

        return {
            "kind": self.kind,
            "stator": list(self.stator),
            "rotor_flux": list(self.rotor_flux),
            "speed": self.speed,
            "torque": format_expression(self.torque),
        }


MachineRoles = Union[SynchronousFlux, InductionRoles]


# ------------------------------------------------------------------------------------ validation
def check_roles(
    roles: MachineRoles, states: Mapping[str, sp.Symbol], others: Mapping[str, sp.Symbol], where: str
) -> None:
    """Check a declaration against a model's names.

    ``states`` maps state names to symbols, ``others`` parameter and derived names to symbols. Role names
    must be distinct states; synchronous flux expressions may use ``i_sd``, ``i_sq``, the rotor-current
    states and parameters; the induction torque may use states and parameters.
    """
    names = roles.role_names
    for n in names:
        if n not in states:
            raise ModelError(f"{where}: [flux] names {n!r}, which is not a state of the model")
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ModelError(f"{where}: [flux] gives the state {sorted(dup)[0]!r} two roles")
    if isinstance(roles, SynchronousFlux):
        for n in ROTOR_FRAME_CURRENTS:
            if n in states or n in others:
                raise ModelError(
                    f"{where}: [flux] uses {n!r} for the rotor-frame stator current, but the model declares a "
                    f"symbol {n!r}; rename it"
                )
        allowed = {**others, **{n: rotor_frame_symbol(n) for n in ROTOR_FRAME_CURRENTS}}
        allowed.update({n: states[n] for n in roles.rotor_currents})
    else:
        allowed = {**others, **states}
    for key, expr in roles.expressions().items():
        if not isinstance(expr, sp.Basic):
            raise ModelError(f"{where}: [flux] {key} must be an expression")
        for s in sorted(expr.free_symbols, key=str):
            nm = str(s)
            if nm in allowed and allowed[nm] == s:
                continue
            if nm in states:
                raise ModelError(
                    f"{where}: [flux] {key} uses the state {nm!r}; flux linkages are written in the rotor-frame "
                    f"currents {', '.join(ROTOR_FRAME_CURRENTS)}, the rotor-circuit currents and parameters"
                )
            raise ModelError(f"{where}: [flux] {key}: unknown symbol {nm!r}")
        if expr.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
            raise ModelError(f"{where}: [flux] {key} is not finite")


# ---------------------------------------------------------------------------------------- parsing
def _name(tab: Mapping[str, Any], key: str, where: str) -> str:
    if key not in tab:
        raise ModelError(f"{where}: [flux] needs {key!r}")
    v = tab[key]
    if not isinstance(v, str) or not v:
        raise ModelError(f"{where}: [flux] {key} must be a state name")
    return v


def _pair(tab: Mapping[str, Any], key: str, where: str) -> tuple[str, str]:
    if key not in tab:
        raise ModelError(f"{where}: [flux] needs {key!r} (two state names, alpha then beta)")
    v = tab[key]
    if not isinstance(v, list) or len(v) != 2 or not all(isinstance(s, str) and s for s in v):
        raise ModelError(f"{where}: [flux] {key} must be a list of two state names (alpha, beta)")
    return (v[0], v[1])


def _expr(value: Any, symbols: Mapping[str, sp.Symbol], where: str) -> sp.Expr:
    from .expressions import parse_expression

    if isinstance(value, bool):
        raise ModelError(f"{where}: expected an expression, got {value!r}")
    if isinstance(value, (int, float)):
        value = repr(value)
    if isinstance(value, sp.Basic):
        repl = {s: symbols[s.name] for s in value.free_symbols if isinstance(s, sp.Symbol) and s.name in symbols}
        return sp.sympify(value.xreplace(repl))
    if not isinstance(value, str):
        raise ModelError(f"{where}: expected an expression as a string, got {type(value).__name__}")
    return parse_expression(value, symbols, where=where)


def roles_from_spec(
    spec: MachineRoles | Mapping[str, Any],
    states: Mapping[str, sp.Symbol],
    others: Mapping[str, sp.Symbol],
    source: str,
) -> MachineRoles:
    """A declaration from a ``[flux]`` table (or an already built one, mapped to the model's symbols)."""
    if isinstance(spec, (SynchronousFlux, InductionRoles)):
        spec = _symbolic_table(spec)
    if not isinstance(spec, Mapping):
        raise ModelError(f"{source}: [flux] must be a table")
    kind = spec.get("kind")
    if kind == "synchronous":
        allowed_keys = {"kind", "stator", "angle", "speed", "psi_sd", "psi_sq", "rotor"}
    elif kind == "induction":
        allowed_keys = {"kind", "stator", "rotor_flux", "speed", "torque"}
    else:
        raise ModelError(f"{source}: [flux] kind must be 'synchronous' or 'induction', got {kind!r}")
    unknown = set(spec) - allowed_keys
    if unknown:
        raise ModelError(f"{source}: [flux] unknown key {sorted(unknown)[0]!r} for kind {kind!r}")
    every = {**states, **others}
    if kind == "induction":
        torque = spec.get("torque")
        if torque is None:
            raise ModelError(f"{source}: [flux] needs 'torque' (the electromagnetic torque expression)")
        roles: MachineRoles = InductionRoles(
            _pair(spec, "stator", source),
            _pair(spec, "rotor_flux", source),
            _name(spec, "speed", source),
            _expr(torque, every, f"{source}: [flux] torque"),
        )
    else:
        rotor_tab = spec.get("rotor", {})
        if not isinstance(rotor_tab, Mapping):
            raise ModelError(f"{source}: [flux.rotor] must be a table (rotor current state = flux linkage)")
        syms = dict(others)
        syms.update({n: rotor_frame_symbol(n) for n in ROTOR_FRAME_CURRENTS})
        for n in rotor_tab:
            if n in states:
                syms[n] = states[n]
        # states that are not rotor currents parse (so the check can say what is wrong) but are refused
        parse_syms = {**states, **syms}
        for key in ("psi_sd", "psi_sq"):
            if key not in spec:
                raise ModelError(f"{source}: [flux] needs {key!r} (stator flux linkage in i_sd, i_sq, rotor currents)")
        roles = SynchronousFlux(
            _pair(spec, "stator", source),
            _name(spec, "angle", source),
            _name(spec, "speed", source),
            _expr(spec["psi_sd"], parse_syms, f"{source}: [flux] psi_sd"),
            _expr(spec["psi_sq"], parse_syms, f"{source}: [flux] psi_sq"),
            tuple((str(n), _expr(e, parse_syms, f"{source}: [flux.rotor] {n}")) for n, e in rotor_tab.items()),
        )
    check_roles(roles, states, others, source)
    return roles


def _symbolic_table(roles: MachineRoles) -> dict[str, Any]:
    if isinstance(roles, SynchronousFlux):
        tab: dict[str, Any] = {
            "kind": roles.kind,
            "stator": list(roles.stator),
            "angle": roles.angle,
            "speed": roles.speed,
            "psi_sd": roles.psi_sd,
            "psi_sq": roles.psi_sq,
        }
        if roles.rotor:
            tab["rotor"] = dict(roles.rotor)
        return tab
    return {
        "kind": roles.kind,
        "stator": list(roles.stator),
        "rotor_flux": list(roles.rotor_flux),
        "speed": roles.speed,
        "torque": roles.torque,
    }


__all__ = [
    "ROTOR_FRAME_CURRENTS",
    "InductionRoles",
    "MachineRoles",
    "SynchronousFlux",
    "check_roles",
    "derivative_name",
    "roles_from_spec",
    "rotor_frame_symbol",
]
