"""Machine observability conditions (paper, sections 3.4 and 4.4), symbolic and as numpy functions.

Everything is derived from what the model declares about itself (:mod:`driveobs.flux`), never from the
names of its parameters; a model that declares nothing gets an :class:`~driveobs.errors.AnalysisError`
saying what is missing (the determinant and the numeric measures remain available to it).

Synchronous machines: the *observability vector* ``Psi_O`` in the rotor frame, its angle ``theta_O`` and
speed ``omega_O = d theta_O/dt``; observability is guaranteed where ``omega != omega_O`` (exactly for the
brushless machines, up to the factor ``k`` of eq. ``approx_wrsm`` for wound rotors). ``Psi_O`` is the
position sensitivity of the stator flux at fixed stationary-frame currents, with the rotor circuits'
flux linkages held fixed (their natural state)::

    d psi_ab / d theta = R(theta) [J psi_dq - (d psi_dq / d i_dq)|_{psi_rotor fixed} J i_dq]
                       = R(theta) J [Psi_Od, -Psi_Oq]^T

with ``J = [[0, -1], [1, 0]]``; the Jacobian at fixed rotor flux is the Schur complement
``A - B C^-1 B'`` of the declared flux linkages' Jacobian (``A = d psi_dq/d i_dq``, ``B = d psi_dq/d i_r``,
``C = d psi_r/d i_r``, ``B' = d psi_r/d i_dq``). For the linear machines of the paper this gives its
definition, ``Psi_Od = L_Delta i_sd + M_f i_f + psi_r``, ``Psi_Oq = (L_Delta - M_f^2/L_f) i_sq``; for a
saturated machine it is the same construction on its own flux linkages.

The determinant of the currents and their first derivatives (rows ``y``, ``dy_s/dt`` of the stator) follows
from the flux linkages alone: with ``Phi(i, theta)`` the flux linkages of all circuits in the stator frame,
``L = dPhi/di``, ``Phi_t = dPhi/dtheta``, ``P(g) = g_s - L_sr L_rr^-1 g_r`` (the stator part seen with the
rotor flux fixed) and ``S = L_ss - L_sr L_rr^-1 L_rs``::

    Delta = det[P(Phi_t), omega P(dPhi_t/dtheta) + P((dPhi_t/di) di/dt)] / det S      (:attr:`determinant`)

affine in ``omega``: ``Delta = D omega + N``, zero exactly where ``omega = k omega_O`` with
``k = -N / (D omega_O)`` (eq. ``approx_wrsm``; ``k = 1`` for brushless machines, where
``Delta = (|Psi_O|^2 omega - (Psi_Od dPsi_Oq - Psi_Oq dPsi_Od)) / det S``). For the paper's WRSM
``k = |Psi_O|^2 / (Psi_O . Psi_O')`` with ``Psi_O'`` the vector at fixed rotor *currents*. These are checked
by the tests at random exact points against the engine's determinant (and by ``driveobs paper``), for the
library machines, a user's model and saturated flux linkages.

Induction machine: ``d/dt arctan(tau_r omega_e) + omega_s != 0`` (eq. ``cond_obsv_im``), with the flux angle
speed ``omega_s``, ``tau_r`` and the speed derivative taken from the model's own dynamics and the torque
from its declared roles, and the unobservability line ``omega_e = slope * T_m`` derived from them.

Caches: every result here depends on the model's structure only (parameters stay symbols), so
:func:`observability_vector`, :func:`induction_conditions` and :func:`unobservability_line` are cached on
:func:`~driveobs.structure.structure_key` (at most :data:`CACHE_SIZE` entries each). A model that differs
only in parameter values gets the cached derivation bound to itself (``with_model``): its symbolic parts,
and the functions of ``numeric()``, lambdified once with the parameters as arguments, are shared; the
numbers follow the model's own parameter values, given at evaluation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Generic, TypeVar, overload

import numpy as np
import sympy as sp

from ..errors import AnalysisError
from ..flux import ROTOR_FRAME_CURRENTS, InductionRoles, SynchronousFlux, derivative_name, rotor_frame_symbol
from ..model import Model, make_symbol, measuring_output
from ..structure import StructureCache, structure_key

Signals = Mapping[str, np.ndarray | float]

#: what a caller says when a model has no [flux] table (the vector indicators are then skipped)
NO_FLUX_REASON = (
    "the observability vector needs the model's rotor-frame flux linkages (a [flux] table of kind "
    "'synchronous', see driveobs.flux); without it the determinant and the numeric measure are used instead"
)
NO_ROLES_REASON = (
    "the induction-machine conditions need the model's roles (a [flux] table of kind 'induction': stator "
    "currents, rotor fluxes, speed and torque, see driveobs.flux); without it the determinant and the numeric "
    "measure are used instead"
)


R = TypeVar("R")

#: most derivations kept per kind (vectors, induction conditions, lines), least recently used dropped first
CACHE_SIZE = 32


class _SharedProperty(Generic[R]):
    """Like :func:`functools.cached_property`, but kept in the instance's ``_memo`` dictionary, which the
    copies made by ``with_model`` share: a value derived for one parameter variant serves all of them."""

    def __init__(self, fn: Callable[[Any], R]) -> None:
        self.fn = fn
        self.name = fn.__name__
        self.__doc__ = fn.__doc__

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> _SharedProperty[R]: ...

    @overload
    def __get__(self, obj: Any, owner: type | None = None) -> R: ...

    def __get__(self, obj: Any, owner: type | None = None) -> _SharedProperty[R] | R:
        if obj is None:
            return self
        memo: dict[str, Any] = obj._memo
        if self.name not in memo:
            memo[self.name] = self.fn(obj)
        return memo[self.name]  # type: ignore[no-any-return]


def _same_structure(old: Model, new: Model) -> None:
    if new is not old and structure_key(new) != structure_key(old):
        raise AnalysisError(
            f"model {new.name!r} does not have the structure of model {old.name!r} (names, expressions, "
            "roles): a derivation is rebound only to parameter variants"
        )


D = TypeVar("D", "ObservabilityVector", "InductionConditions")


def _rebound(obj: D, model: Model) -> D:
    """``obj`` for ``model`` (same structure), sharing its ``_memo``; ``dataclasses.replace`` of any other
    field starts a fresh memo (``init=False``), so a changed expression never reads another's parts."""
    if model is obj.model:
        return obj
    _same_structure(obj.model, model)
    new = dataclasses.replace(obj, model=model)
    object.__setattr__(new, "_memo", obj._memo)
    return new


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
J2 = sp.Matrix([[0, -1], [1, 0]])


