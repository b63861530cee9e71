"""The runs of a sweep: the value of every axis and the noise seed of each run, deterministic in the spec.

The runs are the Cartesian product of the enumerated axes (``values`` and ``grid``, in file order, the last
one varying fastest) with ``runs`` samples of the drawn axes (``uniform``, ``loguniform`` and ``lhs``): run
``r = g * runs + s`` is grid point ``g`` with sample ``s``. Every draw comes from a
:class:`numpy.random.Generator` seeded with the design's ``seed`` (``uniform`` and ``loguniform`` axes each
from their own stream; the ``lhs`` axes together from one :class:`scipy.stats.qmc.LatinHypercube`), so the
same file always gives the same runs, whatever executes them. A run's noise seed is the ``seed`` axis' value,
else drawn (63 bits) from a generator seeded with ``[seed, 2]``: each run can be rerun alone from its row.
At most :data:`MAX_RUNS` runs.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...errors import SweepError
from .spec import Axis, SweepSpec

__all__ = ["MAX_RUNS", "Design", "count_runs", "design"]

#: the largest sweep (its design holds a float per run and axis)
MAX_RUNS = 10_000_000


@dataclass(frozen=True, eq=False)
class Design:
    """The runs of a sweep.

    Attributes
    ----------
    n_runs
        Number of runs.
    values
        Axis name -> ``(n_runs,)`` values (the seed axis as integers).
    seeds
        ``(n_runs,)`` noise seed of each run.
    chunk
        Runs per chunk.
    """

    n_runs: int
    values: dict[str, NDArray[np.float64]]
    seeds: NDArray[np.int64]
    chunk: int

    @property
    def n_chunks(self) -> int:
        return -(-self.n_runs // self.chunk)

    def chunk_runs(self, k: int) -> range:
        """The run numbers of chunk ``k``."""
        return range(k * self.chunk, min((k + 1) * self.chunk, self.n_runs))

    def rows(self, runs: range) -> list[dict[str, float | int]]:
        """``run``, ``seed`` and every axis' value of the runs ``runs``."""
        out: list[dict[str, float | int]] = []
        for r in runs:
            row: dict[str, float | int] = {"run": r, "seed": int(self.seeds[r])}
            row.update({name: float(v[r]) for name, v in self.values.items() if name != "seed"})
            out.append(row)
        return out


def count_runs(spec: SweepSpec) -> int:
    """The number of runs of ``spec``, checked against :data:`MAX_RUNS` before anything is drawn."""
    n = spec.runs if any(a.sampled for a in spec.axes) else 1
    for a in spec.axes:
        if not a.sampled:
            n *= len(a.values) if a.draw == "values" else a.steps
    if n > MAX_RUNS:
        raise SweepError(
            f"{spec.source}: [sweep] runs: the sweep has {n} runs (grid points times runs), more than {MAX_RUNS}: "
            "split it into several sweeps"
        )
    return n


def _grid_values(axis: Axis) -> NDArray[np.float64]:
    if axis.draw == "values":
        return np.array(axis.values, dtype=float)
    return np.linspace(axis.low, axis.high, axis.steps)


def _samples(spec: SweepSpec) -> dict[str, NDArray[np.float64]]:
    from scipy.stats import qmc

    n = spec.runs
    out: dict[str, NDArray[np.float64]] = {}
    lhs = [a for a in spec.axes if a.draw == "lhs"]
    if lhs:
        unit = qmc.LatinHypercube(d=len(lhs), seed=np.random.default_rng([spec.seed, 0])).random(n)
        for j, a in enumerate(lhs):
            out[a.name] = a.low + (a.high - a.low) * unit[:, j]
    for i, a in enumerate(spec.axes):
        if a.draw in ("uniform", "loguniform"):
            u = np.random.default_rng([spec.seed, 1, i]).random(n)
            if a.draw == "uniform":
                out[a.name] = a.low + (a.high - a.low) * u
            else:
                out[a.name] = np.exp(np.log(a.low) + (np.log(a.high) - np.log(a.low)) * u)
    return out


def design(spec: SweepSpec) -> Design:
    """The runs of ``spec`` (see the module docstring)."""
    grid_axes = [a for a in spec.axes if not a.sampled]
    grids = [_grid_values(a) for a in grid_axes]
    n_runs = count_runs(spec)
    points = list(itertools.product(*[range(len(g)) for g in grids])) if grids else [()]
    sampled = _samples(spec)
    n_s = spec.runs if sampled else 1
    values: dict[str, NDArray[np.float64]] = {}
    for a in spec.axes:
        if a.sampled:
            values[a.name] = np.tile(sampled[a.name], len(points))
        else:
            j = grid_axes.index(a)
            idx = np.array([p[j] for p in points], dtype=np.int64)
            values[a.name] = np.repeat(grids[j][idx], n_s)
    seed_axis = next((a for a in spec.axes if a.is_seed), None)
    if seed_axis is not None:
        seeds = values[seed_axis.name].astype(np.int64)
    else:
        seeds = np.random.default_rng([spec.seed, 2]).integers(0, 2**63 - 1, size=n_runs, dtype=np.int64)
    return Design(n_runs=n_runs, values=values, seeds=seeds, chunk=spec.chunk)
