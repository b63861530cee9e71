"""Symbolic observability matrices: full (orders 0..n-1) or partial (chosen rows), and the Kalman matrix.

A row is one output differentiated ``k`` times: ``Row("i_sa", 1)`` is the row of ``L_f i_sa``. The paper's
partial matrices are row selections: the WRSM's "first five lines" are
``i_sa:0, i_sb:0, i_f:0, i_sa:1, i_sb:1``; the IM's ``O_y2`` is ``i_sa:0, i_sb:0, i_sa:1, i_sb:1, i_sa:2,
i_sb:2``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import sympy as sp

from ..errors import AnalysisError
from ..model import Model
from .lie import lie_derivatives


@dataclass(frozen=True)
class Row:
    """The row ``d/dx L_f^order h_output``."""

    output: str
    order: int

    @property
    def label(self) -> str:
        if self.order == 0:
            return self.output
        if self.order == 1:
            return f"L_f {self.output}"
        return f"L_f^{self.order} {self.output}"

    def __str__(self) -> str:
        return f"{self.output}:{self.order}"


def parse_rows(spec: str | Sequence[str], model: Model) -> tuple[Row, ...]:
    """Rows from ``"i_sa:0, i_sb:0, i_sa:1"`` (output:order; a bare output name means order 0)."""
    tokens = [t for t in re.split(r"[,\s]+", spec.strip())] if isinstance(spec, str) else list(spec)
    rows: list[Row] = []
    for tok in tokens:
        if not tok:
            continue
        name, _, order = tok.partition(":")
        if name not in model.output_names:
            raise AnalysisError(
                f"row {tok!r}: {name!r} is not an output of {model.name!r} (outputs: {', '.join(model.output_names)})"
            )
        try:
            k = int(order) if order else 0
        except ValueError:
            raise AnalysisError(f"row {tok!r}: the order {order!r} is not an integer") from None
        if k < 0:
            raise AnalysisError(f"row {tok!r}: the order must be >= 0")
        rows.append(Row(name, k))
    if not rows:
        raise AnalysisError("no rows selected")
    if len(set(rows)) != len(rows):
        raise AnalysisError("a row is selected twice")
    return tuple(rows)


def full_rows(model: Model, order: int | None = None) -> tuple[Row, ...]:
    """All rows of orders ``0..order`` (default ``n - 1``), order by order."""
    K = model.n - 1 if order is None else order
    return tuple(Row(o, k) for k in range(K + 1) for o in model.output_names)


@dataclass(frozen=True)
class ObservabilityMatrix:
    """Rows ``d/dx L_f^k h_j`` of a model, with the Lie derivatives they come from.

    Attributes
    ----------
    model
        The model.
    rows
        The selected rows.
    functions
        Column of the Lie derivatives ``L_f^k h_j`` of the rows.
    matrix
        Their Jacobian with respect to the state.
    constant_inputs
        Whether inputs were taken as constants.
    """

    model: Model
    rows: tuple[Row, ...]
    functions: sp.Matrix
    matrix: sp.Matrix
    constant_inputs: bool

    @property
    def is_square(self) -> bool:
        return self.matrix.rows == self.matrix.cols


def observability_matrix(
    model: Model,
    rows: Sequence[Row] | str | None = None,
    *,
    order: int | None = None,
    constant_inputs: bool = False,
) -> ObservabilityMatrix:
    """The observability matrix of ``model`` (paper, definition of the observability rank condition).

    Parameters
    ----------
    model
        The model.
    rows
        Row selection (see :func:`parse_rows`); default: all rows of orders ``0..order``.
    order
        Highest order of the full matrix (default ``n - 1``); ignored when ``rows`` is given.
    constant_inputs
        Treat inputs as constants (no input-derivative symbols).
    """
    sel = (
        full_rows(model, order) if rows is None else (parse_rows(rows, model) if isinstance(rows, str) else tuple(rows))
    )
    K = max(r.order for r in sel)
    lies = lie_derivatives(model, K, constant_inputs)
    idx = {name: j for j, name in enumerate(model.output_names)}
    funcs = sp.Matrix([lies[r.order][idx[r.output]] for r in sel])
    return ObservabilityMatrix(model, sel, funcs, funcs.jacobian(model.x), constant_inputs)


# ---------------------------------------------------------------------------------------------- LTI
@dataclass(frozen=True)
class LinearModel:
    """``dx/dt = A x + B u``, ``y = C x`` extracted from a model whose f and h are linear."""

    A: sp.Matrix
    B: sp.Matrix
    C: sp.Matrix


def linear_model(model: Model) -> LinearModel | None:
    """``(A, B, C)`` when f is linear in (x, u) and h linear in x with state-independent coefficients."""
    x, u = model.x, model.u
    A = model.f.jacobian(x)
    B = model.f.jacobian(u) if u.rows else sp.zeros(model.n, 0)
    C = model.h.jacobian(x)
    syms = set(x) | set(u)
    for M in (A, B, C):
        if any(e.free_symbols & syms for e in M):
            return None
    rest = (model.f - A * x - (B * u if u.rows else sp.zeros(model.n, 1))).applyfunc(sp.simplify)
    if any(e != 0 for e in rest) or any(e != 0 for e in (model.h - C * x).applyfunc(sp.simplify)):
        return None
    return LinearModel(A, B, C)


def kalman_matrix(A: sp.Matrix, C: sp.Matrix) -> sp.Matrix:
    """The Kalman observability matrix ``[C; CA; ...; CA^(n-1)]`` (paper, section 2.2)."""
    n = A.rows
    blocks = [C]
    for _ in range(n - 1):
        blocks.append(blocks[-1] * A)
    return sp.Matrix.vstack(*blocks)


def kalman_criterion(model: Model) -> tuple[sp.Matrix, int] | None:
    """Kalman matrix and its rank for a linear model (``None`` if the model is not linear)."""
    lin = linear_model(model)
    if lin is None:
        return None
    O = kalman_matrix(lin.A, lin.C)
    return O, O.rank()