def synchronous_flux(model: Model) -> SynchronousFlux:
    """The model's declared rotor-frame flux linkages, or an :class:`AnalysisError` saying they are needed."""
    if not isinstance(model.flux, SynchronousFlux):
        raise AnalysisError(f"model {model.name!r}: {NO_FLUX_REASON}")
    return model.flux


@dataclass(frozen=True)
class FluxJacobians:
    """The flux linkages of a synchronous machine and their Jacobians, in rotor-frame symbols.

    Attributes
    ----------
    psi_dq
        ``[psi_sd, psi_sq]``.
    i_dq, i_rotor
        ``[i_sd, i_sq]`` and the rotor-circuit currents.
    A, B, C, B_rotor
        ``d psi_dq/d i_dq``, ``d psi_dq/d i_rotor``, ``d psi_rotor/d i_rotor``, ``d psi_rotor/d i_dq``.
    """

    psi_dq: sp.Matrix
    i_dq: sp.Matrix
    i_rotor: sp.Matrix
    A: sp.Matrix
    B: sp.Matrix
    C: sp.Matrix
    B_rotor: sp.Matrix

    @cached_property
    def incremental_inductance(self) -> sp.Matrix:
        """``d psi_dq / d i_dq`` with the rotor flux linkages held fixed: ``A - B C^-1 B'``."""
        if not self.i_rotor.rows:
            return self.A
        if sp.simplify(self.C.det()) == 0:
            raise AnalysisError("the rotor circuits' inductance matrix d psi_rotor/d i_rotor is singular")
        return (self.A - self.B * self.C.inv() * self.B_rotor).applyfunc(sp.cancel)


