"""The observability vector derived from a model's declared flux linkages ([flux] table, driveobs.flux).

The vector, the WRSM factor k and the determinant predicted from the flux linkages are checked against the
engine's determinant at random exact points: for every library synchronous machine, for a user's SPMSM whose
magnet flux is called ``psi_m``, and for saturated (nonlinear) flux linkages, brushless and wound.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
import sympy as sp

from driveobs.errors import AnalysisError, ModelError
from driveobs.flux import InductionRoles, SynchronousFlux
from driveobs.machines import MACHINES, get_machine
from driveobs.model import Model, Parameter, Variable
from driveobs.modelfile import model_from_toml, model_to_toml
from driveobs.observability.conditions import (
    NO_FLUX_REASON,
    induction_conditions,
    observability_vector,
    wrsm_approximation_factor,
)
from driveobs.observability.determinant import rotor_frame_determinant
from driveobs.observability.matrix import observability_matrix

SYNCHRONOUS = ["wrsm", "hesm", "ipmsm", "spmsm", "syrm"]
I_SD, I_SQ, I_F = (sp.Symbol(n, real=True) for n in ("i_sd", "i_sq", "i_f"))


def _rows(m: Model) -> str:
    return "i_sa:0 i_sb:0 i_f:0 i_sa:1 i_sb:1" if "i_f" in m.state_names else "i_sa:0 i_sb:0 i_sa:1 i_sb:1"


def _random_points(expr: sp.Expr, m: Model, seed: int, count: int = 4) -> list[dict[sp.Symbol, sp.Expr]]:
    """Random positive rational values of every free symbol of ``expr`` (parameters included)."""
    rnd = random.Random(seed)
    syms = sorted(expr.free_symbols, key=str)
    return [{s: sp.Rational(rnd.randint(1, 97), rnd.randint(1, 97)) for s in syms} for _ in range(count)]


def _user_spmsm() -> Model:
    """The library SPMSM as a user would write it: magnet flux ``psi_m``, inductance ``L_s``, read from TOML."""
    text = model_to_toml(get_machine("spmsm")).replace("psi_r", "psi_m").replace("L_0", "L_s")
    return model_from_toml(text.replace('name = "spmsm"', 'name = "my_spmsm"'), source="my_spmsm.toml")


def _model_from_flux(
    name: str,
    psi_sd: sp.Expr,
    psi_sq: sp.Expr,
    rotor: list[tuple[str, sp.Expr]],
    params: list[tuple[str, float]],
    *,
    via_toml: bool = True,
) -> Model:
    """A user's synchronous machine written from its flux linkages, ``V = R I + dPhi/dt`` in the stationary
    frame (``Phi_s = R(theta) psi_dq(R(theta)^T i_s, i_r)``), with a [flux] table, through a TOML file
    (``via_toml``; the wound rotor's expressions exceed the model files' size limit)."""
    i_sa, i_sb, omega, theta = (sp.Symbol(n, real=True) for n in ("i_sa", "i_sb", "omega", "theta"))
    R = sp.Matrix([[sp.cos(theta), -sp.sin(theta)], [sp.sin(theta), sp.cos(theta)]])
    idq = R.T * sp.Matrix([i_sa, i_sb])
    sub = {I_SD: idq[0], I_SQ: idq[1]}
    rotor_names = [n for n, _ in rotor]
    cur = [i_sa, i_sb, *(sp.Symbol(n, real=True) for n in rotor_names)]
    phi = sp.Matrix([*(R * sp.Matrix([psi_sd, psi_sq]).xreplace(sub)), *(e.xreplace(sub) for _, e in rotor)])
    V = sp.Matrix([sp.Symbol(n, real=True) for n in ["v_sa", "v_sb", *(f"v_{n}" for n in rotor_names)]])
    res = sp.diag(*[sp.Symbol("R_s", positive=True)] * 2, *(sp.Symbol(f"R_{n}", positive=True) for n in rotor_names))
    didt = phi.jacobian(cur).LUsolve(V - res * sp.Matrix(cur) - omega * phi.diff(theta))
    states = ["i_sa", "i_sb", *rotor_names]
    dyn: dict[str, sp.Expr] = {n: didt[k] for k, n in enumerate(states)}
    dyn.update({"omega": sp.Integer(0), "theta": omega})
    m = Model.build(
        name,
        states=[*states, "omega", Variable("theta", "rad", angle=True)],
        inputs=[str(v) for v in V],
        dynamics=dyn,
        outputs=states,
        parameters=[Parameter(n, v, constraint="positive") for n, v in params],
        flux={
            "kind": "synchronous",
            "stator": ["i_sa", "i_sb"],
            "angle": "theta",
            "speed": "omega",
            "psi_sd": psi_sd,
            "psi_sq": psi_sq,
            "rotor": dict(rotor),
        },
    )
    return model_from_toml(model_to_toml(m), source=f"{name}.toml") if via_toml else m


def _engine_determinant_at(m: Model, seed: int) -> list[tuple[sp.Expr, dict[sp.Symbol, sp.Expr]]]:
    """The engine's determinant (rows currents and first stator-current derivatives) evaluated exactly at
    random points and three angles on the unit circle, with the rotor-frame signals of each point."""
    vec = observability_vector(m)
    M = observability_matrix(m, _rows(m)).matrix.applyfunc(sp.expand_trig)
    f = m.f.applyfunc(sp.expand_trig)
    th, w = m.sym("theta"), m.sym("omega")
    rnd = random.Random(seed)
    out = []
    J = sp.Matrix([[0, -1], [1, 0]])
    for c, s in ((1, 0), (sp.Rational(3, 5), sp.Rational(4, 5)), (sp.Rational(-5, 13), sp.Rational(12, 13))):
        vals = {p.symbol: sp.Rational(rnd.randint(1, 97), rnd.randint(1, 97)) for p in m.parameters}
        vals.update({x: sp.Rational(rnd.randint(-97, 97), rnd.randint(1, 97)) for x in m.x if x != th})
        vals.update({u: sp.Rational(rnd.randint(-97, 97), rnd.randint(1, 97)) for u in m.u})
        trig = {sp.cos(th): c, sp.sin(th): s}
        det = sp.cancel(M.xreplace(trig).xreplace(vals).det())
        fv = f.xreplace(trig).xreplace(vals)
        R = sp.Matrix([[c, -s], [s, c]])
        idq = R.T * sp.Matrix([vals[m.sym("i_sa")], vals[m.sym("i_sb")]])
        didq = R.T * sp.Matrix(fv[:2]) - vals[w] * J * idq
        d = vec.symbols
        sig: dict[sp.Symbol, sp.Expr] = {
            d["i_sd"]: idq[0],
            d["i_sq"]: idq[1],
            d["di_sd"]: didq[0],
            d["di_sq"]: didq[1],
            w: vals[w],
        }
        sig.update({p.symbol: vals[p.symbol] for p in m.parameters})
        for n in vec.flux.rotor_currents:
            sig[d[n]] = vals[m.sym(n)]
            sig[d[f"d{n}"]] = fv[m.state_names.index(n)]
        out.append((det, sig))
    return out


# ------------------------------------------------------------------------------------ library machines
@pytest.mark.parametrize("name", SYNCHRONOUS)
def test_flux_determinant_is_the_engines_rotor_frame_determinant(name: str) -> None:
    """The determinant predicted from the declared flux linkages equals the engine's, exactly."""
    m = get_machine(name)
    vec = observability_vector(m)
    engine = rotor_frame_determinant(observability_matrix(m, _rows(m)))
    diff = m.expand(engine - vec.determinant)
    for pt in _random_points(diff, m, seed=11):
        assert sp.cancel(diff.xreplace(pt)) == 0


