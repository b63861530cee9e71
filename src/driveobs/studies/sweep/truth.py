"""True values of an observer's states along a plant's recording, with the plant's parameter values of the run.

:func:`driveobs.studies.reproduce.true_states` derives a state the plant does not simulate (the IM's resistant
torque ``T_r``) with both models' *nominal* parameter values substituted. In a sweep the plant's parameters
change from run to run, so here the same derivation keeps the parameters as symbols: the speed equation (any
shared state's dynamics that involve the missing state) of the observer's model is equated with the plant's
and solved once per pair of models; each run evaluates the solution with *its* plant values (a parameter only
the observer's model has takes that model's nominal value: the truth is the plant's, never the observer's
mismatched guess).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import cache
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import NDArray

from ...errors import SweepError
from ...model import Model
from ...recording import Recording

__all__ = ["evaluator", "true_states"]

FloatArray = NDArray[np.float64]


def evaluator(expr: sp.Expr) -> tuple[tuple[str, ...], Callable[..., Any]]:
    """``expr`` lambdified in its free symbols, sorted by name; returns their names and the function."""
    syms = sorted(expr.free_symbols, key=str)
    return tuple(str(s) for s in syms), sp.lambdify(syms, expr, "numpy", dummify=True)


@cache
def _solution(model: Model, plant: Model, name: str) -> tuple[tuple[str, ...], Callable[..., Any]]:
    s = model.sym(name)
    f_m = dict(zip(model.state_names, model.expand(model.f), strict=True))
    f_p = dict(zip(plant.state_names, plant.expand(plant.f), strict=True))
    known = set(plant.state_names) | set(plant.input_names) | set(plant.parameter_names) | set(model.parameter_names)
    for z in model.state_names:
        if z not in f_p or not f_m[z].has(s):
            continue
        sol = sp.solve(sp.expand(f_m[z] - f_p[z]), s, dict=False)
        if len(sol) != 1:
            continue
        names, fn = evaluator(sol[0])
        if set(names) <= known:
            return names, fn
    raise SweepError(
        f"the state {name!r} of model {model.name!r} is not simulated by the plant {plant.name!r}, and no shared "
        "state's dynamics determine it"
    )


def true_states(model: Model, plant: Model, rec: Recording, plant_values: Mapping[str, float]) -> dict[str, FloatArray]:
    """The true trajectory of every state of ``model`` along ``rec``, the plant's parameters at
    ``plant_values`` (by name; see the module docstring)."""
    out: dict[str, FloatArray] = {}
    nominal = model.parameter_values
    for name in model.state_names:
        if name in rec:
            out[name] = np.asarray(rec[name], dtype=float)
            continue
        names, fn = _solution(model, plant, name)
        args: list[FloatArray | float] = []
        for a in names:
            if a in rec:
                args.append(np.asarray(rec[a], dtype=float))
            elif a in plant_values:
                args.append(plant_values[a])
            else:
                args.append(nominal[a])
        values = np.asarray(fn(*args), dtype=float)
        out[name] = np.broadcast_to(values, rec.t.shape).copy()
    return out
