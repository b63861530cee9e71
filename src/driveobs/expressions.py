"""Safe text <-> sympy conversion for model files.

Expressions in model files are parsed through a whitelist of the Python AST: numbers, names,
``+ - * / **``, unary minus and plus, and calls of a fixed set of functions. Nothing is ever passed to
``eval`` or to ``sympy.sympify``. Floating-point literals become exact rationals (``0.01`` -> ``1/100``)
so that symbolic analysis stays exact.

Every expression read is also bounded and checked for values (limits in :mod:`driveobs.limits`):

- text length, operator count and nesting depth are checked *before* Python's parser sees the text (5,000
  nested unary minus would overflow it), and the parser's own RecursionError/MemoryError become a
  :class:`~driveobs.errors.ModelError`;
- a numeric exponent is at most :data:`~driveobs.limits.MAX_EXPONENT` in magnitude and an exact constant
  power is refused before sympy computes it (``9**9**9`` would hang);
- a number literal has at most :data:`~driveobs.limits.MAX_LITERAL_DIGITS` digits and is a finite double;
- division by zero (``x/0``, ``0/0``: sympy's ``zoo`` and ``nan``), infinities and complex constants
  (``sqrt(-1)``, ``log(-1)``, ``(-1)**(1/2)``) are refused, so is any constant that is not a finite real
  double;
- only functions that every analysis evaluates are whitelisted (``sin cos tan exp log sqrt tanh atan
  atan2 abs``: the Taylor-coefficient engine of :mod:`driveobs.observability.taylor`, the symbolic Lie
  derivatives and the generated kernels), and a function that sympy's rewriting would introduce and no
  analysis evaluates is refused at read time, not in the middle of an analysis.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping

import sympy as sp

from .errors import ModelError
from .limits import (
    MAX_CONSTANT_BITS,
    MAX_CONSTANT_MAGNITUDE,
    MAX_DEPTH,
    MAX_EXPONENT,
    MAX_EXPRESSION_LENGTH,
    MAX_LITERAL_DIGITS,
    MAX_OPERATORS,
    MAX_SYMBOLIC_DEPTH,
)

#: functions an expression may call, by the name used in model files: every one is evaluated by every
#: analysis (the Taylor-coefficient engine of :mod:`driveobs.observability.taylor`, the symbolic Lie
#: derivatives and the generated kernels)
FUNCTIONS: dict[str, Callable[..., sp.Expr]] = {
    "sin": sp.sin,
    "cos": sp.cos,
    "tan": sp.tan,
    "exp": sp.exp,
    "log": sp.log,
    "sqrt": sp.sqrt,
    "tanh": sp.tanh,
    "atan": sp.atan,
    "atan2": sp.atan2,
    "abs": sp.Abs,
}
#: names of constants an expression may use
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}
#: names a model's symbols may not have: every function and constant of model files
RESERVED_NAMES: frozenset[str] = frozenset(FUNCTIONS) | frozenset(CONSTANTS)
#: sympy function classes the analyses evaluate: what :data:`FUNCTIONS` gives after sympy's own rewriting
#: (``atan2(y, x)`` of a positive ``x`` becomes ``atan(y/x)``, ``sqrt(x**2)`` of a real ``x`` becomes ``Abs(x)``)
_EVALUABLE = (sp.sin, sp.cos, sp.tan, sp.exp, sp.log, sp.tanh, sp.atan, sp.atan2, sp.Abs)

_ARITY: dict[str, int] = {"atan2": 2}

_CHAINS: dict[type, str] = {ast.Add: "sum", ast.Sub: "sum", ast.Mult: "product", ast.Div: "product"}
_UNDEFINED = (sp.S.ComplexInfinity, sp.S.NaN, sp.S.Infinity, sp.S.NegativeInfinity)


def _shown(text: str) -> str:
    """``text`` for a message: repr (control characters escaped), shortened."""
    shown = repr(text)
    return shown if len(shown) <= 100 else shown[:97] + "..."


def _check_text(text: str, where: str) -> None:
    """Limits that are checked on the text, before Python's parser (which can overflow) sees it."""
    if len(text) > MAX_EXPRESSION_LENGTH:
        raise ModelError(
            f"{where}: the expression has {len(text):,} characters, more than the limit of {MAX_EXPRESSION_LENGTH:,}"
        )
    depth = deepest = operators = run = 0
    prev = ""
    for ch in text:
        if ch in "([{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in ")]}":
            depth -= 1
        if ch in "+-*/~":
            if not (ch == "*" and prev == "*"):
                operators += 1
            run += 1
        elif not ch.isspace():
            run = 0
        prev = ch
        if deepest > MAX_DEPTH or run > MAX_DEPTH:
            raise ModelError(f"{where}: the expression is nested deeper than the limit of {MAX_DEPTH}")
    if operators > MAX_OPERATORS:
        raise ModelError(
            f"{where}: the expression has {operators:,} operators, more than the limit of {MAX_OPERATORS:,}"
        )


