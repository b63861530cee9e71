"""LaTeX of a symbolic form for reports (``driveobs analyze --format latex``, ``driveobs paper``).

The symbols of the library's machines are written as in the paper (``i_sa`` -> ``i_{s\\alpha}``); any other
symbol is left to :func:`sympy.latex`. Small expressions are factored for reading; large ones are printed as
they are (factoring them could take longer than the analysis that produced them).
"""

from __future__ import annotations

from typing import TypeAlias

import sympy as sp

__all__ = ["Form", "latex"]

Form: TypeAlias = sp.Expr | sp.Matrix

#: the paper's typesetting of the library's symbol names (display only: no result depends on it)
_LATEX_NAMES = {
    "i_sa": r"i_{s\alpha}",
    "i_sb": r"i_{s\beta}",
    "v_sa": r"v_{s\alpha}",
    "v_sb": r"v_{s\beta}",
    "psi_ra": r"\psi_{r\alpha}",
    "psi_rb": r"\psi_{r\beta}",
    "it_sa": r"\tilde{i}_{s\alpha}",
    "it_sb": r"\tilde{i}_{s\beta}",
    "psit_ra": r"\tilde{\psi}_{r\alpha}",
    "psit_rb": r"\tilde{\psi}_{r\beta}",
    "di_sd": r"\dot{i}_{sd}",
    "di_sq": r"\dot{i}_{sq}",
    "di_f": r"\dot{i}_f",
    "di_sa": r"\dot{i}_{s\alpha}",
    "di_sb": r"\dot{i}_{s\beta}",
    "dv_sa": r"\dot{v}_{s\alpha}",
    "dv_sb": r"\dot{v}_{s\beta}",
    "omega_e": r"\omega_e",
    "tau_r": r"\tau_r",
    "L_sigma": r"L_\sigma",
    "R_sigma": r"R_\sigma",
    "psi_r": r"\psi_r",
    "psi_rd": r"\psi_{rd}",
    "T_m": "T_m",
    "T_r": "T_r",
    "T_l": "T_l",
}


def _display(e: Form) -> Form:
    """A readable form for the report: small expressions simplified (the comparison used the raw ones)."""
    if isinstance(e, sp.MatrixBase):
        return e.applyfunc(_display)
    if len(sp.sstr(e)) > 300:
        return e
    return sp.factor(e)


def latex(e: Form) -> str:
    """The LaTeX of ``e`` (a readable form: see :func:`_display`), the paper's symbols typeset as printed."""
    e = _display(e)
    names = {s: _LATEX_NAMES[s.name] for s in e.free_symbols if isinstance(s, sp.Symbol) and s.name in _LATEX_NAMES}
    return sp.latex(e, symbol_names=names)
