"""The observers a closed-loop scenario can run, by kind: a registry ``kind -> reader``.

A reader turns the scenario's table ``[observers.<label>]`` into an :class:`ObserverSpec` (the observer's
model, its settings for the summary, and how to build its compiled step for a control sample time). A kind
the registry does not hold is refused with the list of the kinds it holds (never a fallback to another
observer). Another observer joins with :func:`register`.

Kinds registered here:

- ``ekf``: the discrete EKF of the paper's figure ``ekf`` (:func:`driveobs.observers.kalman.build_ekf`);
- ``ukf``: the unscented Kalman filter of Wan and van der Merwe, IEEE AS-SPCC 2000
  (:func:`driveobs.observers.kalman.build_ukf`);
- ``mras``: C. Schauder's model-reference adaptive speed estimator, IEEE Trans. Ind. Appl. 1992
  (:func:`driveobs.observers.induction.build_mras`, settings of :class:`~driveobs.observers.induction.MRASConfig`);
- ``adaptive``: the speed-adaptive full-order observer of Kubota, Matsuse and Nakano, IEEE Trans. Ind. Appl.
  1993, with Kubota's gain or Hinkkanen's regeneration-stabilising gain (IEEE Trans. Ind. Electron. 2004)
  (:func:`driveobs.observers.induction.build_adaptive_observer`, settings of
  :class:`~driveobs.observers.induction.AdaptiveObserverConfig`);
- ``active_flux``: the active-flux (back-EMF) observer with a PLL of I. Boldea, M. C. Paicu and G.-D. Andreescu,
  "Active flux concept for motion-sensorless unified AC drives", IEEE Trans. Power Electron. 23(5), 2008, with
  the voltage model of N. Matsui, IEEE Trans. Ind. Electron. 43(2), 1996
  (:func:`driveobs.observers.synchronous.build_active_flux`, settings of
  :class:`~driveobs.observers.synchronous.ActiveFluxConfig`);
- ``injection``: high-frequency voltage injection with demodulation and a PLL, pulsating (M. J. Corley and
  R. D. Lorenz, IEEE Trans. Ind. Appl. 34(4), 1998) or square-wave (Y.-D. Yoon, S.-K. Sul, S. Morimoto and
  K. Ide, "High-bandwidth sensorless algorithm for AC machines based on square-wave-type voltage injection",
  IEEE Trans. Ind. Appl. 47(3), 2011) (:func:`driveobs.observers.injection.build_injection`, settings of
  :class:`~driveobs.observers.injection.InjectionConfig`; ``amplitude`` is required, and the config's ``kind``
  is written ``waveform = "pulsating" | "square"``, the table's ``kind`` being the registry's).

Both read ``model`` (or ``model_file``, ``parameters``), ``method`` (``euler`` | ``rk4``), ``q_kind``
(``discrete`` | ``continuous``), ``Q``, ``P0`` (state order), ``R`` (output order; diagonals or full
matrices) and ``x0`` (every state); the UKF also ``alpha``, ``beta``, ``kappa``. The induction-machine
observers, the active-flux and the injection observers read ``model`` and the fields of their configuration
dataclass (numbers, a name, a pair), each optional with the dataclass's default (a field without one is
required).

A Kalman filter's step reads every input of its model (e.g. the field voltage of a wound-rotor machine, not
only the two stator voltages), and a state estimate whose name ``<state>_hat`` is already taken by the angle
or the speed estimate (a synchronous model whose angle and speed states are called ``theta`` and ``omega``)
is exposed as ``<state>_state_hat`` (:mod:`driveobs.observers.kalman`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ...estimation import EKFConfig
from ...model import Model
from ...observers.base import ObserverStep
from ...observers.induction import AdaptiveObserverConfig, MRASConfig, build_adaptive_observer, build_mras
from ...observers.injection import InjectionConfig, build_injection
from ...observers.kalman import UKFConfig, build_ekf, build_ukf
from ...observers.synchronous import ActiveFluxConfig, build_active_flux
from ...tomltable import Table

if TYPE_CHECKING:
    from ..scenario import _Loader

_METHODS: tuple[Literal["euler", "rk4"], ...] = ("euler", "rk4")
_Q_KINDS: tuple[Literal["discrete", "continuous"], ...] = ("discrete", "continuous")

__all__ = ["OBSERVER_KINDS", "ObserverReader", "ObserverSpec", "read_observer", "register"]


@dataclass(frozen=True)
class ObserverSpec:
    """An observer of a closed-loop scenario.

    Attributes
    ----------
    label
        The table's name (the results folder ``DIR/<label>``).
    kind
        The registry's key.
    model
        The observer's model.
    settings
        Its configuration as written (for the summary).
    build
        ``build(Ts) -> ObserverStep`` at the control sample time.
    """

    label: str
    kind: str
    model: Model
    settings: dict[str, Any]
    build: Callable[[float], ObserverStep]


#: ``reader(label, table, loader) -> ObserverSpec``; ``loader`` reads models and matrices as the scenarios do
ObserverReader = Callable[[str, Table, "_Loader"], ObserverSpec]

OBSERVER_KINDS: dict[str, ObserverReader] = {}


def register(kind: str, reader: ObserverReader) -> None:
    """Add an observer kind; a kind is registered once."""
    if kind in OBSERVER_KINDS:
        raise ValueError(f"observer kind {kind!r} is already registered")
    OBSERVER_KINDS[kind] = reader


def read_observer(label: str, tab: Table, loader: _Loader) -> ObserverSpec:
    """The observer of the table ``[observers.<label>]`` by its ``kind``."""
    kind = tab.string("kind")
    if kind not in OBSERVER_KINDS:
        raise tab.error("kind", f"unknown observer kind {kind!r}; the registry has: {', '.join(OBSERVER_KINDS)}")
    return OBSERVER_KINDS[kind](label, tab, loader)


def _kalman(label: str, tab: Table, loader: _Loader) -> tuple[Model, dict[str, Any], Callable[[float], EKFConfig]]:
    """The model and the Kalman tuning shared by the EKF and the UKF."""
    model = loader.model(tab)
    method = tab.choice("method", _METHODS, "euler")
    q_kind = tab.choice("q_kind", _Q_KINDS)

    def matrix(key: str, names: tuple[str, ...], what: str) -> tuple[tuple[float, ...], ...]:
        return tab.matrix(key, len(names), order=f"({what} order: {', '.join(names)})", positive_definite=True)

    Q = matrix("Q", model.state_names, "state")
    R = matrix("R", model.output_names, "output")
    P0 = matrix("P0", model.state_names, "state")
    x0 = loader.state_values(tab.table("x0"), model, complete=True)
    x0_vec = [x0[s] for s in model.state_names]
    settings: dict[str, Any] = {
        "model": model.name,
        "method": method,
        "q_kind": q_kind,
        "Q": [list(r) for r in Q],
        "R": [list(r) for r in R],
        "P0": [list(r) for r in P0],
        "x0": x0,
    }

    def config(Ts: float) -> EKFConfig:
        return EKFConfig(
            Q=np.array(Q), R=np.array(R), P0=np.array(P0), x0=x0_vec, Ts=Ts, q_kind=q_kind, method=method, label=label
        )

    return model, settings, config


def _ekf(label: str, tab: Table, loader: _Loader) -> ObserverSpec:
    model, settings, config = _kalman(label, tab, loader)
    tab.done()

    def build(Ts: float) -> ObserverStep:
        return tab.wrap(None, lambda: build_ekf(model, config(Ts), Ts))

    return ObserverSpec(label, "ekf", model, settings, build)


def _ukf(label: str, tab: Table, loader: _Loader) -> ObserverSpec:
    model, settings, config = _kalman(label, tab, loader)
    alpha = tab.number("alpha", 1.0)
    beta = tab.number("beta", 2.0)
    kappa = tab.number("kappa", 0.0)
    tab.done()
    settings.update(alpha=alpha, beta=beta, kappa=kappa)

    def build(Ts: float) -> ObserverStep:
        return tab.wrap(None, lambda: build_ukf(model, UKFConfig(config(Ts), alpha, beta, kappa), Ts))

    return ObserverSpec(label, "ukf", model, settings, build)


def _config_fields(tab: Table, cls: type, keys: Mapping[str, str]) -> dict[str, Any]:
    """The fields of the configuration dataclass ``cls`` given in ``tab`` (under the key ``keys[field]``, default
    the field's name), read by the type of their default (a number, a name, a pair of numbers); the others keep
    the dataclass's default, a field without a default is required."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        key = keys.get(f.name, f.name)
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if not tab.has(key) and not required:
            continue
        default = f.default
        if isinstance(default, str):
            out[f.name] = tab.string(key)
        elif isinstance(default, tuple):
            out[f.name] = tab.numbers(key, size=len(default))
        else:
            out[f.name] = tab.number(key)
    return out


def _config_reader(
    kind: str, cls: type, builder: Callable[[Model, Any, float], ObserverStep], keys: Mapping[str, str] | None = None
) -> ObserverReader:
    def read(label: str, tab: Table, loader: _Loader) -> ObserverSpec:
        model = loader.model(tab)
        given = _config_fields(tab, cls, keys or {})
        tab.done()
        config = tab.wrap(None, lambda: cls(**given))
        settings = {"model": model.name, **dataclasses.asdict(config)}

        def build(Ts: float) -> ObserverStep:
            return tab.wrap(None, lambda: builder(model, config, Ts))

        return ObserverSpec(label, kind, model, settings, build)

    return read


register("ekf", _ekf)
register("ukf", _ukf)
register("mras", _config_reader("mras", MRASConfig, build_mras))
register("adaptive", _config_reader("adaptive", AdaptiveObserverConfig, build_adaptive_observer))
register("active_flux", _config_reader("active_flux", ActiveFluxConfig, build_active_flux))
#: the table's ``kind`` is the registry's: the injection's own ``InjectionConfig.kind`` is written ``waveform``
register("injection", _config_reader("injection", InjectionConfig, build_injection, {"kind": "waveform"}))
