"""The ``driveobs`` command line.

Every user error (bad model file, unknown machine, bad point, bad option) ends with one line
``driveobs: error: ...`` on stderr and exit code 2 (argparse's own errors too: :class:`_Parser`); Ctrl-C
ends any command with one line and exit code 130. Every file is written atomically
(:mod:`driveobs.atomic`), so nothing is half-written, and output folders are checked before anything runs
(:mod:`driveobs.outdir`).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from .atomic import OutputError, write_text
from .errors import AnalysisError, DriveObsError
from .model import Model
from .modelfile import load_model, model_to_toml
from .params import add_parameter_arguments, apply_parameters, base_source, given_parameters, parameter_record
from .points import parse_at as _parse_at

__all__ = ["build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``driveobs: error: driveobs estimate: ...`` and exit code 2 (instead of
    the usage text and ``prog: error:``); the sub-command parsers are of the same class."""

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        text = " ".join(message.split())
        self.exit(2, f"driveobs: error: {self.prog}: {text} (see '{self.prog} --help')\n")


#: what ``add_subparsers`` returns (argparse names no public type for it)
_Subparsers = argparse._SubParsersAction


def _base_model(args: argparse.Namespace) -> Model:
    from .machines import get_machine

    if args.model_file and args.model:
        raise DriveObsError("give either a library MODEL or --model-file, not both")
    if args.model_file:
        return load_model(args.model_file)
    if not args.model:
        raise DriveObsError("name a library model (see 'driveobs machines') or give --model-file FILE.toml")
    return get_machine(args.model)


def _machine_json(name: str, m: Model) -> dict[str, object]:
    """One library machine for ``driveobs machines --format json``."""
    return {
        "name": name,
        "description": m.description,
        "reference": m.reference,
        "states": [{"name": v.name, "unit": v.unit, "description": v.description} for v in m.states],
        "inputs": [{"name": v.name, "unit": v.unit} for v in m.inputs],
        "outputs": list(m.output_names),
        "parameters": [
            {"name": p.name, "value": p.value, "unit": p.unit, "description": p.description} for p in m.parameters
        ],
    }


def _cmd_machines(args: argparse.Namespace) -> int:
    from .machines import MACHINES, get_machine

    models = {name: get_machine(name) for name in MACHINES}
    if args.format == "json":
        print(json.dumps([_machine_json(name, m) for name, m in models.items()], indent=2))
        return 0
    for name, m in models.items():
        print(f"{name}: {m.description} [{m.reference}]")
        print("  x = [" + ", ".join(f"{v.name} ({v.unit})" for v in m.states) + "]")
        print("  u = [" + ", ".join(f"{v.name} ({v.unit})" for v in m.inputs) + "]")
        print("  y = [" + ", ".join(m.output_names) + "]")
        for p in m.parameters:
            print(f"    {p.name:8s} = {p.value:<12g} {p.unit:10s} {p.description}")
    return 0


def _names_list(items: Sequence[str] | None, option: str) -> tuple[str, ...]:
    """``NAME,NAME`` (repeatable option) -> names, each checked as an identifier."""
    from .names import check_identifier

    out: list[str] = []
    for item in items or ():
        for name in item.split(","):
            name = name.strip()
            if not name:
                raise DriveObsError(f"{option} {item!r}: an empty name")
            out.append(check_identifier(name, option))
    return tuple(out)


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .studies.analyze import analyze

    given = given_parameters(args)
    model = apply_parameters(_base_model(args), given)
    at = _parse_at(args.at) if args.at else None
    rows = " ".join(args.rows) if args.rows else None
    if not (0 < args.tol < 1):
        raise DriveObsError(f"--tol {args.tol}: must be between 0 and 1")
    try:
        result = analyze(
            model,
            order=args.order,
            rows=rows,
            constant_inputs=args.constant_inputs,
            at=at,
            parameters=args.parameters,
            arithmetic=args.arithmetic,
            tol=args.tol,
            unknown=_names_list(args.unknown, "--unknown"),
            budget=args.budget,
        )
    except (ValueError, ArithmeticError) as exc:  # math domain error, 1/0, overflow: at the user's point
        if at is None:
            raise
        shown = ", ".join(f"{k}={v:g}" for k, v in at.items())
        reason = str(exc) or type(exc).__name__
        raise AnalysisError(
            f"--at {shown}: the model {model.name!r} cannot be evaluated at this point ({reason}): "
            "choose a point inside the domain of its functions"
        ) from None
    if args.format == "json":
        data = result.to_json()
        data["parameters"] = parameter_record(
            model, given, base=base_source(args.model_file), base_file=args.model_file
        )
        print(json.dumps(data, indent=2))
    elif args.format == "latex":
        print(result.to_latex())
    else:
        print(result.to_text())
        if given:
            print("parameters given: " + ", ".join(f"{n} = {v:g} ({src})" for n, v, src, _ in given.values))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from .nominal import derived_nominals, parse_nominals, with_nominals

    given = given_parameters(args)
    model = apply_parameters(_base_model(args), given)
    chosen = parse_nominals(args.nominal, model)
    notes: list[str] = []
    if given or chosen:  # the scaling of the states and inputs follows the user's machine, not the library's
        nominals = derived_nominals(model) if given else {}
        nominals.update({k: (v, "--nominal") for k, v in chosen.items()})
        model, notes = with_nominals(model, nominals)
    text = model_to_toml(model)
    if notes:
        text = "".join(f"# {n}\n" for n in notes) + text
    if args.out:
        out = Path(args.out)
        if out.is_dir():
            raise OutputError(f"--out {out}: is a folder; give the model file to write (e.g. {out / 'model.toml'})")
        if args.model_file and out.exists() and os.path.samefile(out, args.model_file):
            raise OutputError(f"--out {out}: is the model file read (--model-file): write to another file")
        for p in args.params or ():
            if out.exists() and os.path.samefile(out, p):
                raise OutputError(f"--out {out}: is the parameter file read (--params): write to another file")
        write_text(out, text)
    else:
        print(text, end="")
    return 0