def flux_jacobians(flux: SynchronousFlux, model: Model) -> FluxJacobians:
    i_dq = sp.Matrix([rotor_frame_symbol(n) for n in ROTOR_FRAME_CURRENTS])
    i_r = sp.Matrix([model.sym(n) for n in flux.rotor_currents])
    psi = sp.Matrix([flux.psi_sd, flux.psi_sq])
    psi_r = sp.Matrix([e for _, e in flux.rotor])
    if i_r.rows:
        return FluxJacobians(
            psi, i_dq, i_r, psi.jacobian(i_dq), psi.jacobian(i_r), psi_r.jacobian(i_r), psi_r.jacobian(i_dq)
        )
    empty = sp.zeros(2, 0)
    return FluxJacobians(psi, i_dq, i_r, psi.jacobian(i_dq), empty, sp.zeros(0, 0), empty.T)


def position_sensitivity(psi_dq: sp.Matrix, inductance: sp.Matrix, i_dq: sp.Matrix) -> tuple[sp.Expr, sp.Expr]:
    """``(Psi_Od, Psi_Oq)`` from ``R(theta)^T d psi_ab/d theta = J psi_dq - L J i_dq = J [Psi_Od, -Psi_Oq]``."""
    bracket = J2 * psi_dq - inductance * J2 * i_dq
    # J [a, -b] = [b, a]
    return sp.factor(bracket[1]), sp.factor(bracket[0])


