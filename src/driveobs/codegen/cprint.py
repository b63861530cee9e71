"""C99 text of sympy expressions, for the generated controller code (issue 11).

:class:`CPrinter` prints the scalar expressions of a model (and of the generators' plans built from it) as
C99 in ``double`` or ``float``:

- every literal carries the precision's type (``2.0`` / ``2.0f``, rationals as ``(1.0/3.0)``), so a ``float``
  build never promotes to ``double`` behind the programmer's back;
- the functions of :data:`driveobs.expressions.FUNCTIONS` become their ``math.h`` counterparts (``sinf``,
  ``cosf``, ``sqrtf`` ... in ``float``), ``sign`` (the derivative of ``abs``) becomes ``copysign``; anything
  else (a sympy object no model file can produce) is refused with a :class:`~driveobs.errors.GeneratedCodeError`;
- small integer powers become multiplications (``x*x*x``), ``x**(1/2)`` a ``sqrt``, negative powers a
  division; other powers ``pow``/``powf``;
- every identifier is either a model symbol's name, checked by :func:`driveobs.names.check_identifier` and
  renamed (``m_<name>``) if it could clash with C (keywords, ``math.h``, the generator's own names), or a
  generator temporary (a plain sympy symbol ``_<name>``, printed ``g_<name>``): a model symbol can never
  become a generated name nor break out of an identifier.

Exported names carry a caller's prefix checked by :func:`check_prefix`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import precedence

from ..errors import DriveObsError, GeneratedCodeError
from ..names import check_identifier

Precision = Literal["double", "float"]
PRECISIONS: tuple[Precision, ...] = ("double", "float")

#: powers ``x**n`` with ``|n|`` up to this are printed as products
MAX_UNROLLED_POWER = 8
#: the longest accepted prefix (C99 guarantees 31 significant characters of an external name)
MAX_PREFIX_LENGTH = 16

#: C keywords (C89 ... C23) and C++ keywords a header may meet when included from C++
C_KEYWORDS: frozenset[str] = frozenset(
    [
        "auto",
        "break",
        "case",
        "char",
        "const",
        "continue",
        "default",
        "do",
        "double",
        "else",
        "enum",
        "extern",
        "float",
        "for",
        "goto",
        "if",
        "inline",
        "int",
        "long",
        "register",
        "restrict",
        "return",
        "short",
        "signed",
        "sizeof",
        "static",
        "struct",
        "switch",
        "typedef",
        "union",
        "unsigned",
        "void",
        "volatile",
        "while",
        "_Bool",
        "_Complex",
        "_Imaginary",
        "_Alignas",
        "_Alignof",
        "_Atomic",
        "_Generic",
        "_Noreturn",
        "_Static_assert",
        "_Thread_local",
        "alignas",
        "alignof",
        "bool",
        "constexpr",
        "false",
        "nullptr",
        "static_assert",
        "thread_local",
        "true",
        "typeof",
        "typeof_unqual",
        "asm",
        "catch",
        "class",
        "delete",
        "explicit",
        "friend",
        "mutable",
        "namespace",
        "new",
        "operator",
        "private",
        "protected",
        "public",
        "template",
        "this",
        "throw",
        "try",
        "typename",
        "using",
        "virtual",
        "wchar_t",
    ]
)
#: names ``math.h`` (C99 and POSIX/glibc extensions) declares or defines, and the standard headers' macros
MATH_H_NAMES: frozenset[str] = frozenset(
    {
        stem + suffix
        for stem in [
            "acos",
            "acosh",
            "asin",
            "asinh",
            "atan",
            "atan2",
            "atanh",
            "cbrt",
            "ceil",
            "copysign",
            "cos",
            "cosh",
            "erf",
            "erfc",
            "exp",
            "exp2",
            "expm1",
            "fabs",
            "fdim",
            "floor",
            "fma",
            "fmax",
            "fmin",
            "fmod",
            "frexp",
            "hypot",
            "ilogb",
            "ldexp",
            "lgamma",
            "llrint",
            "llround",
            "log",
            "log10",
            "log1p",
            "log2",
            "logb",
            "lrint",
            "lround",
            "modf",
            "nan",
            "nearbyint",
            "nextafter",
            "nexttoward",
            "pow",
            "remainder",
            "remquo",
            "rint",
            "round",
            "scalbln",
            "scalbn",
            "sin",
            "sinh",
            "sqrt",
            "tan",
            "tanh",
            "tgamma",
            "trunc",
            "j0",
            "j1",
            "jn",
            "y0",
            "y1",
            "yn",
            "gamma",
            "drem",
            "finite",
            "significand",
            "exp10",
            "pow10",
            "sincos",
            "scalb",
        ]
        for suffix in ("", "f", "l")
    }
    | set(
        [
            "isfinite",
            "isinf",
            "isnan",
            "isnormal",
            "signbit",
            "fpclassify",
            "isgreater",
            "isgreaterequal",
            "isless",
            "islessequal",
            "islessgreater",
            "isunordered",
            "HUGE_VAL",
            "HUGE_VALF",
            "HUGE_VALL",
            "INFINITY",
            "NAN",
            "FP_INFINITE",
            "FP_NAN",
            "FP_NORMAL",
            "FP_SUBNORMAL",
            "FP_ZERO",
            "FP_FAST_FMA",
            "FP_FAST_FMAF",
            "FP_FAST_FMAL",
            "FP_ILOGB0",
            "FP_ILOGBNAN",
            "MATH_ERRNO",
            "MATH_ERREXCEPT",
            "math_errhandling",
            "float_t",
            "double_t",
            "signgam",
            "errno",
            "assert",
            "NULL",
            "EOF",
            "main",
        ]
    )
)

_C_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
#: generator temporaries: plain sympy symbols named ``_<letter or digit>...``
_TEMPORARY = re.compile(r"_[A-Za-z0-9][A-Za-z0-9_]*\Z")


def checked_name(name: object, where: str) -> str:
    """:func:`~driveobs.names.check_identifier`, its refusal raised as a :class:`GeneratedCodeError`."""
    try:
        return check_identifier(name, where)
    except DriveObsError as exc:
        raise GeneratedCodeError(str(exc)) from None


def check_prefix(prefix: object, where: str = "codegen prefix") -> str:
    """Return ``prefix`` if it can start every exported C name (``<prefix>_ekf_step``), else raise.

    A prefix is a checked identifier (:func:`~driveobs.names.check_identifier`) of at most
    :data:`MAX_PREFIX_LENGTH` characters that starts with a letter (C reserves names starting with ``_``) and
    is not a C keyword.

    Raises
    ------
    GeneratedCodeError
        Naming the prefix and why it is refused.
    """
    name = checked_name(prefix, where)
    if not _C_IDENTIFIER.match(name):
        raise GeneratedCodeError(f"{where}: {name!r} must start with a letter (C reserves names starting with '_')")
    if len(name) > MAX_PREFIX_LENGTH:
        raise GeneratedCodeError(f"{where}: {name!r} is longer than {MAX_PREFIX_LENGTH} characters")
    if name in C_KEYWORDS:
        raise GeneratedCodeError(f"{where}: {name!r} is a C keyword")
    if "__" in name:
        raise GeneratedCodeError(f"{where}: {name!r} contains '__' (reserved in C++)")
    return name


def c_local_names(
    names: Iterable[str], where: str, *, taken: Iterable[str] = (), exported: Iterable[str] = ()
) -> dict[str, str]:
    """Model symbol name -> C identifier of its local variable, one-to-one.

    Each name is checked (:func:`~driveobs.names.check_identifier`); it is kept as it is unless it is a C or
    C++ keyword, a ``math.h`` name, one of ``taken`` (the generator's own fixed names), starts with ``m_``,
    ``g_`` or ``_``, or starts with one of ``exported`` (the prefixes of the generated file's own functions
    and macros, e.g. ``"im_ekf_"``, ``"im_EKF_"``: a local of that name would shadow a function or be
    replaced by a macro); then it becomes ``m_<name>``. Generator temporaries print as ``g_<name>``, so
    neither can become the other; a renamed name starts with ``m_`` followed by a name that was renamed,
    so it cannot start with an exported prefix either (with the prefix ``m``, ``m_ekf_x`` only comes from
    ``ekf_x``, which is kept, or ``m_ekf_x``, which becomes ``m_m_ekf_x``).

    Raises
    ------
    GeneratedCodeError
        For a name that is not an identifier.
    """
    banned = C_KEYWORDS | MATH_H_NAMES | set(taken)
    avoid = tuple(exported)
    out: dict[str, str] = {}
    for name in names:
        ident = checked_name(name, where)
        if ident in banned or ident.startswith(("m_", "g_", "_", *avoid)):
            ident = "m_" + ident
        out[name] = ident
    if len(set(out.values())) != len(out):  # cannot happen (m_ is added only to names not starting m_... once)
        raise GeneratedCodeError(f"{where}: two symbols map to one C identifier")
    return out


def literal(value: float, precision: Precision) -> str:
    """A C literal of the finite number ``value`` that round-trips in double (``f`` suffix for float)."""
    if not math.isfinite(value):
        raise GeneratedCodeError(f"the number {value!r} has no C literal (NaN or infinite)")
    text = repr(float(value))
    if "e" not in text and "." not in text:
        text += ".0"
    return text + ("f" if precision == "float" else "")


@dataclass(frozen=True)
class _Function:
    """A math.h function: the name in double, its arity."""

    name: str
    arity: int


_FUNCTIONS: dict[type, _Function] = {
    sp.sin: _Function("sin", 1),
    sp.cos: _Function("cos", 1),
    sp.tan: _Function("tan", 1),
    sp.exp: _Function("exp", 1),
    sp.log: _Function("log", 1),
    sp.tanh: _Function("tanh", 1),
    sp.atan: _Function("atan", 1),
    sp.atan2: _Function("atan2", 2),
    sp.Abs: _Function("fabs", 1),
}
#: node types the printer accepts (besides the functions above and sign)
_ATOMS = (sp.Symbol, sp.Integer, sp.Rational, sp.Float)
_OPERATORS = (sp.Add, sp.Mul, sp.Pow)


def _check_tree(expr: sp.Basic) -> None:
    """Refuse any node the printer has no exact C for (before printing any of it)."""
    for node in sp.preorder_traversal(expr):
        if isinstance(node, _OPERATORS) or node is sp.pi or node is sp.E:
            continue
        if isinstance(node, _ATOMS):
            if isinstance(node, sp.Symbol) and type(node) is not sp.Symbol:
                raise GeneratedCodeError(f"{type(node).__name__} {str(node)[:80]!r} cannot be printed as C")
            if node.is_Number and not node.is_finite:
                raise GeneratedCodeError(f"the expression has the value {node} (undefined): refused")
            continue
        if type(node) in _FUNCTIONS or isinstance(node, sp.sign):
            continue
        raise GeneratedCodeError(f"{type(node).__name__} in {str(node)[:80]!r} cannot be printed as C")


class CPrinter(C99CodePrinter):  # type: ignore[misc]
    """C99 printer of scalar expressions in one precision with checked identifiers (see the module doc).

    Parameters
    ----------
    names
        sympy symbol -> C identifier of every model symbol the expressions may use (from
        :func:`c_local_names`); any other symbol must be a generator temporary ``_<name>``.
    precision
        ``"double"`` or ``"float"``: the type of every literal and function.
    """

    def __init__(self, names: Mapping[sp.Symbol, str], precision: Precision) -> None:
        if precision not in PRECISIONS:
            raise GeneratedCodeError(f"precision must be 'double' or 'float', got {precision!r}")
        super().__init__({"strict": False})
        self._names = dict(names)
        self.precision: Precision = precision
        self._suffix = "f" if precision == "float" else ""
        self.ctype = precision

    # ------------------------------------------------------------------ entry points
    def expr(self, expr: Any) -> str:
        """C text of one scalar expression (its nodes checked first)."""
        e = sp.sympify(expr)
        _check_tree(e)
        return str(self.doprint(e))

    def symbol(self, sym: sp.Symbol) -> str:
        """C identifier of a symbol (a model symbol or a generator temporary)."""
        return self._print_Symbol(sym)

    # ------------------------------------------------------------------ atoms
    def _print_Symbol(self, expr: sp.Symbol) -> str:
        name = self._names.get(expr)
        if name is not None:
            return name
        text = str(expr.name)
        if type(expr) is not sp.Symbol or not _TEMPORARY.match(text):
            raise GeneratedCodeError(f"symbol {text[:80]!r} is not a declared name of the model")
        return "g_" + text[1:]

    def _print_Integer(self, expr: sp.Integer) -> str:
        return f"{int(expr)}.0{self._suffix}"

    def _print_Rational(self, expr: sp.Rational) -> str:
        return f"({int(expr.p)}.0{self._suffix}/{int(expr.q)}.0{self._suffix})"

    def _print_Float(self, expr: sp.Float) -> str:
        return literal(float(expr), self.precision)

    def _print_Pi(self, expr: Any) -> str:
        return literal(math.pi, self.precision)

    def _print_Exp1(self, expr: Any) -> str:
        return literal(math.e, self.precision)

    def _print_NegativeOne(self, expr: Any) -> str:
        return f"-1.0{self._suffix}"

    def _print_One(self, expr: Any) -> str:
        return f"1.0{self._suffix}"

    def _print_Zero(self, expr: Any) -> str:
        return f"0.0{self._suffix}"

    def _print_Half(self, expr: Any) -> str:
        return self._print_Rational(expr)

    # ------------------------------------------------------------------ operators and functions
    def _call(self, name: str, *args: sp.Expr) -> str:
        return f"{name}{self._suffix}({', '.join(self._print(a) for a in args)})"

    def _print_Pow(self, expr: sp.Pow) -> str:
        base, exp = expr.args
        one = f"1.0{self._suffix}"
        if exp.is_Integer:
            n = int(exp)
            if n == 0:
                return one
            if abs(n) <= MAX_UNROLLED_POWER:
                b = self.parenthesize(base, precedence(expr))
                prod = "*".join([b] * abs(n))
                return prod if n == 1 else (f"({prod})" if n > 0 else f"({one}/({prod}))")
        if exp == sp.Rational(1, 2):
            return self._call("sqrt", base)
        if exp == sp.Rational(-1, 2):
            return f"({one}/{self._call('sqrt', base)})"
        return self._call("pow", base, exp)

    def _print_Function(self, expr: Any) -> str:
        fn = _FUNCTIONS.get(type(expr))
        if fn is None or len(expr.args) != fn.arity:
            raise GeneratedCodeError(f"{type(expr).__name__} in {str(expr)[:80]!r} cannot be printed as C")
        return self._call(fn.name, *expr.args)

    def _print_sign(self, expr: Any) -> str:
        (arg,) = expr.args
        a = self._print(arg)
        zero, one = f"0.0{self._suffix}", f"1.0{self._suffix}"
        return f"(({a}) == {zero} ? {zero} : copysign{self._suffix}({one}, {a}))"

    def _print_Abs(self, expr: Any) -> str:
        return self._print_Function(expr)

    def _print_not_supported(self, expr: Any) -> str:
        raise GeneratedCodeError(f"{type(expr).__name__} in {str(expr)[:80]!r} cannot be printed as C")

    emptyPrinter = _print_not_supported

    def _print_math_function(self, expr: Any) -> str:
        return self._print_Function(expr)

    _print_sin = _print_cos = _print_tan = _print_exp = _print_log = _print_math_function
    _print_tanh = _print_atan = _print_atan2 = _print_math_function


def declarations(
    printer: CPrinter, assignments: Iterable[tuple[sp.Symbol, sp.Expr]], indent: str = "    "
) -> list[str]:
    """``const <type> <target> = <expr>;`` lines, in order (each target a generator temporary or mapped name)."""
    return [f"{indent}const {printer.ctype} {printer.symbol(t)} = {printer.expr(e)};" for t, e in assignments]


def cse_declarations(
    printer: CPrinter, exprs: Sequence[sp.Expr], tag: str, indent: str = "    "
) -> tuple[list[str], list[sp.Expr]]:
    """Common subexpressions of ``exprs`` as ``const`` declarations of temporaries ``g_<tag>_<i>``.

    Returns the declaration lines and the reduced expressions (in terms of the temporaries), to print with
    the same ``printer`` after the lines. ``tag`` (letters, digits, ``_``) keeps two blocks apart.
    """
    if not re.fullmatch(r"[A-Za-z0-9_]+", tag):
        raise GeneratedCodeError(f"cse tag {tag!r} is not made of letters, digits and _")
    repl, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols(f"_{tag}_"), order="none")
    return declarations(printer, repl, indent), list(reduced)


__all__ = [
    "C_KEYWORDS",
    "MATH_H_NAMES",
    "MAX_PREFIX_LENGTH",
    "MAX_UNROLLED_POWER",
    "PRECISIONS",
    "CPrinter",
    "Precision",
    "c_local_names",
    "check_prefix",
    "checked_name",
    "cse_declarations",
    "declarations",
    "literal",
]
