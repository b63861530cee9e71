"""Compare a derived expression (or matrix) with a printed one: symbolically and at random points."""

from __future__ import annotations

import random
from dataclasses import dataclass

import sympy as sp

from ...model import Model
from ...observability.determinant import angle_circles, to_poly_trig

__all__ = ["Comparison", "compare", "is_zero_numeric", "is_zero_symbolic"]


def _prepared(expr: sp.Expr, model: Model | None) -> tuple[sp.Expr, list]:
    e = model.expand(expr) if model is not None else expr
    circles = angle_circles(model) if model is not None else []
    circles = [c for c in circles if e.has(c.angle)]
    if circles:
        e = to_poly_trig(e, circles)
    return e, circles


def is_zero_symbolic(expr: sp.Expr, model: Model | None = None) -> bool:
    """``expr == 0`` identically: derived quantities expanded, ``cos``/``sin`` of angle states as
    polynomial symbols, the numerator over the rational-function field reduced modulo ``c^2 + s^2 - 1``."""
    e, circles = _prepared(expr, model)
    if e == 0:
        return True
    syms = sorted(e.free_symbols, key=str)
    if not syms:
        return bool(sp.nsimplify(e) == 0)
    dom = sp.QQ.frac_field(*syms)
    frac = dom.from_sympy(e)
    num = frac.numer
    if circles:
        ring = num.ring
        num = num.rem([ring(c.c**2 + c.s**2 - 1) for c in circles])
    return bool(num == 0)


def is_zero_numeric(expr: sp.Expr, model: Model | None = None, points: int = 3, seed: int = 1) -> bool:
    """``expr == 0`` at random points, evaluated exactly: every symbol a random rational, the angles at
    random rational points of the unit circle (``cos = (1-t^2)/(1+t^2)``, ``sin = 2t/(1+t^2)``)."""
    e, circles = _prepared(expr, model)
    if e == 0:
        return True
    rnd = random.Random(seed)
    gens = {g for c in circles for g in (c.c, c.s)}
    syms = sorted(e.free_symbols - gens, key=str)
    done = tries = 0
    while done < points:
        tries += 1
        if tries > 10 * points:
            raise ValueError("no random point avoids the denominators")
        vals: dict[sp.Symbol, sp.Expr] = {s: sp.Rational(rnd.randint(1, 2000), rnd.randint(1, 2000)) for s in syms}
        for c in circles:
            t = sp.Rational(rnd.randint(1, 2000), rnd.randint(1, 2000))
            vals[c.c], vals[c.s] = (1 - t**2) / (1 + t**2), 2 * t / (1 + t**2)
        v = e.xreplace(vals)
        if v.has(sp.zoo, sp.nan, sp.oo):
            continue
        done += 1
        if v != 0:
            return False
    return True


@dataclass(frozen=True)
class Comparison:
    symbolic: bool
    numeric: bool
    mismatches: tuple[tuple[int, int], ...]  # matrix entries (row, column), 1-based

    @property
    def matched(self) -> bool:
        return self.symbolic and self.numeric


def compare(derived: sp.Expr | sp.Matrix, paper: sp.Expr | sp.Matrix, model: Model | None = None) -> Comparison:
    """Compare entry by entry (matrices) or as a whole (expressions)."""
    if isinstance(derived, sp.MatrixBase) or isinstance(paper, sp.MatrixBase):
        A, B = sp.Matrix(derived), sp.Matrix(paper)
        if A.shape != B.shape:
            return Comparison(False, False, ())
        bad = []
        sym_ok = num_ok = True
        for i in range(A.rows):
            for j in range(A.cols):
                d = A[i, j] - B[i, j]
                s = is_zero_symbolic(d, model)
                n = is_zero_numeric(d, model)
                if not (s and n):
                    bad.append((i + 1, j + 1))
                sym_ok &= s
                num_ok &= n
        return Comparison(sym_ok, num_ok, tuple(bad))
    d = derived - paper
    return Comparison(is_zero_symbolic(d, model), is_zero_numeric(d, model), ())
