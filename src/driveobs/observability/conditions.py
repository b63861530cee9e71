"""Machine observability conditions (paper, sections 3.4 and 4.4), symbolic and as numpy functions.

Synchronous machines: the *observability vector* ``Psi_O`` in the rotor frame, its angle ``theta_O`` and
speed ``omega_O = d theta_O/dt``; observability is guaranteed where ``omega != omega_O`` (exactly for
the brushless machines, up to the factor of eq. ``approx_wrsm`` for the wound rotor). The vector is the
paper's definition for the general (hybrid-excited) machine, specialised by the model's parameters:

    Psi_Od = L_Delta i_sd + M_f i_f + psi_r,     Psi_Oq = sigma_Delta L_Delta i_sq = (L_Delta - M_f^2/L_f) i_sq

with ``L_Delta = L_d - L_q`` (0 for a non-salient machine) and ``M_f``, ``i_f``, ``psi_r`` zero where the
machine has no field winding or no magnets. Its relation with the determinant is *checked* (tests,
``driveobs paper``), not assumed.

Induction machine: ``d/dt arctan(tau_r omega_e) + omega_s != 0`` (eq. ``cond_obsv_im``), with the flux
angle speed ``omega_s`` and the speed derivative taken from the model's own dynamics, and the
unobservability line ``omega_e = -(R_r/p) T_m / psi_rd^2`` derived from them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp

from ..errors import AnalysisError
from ..model import Model, make_symbol
from .determinant import dq_symbols

Signals = Mapping[str, np.ndarray | float]


def _lambdify(args: list[sp.Symbol], expr: sp.Expr) -> Callable[..., np.ndarray]:
    return sp.lambdify(args, expr, modules="numpy", cse=True)  # type: ignore[no-any-return]


def _call(fn: Callable[..., np.ndarray], names: list[str], signals: Signals, values: Mapping[str, float]) -> np.ndarray:
    args: list[np.ndarray | float] = []
    for nm in names:
        if nm in signals:
            args.append(np.asarray(signals[nm], dtype=float))
        elif nm in values:
            args.append(values[nm])
        else:
            raise AnalysisError(f"the signal {nm!r} is needed (and was not given)")
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(fn(*args), dtype=float)


# --------------------------------------------------------------------------------------- synchronous
@dataclass(frozen=True)
class ObservabilityVector:
    """The observability vector of a synchronous machine model.

    Attributes
    ----------
    model
        The machine model (stationary frame), which supplies the parameters.
    psi_Od, psi_Oq
        Components in the rotor frame, functions of ``i_sd, i_sq`` (and ``i_f``) and parameters.
    """

    model: Model
    psi_Od: sp.Expr
    psi_Oq: sp.Expr

    @property
    def wound(self) -> bool:
        return "i_f" in self.model.state_names

    @cached_property
    def symbols(self) -> dict[str, sp.Symbol]:
        return dq_symbols(self.wound)

    @cached_property
    def currents(self) -> list[sp.Symbol]:
        d = self.symbols
        return [d["i_sd"], d["i_sq"]] + ([d["i_f"]] if self.wound else [])

    @cached_property
    def current_derivatives(self) -> list[sp.Symbol]:
        d = self.symbols
        return [d["di_sd"], d["di_sq"]] + ([d["di_f"]] if self.wound else [])

    def time_derivative(self, e: sp.Expr) -> sp.Expr:
        """``de/dt`` for an expression of the rotor-frame currents (parameters constant)."""
        return sum((sp.diff(e, i) * di for i, di in zip(self.currents, self.current_derivatives)), sp.Integer(0))

    @cached_property
    def theta_O(self) -> sp.Expr:
        """Angle of ``Psi_O`` in the rotor frame."""
        return sp.atan2(self.psi_Oq, self.psi_Od)

    @cached_property
    def magnitude2(self) -> sp.Expr:
        """``|Psi_O|^2``."""
        return self.psi_Od**2 + self.psi_Oq**2

    @cached_property
    def omega_O(self) -> sp.Expr:
        """``d theta_O / dt = (Psi_Od dPsi_Oq - Psi_Oq dPsi_Od) / |Psi_O|^2``."""
        num = self.psi_Od * self.time_derivative(self.psi_Oq) - self.psi_Oq * self.time_derivative(self.psi_Od)
        return num / self.magnitude2

    def numeric(self) -> Callable[[Signals], dict[str, np.ndarray]]:
        """Vectorised evaluation: signals ``i_sd, i_sq[, i_f], di_sd, di_sq[, di_f], omega`` ->
        ``psi_Od, psi_Oq, theta_O, omega_O, omega_minus_omega_O``."""
        args = self.currents + self.current_derivatives
        params = [p.symbol for p in self.model.parameters]
        names = [str(a) for a in args] + [str(p) for p in params]
        fns = {
            "psi_Od": _lambdify(args + params, self.psi_Od),
            "psi_Oq": _lambdify(args + params, self.psi_Oq),
            "omega_O": _lambdify(args + params, self.omega_O),
        }
        values = self.model.parameter_values

        def evaluate(signals: Signals) -> dict[str, np.ndarray]:
            out = {k: _call(fn, names, signals, values) for k, fn in fns.items()}
            out["theta_O"] = np.arctan2(out["psi_Oq"], out["psi_Od"])
            if "omega" in signals:
                out["omega_minus_omega_O"] = np.asarray(signals["omega"], dtype=float) - out["omega_O"]
            return out

        return evaluate


def observability_vector(model: Model) -> ObservabilityVector:
    """The observability vector of a synchronous machine of the library (or of the same form)."""
    names = set(model.parameter_names)
    if not {"i_sa", "i_sb", "omega", "theta"} <= set(model.state_names):
        raise AnalysisError(f"model {model.name!r} is not a synchronous machine (states i_sa, i_sb, omega, theta)")
    d = dq_symbols("i_f" in model.state_names)
    if {"L_d", "L_q"} <= names:
        L_Delta = model.sym("L_d") - model.sym("L_q")
    elif "L_0" in names:
        L_Delta = sp.Integer(0)
    else:
        raise AnalysisError(f"model {model.name!r}: needs parameters L_d and L_q, or L_0")
    zero = sp.Integer(0)
    M_f = model.sym("M_f") if "M_f" in names else zero
    L_f = model.sym("L_f") if "L_f" in names else sp.Integer(1)
    psi_r = model.sym("psi_r") if "psi_r" in names else zero
    i_f = d.get("i_f", zero)
    psi_Od = L_Delta * d["i_sd"] + M_f * i_f + psi_r
    psi_Oq = (L_Delta - M_f**2 / L_f) * d["i_sq"]
    return ObservabilityVector(model, psi_Od, psi_Oq)


def wrsm_approximation_factor(vec: ObservabilityVector) -> sp.Expr:
    """The factor of eq. ``approx_wrsm``: ``Delta = 0`` exactly where ``omega = factor * omega_O``.

    ``(Psi_Od^2 + sigma_Delta^2 L_Delta^2 i_sq^2) / (Psi_Od^2 + sigma_Delta L_Delta^2 i_sq^2)``, i.e.
    ``|Psi_O|^2`` over the same sum with ``sigma_Delta`` instead of ``sigma_Delta^2``; 1 for brushless
    machines.
    """
    m = vec.model
    names = set(m.parameter_names)
    if not {"M_f", "L_f", "L_d", "L_q"} <= names:
        return sp.Integer(1)
    L_Delta = m.sym("L_d") - m.sym("L_q")
    sigma_Delta = 1 - m.sym("M_f") ** 2 / (L_Delta * m.sym("L_f"))
    i_sq = vec.symbols["i_sq"]
    return vec.magnitude2 / (vec.psi_Od**2 + sigma_Delta * L_Delta**2 * i_sq**2)


# ------------------------------------------------------------------------------------------ induction
@dataclass(frozen=True)
class InductionConditions:
    """The induction machine's condition ``d/dt arctan(tau_r omega_e) + omega_s != 0`` and its parts.

    All are expressions of the state and input of the model (``i_sa, i_sb, psi_ra, psi_rb, omega_e, T_r``,
    ``v_sa, v_sb``), with the derivatives taken from the model's dynamics.
    """

    model: Model
    omega_s: sp.Expr
    darctan: sp.Expr
    omega_r: sp.Expr
    T_m: sp.Expr

    @property
    def condition(self) -> sp.Expr:
        """``d/dt arctan(tau_r omega_e) + omega_s`` (eq. ``cond_obsv_im``)."""
        return self.darctan + self.omega_s

    @cached_property
    def delta_y2(self) -> sp.Expr:
        """Determinant of the currents and their first two derivatives (eq. ``delta_im``, here with
        respect to the model's own, unscaled, states), derived by the engine."""
        from .determinant import determinant
        from .matrix import observability_matrix

        rows = "i_sa:0 i_sb:0 i_sa:1 i_sb:1 i_sa:2 i_sb:2"
        return sp.factor(determinant(observability_matrix(self.model, rows)))

    def numeric(self) -> Callable[[Signals], dict[str, np.ndarray]]:
        """Vectorised evaluation from state/input signals -> ``omega_s, darctan, condition, omega_r, T_m,
        delta_y2``."""
        m = self.model
        args = list(m.x) + list(m.u)
        params = [p.symbol for p in m.parameters]
        names = [str(a) for a in args] + [str(p) for p in params]
        exprs = {
            "omega_s": self.omega_s,
            "darctan": self.darctan,
            "condition": self.condition,
            "omega_r": self.omega_r,
            "T_m": self.T_m,
            "delta_y2": self.delta_y2,
        }
        fns = {k: _lambdify(args + params, m.expand(e)) for k, e in exprs.items()}
        values = m.parameter_values

        def evaluate(signals: Signals) -> dict[str, np.ndarray]:
            return {k: _call(fn, names, signals, values) for k, fn in fns.items()}

        return evaluate


def induction_conditions(model: Model) -> InductionConditions:
    """Build the IM conditions from a model with states ``psi_ra, psi_rb, omega_e`` (library ``im``)."""
    needed = {"i_sa", "i_sb", "psi_ra", "psi_rb", "omega_e"}
    if not needed <= set(model.state_names):
        raise AnalysisError(f"model {model.name!r} is not an induction machine in the unscaled states {sorted(needed)}")
    f = dict(zip(model.state_names, model.f))
    pa, pb, w = model.syms("psi_ra psi_rb omega_e")
    ia, ib = model.syms("i_sa i_sb")
    tau_r, k_r, p = model.syms("tau_r k_r p")
    omega_s = (pa * f["psi_rb"] - pb * f["psi_ra"]) / (pa**2 + pb**2)
    darctan = sp.diff(sp.atan(tau_r * w), w) * f["omega_e"]
    T_m = p * k_r * (pa * ib - pb * ia)
    return InductionConditions(model, sp.simplify(omega_s), darctan, sp.simplify(omega_s - w), T_m)


@dataclass(frozen=True)
class UnobservabilityLine:
    """``omega_e = slope * T_m`` with ``slope = -R_r / (p psi_rd^2)`` (paper, section 4.4)."""

    slope: sp.Expr  # in parameters and psi_rd
    psi_rd: sp.Symbol
    T_m: sp.Symbol

    def omega_e(self, T_m: np.ndarray | float, psi_rd: np.ndarray | float, values: Mapping[str, float]) -> np.ndarray:
        fn = _lambdify(
            [self.T_m, self.psi_rd, *sorted(self.slope.free_symbols - {self.psi_rd}, key=str)], self.slope * self.T_m
        )
        others = [values[str(s)] for s in sorted(self.slope.free_symbols - {self.psi_rd}, key=str)]
        return np.asarray(fn(np.asarray(T_m, dtype=float), np.asarray(psi_rd, dtype=float), *others), dtype=float)


def unobservability_line(cond: InductionConditions) -> UnobservabilityLine:
    """Derive the line ``omega_s = 0`` in the (omega_e, T_m) plane.

    ``omega_r = omega_s - omega_e`` is written in terms of the torque by eliminating ``i_sb`` with
    ``T_m = p k_r (psi_ra i_sb - psi_rb i_sa)``; in rotor-flux orientation ``|Psi_r| = psi_rd``, and the
    slip is ``omega_r = (R_r/p) T_m/psi_rd^2``; ``omega_s = 0`` is then ``omega_e = -omega_r``.
    """
    m = cond.model
    T_m, psi_rd = make_symbol("T_m", "real"), make_symbol("psi_rd", "positive")
    ia, ib = m.syms("i_sa i_sb")
    pa, pb = m.syms("psi_ra psi_rb")
    ib_sol = sp.solve(sp.Eq(cond.T_m, T_m), ib)
    if len(ib_sol) != 1:
        raise AnalysisError("cannot solve the torque for i_sb")
    omega_r = sp.simplify(m.expand(cond.omega_r.xreplace({ib: ib_sol[0]})))
    # rotor-flux orientation: psi_ra = psi_rd, psi_rb = 0
    omega_r = sp.simplify(omega_r.xreplace({pa: psi_rd, pb: 0}))
    if omega_r.has(ia):
        raise AnalysisError("the slip still depends on the current after eliminating the torque")
    return UnobservabilityLine(sp.simplify(-omega_r / T_m), psi_rd, T_m)
