"""The machine library: each machine of the paper as a :class:`~driveobs.model.Model`."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

from ..errors import ModelError
from ..model import Model
from .dc import pm_dc, series_dc
from .induction import im, im_plant, im_scaled
from .synchronous import hesm, ipmsm, spmsm, synchronous_machine, syrm, wrsm

#: library name -> factory; ``*_paper``: the paper's torque convention (no 3/2), for its printed numbers
MACHINES: dict[str, Callable[[], Model]] = {
    "pm_dc": pm_dc,
    "series_dc": series_dc,
    "wrsm": wrsm,
    "wrsm_mech": lambda: wrsm(mechanics=True),
    "wrsm_mech_paper": lambda: wrsm(mechanics=True, torque="paper"),
    "hesm": hesm,
    "hesm_mech": lambda: hesm(mechanics=True),
    "hesm_mech_paper": lambda: hesm(mechanics=True, torque="paper"),
    "ipmsm": ipmsm,
    "ipmsm_mech": lambda: ipmsm(mechanics=True),
    "ipmsm_mech_paper": lambda: ipmsm(mechanics=True, torque="paper"),
    "spmsm": spmsm,
    "spmsm_mech": lambda: spmsm(mechanics=True),
    "spmsm_mech_paper": lambda: spmsm(mechanics=True, torque="paper"),
    "syrm": syrm,
    "syrm_mech": lambda: syrm(mechanics=True),
    "syrm_mech_paper": lambda: syrm(mechanics=True, torque="paper"),
    "im": im,
    "im_paper": lambda: im(torque="paper"),
    "im_speed": lambda: im(speed_measured=True),
    "im_speed_paper": lambda: im(speed_measured=True, torque="paper"),
    "im_scaled": im_scaled,
    "im_scaled_paper": lambda: im_scaled(torque="paper"),
    "im_scaled_speed": lambda: im_scaled(speed_measured=True),
    "im_scaled_speed_paper": lambda: im_scaled(speed_measured=True, torque="paper"),
    "im_plant": im_plant,
    "im_plant_paper": lambda: im_plant(torque="paper"),
}

#: the torque conventions: ``physical`` (``T = 3/2 p psi x i``, the default) and ``paper`` (without 3/2)
TORQUE_CONVENTIONS = ("physical", "paper")


def machine_name(name: str, torque: str = "physical") -> str:
    """The library key of ``name`` in a torque convention.

    ``machine_name("im", "paper") == "im_paper"``; a machine without a torque (constant speed, DC) is the
    same model in both conventions. Raises :class:`~driveobs.errors.ModelError` for an unknown machine or
    convention.
    """
    key = name.strip().lower().replace("-", "_")
    if torque not in TORQUE_CONVENTIONS:
        raise ModelError(f"unknown torque convention {torque!r}; use one of {', '.join(TORQUE_CONVENTIONS)}")
    if key not in MACHINES:
        raise ModelError(f"unknown machine {name!r}; the library has: {', '.join(MACHINES)}")
    if torque == "paper" and not key.endswith("_paper") and f"{key}_paper" in MACHINES:
        return f"{key}_paper"
    if torque == "physical" and key.endswith("_paper"):
        raise ModelError(f"machine {name!r} is the paper's torque convention; ask for {key.removesuffix('_paper')!r}")
    return key


@cache
def get_machine(name: str, torque: str = "physical") -> Model:
    """The library model called ``name`` (``-`` and ``_`` are interchangeable).

    ``torque="paper"`` gives the variant with the paper's torque convention (no 3/2), where the machine has
    one (``im`` -> ``im_paper``, ``wrsm_mech`` -> ``wrsm_mech_paper``); the names ``*_paper`` may also be
    asked for directly.
    """
    key = name.strip().lower().replace("-", "_")
    if key.endswith("_paper") and key in MACHINES:
        return MACHINES[key]()
    return MACHINES[machine_name(name, torque)]()


__all__ = [
    "MACHINES",
    "TORQUE_CONVENTIONS",
    "get_machine",
    "hesm",
    "im",
    "im_plant",
    "im_scaled",
    "ipmsm",
    "machine_name",
    "pm_dc",
    "series_dc",
    "spmsm",
    "synchronous_machine",
    "syrm",
    "wrsm",
]