@dataclass(frozen=True)
class ObservabilityVector:
    """The observability vector of a synchronous machine model, derived from its flux linkages.

    Attributes
    ----------
    model
        The machine model (stationary frame), which supplies the parameters and the flux declaration.
    psi_Od, psi_Oq
        Components in the rotor frame, functions of ``i_sd, i_sq``, the rotor currents and parameters,
        with the rotor flux linkages held fixed.
    psi_Od_c, psi_Oq_c
        The same construction with the rotor *currents* held fixed (equal to ``psi_Od``, ``psi_Oq`` without
        rotor circuits); they give the factor of eq. ``approx_wrsm``.
    inductance_det
        ``det(d psi_dq/d i_dq)`` at fixed rotor flux linkages (``L_d L_q`` for the IPMSM).
    """

    model: Model
    psi_Od: sp.Expr
    psi_Oq: sp.Expr
    psi_Od_c: sp.Expr
    psi_Oq_c: sp.Expr
    inductance_det: sp.Expr
    #: derived parts, shared with the copies of :meth:`with_model` (structural: no parameter values)
    _memo: dict[str, Any] = field(default_factory=dict, init=False, compare=False, repr=False)

    def with_model(self, model: Model) -> ObservabilityVector:
        """The same vector for a model of the same structure (another parameter variant); the derived parts
        and the lambdified functions are shared, the numbers follow ``model``'s parameter values."""
        return _rebound(self, model)

    @property
    def flux(self) -> SynchronousFlux:
        return synchronous_flux(self.model)

    @property
    def wound(self) -> bool:
        """True if the machine has rotor circuits (their currents are states)."""
        return bool(self.flux.rotor)

    @_SharedProperty
    def symbols(self) -> dict[str, sp.Symbol]:
        """Rotor-frame signals by name: ``i_sd, i_sq, di_sd, di_sq`` and each rotor current and derivative."""
        names = [*ROTOR_FRAME_CURRENTS, *(derivative_name(n) for n in ROTOR_FRAME_CURRENTS)]
        for n in self.flux.rotor_currents:
            names += [n, derivative_name(n)]
        return {n: rotor_frame_symbol(n) for n in names}

    @_SharedProperty
    def currents(self) -> list[sp.Symbol]:
        d = self.symbols
        return [d[n] for n in (*ROTOR_FRAME_CURRENTS, *self.flux.rotor_currents)]

    @_SharedProperty
    def current_derivatives(self) -> list[sp.Symbol]:
        d = self.symbols
        return [d[derivative_name(n)] for n in (*ROTOR_FRAME_CURRENTS, *self.flux.rotor_currents)]

    def time_derivative(self, e: sp.Expr) -> sp.Expr:
        """``de/dt`` for an expression of the rotor-frame currents (parameters constant)."""
        return sum((sp.diff(e, i) * di for i, di in zip(self.currents, self.current_derivatives)), sp.Integer(0))

    @_SharedProperty
    def theta_O(self) -> sp.Expr:
        """Angle of ``Psi_O`` in the rotor frame."""
        return sp.atan2(self.psi_Oq, self.psi_Od)

    @_SharedProperty
    def magnitude2(self) -> sp.Expr:
        """``|Psi_O|^2``."""
        return self.psi_Od**2 + self.psi_Oq**2

    @_SharedProperty
    def cross_rate(self) -> sp.Expr:
        """``Psi_Od dPsi_Oq/dt - Psi_Oq dPsi_Od/dt`` (``|Psi_O|^2 omega_O``)."""
        return self.psi_Od * self.time_derivative(self.psi_Oq) - self.psi_Oq * self.time_derivative(self.psi_Od)

    @_SharedProperty
    def omega_O(self) -> sp.Expr:
        """``d theta_O / dt = (Psi_Od dPsi_Oq - Psi_Oq dPsi_Od) / |Psi_O|^2``."""
        return self.cross_rate / self.magnitude2

    @_SharedProperty
    def D_N(self) -> tuple[sp.Expr, sp.Expr]:
        """``Delta = D omega + N`` from the flux linkages (:func:`flux_determinant`)."""
        # affine in omega by construction (omega enters the second column linearly, nothing else)
        omega = self.model.sym(self.flux.speed)
        det = self.determinant
        return sp.cancel(sp.diff(det, omega)), sp.cancel(det.xreplace({omega: 0}))

    @_SharedProperty
    def approximation_factor(self) -> sp.Expr:
        """``k = -N / (D omega_O)``: ``Delta = 0`` exactly where ``omega = k omega_O`` (eq. ``approx_wrsm``)."""
        D, N = self.D_N
        if N == 0:  # Delta = D omega: zero exactly where omega = 0 = omega_O (the SPMSM)
            return sp.Integer(1)
        if self.cross_rate == 0:
            raise AnalysisError(f"model {self.model.name!r}: omega_O = 0 identically; the factor k is undefined")
        return sp.cancel(-N * self.magnitude2 / (D * self.cross_rate))

    @_SharedProperty
    def determinant(self) -> sp.Expr:
        """The determinant of the currents and their first derivatives, derived from the flux linkages in the
        rotor-frame signals (:func:`flux_determinant`)."""
        return flux_determinant(self)

    @_SharedProperty
    def _functions(self) -> tuple[list[str], dict[str, Callable[..., np.ndarray]]]:
        """The argument names and the lambdified ``psi_Od, psi_Oq, omega_O`` (parameters as arguments)."""
        args = self.currents + self.current_derivatives
        params = [p.symbol for p in self.model.parameters]
        names = [str(a) for a in args] + [str(p) for p in params]
        m = self.model
        fns = {
            "psi_Od": _lambdify(args + params, m.expand(self.psi_Od)),
            "psi_Oq": _lambdify(args + params, m.expand(self.psi_Oq)),
            "omega_O": _lambdify(args + params, m.expand(self.omega_O)),
        }
        return names, fns

    def numeric(self) -> Callable[[Signals], dict[str, np.ndarray]]:
        """Vectorised evaluation: signals ``i_sd, i_sq[, i_f], di_sd, di_sq[, di_f], omega`` ->
        ``psi_Od, psi_Oq, theta_O, omega_O, omega_minus_omega_O``, at this model's parameter values (the
        lambdified functions are shared by every parameter variant)."""
        names, fns = self._functions
        values = self.model.parameter_values

        def evaluate(signals: Signals) -> dict[str, np.ndarray]:
            out = {k: _call(fn, names, signals, values) for k, fn in fns.items()}
            out["theta_O"] = np.arctan2(out["psi_Oq"], out["psi_Od"])
            if "omega" in signals:
                out["omega_minus_omega_O"] = np.asarray(signals["omega"], dtype=float) - out["omega_O"]
            return out

        return evaluate


