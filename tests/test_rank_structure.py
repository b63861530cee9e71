"""The Taylor programs behind the ranks and the numeric measures are cached on the model's structure
(issue 10): parameter variants share one program, their numbers follow their own parameter values, and the
cache is bounded."""

from __future__ import annotations

import dataclasses

import numpy as np

from driveobs.machines import get_machine
from driveobs.model import Model
from driveobs.observability.canonical import canonical_model
from driveobs.observability.rank import generic_rank, rank_at
from driveobs.observability.taylor import Program, _compile, program_for, taylor_jets


def _variants(model: Model, n: int, seed: int) -> list[Model]:
    """``n`` copies of ``model`` with every parameter scaled by a random factor in [0.8, 1.2]."""
    rng = np.random.default_rng(seed)
    vals = model.parameter_values
    return [model.with_parameters(**{k: v * rng.uniform(0.8, 1.2) for k, v in vals.items()}) for _ in range(n)]


def _fresh_program(model: Model) -> Program:
    """The model's program compiled anew, past the cache."""
    base = canonical_model(model.expand_derived())
    return _compile(list(base.f), list(base.h), list(base.x), list(base.u), [p.symbol for p in base.parameters])


def test_variants_share_one_program_and_follow_their_parameters() -> None:
    base = get_machine("im")
    variants = _variants(base, 5, seed=11)
    misses = program_for.cache.misses  # type: ignore[attr-defined]
    programs = [program_for(m) for m in [base, *variants]]
    assert program_for.cache.misses - misses <= 1  # type: ignore[attr-defined]
    assert all(p is programs[0] for p in programs)
    rng = np.random.default_rng(12)
    K = base.n - 1
    x = np.array([v.nominal for v in base.states]) * rng.uniform(0.5, 1.5, base.n)
    ud = rng.uniform(-1.0, 1.0, (len(base.inputs), K + 1)) * 100.0
    ref = taylor_jets(programs[0], x, ud, base.parameter_array(), K).matrix()
    for m in variants:
        shared = taylor_jets(program_for(m), x, ud, m.parameter_array(), K).matrix()
        fresh = taylor_jets(_fresh_program(m), x, ud, m.parameter_array(), K).matrix()
        np.testing.assert_array_equal(shared, fresh)
        assert not np.allclose(shared, ref)  # the variant's own parameters, not the cached model's


def test_rank_of_a_variant_is_its_own() -> None:
    base = get_machine("pm_dc")
    point = {v.name: v.nominal for v in base.states} | {v.name: v.nominal for v in base.inputs}
    for m in _variants(base, 3, seed=13):
        r = rank_at(m, point)
        g = generic_rank(m, parameters="model")
        assert r.rank <= g.rank <= m.n
        fresh = rank_at(dataclasses.replace(m, name=m.name + "_fresh"), point)  # another structure: compiled anew
        assert (fresh.rank, fresh.singular_values) == (r.rank, r.singular_values)


def test_program_cache_is_bounded() -> None:
    base = get_machine("pm_dc")
    size = program_for.cache.maxsize  # type: ignore[attr-defined]
    for k in range(size + 3):  # structurally distinct: the name is part of the structure
        program_for(dataclasses.replace(base, name=f"pm_dc_{k}"))
    assert len(program_for.cache) == size  # type: ignore[attr-defined]
