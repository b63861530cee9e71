"""``driveobs codegen``: write the C library of a model (the EKF step and the observability monitor).

::

    driveobs codegen MODEL | --model-file F.toml --out DIR [--what ekf,monitor] [--precision double|float]
                     [--param NAME=VALUE] [--params FILE.toml] [--config EKF.toml] [--prefix P]
                     [--derivatives filter|model] [--no-window] [--window-max N]

writes ``DIR/<prefix>.h`` and ``DIR/<prefix>.c`` (:mod:`driveobs.codegen.library`) and prints, per component,
the worst-case operation count of one step and the bytes of its state and config structs: what a drive
engineer checks against the interrupt budget. ``--param``/``--params`` set the parameter values the
generated defaults carry (``<p>_monitor_default_params``); ``--config EKF.toml`` (the format of
``driveobs estimate``) gives the EKF's method and the monitor's settings (its ``[monitor]`` table and the
first filter's ``Ts``, for ``<p>_monitor_default_config``). The default prefix is the model's name. The
monitor has the windowed measure (``sigma_min``, ``sigma_window``) when the model allows it; its state holds
``--window-max`` samples of the window (default: the configuration's window, else 512), which is most of
its memory; ``--no-window`` leaves it out (the flag is then the Python monitor's with ``windowed = false``).

Bad input (unknown model or component, a prefix that is no C identifier, a model the monitor cannot serve,
an unusable output folder) is a :class:`~driveobs.errors.DriveObsError`: the CLI prints one line and exits
with 2; nothing is written then.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from ..errors import DriveObsError, GeneratedCodeError
from ..model import Model
from ..monitor import MonitorConfig
from .component import CComponent
from .cprint import PRECISIONS, check_prefix
from .library import COMPONENTS, build_library, parse_components, write_library

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``driveobs codegen``."""
    from ..params import add_parameter_arguments

    parser.add_argument("model", nargs="?", help="a library machine (see 'driveobs machines')")
    parser.add_argument("--model-file", help="a TOML model file instead of a library machine")
    parser.add_argument("--out", required=True, help="output folder: writes <prefix>.h and <prefix>.c there")
    parser.add_argument(
        "--what",
        help="components, comma-separated (default: ekf,monitor; the monitor only for a machine it serves)",
    )
    parser.add_argument("--precision", choices=PRECISIONS, default="double", help="the C type of every real")
    parser.add_argument("--prefix", help="prefix of every exported C name (default: the model's name)")
    parser.add_argument("--config", help="EKF configuration (TOML, as for 'driveobs estimate'): method, monitor")
    parser.add_argument(
        "--derivatives",
        choices=("filter", "model"),
        default="filter",
        help="the monitor's derivatives: causal derivative filter (default) or the model's f(x_hat, u)",
    )
    parser.add_argument(
        "--no-window", action="store_true", help="no windowed measure in the monitor (less memory, fewer flops)"
    )
    parser.add_argument(
        "--window-max", type=int, help="longest window the monitor's state holds, samples (default: the config's)"
    )
    add_parameter_arguments(parser)


def _model(args: argparse.Namespace) -> Model:
    from ..machines import get_machine
    from ..modelfile import load_model
    from ..params import apply_parameters, read_parameter_options

    if bool(args.model) == bool(args.model_file):
        raise GeneratedCodeError("codegen: give the model: a library machine name or --model-file M.toml")
    base = load_model(args.model_file) if args.model_file else get_machine(args.model)
    return apply_parameters(base, read_parameter_options(args.param, args.params))


def _settings(args: argparse.Namespace) -> tuple[str, MonitorConfig | None, list[str]]:
    """The EKF method and the monitor settings of ``--config`` (notes for what differs from it)."""
    if not args.config:
        return "euler", None, []
    from ..studies.estimate import EstimateConfig

    config = EstimateConfig.load(args.config)
    if not config.filters:
        raise GeneratedCodeError(f"{config.source}: no [[filter]] table (the sample time comes from it)")
    first = config.filters[0]
    notes = []
    if len(config.filters) > 1:
        notes.append(f"{config.source}: the first filter ({first.label!r}) gives the method and Ts")
    mon: dict[str, Any] = dict(config.analysis.monitor)
    if args.no_window and mon.get("windowed", True):
        notes.append("monitor: --no-window: the windowed measure (sigma_min, sigma_window) is not generated")
        mon["windowed"] = False
    try:
        mcfg = MonitorConfig(Ts=first.Ts, **mon)
    except (TypeError, DriveObsError) as exc:
        raise GeneratedCodeError(f"{config.source}: [monitor]: {exc}") from None
    if mcfg.derivatives != args.derivatives:
        mcfg = dataclasses.replace(mcfg, derivatives=args.derivatives)
        notes.append(f"monitor: derivatives = {args.derivatives!r} (--derivatives)")
    return first.method, mcfg, notes


def _line(c: CComponent) -> str:
    o = c.ops
    return (
        f"{c.name}: per step {o.additions} additions, {o.multiplications} multiplications, {o.divisions} "
        f"divisions, {o.sqrt} square roots, {o.trig} sin/cos/atan calls, {o.calls} other calls, "
        f"{o.comparisons} comparisons ({o.flops} flops); state {c.state_bytes} bytes, config {c.config_bytes} bytes"
    )


def run(args: argparse.Namespace) -> int:
    """``driveobs codegen``: returns 0 after writing the two files."""
    from ..outdir import check_output_folder

    components = parse_components(args.what) if args.what is not None else COMPONENTS
    model = _model(args)
    prefix = check_prefix(args.prefix if args.prefix is not None else model.name, "--prefix")
    inputs = {"--config": args.config, "--model-file": args.model_file}
    inputs.update({f"--params {p}": p for p in args.params})
    out = check_output_folder(args.out, files=[f"{prefix}.h", f"{prefix}.c"], inputs=inputs)
    method, mcfg, notes = _settings(args)
    windowed = not args.no_window and (mcfg is None or mcfg.windowed)
    lib = build_library(
        model,
        prefix=prefix,
        what=components,
        precision=args.precision,
        method=method,
        derivatives=args.derivatives,
        monitor_config=mcfg,
        windowed=windowed,
        window_max=args.window_max,
        optional=("monitor",) if args.what is None else (),
    )
    paths = write_library(lib, out)
    notes += [f"{name}: not generated: {reason}" for name, reason in lib.skipped]
    if lib.monitor is not None:
        notes += [f"monitor: no {name}: {reason}" for name, reason in lib.monitor.skipped]
    if lib.monitor is not None and lib.monitor.window_reason:
        notes.append(f"monitor: no windowed measure: {lib.monitor.window_reason}")
    for n in notes:
        print(n)
    for c in lib.components:
        print(_line(c))
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0
