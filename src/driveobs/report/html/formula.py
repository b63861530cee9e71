"""LaTeX of a formula a run wrote as text (e.g. the map's ``omega_e = -2*R_r/(3*p*psi_rd**2)*T_m``).

The text goes through the model-file parser of :mod:`driveobs.expressions` (a whitelist of the Python AST,
never ``eval``) with every name a symbol; a text it refuses is shown as it was written.
"""

from __future__ import annotations

import ast

import sympy as sp

from ...errors import DriveObsError
from ..latex import latex


def _names(text: str) -> set[str]:
    try:
        tree = ast.parse(text, mode="eval")
    except (SyntaxError, RecursionError, MemoryError, ValueError):
        return set()
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}


def equation_latex(text: str) -> str | None:
    """LaTeX of ``lhs = rhs`` or of an expression; ``None`` if the parser refuses it."""
    parts = text.split("=")
    if len(parts) > 2:
        return None
    out = []
    for part in parts:
        from ...expressions import parse_expression

        names = _names(part.strip())
        if not names and not part.strip():
            return None
        try:
            expr = parse_expression(part, {n: sp.Symbol(n) for n in names}, where="formula")
        except DriveObsError:
            return None
        out.append(latex(expr))
    return " = ".join(out)
