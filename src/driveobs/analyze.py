"""``driveobs analyze``: the observability report of one model (library or TOML file)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import sympy as sp

from .errors import AnalysisError
from .model import Model
from .observability.conditions import induction_conditions, observability_vector
from .observability.determinant import determinant, rotor_frame_determinant, singular_set
from .observability.matrix import Row, full_rows, observability_matrix, parse_rows
from .observability.rank import GenericRank, PointRank, generic_rank, rank_at


@dataclass(frozen=True)
class Analysis:
    """Everything ``driveobs analyze`` reports."""

    model: Model
    rows: tuple[Row, ...]
    order: int
    generic: GenericRank
    lie: tuple[sp.Expr, ...] | None
    matrix: sp.Matrix | None
    determinant: sp.Expr | None
    determinant_dq: sp.Expr | None
    conditions: tuple[str, ...]
    nonvanishing: tuple[str, ...]
    machine_conditions: tuple[str, ...]
    point: PointRank | None
    partial: bool

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {
            "model": self.model.name,
            "states": list(self.model.state_names),
            "inputs": list(self.model.input_names),
            "outputs": list(self.model.output_names),
            "n": self.model.n,
            "order": self.order,
            "rows": [r.label for r in self.rows],
            "rank": self.generic.rank,
            "observable": self.generic.observable,
            "order_needed": self.generic.order,
            "rank_profile": list(self.generic.profile),
            "rank_method": self.generic.method,
            "error_probability": self.generic.error_probability,
            "constant_inputs": self.generic.constant_inputs,
            "determinant": sp.sstr(self.determinant) if self.determinant is not None else None,
            "determinant_rotor_frame": sp.sstr(self.determinant_dq) if self.determinant_dq is not None else None,
            "conditions": list(self.conditions) + list(self.machine_conditions),
            "nonvanishing_factors": list(self.nonvanishing),
        }
        if self.lie is not None:
            out["lie_derivatives"] = [sp.sstr(e) for e in self.lie]
        if self.point is not None:
            p = self.point
            out.update(
                rank_at=p.rank,
                order_at=p.order,
                observable_at=p.observable,
                sigma_min=p.sigma_min,
                sigma_max=p.sigma_max,
                condition_number=p.condition_number if math.isfinite(p.condition_number) else None,
                tolerance=p.tolerance,
                column_scale=list(p.column_scale),
                row_scaling=p.row_scaling,
                rank_profile_at=list(p.profile),
                singular_values=list(p.singular_values),
            )
        return out

    def to_text(self) -> str:
        m = self.model
        g = self.generic
        lines = [
            f"model {m.name}: {m.description}" if m.description else f"model {m.name}",
            f"  states  x = [{', '.join(m.state_names)}]",
            f"  inputs  u = [{', '.join(m.input_names)}]",
            f"  outputs y = [{', '.join(m.output_names)}]",
            f"rows ({'partial' if self.partial else f'full, orders 0..{self.order}'}): "
            + ", ".join(r.label for r in self.rows),
            f"generic rank {g.rank} of {m.n} ({'observable' if g.observable else 'NOT observable'}), "
            f"reached at order {g.order}; rank by order {list(g.profile)}",
            f"  method {g.method}, {'constant' if g.constant_inputs else 'time-varying'} inputs, "
            f"error probability <= {g.error_probability:.1e}",
        ]
        if self.determinant is not None:
            lines.append(f"determinant: {sp.sstr(self.determinant)}")
        if self.determinant_dq is not None:
            lines.append(f"determinant (rotor frame): {sp.sstr(self.determinant_dq)}")
        if self.conditions:
            lines.append("observability not guaranteed where: " + "; ".join(self.conditions))
        if self.nonvanishing:
            lines.append("factors that cannot vanish: " + "; ".join(self.nonvanishing))
        for c in self.machine_conditions:
            lines.append(f"machine condition: {c}")
        if self.point is not None:
            p = self.point
            lines.append(
                f"at the point: rank {p.rank} of {p.n} ({'observable' if p.observable else 'NOT observable'}), "
                f"reached at order {p.order}; sigma_min {p.sigma_min:.3e}, condition number "
                f"{p.condition_number:.3e} (tolerance {p.tolerance:g}, columns scaled by nominal values, rows "
                f"to unit norm)"
            )
        return "\n".join(lines)

    def to_latex(self) -> str:
        from .paper.analysis import latex

        parts = [f"% driveobs analyze {self.model.name}"]
        if self.lie is not None:
            for r, e in zip(self.rows, self.lie):
                parts.append(f"% {r.label}\n\\[ {latex(e)} \\]")
        if self.matrix is not None:
            parts.append(f"\\[ \\mathcal{{O}} = {latex(self.matrix)} \\]")
        if self.determinant is not None:
            parts.append(f"\\[ \\Delta = {latex(self.determinant)} \\]")
        if self.determinant_dq is not None:
            parts.append(f"\\[ \\Delta_{{dq}} = {latex(self.determinant_dq)} \\]")
        return "\n".join(parts)


def analyze(
    model: Model,
    *,
    order: int | None = None,
    rows: str | Sequence[str] | None = None,
    constant_inputs: bool = False,
    at: Mapping[str, float] | None = None,
    symbolic: bool | None = None,
    parameters: str = "generic",
    arithmetic: str = "modp",
    tol: float = 1e-9,
) -> Analysis:
    """Observability analysis of ``model``.

    Parameters
    ----------
    model
        The model.
    order
        Highest Lie-derivative order of the full matrix (default ``n - 1``).
    rows
        A partial matrix (``"i_sa:0 i_sb:0 i_sa:1"``) instead of the full one.
    constant_inputs
        Inputs constant (no input derivatives).
    at
        A point (every state and input by name; input derivatives default to 0): adds the rank, the
        smallest singular value and the condition number there.
    symbolic
        Compute the symbolic matrix (default: when the selection is square or of order <= 2).
    parameters, arithmetic
        Of the generic rank (see :func:`~driveobs.observability.rank.generic_rank`).
    tol
        Relative singular-value tolerance of the rank at the point.
    """
    if order is not None and order < 0:
        raise AnalysisError("--order must be >= 0")
    partial = rows is not None
    sel = parse_rows(rows, model) if rows is not None else full_rows(model, order)
    K = max(r.order for r in sel)
    g = generic_rank(
        model,
        constant_inputs=constant_inputs,
        rows=sel if partial else None,
        max_order=None if partial else K,
        parameters=parameters,
        arithmetic=arithmetic,
    )
    square = len(sel) == model.n
    want_symbolic = symbolic if symbolic is not None else (square or K <= 2)
    lie = matrix = det = det_dq = None
    conds: tuple[str, ...] = ()
    nonvan: tuple[str, ...] = ()
    if want_symbolic:
        obs = observability_matrix(model, sel, constant_inputs=constant_inputs)
        lie = tuple(obs.functions)
        matrix = obs.matrix
        if square:
            det = sp.factor(determinant(obs))
            if {"i_sa", "i_sb", "theta", "omega"} <= set(model.state_names) and model.u.rows == model.h.rows:
                try:
                    det_dq = rotor_frame_determinant(obs)
                except AnalysisError:
                    det_dq = None
            # the singular set reads best in the rotor frame when there is one
            ss = singular_set(det_dq if det_dq is not None else det, model)
            conds = ss.conditions + ss.parameter_conditions
            if det == 0:
                conds = ("everywhere (the determinant is identically zero)",)
            nonvan = tuple(sp.sstr(f) for f, _ in ss.nonvanishing)
    machine: list[str] = []
    if {"i_sa", "i_sb", "theta", "omega"} <= set(model.state_names):
        try:
            v = observability_vector(model)
            machine.append(
                f"omega != omega_O = d/dt atan2(Psi_Oq, Psi_Od), Psi_Od = {sp.sstr(v.psi_Od)}, "
                f"Psi_Oq = {sp.sstr(v.psi_Oq)}"
            )
        except AnalysisError:
            pass
    if {"psi_ra", "psi_rb", "omega_e"} <= set(model.state_names):
        try:
            induction_conditions(model)
            machine.append(
                "d/dt arctan(tau_r omega_e) + omega_s != 0 (unobservability line omega_e = -(R_r/p) T_m/psi_rd^2)"
            )
        except AnalysisError:
            pass
    point = None
    if at is not None:
        point = rank_at(model, at, order=order, rows=sel if partial else None, tol=tol)
    return Analysis(model, sel, K, g, lie, matrix, det, det_dq, conds, nonvan, tuple(machine), point, partial)