def flux_determinant(vec: ObservabilityVector) -> sp.Expr:
    """``Delta`` of the rows (stator currents, rotor currents, stator-current derivatives) over the states
    (stator currents, rotor currents, speed, angle), from the flux linkages alone (see the module text).

    Derived at ``theta = 0`` (the result is rotation invariant): the stator currents are then ``i_sd, i_sq``
    and their stationary-frame derivatives ``di_sd - omega i_sq``, ``di_sq + omega i_sd``.
    """
    model, flux = vec.model, vec.flux
    d = vec.symbols
    th = sp.Symbol("__theta", real=True)
    a, b = sp.Symbol("__i_a", real=True), sp.Symbol("__i_b", real=True)
    R = sp.Matrix([[sp.cos(th), -sp.sin(th)], [sp.sin(th), sp.cos(th)]])
    i_dq = R.T * sp.Matrix([a, b])
    to_dq = {d["i_sd"]: i_dq[0], d["i_sq"]: i_dq[1]}
    rotor = [model.sym(n) for n in flux.rotor_currents]
    phi_s = R * sp.Matrix([flux.psi_sd, flux.psi_sq]).xreplace(to_dq)
    phi = sp.Matrix([*phi_s, *(e.xreplace(to_dq) for _, e in flux.rotor)])
    cur = [a, b, *rotor]
    omega = model.sym(flux.speed)
    di = sp.Matrix(
        [
            d["di_sd"] - omega * d["i_sq"],
            d["di_sq"] + omega * d["i_sd"],
            *(d[derivative_name(n)] for n in flux.rotor_currents),
        ]
    )
    phi_t = phi.diff(th)
    at0 = {th: 0, a: d["i_sd"], b: d["i_sq"]}
    L = phi.jacobian(cur).xreplace(at0)
    g1 = phi_t.xreplace(at0)
    g2 = (omega * phi_t.diff(th) + phi_t.jacobian(cur) * di).xreplace(at0)
    n_r = len(rotor)
    if n_r:
        L_rr = L[2:, 2:]
        if sp.cancel(L_rr.det()) == 0:
            raise AnalysisError(f"model {model.name!r}: the rotor inductance d psi_rotor/d i_rotor is singular")
        G = L[:2, 2:] * L_rr.inv()
        S = L[:2, :2] - G * L[2:, :2]
        p1, p2 = g1[:2, 0] - G * g1[2:, 0], g2[:2, 0] - G * g2[2:, 0]
    else:
        S, p1, p2 = L, g1, g2
    return sp.cancel(sp.Matrix.hstack(p1, p2).det() / S.det())


_VECTORS: StructureCache[ObservabilityVector] = StructureCache(CACHE_SIZE)


def observability_vector(model: Model) -> ObservabilityVector:
    """The observability vector of a synchronous machine, derived from its declared flux linkages.

    Cached on the model's structure: a parameter variant gets the cached vector bound to itself
    (:meth:`ObservabilityVector.with_model`).

    Raises
    ------
    AnalysisError
        If the model declares no ``[flux]`` table of kind ``synchronous`` (:data:`NO_FLUX_REASON`): the
        vector indicators are then not available and callers use the determinant and the numeric measure.
    """
    synchronous_flux(model)  # the reason, before any key is computed
    return _VECTORS.get(structure_key(model), lambda: _observability_vector(model)).with_model(model)


def _observability_vector(model: Model) -> ObservabilityVector:
    flux = synchronous_flux(model)
    jac = flux_jacobians(flux, model)
    # the rotor circuits' flux linkages held fixed (their natural state) ...
    L_rotor_flux = jac.incremental_inductance
    # ... in the rotor-frame current symbols of the signals (the states' own symbols are the same objects)
    psi_Od, psi_Oq = position_sensitivity(jac.psi_dq, L_rotor_flux, jac.i_dq)
    psi_Od_c, psi_Oq_c = position_sensitivity(jac.psi_dq, jac.A, jac.i_dq)
    det = sp.factor(L_rotor_flux.det())
    if det == 0:
        raise AnalysisError(f"model {model.name!r}: the stator inductance d psi_dq/d i_dq is singular")
    return ObservabilityVector(model, psi_Od, psi_Oq, psi_Od_c, psi_Oq_c, det)


