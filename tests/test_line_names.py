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
