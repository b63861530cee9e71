"""A canonical form of a model's expressions that makes the identities between the allowed functions
visible to both engines (the Taylor jets and the symbolic determinant).

The exact generic-rank engine evaluates ``exp``, ``log``, ``sin`` and ``cos`` at random values of their
own (they are transcendental over the rational functions of their arguments); it therefore sees the
*atoms* ``exp(a)``, ``log(a)``, ``sin(a)``, ``cos(a)`` as independent, except for ``sin^2 + cos^2 = 1`` of one
argument. Two spellings of one function, such as ``exp(x + p)`` and ``exp(x) exp(p)``, must therefore
become one spelling before any rank is computed. The canonical form:

* ``tanh(a) = (exp(2a) - 1)/(exp(2a) + 1)``, ``tan(a) = sin(a)/cos(a)``, ``a**b = exp(b log a)`` (``b`` not a
  number);
* ``log``: products, quotients and integer powers split (``log(x p) = log(x) + log(p)``, ``log(x^2) =
  2 log(x)``), which holds wherever the real logarithms are defined (the analysis is local);
* ``exp``: sums split into products, integer multiples into powers (``exp(2x + p) = exp(x)^2 exp(p)``),
  ``exp(log(a)) = a``;
* ``sin``, ``cos``: angle additions and integer multiples expanded (``sin(2x + p)`` in ``sin(x), cos(x),
  sin(p), cos(p)``).

Arguments that stay rationally related afterwards (``exp(x/2)`` next to ``exp(x)``) are detected by the
compiler, which then falls back to floating point and says why.
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp

from ..errors import AnalysisError
from ..model import Model


def _split_exp(arg: sp.Expr) -> sp.Expr:
    """``exp(arg)`` as a product of ``exp(term)`` over the terms of the expanded ``arg``."""
    return sp.Mul(*[sp.exp(t) for t in sp.Add.make_args(sp.expand(arg))])


def canonical(expr: sp.Expr) -> sp.Expr:
    """The canonical form of one expression (see the module docstring)."""
    e = sp.sympify(expr)
    e = e.replace(sp.tanh, lambda a: (sp.exp(2 * a) - 1) / (sp.exp(2 * a) + 1))
    e = e.replace(sp.tan, lambda a: sp.sin(a) / sp.cos(a))
    e = e.replace(
        lambda x: x.is_Pow and not x.exp.is_Number and x.base is not sp.E,
        lambda x: sp.exp(x.exp * sp.log(x.base)),
    )
    # exp(a) with a symbolic argument is stored as Pow(E, a) by sympy
    e = e.replace(lambda x: x.is_Pow and x.base is sp.E, lambda x: sp.exp(x.exp))
    for _ in range(4):  # nested functions: repeat until nothing changes
        new = sp.expand_log(e, force=True)
        new = new.replace(lambda x: isinstance(x, sp.exp), lambda x: _split_exp(x.args[0]))
        new = sp.expand_trig(new)
        if new == e:
            break
        e = new
    return e


@lru_cache(maxsize=64)
def canonical_model(model: Model) -> Model:
    """``model`` with every dynamics row and output in canonical form (same states, names, parameters)."""
    from dataclasses import replace

    try:
        dyn = tuple(canonical(e) for e in model.dynamics)
        outs = tuple(replace(o, expr=canonical(o.expr)) for o in model.outputs)
    except (RecursionError, ValueError, TypeError) as exc:  # sympy on pathological input
        raise AnalysisError(f"model {model.name!r}: cannot bring the expressions to canonical form ({exc})") from None
    return replace(model, dynamics=dyn, outputs=outs)