@pytest.mark.parametrize("name", ["ipmsm", "spmsm", "syrm"])
def test_brushless_determinant_is_psi_O_squared_times_omega_minus_omega_O(name: str) -> None:
    """Delta = (|Psi_O|^2 omega - (Psi_Od dPsi_Oq - Psi_Oq dPsi_Od)) / det(L_dq) (k = 1)."""
    m = get_machine(name)
    vec = observability_vector(m)
    engine = rotor_frame_determinant(observability_matrix(m, _rows(m)))
    identity = engine - (vec.magnitude2 * m.sym("omega") - vec.cross_rate) / vec.inductance_det
    for pt in _random_points(identity, m, seed=5):
        assert sp.cancel(identity.xreplace(pt)) == 0
    assert vec.approximation_factor == 1


@pytest.mark.parametrize("name", ["wrsm", "hesm"])
def test_wound_rotor_determinant_vanishes_at_k_omega_O(name: str) -> None:
    """Delta = D (omega - k omega_O) with k derived from the flux linkages, and for these linear machines
    k = |Psi_O|^2 / (Psi_O . Psi_O'), Psi_O' the vector with the field current (not its flux) held fixed."""
    m = get_machine(name)
    vec = observability_vector(m)
    engine = rotor_frame_determinant(observability_matrix(m, _rows(m)))
    D, _ = vec.D_N
    k = wrsm_approximation_factor(vec)
    identity = engine - D * (m.sym("omega") - k * vec.omega_O)
    for pt in _random_points(identity, m, seed=3):
        assert sp.cancel(identity.xreplace(pt)) == 0
    dot = vec.psi_Od * vec.psi_Od_c + vec.psi_Oq * vec.psi_Oq_c
    assert sp.cancel(k - vec.magnitude2 / dot) == 0
    assert k != 1


