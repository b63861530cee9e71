"""Symbolic Lie derivatives ``L_f^k h`` (paper, definition of the observability rank condition).

With time-varying inputs, the derivative of a function ``phi(x, u, u', ...)`` along the system is::

    L_f phi = (d phi / dx) f(x, u) + sum_j sum_k (d phi / d u_j^(k)) u_j^(k+1)

so ``L_f^k h`` contains the input derivatives up to order ``k-1`` as extra symbols (the paper's
``L_f^2 h`` of the induction machine contains ``dV/dt``). With constant inputs the second sum is dropped.
Input derivative symbols are called ``d<u>`` for the first derivative and ``d<k><u>`` for the k-th
(``dv_sa``, ``d2v_sa``).
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp

from ..model import Model, make_symbol


def input_derivative_name(name: str, k: int) -> str:
    """Name of the k-th time derivative of the input ``name`` (``k = 0`` is the input itself)."""
    if k == 0:
        return name
    return f"d{name}" if k == 1 else f"d{k}{name}"


def input_derivative(u: sp.Symbol, k: int) -> sp.Symbol:
    """Symbol of the k-th time derivative of input ``u`` (real)."""
    return u if k == 0 else make_symbol(input_derivative_name(u.name, k), "real")


def input_derivatives(model: Model, max_order: int) -> dict[str, sp.Symbol]:
    """All input-derivative symbols of orders 1..max_order, by name."""
    out: dict[str, sp.Symbol] = {}
    for v in model.inputs:
        for k in range(1, max_order + 1):
            s = input_derivative(v.symbol, k)
            out[s.name] = s
    return out


def lie_derivative(
    phi: sp.Matrix, model: Model, *, constant_inputs: bool = False, max_input_order: int = 8
) -> sp.Matrix:
    """One Lie derivative ``L_f phi`` of a column of functions ``phi(x, u, u', ...)`` along ``model``."""
    out = phi.jacobian(model.x) * model.f
    if not constant_inputs and model.inputs:
        for v in model.inputs:
            for k in range(max_input_order + 1):
                s = input_derivative(v.symbol, k)
                if any(e.has(s) for e in phi):
                    out += phi.diff(s) * input_derivative(v.symbol, k + 1)
    return out


@lru_cache(maxsize=64)
def lie_derivatives(model: Model, order: int, constant_inputs: bool = False) -> tuple[sp.Matrix, ...]:
    """``(h, L_f h, ..., L_f^order h)`` of ``model``, each a column with one entry per output.

    Parameters
    ----------
    model
        The model; derived quantities stay as symbols (they are constants).
    order
        Highest order ``k`` of ``L_f^k h``.
    constant_inputs
        Treat inputs as constants (no input-derivative symbols).
    """
    if order < 0:
        raise ValueError("order must be >= 0")
    if order == 0:
        return (model.h,)
    prev = lie_derivatives(model, order - 1, constant_inputs)
    nxt = lie_derivative(prev[-1], model, constant_inputs=constant_inputs, max_input_order=order)
    return (*prev, nxt)