def _ast_depth(tree: ast.AST) -> int:
    """Nesting depth of ``tree`` (iterative); a left-associative chain ``a + b - c`` or ``a*b/c`` counts once."""
    deepest = 0
    root = tree.body if isinstance(tree, ast.Expression) else tree
    stack: list[tuple[ast.AST, int]] = [(root, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        if deepest > MAX_DEPTH:
            break
        for child in ast.iter_child_nodes(node):
            if not isinstance(child, ast.expr):
                continue  # operators and contexts (ast.Add, ast.Load) are not nesting
            chained = (
                isinstance(node, ast.BinOp)
                and child is node.left
                and isinstance(child, ast.BinOp)
                and _CHAINS.get(type(node.op)) is not None
                and _CHAINS.get(type(node.op)) == _CHAINS.get(type(child.op))
            )
            stack.append((child, d if chained else d + 1))
    return deepest


def numeric_value(value: sp.Expr) -> complex | None:
    """The value of a constant expression as a complex double, or None if it is not a finite number."""
    try:
        out = complex(value.evalf(30))
    except (TypeError, ValueError, OverflowError, ZeroDivisionError):
        return None
    if not (math.isfinite(out.real) and math.isfinite(out.imag)):
        return None
    return out


class _Builder:
    """Builds the sympy expression of one parsed text, checking every node (see the module docstring)."""

    def __init__(self, text: str, symbols: Mapping[str, sp.Symbol], where: str) -> None:
        self.text = text
        self.symbols = symbols
        self.where = where
        # the lines as UTF-8 bytes, split once: the AST's offsets count bytes (ast.get_source_segment
        # splits the whole text at every call, quadratic on a long expression)
        self._lines = [line.encode("utf-8") for line in text.splitlines(keepends=True)]

    def source(self, node: ast.AST) -> str:
        """The text of ``node``."""
        first, last = getattr(node, "lineno", None), getattr(node, "end_lineno", None)
        start, end = getattr(node, "col_offset", None), getattr(node, "end_col_offset", None)
        if first is None or last is None or start is None or end is None:
            return ""
        if first == last:
            return self._lines[first - 1][start:end].decode("utf-8", "replace")
        parts = [self._lines[first - 1][start:], *self._lines[first : last - 1], self._lines[last - 1][:end]]
        return b"".join(parts).decode("utf-8", "replace")

    def segment(self, node: ast.AST) -> str:
        return _shown(self.source(node) or ast.dump(node))

    def fail(self, message: str) -> ModelError:
        return ModelError(f"{self.where}: {message} in {_shown(self.text)}")

    def check_value(self, value: sp.Expr, node: ast.AST, *, constant: bool = False) -> sp.Expr:
        """Refuse undefined, infinite and complex values; with ``constant``, evaluate a constant result."""
        if value.has(*_UNDEFINED):
            raise self.fail(f"{self.segment(node)} is not a finite number (division by zero or a singularity)")
        if value.has(sp.I):
            raise self.fail(f"{self.segment(node)} is complex ({value}); model expressions are real")
        if value.is_Rational:
            p, q = value.as_numer_denom()
            if max(int(p).bit_length(), int(q).bit_length()) > MAX_CONSTANT_BITS:
                raise self.fail(f"the constant {self.segment(node)} has more than {MAX_CONSTANT_BITS} bits")
        elif constant and not value.free_symbols:
            num = numeric_value(value)
            if num is None:
                raise self.fail(f"{self.segment(node)} is not a finite number")
            if abs(num.imag) > 1e-12 * max(1.0, abs(num.real)):
                raise self.fail(f"{self.segment(node)} is complex ({num}); model expressions are real")
        return value

    def build(self, node: ast.AST) -> sp.Expr:
        if isinstance(node, ast.Expression):
            return self.build(node.body)
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            if node.id in self.symbols:
                return self.symbols[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            raise self.fail(f"unknown symbol {node.id!r}")
        if isinstance(node, ast.BinOp) and type(node.op) in _CHAINS:
            return self.chain(node)
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            return self.power(node)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            operand = self.build(node.operand)
            return -operand if isinstance(node.op, ast.USub) else operand
        if isinstance(node, ast.Call):
            return self.call(node)
        raise self.fail(f"{self.segment(node)} is not allowed in an expression")

    def constant(self, node: ast.Constant) -> sp.Expr:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(f"only numbers are allowed as constants, got {self.segment(node)}")
        literal = self.source(node)
        digits = sum(ch.isdigit() for ch in literal.lower().split("e")[0])
        if digits > MAX_LITERAL_DIGITS:
            raise self.fail(f"the number {self.segment(node)} has {digits} digits, more than {MAX_LITERAL_DIGITS}")
        if isinstance(value, int):
            return self.check_value(sp.Integer(value), node)
        if not math.isfinite(value):
            raise self.fail(f"the number {self.segment(node)} is outside the range of a double")
        if value == 0.0 and any(ch in "123456789" for ch in literal.lower().split("e")[0]):
            raise self.fail(f"the number {self.segment(node)} is too small for a double (it would be 0)")
        return sp.Rational(repr(value))

    def chain(self, node: ast.BinOp) -> sp.Expr:
        """A left-associative chain ``a + b - c ...`` or ``a * b / c ...``, built without recursion."""
        kind = _CHAINS[type(node.op)]
        items: list[tuple[ast.operator, ast.expr]] = []
        cur: ast.expr = node
        while isinstance(cur, ast.BinOp) and _CHAINS.get(type(cur.op)) == kind:
            items.append((cur.op, cur.right))
            cur = cur.left
        terms = [self.build(cur)]
        for op, right in reversed(items):
            value = self.build(right)
            if isinstance(op, ast.Sub):
                value = -value
            elif isinstance(op, ast.Div):
                if value.is_zero:
                    raise self.fail(f"division by zero: the divisor {self.segment(right)} is zero")
                value = self.check_value(sp.Pow(value, -1), right)
            terms.append(value)
        result = sp.Add(*terms) if kind == "sum" else sp.Mul(*terms)
        return self.check_value(result, node)

    def power(self, node: ast.BinOp) -> sp.Expr:
        base, ex = self.build(node.left), self.build(node.right)
        if not ex.free_symbols:
            num = numeric_value(ex)
            if num is None or abs(num) > MAX_EXPONENT:
                raise self.fail(
                    f"the exponent {self.segment(node.right)} exceeds the limit of {MAX_EXPONENT} in magnitude"
                )
            if base.is_Rational:
                p, q = base.as_numer_denom()
                bits = float(max(int(p).bit_length(), int(q).bit_length()))
            elif not base.free_symbols:
                # a constant base: its magnitude decides the size of the exact result sympy would compute
                value = numeric_value(base)
                bits = math.inf if value is None else abs(math.log2(abs(value))) if value != 0 else 0.0
            else:
                bits = 0.0
            if bits * abs(num) > MAX_CONSTANT_BITS:
                raise self.fail(f"the constant {self.segment(node)} would have more than {MAX_CONSTANT_BITS} bits")
            if ex.is_Rational and not ex.is_Integer and ex.q % 2 == 0 and base.is_extended_negative:
                raise self.fail(f"{self.segment(node)} is an even root of a negative quantity (complex)")
        return self.check_value(base**ex, node, constant=True)

    def call(self, node: ast.Call) -> sp.Expr:
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            raise self.fail(
                f"call of {self.segment(node.func)} is not allowed (allowed: {', '.join(sorted(FUNCTIONS))})"
            )
        fname = node.func.id
        if node.keywords:
            raise self.fail(f"keyword arguments are not allowed: {self.segment(node)}")
        n_args = _ARITY.get(fname, 1)
        if len(node.args) != n_args:
            raise self.fail(f"{fname} takes {n_args} argument(s), got {len(node.args)} in {self.segment(node)}")
        args = [self.build(a) for a in node.args]
        if fname in {"sqrt", "log"} and args[0].is_extended_negative:
            raise self.fail(f"{self.segment(node)} is the {fname} of a negative quantity (complex)")
        if fname == "log" and args[0].is_zero:
            raise self.fail(f"{self.segment(node)} is the log of zero")
        return self.check_value(FUNCTIONS[fname](*args), node, constant=True)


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
        Location used in error messages, e.g. ``"model.toml:7: [dynamics] i_a"``.

    Raises
    ------
    ModelError
        On a syntax error, a construct outside the whitelist, an unknown name, a value that is not a finite
        real number, or an expression beyond a limit of :mod:`driveobs.limits`; the message names ``where``
        and the offending text.
    """
    if not isinstance(text, str):
        raise ModelError(f"{where}: expected an expression as a string, got {type(text).__name__} {text!r}")
    stripped = text.strip()
    _check_text(stripped, where)
    try:
        tree = ast.parse(stripped, mode="eval")
    except SyntaxError as exc:
        raise ModelError(f"{where}: syntax error in {_shown(stripped)}: {exc.msg}") from None
    except (RecursionError, MemoryError):
        raise ModelError(f"{where}: the expression is too complex for Python's parser") from None
    if _ast_depth(tree) > MAX_DEPTH:
        raise ModelError(f"{where}: the expression is nested deeper than the limit of {MAX_DEPTH}")
    builder = _Builder(stripped, symbols, where)
    try:
        expr = builder.build(tree)
    except RecursionError:
        raise ModelError(f"{where}: the expression is too complex to evaluate") from None
    check_expression(expr, where, parsed=True)
    return expr


def constant_nodes(expr: sp.Basic, constant: Callable[[sp.Basic], bool]) -> set[int]:
    """``id`` of every node of ``expr`` whose symbols all satisfy ``constant`` (one iterative pass, linear).

    ``expr.free_symbols`` asked at every node of a walk costs the size of the tree times its depth; this
    asks each node once.
    """
    out: set[int] = set()
    seen: set[int] = set()
    stack: list[tuple[sp.Basic, bool]] = [(expr, False)]
    while stack:
        e, done = stack.pop()
        if done:
            if all(id(a) in out for a in e.args):
                out.add(id(e))
            continue
        if id(e) in seen:
            continue
        seen.add(id(e))
        if not e.args:
            if not isinstance(e, sp.Symbol) or constant(e):
                out.add(id(e))
            continue
        stack.append((e, True))
        stack.extend((a, False) for a in e.args)
    return out


def check_expression(expr: sp.Basic, where: str, *, parsed: bool = False, max_nodes: int | None = None) -> int:
    """Check a model expression (read from a file or built in code); return its number of tree nodes.

    Refused: undefined or infinite values (``zoo``, ``nan``, ``oo``), the imaginary unit, a numeric
    exponent beyond :data:`~driveobs.limits.MAX_EXPONENT`, a tree deeper than
    :data:`~driveobs.limits.MAX_SYMBOLIC_DEPTH` or with more than ``max_nodes`` nodes. With ``parsed``
    (expressions of model files), also every function an analysis cannot evaluate (one that sympy's
    rewriting of a whitelisted call could introduce) and every constant subexpression that is not a finite
    real double.
    """
    count = 0
    stack: list[tuple[sp.Basic, int]] = [(expr, 1)]
    constants: set[int] = set()
    while stack:
        e, depth = stack.pop()
        count += 1
        if max_nodes is not None and count > max_nodes:
            raise ModelError(f"{where}: the expressions have more than {max_nodes:,} nodes (the limit)")
        if parsed and depth == 1:
            constants = constant_nodes(expr, lambda s: False)
        if depth > MAX_SYMBOLIC_DEPTH:
            raise ModelError(f"{where}: the expression is nested deeper than the limit of {MAX_SYMBOLIC_DEPTH}")
        if any(e is u for u in _UNDEFINED):
            raise ModelError(f"{where}: the expression contains {e} (division by zero or a singularity)")
        if e is sp.I:
            raise ModelError(f"{where}: the expression is complex (contains I); model expressions are real")
        if isinstance(e, sp.Pow) and e.exp.is_Number and abs(e.exp) > MAX_EXPONENT:
            raise ModelError(f"{where}: the exponent {e.exp} in {_shown(str(e))} exceeds the limit of {MAX_EXPONENT}")
        if parsed and isinstance(e, sp.Function) and not isinstance(e, _EVALUABLE):
            raise ModelError(f"{where}: {_shown(str(e))}: the analyses cannot evaluate {type(e).__name__}")
        if parsed and not e.is_Atom and id(e) in constants:
            num = numeric_value(e)
            if num is None or abs(num.imag) > 1e-12 * max(1.0, abs(num.real)):
                raise ModelError(f"{where}: the constant {_shown(str(e))} is not a finite real number")
            if abs(num.real) > MAX_CONSTANT_MAGNITUDE:
                raise ModelError(f"{where}: the constant {_shown(str(e))} is too large for a double ({num.real:.3g})")
            continue
        if parsed and e.is_Number and e != 0:
            value = numeric_value(e)
            if value is None or not 1 / MAX_CONSTANT_MAGNITUDE <= abs(value) <= MAX_CONSTANT_MAGNITUDE:
                raise ModelError(f"{where}: the constant {_shown(str(e))} is outside the range of a double")
        stack.extend((a, depth + 1) for a in e.args)
    return count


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