def test_vector_of_the_paper_from_the_flux_linkages() -> None:
    """The paper's definition follows from the flux linkages: WRSM Psi_Oq = (L_Delta - M_f^2/L_f) i_sq."""
    m = get_machine("hesm")
    vec = observability_vector(m)
    L_d, L_q, M_f, L_f, psi_r = m.syms("L_d L_q M_f L_f psi_r")
    assert sp.cancel(vec.psi_Od - ((L_d - L_q) * I_SD + M_f * I_F + psi_r)) == 0
    assert sp.cancel(vec.psi_Oq - (L_d - L_q - M_f**2 / L_f) * I_SQ) == 0


# ------------------------------------------------------------------------------------- a user's models
def test_user_spmsm_with_psi_m_gets_its_own_vector() -> None:
    """The issue's case: magnet flux called psi_m, inductance L_s. Psi_O = (psi_m, 0) and the identity holds."""
    m = _user_spmsm()
    assert isinstance(m.flux, SynchronousFlux) and "psi_r" not in m.parameter_names
    vec = observability_vector(m)
    assert vec.psi_Od == m.sym("psi_m") and vec.psi_Oq == 0
    out = vec.numeric()(
        {"i_sd": np.zeros(3), "i_sq": np.ones(3), "di_sd": np.zeros(3), "di_sq": np.zeros(3), "omega": np.full(3, 5.0)}
    )
    np.testing.assert_allclose(out["psi_Od"], m.parameter("psi_m").value)
    np.testing.assert_allclose(out["omega_minus_omega_O"], 5.0)
    engine = rotor_frame_determinant(observability_matrix(m, _rows(m)))
    identity = engine - (vec.magnitude2 * m.sym("omega") - vec.cross_rate) / vec.inductance_det
    for pt in _random_points(identity, m, seed=2):
        assert sp.cancel(identity.xreplace(pt)) == 0
    assert sp.cancel(engine - m.sym("psi_m") ** 2 / m.sym("L_s") ** 2 * m.sym("omega")) == 0


