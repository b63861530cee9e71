"""Limits of the observability engine: the generic rank comes first and fast, the symbolic stage stops at
its time budget or its size limit and says which, absurd orders and sizes are refused, a point outside the
model's domain is named, nothing is silently dropped (issue 8, section 1 and 2; issue 9, section 7)."""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp

from driveobs import AnalysisError, Model, Parameter
from driveobs.cli import main
from driveobs.errors import DriveObsError
from driveobs.limits import MAX_STATES
from driveobs.machines import get_machine
from driveobs.studies.analyze import analyze, max_order


def _pk() -> Model:
    """The pharmacokinetic benchmark with its seven parameters unknown: 11 states, one output; its
    symbolic Lie derivatives of order 10 do not finish in minutes."""
    return Model.build(
        "pk",
        states=["x1", "x2", "x3", "x4"],
        dynamics={
            "x1": "a1*(x2 - x1) - (ka*n*x1)/(kc*ka + kc*x3 + ka*x1)",
            "x2": "a2*(x1 - x2)",
            "x3": "b1*(x4 - x3) - (kc*n*x3)/(kc*ka + kc*x3 + ka*x1)",
            "x4": "b2*(x3 - x4)",
        },
        outputs={"y": "x1"},
        parameters=[Parameter(p, 0.5 + i / 10) for i, p in enumerate(["a1", "a2", "ka", "kc", "n", "b1", "b2"])],
    )


def _stage(a: object, name: str) -> tuple[str, str]:
    stages = {s.name: (s.status, s.reason) for s in a.stages}  # type: ignore[attr-defined]
    return stages[name]


def test_rank_first_symbolic_stage_stops_at_its_budget() -> None:
    """The rank, the kernel (all identifiable) are there; the symbolic stage is reported as out of budget."""
    a = analyze(_pk(), unknown=["a1", "a2", "ka", "kc", "n", "b1", "b2"], budget=0.3)
    assert a.generic.rank == 11 and a.kernel is not None and a.kernel.dimension == 0
    status, reason = _stage(a, "Lie derivatives")
    assert status == "skipped" and "time budget of 0.3 s" in reason and "--budget" in reason
    assert _stage(a, "determinant")[0] == "skipped"
    assert a.lie is None and a.determinant is None
    assert "Lie derivatives: skipped (time budget of 0.3 s used up" in a.to_text()
    stages = a.to_json()["symbolic_stages"]
    assert isinstance(stages, list)
    assert any(s["name"] == "determinant" and s["status"] == "skipped" for s in stages)


def test_symbolic_stage_stops_at_the_expression_size_limit() -> None:
    a = analyze(_pk(), unknown=["a1", "a2", "ka", "kc", "n", "b1", "b2"], budget=600.0, max_ops=2000)
    status, reason = _stage(a, "Lie derivatives")
    assert status == "skipped" and "expression size limit" in reason and "(limit 2000 operations)" in reason
    assert a.generic.rank == 11


def test_budget_zero_skips_the_symbolic_stage_and_says_so() -> None:
    a = analyze(get_machine("series_dc"), budget=0)
    assert a.generic.rank == 3 and a.determinant is None
    assert _stage(a, "determinant") == ("skipped", "symbolic stage not run (time budget 0 s)")


def test_determinant_not_computed_below_full_rank() -> None:
    """Two parallel integrators measured as a sum: rank 2 of 3, so the determinant is 0 without sympy."""
    m = Model.build(
        "parallel",
        states=["x1", "x2", "a"],
        dynamics={"x1": "-a*x1", "x2": "-a*x2", "a": "0"},
        outputs={"y": "x1 + x2"},
        parameters=[],
    )
    a = analyze(m)
    assert a.generic.rank == 2 and a.determinant == 0
    status, reason = _stage(a, "determinant")
    assert status == "skipped" and "generic rank is below" in reason
    assert a.conditions == ("everywhere (the determinant is identically zero)",)
    assert a.kernel is not None and set(a.kernel.unobservable) == {"x1", "x2"}