def wrsm_approximation_factor(vec: ObservabilityVector) -> sp.Expr:
    """The factor of eq. ``approx_wrsm``: ``Delta = 0`` exactly where ``omega = factor * omega_O``.

    ``|Psi_O|^2 / (Psi_O . Psi_O')``, derived from the flux linkages (:attr:`ObservabilityVector.approximation_factor`);
    for the paper's WRSM ``(Psi_Od^2 + sigma_Delta^2 L_Delta^2 i_sq^2) / (Psi_Od^2 + sigma_Delta L_Delta^2 i_sq^2)``;
    1 for brushless machines.
    """
    return vec.approximation_factor


# ------------------------------------------------------------------------------------------ induction
def induction_roles(model: Model) -> InductionRoles:
    """The model's declared induction-machine roles, or an :class:`AnalysisError` saying they are needed."""
    if not isinstance(model.flux, InductionRoles):
        raise AnalysisError(f"model {model.name!r}: {NO_ROLES_REASON}")
    return model.flux


@dataclass(frozen=True)
class InductionConditions:
    """The induction machine's condition ``d/dt arctan(tau_r omega_e) + omega_s != 0`` and its parts.

    All are expressions of the state and input of the model (for the library model ``i_sa, i_sb, psi_ra,
    psi_rb, omega_e, T_r`` and ``v_sa, v_sb``), with the derivatives taken from the model's dynamics and the
    torque from its declared roles.
    """

    model: Model
    omega_s: sp.Expr
    darctan: sp.Expr
    omega_r: sp.Expr
    T_m: sp.Expr
    tau_r: sp.Expr
    #: derived parts, shared with the copies of :meth:`with_model` (structural: no parameter values)
    _memo: dict[str, Any] = field(default_factory=dict, init=False, compare=False, repr=False)

    def with_model(self, model: Model) -> InductionConditions:
        """The same conditions for a model of the same structure (another parameter variant); the derived
        parts and the lambdified functions are shared, the numbers follow ``model``'s parameter values."""
        return _rebound(self, model)

    @property
    def roles(self) -> InductionRoles:
        return induction_roles(self.model)

    @property
    def condition(self) -> sp.Expr:
        """``d/dt arctan(tau_r omega_e) + omega_s`` (eq. ``cond_obsv_im``)."""
        return self.darctan + self.omega_s

    @_SharedProperty
    def delta_y2(self) -> sp.Expr:
        """Determinant of the stator currents and their first two derivatives (eq. ``delta_im``, here with
        respect to the model's own states in their order), derived by the engine; the rows are the outputs
        that measure the declared stator currents, whatever they are called."""
        from .determinant import determinant
        from .matrix import observability_matrix

        a, b = (measuring_output(self.model, s) for s in self.roles.stator)
        if a is None or b is None:
            raise AnalysisError(
                f"model {self.model.name!r}: Delta_y2 needs outputs that measure the stator currents "
                f"{', '.join(self.roles.stator)} (h_j = the state)"
            )
        rows = f"{a}:0 {b}:0 {a}:1 {b}:1 {a}:2 {b}:2"
        return sp.factor(determinant(observability_matrix(self.model, rows)))

    @_SharedProperty
    def _arguments(self) -> tuple[list[sp.Symbol], list[str]]:
        """States, inputs and parameters: the arguments of the lambdified functions, and their names."""
        m = self.model
        args = [*m.x, *m.u, *(p.symbol for p in m.parameters)]
        return args, [str(a) for a in args]

    @_SharedProperty
    def _functions(self) -> dict[str, Callable[..., np.ndarray]]:
        """``omega_s, darctan, condition, omega_r, T_m`` lambdified (parameters as arguments)."""
        args, _ = self._arguments
        exprs = {
            "omega_s": self.omega_s,
            "darctan": self.darctan,
            "condition": self.condition,
            "omega_r": self.omega_r,
            "T_m": self.T_m,
        }
        return {k: _lambdify(args, self.model.expand(e)) for k, e in exprs.items()}

    @_SharedProperty
    def _delta_function(self) -> Callable[..., np.ndarray]:
        """``delta_y2`` lambdified (parameters as arguments)."""
        args, _ = self._arguments
        return _lambdify(args, self.model.expand(self.delta_y2))

    def numeric(self, determinant: bool = True) -> Callable[[Signals], dict[str, np.ndarray]]:
        """Vectorised evaluation from state/input signals -> ``omega_s, darctan, condition, omega_r, T_m``
        and (with ``determinant``) ``delta_y2``, at this model's parameter values (the lambdified functions
        are shared by every parameter variant)."""
        _, names = self._arguments
        fns = dict(self._functions)
        if determinant:
            fns["delta_y2"] = self._delta_function
        values = self.model.parameter_values

        def evaluate(signals: Signals) -> dict[str, np.ndarray]:
            return {k: _call(fn, names, signals, values) for k, fn in fns.items()}

        return evaluate


