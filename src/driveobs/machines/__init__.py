"""The machine library: each machine of the paper as a :class:`~driveobs.model.Model`."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

from ..errors import ModelError
from ..model import Model
from .dc import pm_dc, series_dc
from .induction import im, im_plant, im_scaled
from .synchronous import hesm, ipmsm, spmsm, synchronous_machine, syrm, wrsm

#: library name -> factory
MACHINES: dict[str, Callable[[], Model]] = {
    "pm_dc": pm_dc,
    "series_dc": series_dc,
    "wrsm": wrsm,
    "wrsm_mech": lambda: wrsm(mechanics=True),
    "hesm": hesm,
    "hesm_mech": lambda: hesm(mechanics=True),
    "ipmsm": ipmsm,
    "ipmsm_mech": lambda: ipmsm(mechanics=True),
    "spmsm": spmsm,
    "spmsm_mech": lambda: spmsm(mechanics=True),
    "syrm": syrm,
    "syrm_mech": lambda: syrm(mechanics=True),
    "im": im,
    "im_speed": lambda: im(speed_measured=True),
    "im_scaled": im_scaled,
    "im_scaled_speed": lambda: im_scaled(speed_measured=True),
    "im_plant": im_plant,
}


@cache
def get_machine(name: str) -> Model:
    """The library model called ``name`` (``-`` and ``_`` are interchangeable)."""
    key = name.strip().lower().replace("-", "_")
    if key not in MACHINES:
        raise ModelError(f"unknown machine {name!r}; the library has: {', '.join(MACHINES)}")
    return MACHINES[key]()


__all__ = [
    "MACHINES",
    "get_machine",
    "hesm",
    "im",
    "im_plant",
    "im_scaled",
    "ipmsm",
    "pm_dc",
    "series_dc",
    "spmsm",
    "synchronous_machine",
    "syrm",
    "wrsm",
]
