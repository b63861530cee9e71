"""The simulation loops are cached on the model's structure: parameter variants share one compiled loop (the
parameters are an argument of the loop), and the memo is bounded."""

from __future__ import annotations

from driveobs.machines import get_machine
from driveobs.simulation import loop as loop_module


def test_parameter_variants_share_one_loop_and_the_memo_is_bounded() -> None:
    base = get_machine("pm_dc")
    first = loop_module.loop_for_model(base)
    variant = base.with_parameters(**{base.parameters[0].name: 2.0 * base.parameters[0].value})
    assert variant.parameter_values != base.parameter_values
    assert loop_module.loop_for_model(variant) is first
    assert len(loop_module._MODEL_LOOPS) <= loop_module._MODEL_LOOPS.maxsize