def test_saturated_ipmsm_flux_determinant_is_the_engines() -> None:
    """Nonlinear flux linkages (cubic d-axis, saturating q-axis): the same derivation, exact at random points;
    the brushless identity with the incremental inductance holds too."""
    L_d, L_q, psi_m, a, b = (sp.Symbol(n, positive=True) for n in ("L_d", "L_q", "psi_m", "a", "b"))
    m = _model_from_flux(
        "sat_ipmsm",
        psi_m + L_d * I_SD + a * I_SD**3,
        L_q * I_SQ / (1 + b * I_SQ**2),
        [],
        [("L_d", 1e-3), ("L_q", 2e-3), ("psi_m", 0.05), ("a", 1e-6), ("b", 1e-4), ("R_s", 0.1)],
    )
    vec = observability_vector(m)
    assert vec.psi_Od.has(a) and vec.psi_Oq.has(b)  # the saturation enters the vector
    for det, sig in _engine_determinant_at(m, seed=1):
        assert sp.cancel(vec.determinant.xreplace(sig) - det) == 0
        brushless = (vec.magnitude2 * m.sym("omega") - vec.cross_rate) / vec.inductance_det
        assert sp.cancel(brushless.xreplace(sig) - det) == 0
        assert det != 0


def test_saturated_wound_rotor_flux_determinant_is_the_engines() -> None:
    """A wound rotor with a common saturating term a/4 (i_sd + i_f)^4 in the co-energy: the flux-derived
    determinant is exact, and Delta vanishes at omega = k omega_O with k derived from the flux linkages."""
    L_d, L_q, L_f, M_f, a = (sp.Symbol(n, positive=True) for n in ("L_d", "L_q", "L_f", "M_f", "a"))
    W = L_d * I_SD**2 / 2 + L_q * I_SQ**2 / 2 + L_f * I_F**2 / 2 + M_f * I_SD * I_F + a * (I_SD + I_F) ** 4 / 4
    m = _model_from_flux(
        "sat_wrsm",
        sp.diff(W, I_SD),
        sp.diff(W, I_SQ),
        [("i_f", sp.diff(W, I_F))],
        [("L_d", 1e-3), ("L_q", 2e-3), ("L_f", 0.8), ("M_f", 5e-3), ("a", 1e-6), ("R_s", 0.1), ("R_i_f", 5.0)],
        via_toml=False,
    )
    vec = observability_vector(m)
    w = m.sym("omega")
    for det, sig in _engine_determinant_at(m, seed=4):
        assert det != 0 and sp.cancel(vec.determinant.xreplace(sig) - det) == 0
        # D and N at the point; k = -N/(D omega_O) puts the zero of Delta at omega = k omega_O
        D = sp.diff(vec.determinant, w).xreplace(sig)
        N = vec.determinant.xreplace({**sig, w: 0})
        k = -N * vec.magnitude2.xreplace(sig) / (D * vec.cross_rate.xreplace(sig))
        assert sp.cancel(D * (sig[w] - k * vec.omega_O.xreplace(sig)) - det) == 0


def test_model_without_flux_is_refused_with_the_reason() -> None:
    text = model_to_toml(get_machine("ipmsm"))
    bare = model_from_toml(text[: text.index("[flux]")], source="bare.toml")
    assert bare.flux is None
    with pytest.raises(AnalysisError, match=r"needs the model's rotor-frame flux linkages \(a \[flux\] table") as e:
        observability_vector(bare)
    assert "determinant and the numeric measure are used instead" in str(e.value)
    assert NO_FLUX_REASON in str(e.value)
    # and the induction conditions likewise
    im = model_to_toml(get_machine("im"))
    with pytest.raises(AnalysisError, match=r"\[flux\] table of kind 'induction'"):
        induction_conditions(model_from_toml(im[: im.index("[flux]")], source="im.toml"))