def test_order_limit() -> None:
    m = get_machine("series_dc")
    with pytest.raises(AnalysisError, match=r"--order 100000: above the order limit 12 for 3 states"):
        analyze(m, order=100000)
    with pytest.raises(AnalysisError, match="order limit"):
        analyze(m, rows="i_a:5000")
    assert max_order(3) == 12 and max_order(100) == 200
    assert analyze(m, order=12, budget=0).generic.rank == 3  # at the limit: accepted


def test_state_count_limit_at_the_analysis() -> None:
    """Parameters treated as unknown are states too: the analysis refuses more than its limit at once."""
    n_params = MAX_STATES
    params = [Parameter(f"p{i}", 1.0) for i in range(n_params)]
    m = Model.build(
        "many",
        states=["x"],
        dynamics={"x": " + ".join(f"p{i}" for i in range(n_params)) + " - x"},
        outputs={"y": "x"},
        parameters=params,
    )
    with pytest.raises(DriveObsError, match=f"{n_params + 1} states, more than the limit of {MAX_STATES}"):
        analyze(m, unknown=[p.name for p in params])


def test_a_thousand_states_are_refused_quickly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    n = 1000
    states = ", ".join(f'"x{i}"' for i in range(n))
    dyn = "\n".join(f'x{i} = "-x{i}"' for i in range(n))
    path = tmp_path / "big.toml"
    path.write_text(f'[model]\nname = "big"\nstates = [{states}]\n[dynamics]\n{dyn}\n[outputs]\ny = "x0"\n')
    assert main(["analyze", "--model-file", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("driveobs: error:") and err.count("\n") == 1 and "states" in err


@pytest.mark.parametrize("fn", ["exp", "sin"])
def test_nested_functions_answer(fn: str) -> None:
    e = "x2"
    for _ in range(40):
        e = f"{fn}({e})"
    m = Model.build("nested", states=["x1", "x2"], dynamics={"x1": e, "x2": "-x1"}, outputs={"y": "x1"}, parameters=[])
    a = analyze(m, budget=5)
    assert a.generic.rank == 2 and a.generic.method == "exact mod P"


@pytest.mark.parametrize(
    "dyn, point, message",
    [
        ("log(x2) - k*x1", {"x1": 1.0, "x2": -2.0}, "dynamics of 'x1' (-k*x1 + log(x2)) is not defined there"),
        ("1/(x2 - 1) - k*x1", {"x1": 1.0, "x2": 1.0}, "dynamics of 'x1' (-k*x1 + 1/(x2 - 1)) is not defined there"),
        ("sqrt(x2) - k*x1", {"x1": 1.0, "x2": 0.0}, "a denominator of a Lie derivative vanishes at this point"),
    ],
)
def test_point_outside_the_domain_is_named(dyn: str, point: dict[str, float], message: str) -> None:
    m = Model.build(
        "dom",
        states=["x1", "x2"],
        dynamics={"x1": dyn, "x2": "-x1"},
        outputs={"y": "x1"},
        parameters=[Parameter("k", 0.5)],
    )
    with pytest.raises(AnalysisError, match="at the point x1=1, x2=") as exc:
        analyze(m, at=point, budget=0)
    assert message in str(exc.value)


def test_point_outside_the_domain_through_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "dom.toml"
    path.write_text(
        '[model]\nname = "dom"\nstates = ["x1", "x2"]\n[dynamics]\nx1 = "log(x2) - k*x1"\nx2 = "-x1"\n'
        '[outputs]\ny = "x1"\n[parameters]\nk = 0.5\n'
    )
    assert main(["analyze", "--model-file", str(path), "--at", "x1=1", "--at", "x2=-2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x2=-2" in err and "dynamics of 'x1'" in err and "Traceback" not in err


def test_unknown_and_budget_options(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["analyze", "im", "--unknown", "R_s,R_r", "--unknown", "L_s", "--budget", "0", "--format", "json"])
    import json

    data = json.loads(capsys.readouterr().out)
    assert code == 0 and data["unknown_parameters"] == ["R_s", "R_r", "L_s"] and data["n"] == 9
    assert set(data["kernel"]["identifiable_parameters"]) == {"R_s", "R_r", "L_s"}
    assert main(["analyze", "im", "--unknown", "R_x"]) == 2
    assert "'R_x': not a parameter of 'im'" in capsys.readouterr().err
    assert main(["analyze", "im", "--budget", "nan"]) == 2
    assert "budget" in capsys.readouterr().err


def test_machine_conditions_are_derived_or_their_absence_explained() -> None:
    """No silent fallback: a model without machine roles says why there is no observability vector; the IM
    condition printed is the expression derived from the model."""
    m = Model.build(
        "plain", states=["x1", "x2"], dynamics={"x1": "x2", "x2": "-x1"}, outputs={"y": "x1"}, parameters=[]
    )
    a = analyze(m)
    status, reason = _stage(a, "machine conditions")
    assert status == "skipped" and "declares no machine roles" in reason
    assert "machine conditions: skipped (the model declares no machine roles" in a.to_text()
    with_unknown = analyze(get_machine("spmsm"), unknown=["R_s"], budget=5)
    assert "not derived with --unknown" in _stage(with_unknown, "machine conditions")[1]
    im = analyze(get_machine("im"))
    (line,) = [c for c in im.machine_conditions if "cond_obsv_im" in c]
    from driveobs.observability.conditions import induction_conditions

    assert sp.sstr(induction_conditions(get_machine("im")).condition) in line


def test_rotor_frame_needs_an_angle_state() -> None:
    """A synchronous machine whose angle is not declared an angle: a message, not a StopIteration."""
    from dataclasses import replace

    from driveobs.observability.determinant import rotor_frame_determinant
    from driveobs.observability.matrix import observability_matrix

    m = get_machine("spmsm")
    states = tuple(replace(v, angle=False) for v in m.states)
    plain = replace(m, states=states)
    with pytest.raises(AnalysisError, match="declared as an angle"):
        rotor_frame_determinant(observability_matrix(plain, "i_sa:0 i_sb:0 i_sa:1 i_sb:1"))


def test_an_identity_the_exact_engine_misses_is_an_engine_error_not_an_answer() -> None:
    """atan2(x2, x3) - atan(x2/x3) is locally constant (0 for x3 > 0): the exact engine gives the two
    functions independent random values, the high-precision cross-check evaluates them at a real point;
    the contradiction is reported, no rank is printed."""
    x1, x2, x3, p, k = sp.symbols("x1 x2 x3 p k", real=True)
    m = Model.build(
        "atan_identity",
        states=["x1", "x2", "x3"],
        dynamics={"x1": -k * x1 + p * (sp.atan2(x2, x3) - sp.atan(x2 / x3)), "x2": 0, "x3": 0},
        outputs={"y": x1},
        parameters=[Parameter("p", 1.3), Parameter("k", 0.5)],
    )
    with pytest.raises(AnalysisError, match=r"engine inconsistency.*generic rank is 3.*2 in 100-digit"):
        analyze(m, unknown=["p", "k"], budget=0)


def test_the_rank_is_cross_checked_in_high_precision() -> None:
    a = analyze(get_machine("im"), unknown=["R_s", "R_r"], budget=0)
    assert a.cross_check is not None and a.cross_check.rank == a.generic.rank == 8
    assert "the same rank in 100-digit floating point" in a.to_text()
    assert a.to_json()["rank_cross_check"] == {
        "rank": 8,
        "method": a.cross_check.method,
        "digits": 100,
        "tolerance": 1e-40,
    }