def rotor_time_constant(model: Model, roles: InductionRoles) -> sp.Expr:
    """``tau_r`` read from the rotor-flux dynamics: ``-d(dpsi_ra/dt)/dpsi_ra = 1/tau_r`` (eq. ``ss_IM:2``).

    Raises :class:`AnalysisError` if that coefficient depends on the state or input, or differs between
    the two axes (the model is then not of the form of eq. ``ss_im``).
    """
    f = dict(zip(model.state_names, model.f))
    pa, pb = model.syms(" ".join(roles.rotor_flux))
    inv_a = sp.cancel(-sp.diff(f[roles.rotor_flux[0]], pa))
    inv_b = sp.cancel(-sp.diff(f[roles.rotor_flux[1]], pb))
    moving = set(model.x) | set(model.u)
    if inv_a.free_symbols & moving or sp.cancel(model.expand(inv_a - inv_b)) != 0:
        raise AnalysisError(
            f"model {model.name!r}: the rotor-flux dynamics are not of the form of eq. ss_im "
            f"(d(dpsi/dt)/dpsi = {sp.sstr(-inv_a)} is not a constant -1/tau_r on both axes)"
        )
    if sp.cancel(model.expand(inv_a)) == 0:
        raise AnalysisError(f"model {model.name!r}: the rotor flux has no damping (1/tau_r = 0)")
    return sp.cancel(1 / inv_a)


_INDUCTION: StructureCache[InductionConditions] = StructureCache(CACHE_SIZE)


def induction_conditions(model: Model) -> InductionConditions:
    """Build the IM conditions from the model's declared roles (library ``im``, ``im_paper``...).

    Cached on the model's structure: a parameter variant gets the cached conditions bound to itself
    (:meth:`InductionConditions.with_model`).

    Raises
    ------
    AnalysisError
        If the model declares no ``[flux]`` table of kind ``induction`` (:data:`NO_ROLES_REASON`), or its
        rotor-flux dynamics are not those of eq. ``ss_im``.
    """
    induction_roles(model)  # the reason, before any key is computed
    return _INDUCTION.get(structure_key(model), lambda: _induction_conditions(model)).with_model(model)


def _induction_conditions(model: Model) -> InductionConditions:
    roles = induction_roles(model)
    f = dict(zip(model.state_names, model.f))
    pa, pb = model.syms(" ".join(roles.rotor_flux))
    w = model.sym(roles.speed)
    tau_r = rotor_time_constant(model, roles)
    omega_s = (pa * f[roles.rotor_flux[1]] - pb * f[roles.rotor_flux[0]]) / (pa**2 + pb**2)
    darctan = sp.diff(sp.atan(tau_r * w), w) * f[roles.speed]
    omega_s = sp.simplify(omega_s)
    return InductionConditions(model, omega_s, darctan, sp.simplify(omega_s - w), roles.torque, tau_r)