def _cmd_paper(args: argparse.Namespace) -> int:
    from .outdir import check_output_folder
    from .studies.paper.analysis import write_report

    out = check_output_folder(args.out, files=("analysis.md", "analysis.json"))
    report = write_report(out)
    print(f"{report.summary} ({round(report.total_seconds, 3)} s) -> {out / 'analysis.md'}, {out / 'analysis.json'}")
    return 1 if report.counts.mismatches else 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .studies.reproduce import reproduce

    return reproduce(args.scenario, Path(args.out), progress=not args.quiet, parameters=given_parameters(args))


def _add_analyze(sub: _Subparsers) -> None:
    """The ``analyze`` sub-command's options."""
    from .studies.analyze import DEFAULT_BUDGET

    a = sub.add_parser("analyze", help="observability analysis of a model")
    a.add_argument("model", nargs="?", help="library model name (see 'driveobs machines')")
    a.add_argument("--model-file", help="a TOML model file")
    a.add_argument("--order", type=int, help="highest Lie-derivative order of the full matrix (default n-1)")
    a.add_argument("--rows", nargs="+", help="partial matrix rows, e.g. i_sa:0 i_sb:0 i_sa:1 (output:order)")
    a.add_argument("--constant-inputs", action="store_true", help="inputs constant (no input derivatives)")
    a.add_argument(
        "--at",
        action="append",
        metavar="NAME=VALUE",
        help="a point: every state and input (input derivatives such as dv_sa default to 0)",
    )
    a.add_argument(
        "--parameters",
        choices=["generic", "model"],
        default="generic",
        help="generic rank for almost all parameter values (default) or for the model's values",
    )
    a.add_argument(
        "--arithmetic",
        choices=["modp", "rational"],
        default="modp",
        help="exact arithmetic of the generic rank: modulo 2^31-1 (default) or fractions",
    )
    a.add_argument("--tol", type=float, default=1e-9, help="relative singular-value tolerance at --at (1e-9)")
    a.add_argument(
        "--unknown",
        action="append",
        metavar="NAME,...",
        help="parameters treated as unknown constants: which of them (or which combinations) the outputs identify",
    )
    a.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET,
        metavar="SECONDS",
        help=f"time budget of the symbolic stage (Lie derivatives, determinant, singular set; default "
        f"{DEFAULT_BUDGET:g} s, 0: skip); the generic rank and the kernel are always computed",
    )
    a.add_argument("--format", choices=["text", "latex", "json"], default="text")
    add_parameter_arguments(a)
    a.set_defaults(func=_cmd_analyze)


def _add_export(sub: _Subparsers) -> None:
    """The ``export`` sub-command's options."""
    e = sub.add_parser("export", help="write a library model as a TOML model file")
    e.add_argument("model", nargs="?")
    e.add_argument("--model-file")
    e.add_argument("--out", help="file to write (default: standard output)")
    add_parameter_arguments(e)
    e.add_argument(
        "--nominal",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="nominal (scaling) value of a state or input, SI (default with --param: from a parameter of "
        "the same unit where there is one)",
    )
    e.set_defaults(func=_cmd_export)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="driveobs", description="Observability of sensorless electric drives.")
    sub = p.add_subparsers(dest="command", required=True)

    m = sub.add_parser("machines", help="list the machine library with parameters and units")
    m.add_argument("--format", choices=["text", "json"], default="text")
    m.set_defaults(func=_cmd_machines)

    _add_analyze(sub)
    _add_export(sub)

    pa = sub.add_parser("paper", help="derive and check every analytic result of the paper (sections 2-4)")
    pa.add_argument("--out", default="results/paper")
    pa.set_defaults(func=_cmd_paper)

    r = sub.add_parser("reproduce", help="run the paper's simulation studies (section 5)")
    r.add_argument("scenario", help="scenario name or 'all'")
    r.add_argument("--out", default="results")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    add_parameter_arguments(r)  # applied to every model of the scenario that has the parameter
    r.set_defaults(func=_cmd_reproduce)

    # subcommands implemented in their own modules: each module has add_arguments(parser) and run(args) -> int
    for name, module, text in (
        ("map", "studies.maps", "observability maps over an operating envelope"),
        ("estimate", "studies.estimate", "run the EKF(s) and the monitors on a recording (measured or simulated)"),
        ("codegen", "codegen.command", "write the C library of a model: the EKF step and the observability monitor"),
        ("sweep", "studies.sweep.command", "parameter, noise and operating-point sweeps on Dask (Monte-Carlo runs)"),
        ("report", "report.command", "one self-contained HTML file (opens offline) of an output folder"),
    ):
        mod = importlib.import_module(f"driveobs.{module}")
        sp_ = sub.add_parser(name, help=text)
        mod.add_arguments(sp_)
        sp_.set_defaults(func=mod.run)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args))
    except DriveObsError as exc:
        text = " ".join(str(exc).split())  # one line, whatever the message holds
        print(f"driveobs: error: {text}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into head
        return 0
    except KeyboardInterrupt:  # Ctrl-C: every output is atomic, so nothing is left half-written
        # a second Ctrl-C while the interpreter shuts down (worker processes, threads) must not turn the exit
        # into a traceback or a death by signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("driveobs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
