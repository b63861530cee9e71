"""Safe text <-> sympy conversion for model files.

Expressions in model files are parsed through a whitelist of the Python AST: numbers, names,
``+ - * / **``, unary minus and plus, and calls of a fixed set of functions. Nothing is ever passed to
``eval`` or to ``sympy.sympify``. Floating-point literals become exact rationals (``0.01`` -> ``1/100``)
so that symbolic analysis stays exact.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Mapping

import sympy as sp

from .errors import ModelError

#: functions an expression may call, by the name used in model files
FUNCTIONS: dict[str, Callable[..., sp.Expr]] = {
    "sin": sp.sin,
    "cos": sp.cos,
    "tan": sp.tan,
    "exp": sp.exp,
    "log": sp.log,
    "sqrt": sp.sqrt,
    "atan2": sp.atan2,
    "tanh": sp.tanh,
    "abs": sp.Abs,
}
#: names of constants an expression may use
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}

_ARITY = {"atan2": 2}

_BINOPS: dict[type, Callable[[sp.Expr, sp.Expr], sp.Expr]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}


def parse_expression(
    text: str,
    symbols: Mapping[str, sp.Symbol],
    *,
    where: str = "<expression>",
) -> sp.Expr:
    """Parse ``text`` into a sympy expression over the given symbols.

    Parameters
    ----------
    text
        The expression, e.g. ``"(v - R*i_a - K*i_a*Omega)/L"``.
    symbols
        The names an expression may refer to, mapped to their sympy symbols.
    where
        Location used in error messages, e.g. ``"model.toml: [dynamics] i_a"``.

    Raises
    ------
    ModelError
        On a syntax error, a construct outside the whitelist, or an unknown name; the message names
        ``where`` and the offending text.
    """
    if not isinstance(text, str):
        raise ModelError(f"{where}: expected an expression as a string, got {type(text).__name__} {text!r}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ModelError(f"{where}: syntax error in {text!r}: {exc.msg}") from None

    def segment(node: ast.AST) -> str:
        return ast.get_source_segment(text.strip(), node) or ast.dump(node)

    def build(node: ast.AST) -> sp.Expr:
        if isinstance(node, ast.Expression):
            return build(node.body)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ModelError(f"{where}: only numbers are allowed as constants, got {segment(node)!r}")
            if isinstance(node.value, int):
                return sp.Integer(node.value)
            return sp.Rational(repr(node.value))
        if isinstance(node, ast.Name):
            if node.id in symbols:
                return symbols[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            raise ModelError(f"{where}: unknown symbol {node.id!r} in {text!r}")
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return _BINOPS[type(node.op)](build(node.left), build(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            operand = build(node.operand)
            return -operand if isinstance(node.op, ast.USub) else operand
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                raise ModelError(
                    f"{where}: call of {segment(node.func)!r} is not allowed in {text!r} "
                    f"(allowed: {', '.join(sorted(FUNCTIONS))})"
                )
            if node.keywords:
                raise ModelError(f"{where}: keyword arguments are not allowed: {segment(node)!r}")
            n_args = _ARITY.get(node.func.id, 1)
            if len(node.args) != n_args:
                raise ModelError(
                    f"{where}: {node.func.id} takes {n_args} argument(s), got {len(node.args)} in {segment(node)!r}"
                )
            return FUNCTIONS[node.func.id](*(build(a) for a in node.args))
        raise ModelError(f"{where}: {segment(node)!r} is not allowed in an expression ({text!r})")

    return build(tree)


class _ModelFilePrinter(sp.printing.str.StrPrinter):  # type: ignore[name-defined,misc]
    """Prints expressions in the whitelist's syntax (``abs`` instead of ``Abs``)."""

    def _print_Abs(self, expr: sp.Abs) -> str:
        return f"abs({self._print(expr.args[0])})"

    def _print_Rational(self, expr: sp.Rational) -> str:
        if expr.q == 1:
            return str(expr.p)
        return f"({expr.p}/{expr.q})"

    def _print_ImaginaryUnit(self, expr: sp.Expr) -> str:
        return "sqrt(-1)"

    def _print_Exp1(self, expr: sp.Expr) -> str:
        return "exp(1)"

    def _print_Float(self, expr: sp.Float) -> str:
        return repr(float(expr))


def format_expression(expr: sp.Expr) -> str:
    """Write ``expr`` in the syntax that :func:`parse_expression` reads back to the same expression."""
    text: str = _ModelFilePrinter({"order": "none"}).doprint(sp.sympify(expr))
    return text