@dataclass(frozen=True)
class UnobservabilityLine:
    """``omega_e = slope * T_m`` (paper, section 4.4), ``T_m`` the model's own torque.

    With the paper's torque ``T_m = p k_r (psi x i)`` the slope is ``-R_r / (p psi_rd^2)``; with the
    physical torque ``T_m = 3/2 p k_r (psi x i)`` of the library's default models it is
    ``-2/3 R_r / (p psi_rd^2)``: the same line in the (omega_e, slip) plane, read on a torque axis 3/2 larger.
    """

    slope: sp.Expr  # in parameters and psi_rd
    psi_rd: sp.Symbol
    T_m: sp.Symbol

    @cached_property
    def _function(self) -> tuple[Callable[..., np.ndarray], list[str]]:
        """``slope * T_m`` lambdified in ``T_m, psi_rd`` and the parameters it needs, and their names."""
        others = sorted(self.slope.free_symbols - {self.psi_rd}, key=str)
        return _lambdify([self.T_m, self.psi_rd, *others], self.slope * self.T_m), [str(s) for s in others]

    def omega_e(self, T_m: np.ndarray | float, psi_rd: np.ndarray | float, values: Mapping[str, float]) -> np.ndarray:
        """The line's speed at torque ``T_m`` and flux ``psi_rd``, with the parameter ``values`` by name."""
        fn, names = self._function
        missing = [n for n in names if n not in values]
        if missing:
            raise AnalysisError(f"the unobservability line needs the parameter {missing[0]!r} (not given)")
        others = [values[n] for n in names]
        return np.asarray(fn(np.asarray(T_m, dtype=float), np.asarray(psi_rd, dtype=float), *others), dtype=float)


_LINES: StructureCache[UnobservabilityLine] = StructureCache(CACHE_SIZE)


def unobservability_line(cond: InductionConditions) -> UnobservabilityLine:
    """Derive the line ``omega_s = 0`` in the (omega_e, T_m) plane (cached on the model's structure: the
    slope is in parameters, given as numbers to :meth:`UnobservabilityLine.omega_e`).

    ``omega_r = omega_s - omega_e`` is written in terms of the torque by eliminating the beta stator current
    with the model's torque expression (e.g. ``T_m = 3/2 p k_r (psi_ra i_sb - psi_rb i_sa)``); in rotor-flux
    orientation ``|Psi_r| = psi_rd``, and the slip is ``omega_r = (R_r/(c p)) T_m/psi_rd^2`` (``c`` = 3/2 for
    the physical torque, 1 in the paper's convention); ``omega_s = 0`` is then ``omega_e = -omega_r``.
    """
    return _LINES.get(structure_key(cond.model), lambda: _unobservability_line(cond))


def _fresh(model: Model, name: str, constraint: str) -> sp.Symbol:
    """A symbol called ``name`` (``name_``, ``name__``... when the model has a symbol of that name already)."""
    while name in model.symbol_map:
        name += "_"
    return make_symbol(name, constraint)


def _unobservability_line(cond: InductionConditions) -> UnobservabilityLine:
    m = cond.model
    roles = cond.roles
    T_m, psi_rd = _fresh(m, "T_m", "real"), _fresh(m, "psi_rd", "positive")
    _, ib = m.syms(" ".join(roles.stator))
    pa, pb = m.syms(" ".join(roles.rotor_flux))
    ib_sol = sp.solve(sp.Eq(cond.T_m, T_m), ib)
    if len(ib_sol) != 1:
        raise AnalysisError(f"model {m.name!r}: cannot solve the torque for {roles.stator[1]}")
    omega_r = sp.simplify(m.expand(cond.omega_r.xreplace({ib: ib_sol[0]})))
    # rotor-flux orientation: psi_ra = psi_rd, psi_rb = 0
    omega_r = sp.simplify(omega_r.xreplace({pa: psi_rd, pb: 0}))
    if omega_r.free_symbols & (set(m.x) | set(m.u)):
        raise AnalysisError(f"model {m.name!r}: the slip still depends on the state after eliminating the torque")
    return UnobservabilityLine(sp.simplify(-omega_r / T_m), psi_rd, T_m)