# ------------------------------------------------------------------------------------- the [flux] table
@pytest.mark.parametrize("name", sorted(MACHINES))
def test_every_library_model_round_trips_with_its_flux(name: str) -> None:
    m = get_machine(name)
    again = model_from_toml(model_to_toml(m), source=f"{name}.toml")
    assert again == m and again.flux == m.flux


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (('speed = "omega"', 'speed = "w"'), r"x\.toml: \[flux\] names 'w', which is not a state"),
        (('psi_sd = "psi_r + i_sd*L_0"', 'psi_sd = "psi_r + i_sa*L_0"'), r"psi_sd uses the state 'i_sa'"),
        (('psi_sq = "i_sq*L_0"', 'psi_sq = "i_sq*L_x"'), r"\[flux\] psi_sq.*'L_x'"),
        (('kind = "synchronous"', 'kind = "dc"'), r"kind must be 'synchronous' or 'induction'"),
        (('angle = "theta"', 'angle = "theta"\nsped = "omega"'), r"unknown key 'sped'"),
        (('angle = "theta"', 'angle = "omega"'), r"gives the state 'omega' two roles"),
        (('psi_sq = "i_sq*L_0"\n', ""), r"needs 'psi_sq'"),
    ],
)
def test_bad_flux_tables_are_refused_naming_the_file_and_key(edit: tuple[str, str], message: str) -> None:
    text = model_to_toml(get_machine("spmsm"))
    assert edit[0] in text
    with pytest.raises(ModelError, match=message):
        model_from_toml(text.replace(*edit), source="x.toml")


def test_rotor_frame_names_may_not_be_model_symbols() -> None:
    text = model_to_toml(get_machine("spmsm")).replace("L_0", "i_sd")
    with pytest.raises(ModelError, match="rotor-frame stator current"):
        model_from_toml(text, source="x.toml")


def test_flux_follows_substitution_and_expansion() -> None:
    im = get_machine("im")
    assert isinstance(im.flux, InductionRoles)
    expanded = im.expand_derived()
    assert isinstance(expanded.flux, InductionRoles) and not expanded.flux.torque.has(im.sym("k_r"))
    he = get_machine("hesm").substitute({"psi_r": 0}, name="wrsm_again")
    vec, ref = observability_vector(he), observability_vector(get_machine("wrsm"))
    assert sp.cancel(vec.psi_Od - ref.psi_Od) == 0 and sp.cancel(vec.psi_Oq - ref.psi_Oq) == 0


def test_induction_roles_give_tau_r_from_the_dynamics() -> None:
    """tau_r is read from the rotor-flux dynamics; a model whose flux damping depends on the state is
    refused instead of being misread."""
    for name in ("im", "im_scaled", "im_plant", "im_paper"):
        cond = induction_conditions(get_machine(name))
        assert cond.tau_r == get_machine(name).sym("tau_r")
    text = model_to_toml(get_machine("im"))
    bad = text.replace('psi_ra = "', 'psi_ra = "-omega_e**2*psi_ra + ', 1)
    assert bad != text
    with pytest.raises(AnalysisError, match=r"not of the form of eq\. ss_im"):
        induction_conditions(model_from_toml(bad, source="bad.toml"))


@pytest.mark.parametrize(
    ("text_edit", "message"),
    [
        (("[flux.rotor]\ni_f = ", "[flux.rotor]\ni_x = "), r"\[flux\] names 'i_x', which is not a state"),
        (('stator = ["i_sa", "i_sb"]', 'stator = ["i_sa"]'), r"stator must be a list of two state names"),
        (('angle = "theta"', "angle = 3"), r"\[flux\] angle must be a state name"),
    ],
)
def test_bad_rotor_circuits_and_roles_are_refused(text_edit: tuple[str, str], message: str) -> None:
    text = model_to_toml(get_machine("wrsm"))
    assert text_edit[0] in text
    with pytest.raises(ModelError, match=message):
        model_from_toml(text.replace(*text_edit), source="w.toml")


def test_bad_induction_roles_are_refused() -> None:
    text = model_to_toml(get_machine("im"))
    i = text.index("torque = ")
    bad = text[:i] + 'torque = "p*q*psi_ra"\n' + text[text.index("\n", i) + 1 :]
    with pytest.raises(ModelError, match=r"torque.*'q'"):
        model_from_toml(bad, source="i.toml")
    with pytest.raises(ModelError, match=r"\[flux\] must be a table"):
        model_from_toml("flux = 3\n" + text[: text.index("[flux]")], source="i.toml")
