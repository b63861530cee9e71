"""The command line of ``driveobs estimate``: its arguments and the run that prints one line per output
group (the notes, and the warnings of the self-checks on stderr)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from ...errors import DriveObsError, EstimateError
from ...model import Model
from ...modelfile import load_model
from .config import EstimateConfig
from .defaults import builtin_machines, config_template, default_config, shipped_config_text
from .run import estimate

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``driveobs estimate``."""
    from ...params import add_parameter_arguments

    parser.add_argument(
        "recording",
        nargs="?",
        help="the recorded file: CSV (or .csv.gz), Parquet, MAT (v5 or v7.3) or HDF5",
    )
    parser.add_argument(
        "--mapping",
        help="TOML mapping file: which column is which signal, units, time (not needed for files written by driveobs)",
    )
    parser.add_argument(
        "--machine",
        help="library model of the filters (any machine of 'driveobs machines'; "
        f"built-in configurations for {', '.join(builtin_machines())}, the "
        "others need --config)",
    )
    parser.add_argument("--model-file", help="a TOML model file instead of --machine (needs --config)")
    parser.add_argument(
        "--config",
        help="EKF configuration (TOML); default: the built-in one of --machine; "
        "--print-config prints it, or a template for any model",
    )
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the built-in configuration of --machine (or a template for the model's states "
        "and outputs) and exit",
    )
    add_parameter_arguments(parser)
    parser.add_argument("--out", help="output folder (required unless --print-config)")
    parser.add_argument("--window", nargs=2, type=float, metavar=("T0", "T1"), help="study window, s")
    parser.add_argument(
        "--zoom",
        nargs=2,
        type=float,
        metavar=("T0", "T1"),
        help="zoom window, s (synchronous)",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the figures")
    parser.add_argument("--no-recording", action="store_true", help="do not write DIR/recording.parquet")


def _span_arg(value: Sequence[float] | None, name: str) -> tuple[float, float] | None:
    if value is None:
        return None
    a, b = float(value[0]), float(value[1])
    if not (math.isfinite(a) and math.isfinite(b) and b > a):
        raise EstimateError(f"--{name} {a:g} {b:g}: expected T0 < T1, finite")
    return a, b


def run(args: argparse.Namespace) -> int:
    """``driveobs estimate``: prints one line per output group; returns 0, or 1 when a filter's self-check says
    that its model does not fit the recording (``untrusted_filters``; the warnings on stderr)."""
    from ...machines import get_machine
    from ...params import (
        LIBRARY_SOURCE,
        MODEL_FILE_SOURCE,
        apply_parameters,
        library_note,
        parameter_record,
        read_parameter_options,
    )

    if bool(args.machine) == bool(args.model_file):
        raise EstimateError("give the filters' model: --machine NAME (see 'driveobs machines') or --model-file M.toml")
    base = load_model(args.model_file) if args.model_file else get_machine(args.machine)
    given = read_parameter_options(args.param, args.params)
    model = apply_parameters(base, given)
    if args.print_config:
        if args.config:
            raise EstimateError("--print-config prints the built-in configuration: do not give --config")
        shipped = shipped_config_text(args.machine) if args.machine else None
        print(shipped if shipped is not None else config_template(model), end="")
        return 0
    if not args.recording:
        raise EstimateError("name the recording: driveobs estimate RECORDING --machine NAME --out DIR")
    if not args.out:
        raise EstimateError("--out DIR is required: the output folder")
    config = _config(args, model)
    note = library_note(model, given) if args.machine else None
    summary = estimate(
        args.recording,
        model=model,
        config=config,
        out=args.out,
        mapping=args.mapping,
        window=_span_arg(args.window, "window"),
        zoom=_span_arg(args.zoom, "zoom"),
        write_recording=not args.no_recording,
        figures=not args.no_figures,
        inputs={"the model file": args.model_file, **given.files()},
        parameters=parameter_record(
            model,
            given,
            base=MODEL_FILE_SOURCE if args.model_file else LIBRARY_SOURCE,
            base_file=args.model_file,
        ),
        parameter_note=note,
    )
    n_fig = sum(1 for p in summary.outputs if p.endswith(".png"))
    print(
        f"{args.recording}: {summary.recording.get('samples')} samples, {len(summary.filters)} EKF(s), "
        f"{n_fig} figures -> {args.out} ({summary.total_wall_s:.1f} s)"
    )
    for text in summary.notes:
        if text != note:  # said on stderr below
            print(f"note: {text}")
    if note:  # after the run, so that an error stays the only line on stderr
        print(f"driveobs: note: {note}", file=sys.stderr)
    for text in summary.warnings:  # the filters' self-checks (NIS, prediction accuracy)
        print(f"driveobs: warning: {text}", file=sys.stderr)
    # the outputs are written, but the estimates do not fit the data: 1; where an indicator is undefined is
    # said once, in summary.json (undefined_indicators)
    return 1 if summary.untrusted_filters else 0


def _config(args: argparse.Namespace, model: Model) -> EstimateConfig:
    """The configuration of the run (``--config``, else the machine's built-in one), checked against
    ``--machine`` when it names the machine it is written for."""
    from ...machines import get_machine

    if args.config:
        config = EstimateConfig.load(args.config)
    elif args.machine:
        config = default_config(args.machine)
    else:
        raise EstimateError(
            "--model-file needs --config EKF.toml (there is no built-in tuning for a model file; "
            "--print-config prints a template for the model)"
        )
    if config.machine and args.machine:
        try:
            written_for = get_machine(config.machine)
        except DriveObsError:
            raise EstimateError(
                f"{config.source}: [analysis] machine: {config.machine!r} is not a library machine"
            ) from None
        if written_for.state_names != model.state_names:
            raise EstimateError(
                f"{config.source} is written for the machine {config.machine!r}, not {args.machine!r} "
                f"(states {', '.join(written_for.state_names)} against "
                f"{', '.join(model.state_names)})"
            )
    return config
