"""Symbolic results cached on the model's structure (issue 10): parameter variants share one derivation,
their numbers follow their own parameters, and the caches are bounded."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import sympy as sp

from driveobs.errors import AnalysisError
from driveobs.machines import get_machine
from driveobs.model import Model, Parameter, Variable
from driveobs.observability import conditions, determinant
from driveobs.observability.conditions import induction_conditions, observability_vector, unobservability_line
from driveobs.observability.determinant import rotor_frame_determinant
from driveobs.observability.matrix import ObservabilityMatrix, observability_matrix
from driveobs.structure import StructureCache, structure_cached, structure_key

WRSM_ROWS = "i_sa:0 i_sb:0 i_f:0 i_sa:1 i_sb:1"


def _variants(model: Model, n: int, seed: int) -> list[Model]:
    """``n`` copies of ``model`` with every parameter scaled by a random factor in [0.8, 1.2]."""
    rng = np.random.default_rng(seed)
    vals = model.parameter_values
    return [model.with_parameters(**{k: v * rng.uniform(0.8, 1.2) for k, v in vals.items()}) for _ in range(n)]


# ------------------------------------------------------------------------------------------------ the key
def test_key_ignores_values_and_sees_structure() -> None:
    m = get_machine("wrsm")
    same = [
        m.with_parameters(R_s=0.5, L_d=1e-3),
        dataclasses.replace(m, description="another text"),
        dataclasses.replace(m, states=tuple(dataclasses.replace(v, unit="x", nominal=7.0) for v in m.states)),
        get_machine("wrsm"),  # built again: other expression objects, same structure
    ]
    for other in same:
        assert structure_key(other) == structure_key(m)
    L_d = m.sym("L_d")
    different = [
        dataclasses.replace(m, name="wrsm_b"),
        dataclasses.replace(m, dynamics=(m.dynamics[0] + 0 * L_d + L_d * 0 + m.sym("i_sa") * L_d, *m.dynamics[1:])),
        dataclasses.replace(m, states=tuple(dataclasses.replace(v, angle=False) for v in m.states)),
        m.substitute({"L_q": "L_d"}),
    ]
    assert isinstance(m.flux, conditions.SynchronousFlux)
    different.append(dataclasses.replace(m, flux=dataclasses.replace(m.flux, psi_sq=2 * m.flux.psi_sq)))
    keys = {structure_key(o) for o in different}
    assert structure_key(m) not in keys and len(keys) == len(different)


def _rl(constraint: str, value: float = 2.0) -> Model:
    """``di/dt = (v - R i)/L`` with ``R`` under ``constraint``."""
    return Model.build(
        "rl",
        states=["i"],
        inputs=["v"],
        dynamics={"i": "(v - R*i)/L"},
        outputs=["i"],
        parameters=[Parameter("R", value, constraint=constraint), Parameter("L", 1e-3)],
    )


def test_a_sign_assumption_is_structure() -> None:
    assert structure_key(_rl("positive")) != structure_key(_rl("real"))  # steers sympy's simplifications
    assert structure_key(_rl("positive")) == structure_key(_rl("positive", 7.0))


# ------------------------------------------------------------------------------------- synchronous machines
def test_wrsm_variants_share_the_vector_and_follow_their_parameters() -> None:
    base = get_machine("wrsm")
    vec0 = observability_vector(base)
    misses = conditions._VECTORS.misses
    sig = {
        "i_sd": np.array([1.0, -2.0]),
        "i_sq": np.array([3.0, 0.5]),
        "i_f": np.array([4.0, 2.0]),
        "di_sd": np.array([10.0, 0.0]),
        "di_sq": np.array([-5.0, 1.0]),
        "di_f": np.array([1.0, 3.0]),
        "omega": np.array([50.0, -20.0]),
    }
    seen = set()
    for m in [base.with_parameters(L_d=1.1e-3), *_variants(base, 5, seed=3)]:
        vec = observability_vector(m)
        assert vec.model is m
        assert vec.psi_Od == vec0.psi_Od and vec.psi_Oq == vec0.psi_Oq  # one symbolic result ...
        assert vec.determinant is vec0.determinant  # ... derived once
        v = m.parameter_values
        out = vec.numeric()(sig)
        # the paper's vector, eq. psi_O of the WRSM, with this variant's values
        L_delta = v["L_d"] - v["L_q"]
        np.testing.assert_allclose(out["psi_Od"], L_delta * sig["i_sd"] + v["M_f"] * sig["i_f"], rtol=1e-12)
        np.testing.assert_allclose(out["psi_Oq"], (L_delta - v["M_f"] ** 2 / v["L_f"]) * sig["i_sq"], rtol=1e-12)
        seen.add(float(out["psi_Od"][0]))
    assert conditions._VECTORS.misses == misses  # no variant derived it again
    assert len(seen) == 6  # the numbers moved with the parameters


def test_spmsm_vector_is_the_magnet_flux_of_each_variant() -> None:
    base = get_machine("spmsm")
    sig = {"i_sd": np.array([0.0, 5.0]), "i_sq": np.array([10.0, -3.0]), "di_sd": np.zeros(2), "di_sq": np.zeros(2)}
    for m in _variants(base, 4, seed=11):
        out = observability_vector(m).numeric()(sig)
        np.testing.assert_allclose(out["psi_Od"], m.parameter_values["psi_r"], rtol=1e-12)
        np.testing.assert_allclose(out["psi_Oq"], 0.0, atol=1e-15)


def test_rotor_frame_determinant_is_derived_once_per_structure() -> None:
    base = get_machine("wrsm")
    d0 = rotor_frame_determinant(observability_matrix(base, WRSM_ROWS))
    misses = determinant._ROTOR_DETERMINANTS.misses
    for m in _variants(base, 3, seed=5):
        assert rotor_frame_determinant(observability_matrix(m, WRSM_ROWS)) is d0
    assert determinant._ROTOR_DETERMINANTS.misses == misses
    # the cached symbolic determinant evaluated at two variants' values gives their own numbers
    a, b = _variants(base, 2, seed=6)
    point = {
        s: sp.Rational(k + 2, 3)
        for k, s in enumerate(sorted(d0.free_symbols - set(base.sym(p) for p in base.parameter_names), key=str))
    }
    va = d0.xreplace(point).xreplace(a.numeric_substitution())
    vb = d0.xreplace(point).xreplace(b.numeric_substitution())
    assert va != vb


def test_a_hand_built_matrix_is_not_given_another_matrix_determinant() -> None:
    m = get_machine("spmsm")
    obs = observability_matrix(m, "i_sa:0 i_sb:0 i_sa:1 i_sb:1")
    d = determinant.determinant(obs)
    forged = ObservabilityMatrix(m, obs.rows, obs.functions, 2 * obs.matrix, obs.constant_inputs)
    assert sp.cancel(determinant.determinant(forged) - 16 * d) == 0  # det(2 M) = 2^4 det(M), derived afresh


def test_with_model_refuses_another_structure() -> None:
    vec = observability_vector(get_machine("wrsm"))
    with pytest.raises(AnalysisError, match="structure"):
        vec.with_model(get_machine("hesm"))


# ------------------------------------------------------------------------------------------ induction machine
def test_im_variants_share_the_conditions_and_follow_their_parameters() -> None:
    base = get_machine("im")
    c0 = induction_conditions(base)
    line0 = unobservability_line(c0)
    misses = (conditions._INDUCTION.misses, conditions._LINES.misses)
    rng = np.random.default_rng(2)
    sig = {n: rng.uniform(0.5, 2.0, 3) for n in (*base.state_names, *base.input_names)}
    for m in _variants(base, 4, seed=8):
        c = induction_conditions(m)
        assert c.model is m and c.omega_s == c0.omega_s and c.delta_y2 is c0.delta_y2
        line = unobservability_line(c)
        assert line is line0
        v = m.parameter_values
        out = c.numeric()(sig)
        k_r = v["M"] / v["L_r"]
        torque = 1.5 * v["p"] * k_r * (sig["psi_ra"] * sig["i_sb"] - sig["psi_rb"] * sig["i_sa"])
        np.testing.assert_allclose(out["T_m"], torque, rtol=1e-12)  # the model's own (physical) torque
        np.testing.assert_allclose(out["condition"], out["darctan"] + out["omega_s"], rtol=1e-12)
        T, psi = np.array([5.0, -8.0]), np.array([0.03, 0.05])
        np.testing.assert_allclose(line.omega_e(T, psi, v), -2 / 3 * v["R_r"] * T / (v["p"] * psi**2), rtol=1e-12)
        assert "delta_y2" not in c.numeric(determinant=False)(sig)
    assert (conditions._INDUCTION.misses, conditions._LINES.misses) == misses


def test_unobservability_line_names_a_missing_parameter() -> None:
    line = unobservability_line(induction_conditions(get_machine("im")))
    with pytest.raises(AnalysisError, match="R_r"):
        line.omega_e(1.0, 0.03, {"p": 4.0})


# ------------------------------------------------------------------------------------------------ bounded
def test_caches_are_bounded() -> None:
    base = get_machine("spmsm")
    for k in range(conditions.CACHE_SIZE + 4):  # structurally distinct: the name is part of the structure
        observability_vector(dataclasses.replace(base, name=f"spmsm_{k}"))
    assert len(conditions._VECTORS) == conditions.CACHE_SIZE
    before = len(conditions._VECTORS)
    for m in _variants(base, 50, seed=1):  # parameter variants of one structure add at most one entry
        observability_vector(m)
    assert len(conditions._VECTORS) <= before


def test_structure_cache_is_lru_and_bounded() -> None:
    cache: StructureCache[int] = StructureCache(3)
    for k in range(3):
        cache.get(k, lambda k=k: k * 10)
    assert cache.get(0, lambda: -1) == 0  # 0 is now the most recent
    cache.get(3, lambda: 30)  # drops 1, the least recently used
    assert 1 not in cache and 0 in cache and len(cache) == 3
    with pytest.raises(ZeroDivisionError):
        cache.get(4, lambda: 1 // 0)
    assert 4 not in cache and len(cache) == 3
    with pytest.raises(ValueError):
        StructureCache(0)


def test_structure_cached_decorator_shares_across_variants() -> None:
    calls: list[str] = []

    @structure_cached(maxsize=2)
    def derive(model: Model, tag: str) -> str:
        calls.append(model.name)
        return f"{model.name}:{tag}"

    base = get_machine("pm_dc")
    for m in _variants(base, 5, seed=4):
        assert derive(m, "a") == "pm_dc:a"
    assert calls == ["pm_dc"]
    renamed = [dataclasses.replace(base, name=f"dc{k}") for k in range(3)]
    for m in renamed:
        derive(m, "a")
    assert len(derive.cache) == 2  # type: ignore[attr-defined]


def test_variable_nominal_is_not_structure() -> None:
    m = get_machine("spmsm")
    states = tuple(Variable(v.name, v.unit, v.description, nominal=3.0, angle=v.angle) for v in m.states)
    assert structure_key(dataclasses.replace(m, states=states)) == structure_key(m)


def test_a_replaced_expression_does_not_read_the_cached_parts() -> None:
    vec = observability_vector(get_machine("wrsm"))
    _ = vec.magnitude2, vec.omega_O
    wrong = dataclasses.replace(vec, psi_Oq=vec.psi_Oq_c)
    assert sp.cancel(wrong.magnitude2 - (vec.psi_Od**2 + vec.psi_Oq_c**2)) == 0
    assert sp.cancel(wrong.magnitude2 - vec.magnitude2) != 0


# ------------------------------------------------------------------------------------------------ monitor
def test_monitor_of_a_variant_from_the_cache_equals_a_fresh_derivation() -> None:
    """The monitor set up for a parameter variant from the cache (derived for the base model) gives the
    numbers of a monitor derived afresh for that variant (renamed: another structure key), and not the base's."""
    from driveobs.monitor import MonitorConfig, ObservabilityMonitor

    base = get_machine("wrsm")
    variant = base.with_parameters(L_d=1.15e-3, M_f=5.0e-3, R_s=0.012)
    rng = np.random.default_rng(21)
    samples = [
        (
            {
                "i_sa": rng.uniform(-10, 10),
                "i_sb": rng.uniform(-10, 10),
                "i_f": rng.uniform(1, 5),
                "omega": rng.uniform(-50, 50),
                "theta": rng.uniform(-3, 3),
            },
            {"v_sa": rng.uniform(-5, 5), "v_sb": rng.uniform(-5, 5), "v_f": rng.uniform(0, 30)},
        )
        for _ in range(12)
    ]
    cfg = MonitorConfig(Ts=1e-4)

    def run(model: Model) -> dict[str, np.ndarray]:
        mon = ObservabilityMonitor(model, cfg)
        rows = [mon.update(k * cfg.Ts, x, u) for k, (x, u) in enumerate(samples)]
        return {key: np.array([r[key] for r in rows]) for key in rows[0]}

    out_base = run(base)
    warm = run(variant)  # from the base's derivation
    cold = run(dataclasses.replace(variant, name="wrsm_fresh"))
    assert warm.keys() == cold.keys() and {"psi_Od", "delta", "sigma_min"} <= set(warm)
    for key in warm:
        np.testing.assert_allclose(warm[key], cold[key], rtol=1e-9, atol=1e-12, equal_nan=True, err_msg=key)
    for key in ("psi_Od", "delta", "sigma_min"):
        assert not np.allclose(warm[key], out_base[key], rtol=1e-6, equal_nan=True), key
