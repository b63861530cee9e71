"""The observability engine on published observability / identifiability benchmarks.

Each model is written here as a driveobs model, with its unknown parameters as constant states
(``analyze(..., unknown=...)``). The expected answer is the published one (cited at each model) and, where
a parameter is not identifiable, it is *proved* in the test, independently of the engine: the stated
symmetry (a scaling ``x_i -> lambda^{c_i} x_i``) leaves the outputs and the dynamics invariant, so the rank
is at most ``n`` minus the number of symmetries; the engine must find exactly that rank and name exactly
the coordinates that the symmetries move. Each answers in a second or so.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import numpy as np
import pytest
import sympy as sp

from driveobs import Model, Parameter
from driveobs.machines import get_machine
from driveobs.observability.rank import rank_at
from driveobs.studies.analyze import analyze


def _model(
    name: str,
    states: list[str],
    dyn: dict[str, str],
    outs: dict[str, str],
    params: dict[str, float],
    inputs: tuple[str, ...] = (),
) -> Model:
    return Model.build(
        name,
        states=states,
        inputs=list(inputs),
        dynamics=dyn,
        outputs=outs,
        parameters=[Parameter(p, v) for p, v in params.items()],
    )


def _assert_symmetry(model: Model, scaling: dict[str, int]) -> None:
    """``x_i -> lambda^{c_i} x_i`` maps solutions to solutions with the same outputs (exact, symbolic)."""
    lam = sp.Symbol("lambda_", positive=True)
    aug = model
    sub = {aug.sym(k): lam**c * aug.sym(k) for k, c in scaling.items()}
    for v, f in zip(aug.states, aug.f):
        c = scaling.get(v.name, 0)
        assert sp.simplify(f.xreplace(sub) - lam**c * f) == 0, v.name
    for o in aug.outputs:
        assert sp.simplify(o.expr.xreplace(sub) - o.expr) == 0, o.name


def _numeric_rank(model: Model, seed: int = 5) -> int:
    """Second, independent method: the float rank (SVD) at a random real point, inputs time-varying."""
    rng = np.random.default_rng(seed)
    point = {v.name: float(rng.uniform(0.6, 1.4)) for v in model.states + model.inputs}
    for v in model.inputs:
        for k in range(1, model.n):
            point[f"d{v.name}" if k == 1 else f"d{k}{v.name}"] = float(rng.uniform(-1, 1))
    return rank_at(model, point, tol=1e-8).rank


# ------------------------------------------------------------------------------------------- models
def lotka_volterra() -> Model:
    """Prey x measured, predator z not: the classical predator scaling z -> lambda z, b -> b/lambda."""
    return _model(
        "lotka_volterra",
        ["x", "z"],
        {"x": "a*x - b*x*z", "z": "-c*z + d*x*z"},
        {"y": "x"},
        {"a": 1.0, "b": 0.4, "c": 0.8, "d": 0.3},
    )


def seir() -> Model:
    """SEIR with a reported fraction k of the infectious (y = k I); Tuncer & Le, "Structural and practical
    identifiability analysis of outbreak models", Math. Biosci. 299 (2018): with the population size not
    known, beta and k are not identifiable (scaling of S, E, I); sigma and gamma are (locally)."""
    return _model(
        "seir",
        ["S", "E", "I"],
        {"S": "-beta*S*I", "E": "beta*S*I - sigma*E", "I": "sigma*E - gamma*I"},
        {"y": "k*I"},
        {"beta": 0.5, "sigma": 0.3, "gamma": 0.2, "k": 0.1},
    )


def two_compartment(elimination_both: bool) -> Model:
    """Linear two-compartment model, input and output in compartment 1 (Cobelli & DiStefano, "Parameter
    and structural identifiability concepts and ambiguities", Am. J. Physiol. 239 (1980) R7-R24; Godfrey,
    Compartmental Models and Their Application, 1983): with elimination from compartment 1 only the rate
    constants are identifiable; with elimination from both, the transfer function gives three
    combinations of four rate constants, and none of them is identifiable."""
    dyn = {"x1": "-(k01 + k21)*x1 + k12*x2 + u", "x2": "k21*x1 - (k12 + k02)*x2"}
    params = {"k01": 0.3, "k21": 0.5, "k12": 0.4, "k02": 0.2}
    if not elimination_both:
        dyn["x2"] = "k21*x1 - k12*x2"
        del params["k02"]
    return _model("two_compartment", ["x1", "x2"], dyn, {"y": "x1"}, params, inputs=("u",))


def pharmacokinetic() -> Model:
    """Demignot & Domurado (1987), the pharmacokinetic benchmark of SIAN (Hong, Ovchinnikov, Pogudin, Yap,
    Bioinformatics 35 (2019) 2873) and StructuralIdentifiability.jl: all seven parameters identifiable
    from y = x1."""
    return _model(
        "pharmacokinetic",
        ["x1", "x2", "x3", "x4"],
        {
            "x1": "a1*(x2 - x1) - (ka*n*x1)/(kc*ka + kc*x3 + ka*x1)",
            "x2": "a2*(x1 - x2)",
            "x3": "b1*(x4 - x3) - (kc*n*x3)/(kc*ka + kc*x3 + ka*x1)",
            "x4": "b2*(x3 - x4)",
        },
        {"y": "x1"},
        {"a1": 0.3, "a2": 0.5, "ka": 1.1, "kc": 0.9, "n": 0.7, "b1": 0.4, "b2": 0.6},
    )


def goodwin() -> Model:
    """The Goodwin oscillator of the SIAN / StructuralIdentifiability.jl benchmarks (y = x1): alpha and gama
    are not identifiable (scalings of x2, x3, alpha and of x3, gama); b, c, beta, delta, sigma are."""
    return _model(
        "goodwin",
        ["x1", "x2", "x3", "x4"],
        {
            "x1": "-b*x1 + 1/(c + x4)",
            "x2": "alpha*x1 - beta*x2",
            "x3": "gama*x2 - delta*x3",
            "x4": "sigma*x4*(gama*x2 - delta*x3)/x3",
        },
        {"y": "x1"},
        {"b": 0.3, "c": 1.2, "alpha": 0.8, "beta": 0.5, "gama": 0.7, "delta": 0.4, "sigma": 0.9},
    )


def hiv_immune() -> Model:
    """HIV with immune response (Wodarz & Nowak, Proc. R. Soc. B 266 (1999); the "HIV" benchmark of SIAN and
    StructuralIdentifiability.jl), outputs w and z: 15 states with the parameters; b, d, h and a, u are
    identifiable, lm, beta, k, c, q are not (two scaling symmetries)."""
    return _model(
        "hiv_immune",
        ["x", "y", "v", "w", "z"],
        {
            "x": "lm - d*x - beta*x*v",
            "y": "beta*x*v - a*y",
            "v": "k*y - u*v",
            "w": "c*x*y*w - c*q*y*w - b*w",
            "z": "c*q*y*w - h*z",
        },
        {"y1": "w", "y2": "z"},
        dict(lm=1.1, d=0.3, beta=0.7, a=0.4, k=1.3, u=0.6, c=0.9, q=0.45, b=0.35, h=0.25),
    )


def hiv_xia_moog() -> Model:
    """Xia & Moog, "Identifiability of nonlinear systems with application to HIV/AIDS models", IEEE TAC 48
    (2003) 330: healthy cells x1 and virus x3 measured; all six parameters identifiable."""
    return _model(
        "hiv_xia_moog",
        ["x1", "x2", "x3"],
        {"x1": "lm - d*x1 - beta*x1*x3", "x2": "beta*x1*x3 - a*x2", "x3": "k*x2 - u*x3"},
        {"y1": "x1", "y2": "x3"},
        dict(lm=1.1, d=0.3, beta=0.7, a=0.4, k=1.3, u=0.6),
    )


def pendulum() -> Model:
    """A damped pendulum measured by its angle: g and l enter only as g/l (a scaling g, l -> lambda)."""
    return _model(
        "pendulum",
        ["theta", "w"],
        {"theta": "w", "w": "-(g/l)*sin(theta) - b*w"},
        {"y": "theta"},
        {"g": 9.81, "l": 0.5, "b": 0.1},
    )


def two_mass_drive() -> Model:
    """Two-mass drive (motor, elastic shaft, load), motor speed measured (Szabat & Orlowska-Kowalska, IEEE
    TIE 54 (2007) 1193): shaft torque, load speed and load torque observable; with the load inertia and the
    shaft stiffness unknown as well, still observable."""
    return _model(
        "two_mass",
        ["w1", "ts", "w2", "tl"],
        {"w1": "(T - ts)/J1", "ts": "ks*(w1 - w2)", "w2": "(ts - tl)/J2", "tl": "0"},
        {"y": "w1"},
        {"J1": 0.01, "J2": 0.02, "ks": 300.0},
        inputs=("T",),
    )


CASES = [
    # model, unknown parameters, expected rank, expected unobservable coordinates, scalings (proved)
    (lotka_volterra, "a b c d", 5, {"z", "b"}, [{"z": -1, "b": 1}]),
    (seir, "beta sigma gamma k", 6, {"S", "E", "I", "beta", "k"}, [{"S": 1, "E": 1, "I": 1, "beta": -1, "k": -1}]),
    (lambda: two_compartment(False), "k01 k21 k12", 5, set(), []),
    (lambda: two_compartment(True), "k01 k21 k12 k02", 5, {"x2", "k01", "k21", "k12", "k02"}, []),
    (pharmacokinetic, "a1 a2 ka kc n b1 b2", 11, set(), []),
    (
        goodwin,
        "b c alpha beta gama delta sigma",
        9,
        {"x2", "x3", "alpha", "gama"},
        [{"x2": 1, "x3": 1, "alpha": 1}, {"x3": 1, "gama": 1}],
    ),
    (
        hiv_immune,
        "lm d beta a k u c q b h",
        13,
        {"x", "y", "v", "lm", "beta", "k", "c", "q"},
        [{"v": 1, "beta": -1, "k": 1}, {"x": 1, "y": 1, "v": 1, "lm": 1, "beta": -1, "c": -2, "q": 1}],
    ),
    (hiv_xia_moog, "lm d beta a k u", 9, set(), []),
    (pendulum, "g l b", 4, {"g", "l"}, [{"g": 1, "l": 1}]),
    (two_mass_drive, "J2 ks", 6, set(), []),
]
IDS = [
    "lotka_volterra",
    "seir",
    "compartment",
    "compartment_2_eliminations",
    "pharmacokinetic",
    "goodwin",
    "hiv_immune",
    "hiv_xia_moog",
    "pendulum",
    "two_mass_drive",
]


@pytest.mark.parametrize("make, unknown, rank, unobservable, scalings", CASES, ids=IDS)
def test_published_benchmark(
    make: Callable[[], Model], unknown: str, rank: int, unobservable: set[str], scalings: list[dict[str, int]]
) -> None:
    model = make()
    a = analyze(model, unknown=unknown.split(), budget=0)
    aug = a.model
    for s in scalings:  # the published non-identifiability, proved without the engine
        _assert_symmetry(aug, s)
    assert a.generic.rank == rank and a.generic.method == "exact mod P"
    assert _numeric_rank(aug) == rank  # an independent method agrees
    assert a.kernel is not None and set(a.kernel.unobservable) == unobservable
    data = a.to_json()
    kernel = data["kernel"]
    assert isinstance(kernel, dict)
    params = set(unknown.split())
    assert set(kernel["unidentifiable_parameters"]) == unobservable & params
    assert set(kernel["identifiable_parameters"]) == params - unobservable
    assert set(kernel["unobservable_states"]) == unobservable - params
    # each proved scaling is among the symmetries the engine recognised
    for s in scalings:
        assert any(all(f"{k} -> {k}*lambda" in t for k in s) for t in a.kernel.symmetries), (s, a.kernel.symmetries)
    text = a.to_text()
    assert f"generic rank {rank} of {aug.n}" in text
    if unobservable & params:
        assert "unidentifiable parameters: " in text


def test_identifiable_combinations_of_the_scalings() -> None:
    """The invariants of the recognised scalings are the identifiable combinations (b z for Lotka-Volterra,
    g/l for the pendulum)."""
    lv = analyze(lotka_volterra(), unknown=["a", "b", "c", "d"], budget=0)
    assert lv.kernel is not None
    combos = [sp.sympify(c) for c in lv.kernel.combinations]
    z, b = sp.symbols("z b")
    assert len(combos) == 1 and sp.simplify(combos[0] - z * b) == 0
    pd = analyze(pendulum(), unknown=["g", "l", "b"], budget=0)
    assert pd.kernel is not None
    g, l = sp.symbols("g l")
    (c,) = [sp.sympify(c) for c in pd.kernel.combinations]
    assert sp.simplify(c - g / l) == 0 or sp.simplify(c - l / g) == 0


def test_induction_machine_has_one_redundant_electrical_parameter() -> None:
    """Slemon, "Modelling of induction machines for electric drives", IEEE TIA 25 (1989) 1126: of the
    T-equivalent circuit's R_s, R_r, L_s, L_r, M only four combinations are seen at the stator terminals
    (the rotor flux scale is arbitrary: the inverse-Gamma circuit); sensorless, the pole-pair number,
    inertia and load torque enter through p/T_r and J/T_r^2 only."""
    m = get_machine("im")
    a = analyze(m, unknown=list(m.parameter_names), budget=0)
    assert a.generic.rank == 11 and a.kernel is not None and a.kernel.dimension == 2
    _assert_symmetry(a.model, {"psi_ra": 1, "psi_rb": 1, "R_r": 2, "L_r": 2, "M": 1})
    _assert_symmetry(a.model, {"T_r": 1, "p": 1, "J": 2})
    assert set(a.kernel.unobservable) == {"psi_ra", "psi_rb", "T_r", "R_r", "L_r", "M", "p", "J"}
    assert {"R_s", "L_s"} <= set(a.to_json()["kernel"]["identifiable_parameters"])  # type: ignore[index]


@pytest.mark.parametrize("name, unknown", [("spmsm", "R_s L_0 psi_r"), ("ipmsm", "R_s L_d L_q psi_r")])
def test_pmsm_parameters_identifiable_with_time_varying_inputs(name: str, unknown: str) -> None:
    """With time-varying voltages (generic inputs) the stator resistance, the inductances and the magnet
    flux of a PMSM are identifiable together with speed and angle from the currents (e.g. Ichikawa et al.,
    IEEE TIE 53 (2006) 363, who identify them on line); with constant inputs they are not all."""
    a = analyze(get_machine(name), unknown=unknown.split(), budget=0)
    assert a.generic.observable and a.kernel is not None and a.kernel.dimension == 0
    assert _numeric_rank(a.model) == a.model.n


# ------------------------------------------------------------------------------ identities of functions
def _identity_model(expr: str) -> Model:
    return _model("identity", ["x1", "x2"], {"x1": expr, "x2": "0"}, {"y": "x1"}, {"p": 1.3, "k": 0.5})


@pytest.mark.parametrize(
    "expr",
    [
        "-k*x1 + exp(x2 + p) - exp(x2)*exp(p)",
        "-k*x1 + sin(x2 + p) - sin(x2)*cos(p) - cos(x2)*sin(p)",
        "-k*x1 + x2*(log(x2*p) - log(x2) - log(p))",
        "-k*x1 + cos(x2)**2 + sin(x2)**2 - 1",
        "-k*x1 + exp(2*x2) - exp(x2)**2",
        "-k*x1 + cos(2*x2) - 2*cos(x2)**2 + 1",
    ],
)
def test_identities_between_functions_are_respected(expr: str) -> None:
    """Each model is dx1/dt = -k x1 in disguise: rank 2 of 4, x2 and p unobservable, determinant 0."""
    a = analyze(_identity_model(expr), unknown=["p", "k"])
    assert a.generic.rank == 2 and a.kernel is not None
    assert set(a.kernel.unobservable) == {"x2", "p"}
    assert a.determinant == 0
    text = a.to_text()
    assert "generic rank 2 of 4 (NOT observable)" in text and not re.search(r"\b(zoo|nan|oo)\b", text)
    assert _numeric_rank(a.model) == 2


def test_pendulum_with_squared_cosine_gets_a_finite_singular_set() -> None:
    """cos(theta)^2 used to end in a sympy PolynomialError; measured by w cos(theta)^2, the pendulum is
    observable except where cos(theta) = 0."""
    m = _model(
        "pendulum_c2",
        ["theta", "w"],
        {"theta": "w", "w": "-g*sin(theta) - b*w"},
        {"y": "w*cos(theta)**2"},
        {"g": 9.81, "b": 0.1},
    )
    a = analyze(m)
    assert a.generic.rank == 2 and a.determinant is not None and a.determinant != 0
    assert "cos(theta) = 0" in a.conditions
    assert not any(re.search(r"\b(zoo|nan|oo)\b", c) for c in a.conditions)
