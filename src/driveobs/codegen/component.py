"""One generated C component (header, source, operation count, memory) and the operation counter.

The operation count is taken from the very expressions the C printer prints
(:class:`~driveobs.codegen.cprint.CPrinter`), node by node, so it is the count of the emitted code: an
``Add`` of ``k`` terms is ``k - 1`` additions, a ``Mul`` of ``k`` factors ``k - 1`` multiplications (a
factor with a negative exponent is a division), an integer power ``x**n`` ``|n| - 1`` multiplications, and
so on. A rational literal such as ``(1.0/3.0)`` is folded by the compiler and counts nothing; a unary minus
counts nothing either (it flips a sign bit or folds into an addition).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import sympy as sp

from .cprint import MAX_UNROLLED_POWER

#: functions counted as ``trig`` (sin, cos and their relatives); the others of math.h count as ``calls``
_TRIG = (sp.sin, sp.cos, sp.tan, sp.atan, sp.atan2, sp.tanh)


@dataclass(frozen=True)
class OpCount:
    """Scalar floating-point operations of one piece of generated code.

    Attributes
    ----------
    additions
        Additions and subtractions.
    multiplications
        Multiplications.
    divisions
        Divisions.
    sqrt
        Square roots.
    trig
        Calls of ``sin``, ``cos``, ``tan``, ``atan``, ``atan2``, ``tanh``.
    calls
        Other ``math.h`` calls (``exp``, ``log``, ``fabs``, ``pow``, ``copysign``).
    comparisons
        Comparisons (the checks of the step, ``sign``).
    """

    additions: int = 0
    multiplications: int = 0
    divisions: int = 0
    sqrt: int = 0
    trig: int = 0
    calls: int = 0
    comparisons: int = 0

    def __add__(self, other: OpCount) -> OpCount:
        return OpCount(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)})

    @property
    def flops(self) -> int:
        """Additions, multiplications, divisions and square roots (each one flop)."""
        return self.additions + self.multiplications + self.divisions + self.sqrt

    def as_dict(self) -> dict[str, int]:
        """The counts by name (for JSON), with ``flops``."""
        out = {f.name: int(getattr(self, f.name)) for f in fields(self)}
        out["flops"] = self.flops
        return out


def _mul_count(expr: sp.Mul) -> OpCount:
    """The operations of a product itself (not of its factors), as sympy's C printer writes it:
    ``-a*b*c/(d*e)`` (the sign and rational literals folded)."""
    numer = 0
    denom = 0
    for factor in expr.args:
        if factor == -1:
            continue  # the sign
        if factor.is_Pow and factor.exp.is_Rational and factor.exp.is_negative:
            denom += 1
        else:
            numer += 1
    mults = max(numer, 1) - 1 + max(denom - 1, 0)
    return OpCount(multiplications=mults, divisions=1 if denom else 0)


def _pow_count(expr: sp.Pow, in_mul: bool) -> OpCount:
    """The operations of ``base**exp`` itself, as :meth:`CPrinter._print_Pow` writes it (a negative exponent
    inside a product is that product's division)."""
    exp = expr.exp
    negative = bool(exp.is_Rational and exp.is_negative)
    exp = -exp if negative else exp
    division = OpCount(divisions=1) if negative and not in_mul else OpCount()
    if exp.is_Integer and abs(int(exp)) <= MAX_UNROLLED_POWER:
        return division + OpCount(multiplications=max(abs(int(exp)) - 1, 0))
    if exp == sp.Rational(1, 2):
        return division + OpCount(sqrt=1)
    return division + OpCount(calls=1)


def _count(expr: sp.Basic, in_mul: bool) -> OpCount:
    if isinstance(expr, sp.Add):
        total = OpCount(additions=len(expr.args) - 1)
    elif isinstance(expr, sp.Mul):
        total = _mul_count(expr)
    elif isinstance(expr, sp.Pow):
        total = _pow_count(expr, in_mul)
        if expr.exp.is_Number:
            return total + _count(expr.base, False)
    elif isinstance(expr, _TRIG):
        total = OpCount(trig=1)
    elif isinstance(expr, sp.sign):
        total = OpCount(comparisons=1, calls=1)
    elif isinstance(expr, sp.Function):
        total = OpCount(calls=1)
    else:
        return OpCount()
    children = isinstance(expr, sp.Mul)
    for arg in expr.args:
        total += _count(arg, children)
    return total


def count_ops(expr: sp.Basic) -> OpCount:
    """The operations the C printer's text of ``expr`` performs (see the module doc)."""
    return _count(sp.sympify(expr), False)


@dataclass(frozen=True)
class CComponent:
    """One generated C component: a header, a source file and what they cost.

    Attributes
    ----------
    name
        The component (``"ekf"``, ``"monitor"``).
    prefix
        The prefix of every exported name.
    precision
        ``"double"`` or ``"float"``.
    header, source
        The text of ``<prefix>_<name>.h`` and ``<prefix>_<name>.c``.
    ops
        The worst-case operations of one step (every check passes, every line runs).
    state_bytes, config_bytes
        ``sizeof`` the state and the config struct on an LP64 host (``long`` 8 bytes; computed from the
        fields and their alignment, checked against ctypes in the tests).
    functions
        The exported function names.
    header_name, source_name
        File names of the header and the source.
    """

    name: str
    prefix: str
    precision: str
    header: str
    source: str
    ops: OpCount
    state_bytes: int
    config_bytes: int
    functions: tuple[str, ...]
    header_name: str
    source_name: str


__all__ = ["CComponent", "OpCount", "count_ops"]
