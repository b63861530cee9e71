"""The IM's unobservability line of a user model whose symbols are called like the line's own variables."""

from __future__ import annotations

import re

import pytest

from driveobs.machines import get_machine
from driveobs.modelfile import model_from_toml, model_to_toml
from driveobs.observability.conditions import induction_conditions, unobservability_line


@pytest.mark.parametrize("name", ["T_m", "psi_rd"])
def test_a_parameter_named_like_the_line_variables_gives_the_same_line(name: str) -> None:
    library = get_machine("im")
    user = model_from_toml(re.sub(r"\bR_r\b", name, model_to_toml(library)), source="user.toml")
    line = unobservability_line(induction_conditions(user))
    ref = unobservability_line(induction_conditions(library))
    for T_m, psi in ((1.0, 0.03), (-40.0, 0.02)):
        assert line.omega_e(T_m, psi, user.parameter_values) == pytest.approx(
            ref.omega_e(T_m, psi, library.parameter_values), rel=1e-12
        )


def test_delta_y2_reads_the_outputs_that_measure_the_stator_currents() -> None:
    """The IM's Delta_y2 of a model whose outputs have other names than the states they measure."""
    library = get_machine("im")
    text = model_to_toml(library)
    head, tail = text.split("[outputs]", 1)
    block, rest = tail.split("\n\n", 1)
    block = block.replace('i_sa = "i_sa"', 'y_a = "i_sa"').replace('i_sb = "i_sb"', 'y_b = "i_sb"')
    rest = re.sub(
        r"(\[output_units\][^\[]*)", lambda m: m.group(1).replace("i_sa =", "y_a =").replace("i_sb =", "y_b ="), rest
    )
    renamed = head + "[outputs]" + block + "\n\n" + rest
    user = model_from_toml(renamed, source="user.toml")
    assert user.output_names != library.output_names  # the renaming took
    import sympy as sp

    assert sp.simplify(induction_conditions(user).delta_y2 - induction_conditions(library).delta_y2) == 0
