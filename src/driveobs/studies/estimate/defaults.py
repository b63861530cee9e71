"""The built-in configurations of ``driveobs estimate`` (the shipped files ``driveobs/configs/<machine>.toml``)
and the template of a configuration for a model without one."""

from __future__ import annotations

from typing import Any

from ...errors import EstimateError
from ...model import Model
from .config import EstimateConfig

__all__ = ["builtin_machines", "config_template", "default_config", "shipped_config_text"]


def _config_files() -> dict[str, Any]:
    """Machine name -> the shipped configuration file (package data ``driveobs/configs/<machine>.toml``)."""
    from importlib.resources import files

    folder = files("driveobs") / "configs"
    return {f.name.removesuffix(".toml"): f for f in folder.iterdir() if f.name.endswith(".toml")}


def builtin_machines() -> tuple[str, ...]:
    """The library machines with a built-in configuration (variants with the same states share one)."""
    return tuple(sorted(_config_files()))


def _config_key(machine: str) -> str | None:
    key = machine.strip().lower().replace("-", "_")
    have = _config_files()
    for k in (
        key,
        key.removesuffix("_paper"),
        key.removesuffix("_paper").removesuffix("_speed"),
    ):
        if k in have:
            return k
    return None


def shipped_config_text(machine: str) -> str | None:
    """The text of the shipped configuration file of ``machine`` (``--print-config``), or ``None``."""
    key = _config_key(machine)
    return None if key is None else str(_config_files()[key].read_text(encoding="utf-8"))


def default_config(machine: str) -> EstimateConfig:
    """The built-in configuration of ``driveobs estimate --machine NAME`` without ``--config``.

    Read from the shipped file ``driveobs/configs/<machine>.toml`` (``--print-config`` prints it). WRSM: the
    paper's section-5.1 tuning of the same EKF at the section-6.1 sample time (the section-6.1 matrices are
    kept in ``[paper]``; ``examples/configs/wrsm-6.1-paper.toml`` runs them). IM (also ``im_speed``): the
    paper's section-6.2 tuning and study window. HESM, IPMSM, SPMSM, SyRM: the WRSM's tuning per state, a
    starting point. Variants ``*_paper`` use their machine's file. Other machines: a clear error with the
    form of the file to write (:func:`config_template`).
    """
    key = _config_key(machine)
    if key is None:
        raise EstimateError(
            f"no built-in configuration for the machine {machine!r} (there is one for "
            f"{', '.join(builtin_machines())}): write one and give --config EKF.toml; "
            f"'driveobs estimate --machine {machine} --print-config' prints a template for its "
            "states and outputs"
        )
    return EstimateConfig.from_toml(shipped_config_text(key) or "", source=f"built-in configuration for {key}")


def config_template(model: Model) -> str:
    """The form of a configuration file for ``model``: its states and outputs in order, every value to be
    chosen (``Q``, ``R``, ``P0`` are written as ``nan``, which the parser refuses, so that the file cannot run
    before the user has tuned it)."""
    n, ny = len(model.state_names), len(model.output_names)
    units = {v.name: v.unit for v in model.states}
    states = ", ".join(f"{s} ({units[s] or '1'})" for s in model.state_names)
    x0 = ", ".join(f'{s} = "measured"' for s in model.state_names)
    return "\n".join(
        [
            f"# driveobs estimate: configuration for the model {model.name!r} -- replace every nan before running",
            f"# states, in the order of Q and P0: {states}",
            f"# outputs, in the order of R: {', '.join(model.output_names)}",
            "[analysis]",
            'settle = 0.5              # s after the start and after each unobservable span before "observable"',
            '# start = 0.0             # s: the filters start here (x0 "measured" is read here)',
            "",
            "[[filter]]",
            'label = "ekf"',
            f"outputs = [{', '.join(repr(o).replace(chr(39), chr(34)) for o in model.output_names)}]",
            "Ts = nan                  # s: the recording's sample time",
            'q_kind = "discrete"       # Q per sample, or "continuous" (a spectral density, Q_d = Q Ts)',
            'method = "euler"          # or "rk4"',
            f"Q = [{', '.join(['nan'] * n)}]",
            f"R = [{', '.join(['nan'] * ny)}]",
            f"P0 = [{', '.join(['nan'] * n)}]",
            f"x0 = {{ {x0} }}   # a number where the recording has no such channel",
            "# x0_offset = { theta = 0.5 }   # added to x0 (e.g. a position error to test convergence)",
            "",
        ]
    )
