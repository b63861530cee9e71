"""``driveobs map``: the options (:func:`add_arguments`) and the command (:func:`run`)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping, Sequence

from ...errors import MapError
from ...flux import InductionRoles, SynchronousFlux
from ...model import Model
from ...modelfile import load_model
from ...outdir import check_output_folder
from ...params import (
    ParameterValues,
    add_parameter_arguments,
    apply_parameters,
    base_source,
    given_parameters,
    parameter_record,
)
from ...points import parse_at
from .closedloop import closed_loop_map, default_closed_loop_envelope
from .grid import Axis, ObservabilityMap, field_current, nominal_value
from .im import default_im_envelope, im_operating_map
from .injection import default_amplitude, sm_injection_map
from .sm import default_dq_envelope, sm_dq_map

__all__ = ["add_arguments", "run"]


# ---------------------------------------------------------------------------------------------- CLI
_KINDS = ("operating", "injection", "dq", "closed-loop")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``driveobs map``."""
    parser.add_argument("machine", nargs="?", help="library machine (im, wrsm, hesm, ipmsm, spmsm, syrm, ...)")
    parser.add_argument("--model-file", help="a TOML model file instead of a library machine")
    parser.add_argument(
        "--kind",
        choices=_KINDS,
        help="operating: the IM (omega_e, T_m) plane (default for induction machines); "
        "injection: HF injection at standstill/low speed (default for synchronous machines); "
        "dq: a synchronous machine at speed over (i_sd, i_sq); "
        "closed-loop: sensorless IM speed control over (omega_ref, T_l), where each observer loses control",
    )
    parser.add_argument(
        "--envelope",
        nargs="+",
        default=[],
        metavar="NAME=LO:HI[:N]",
        help="axis ranges: omega_e, T_m (operating); I_HF (A), f_HF (Hz) (injection); "
        "i_sd, i_sq (dq); omega_ref (rad/s), T_l (N m) (closed-loop). N is the number of points",
    )
    parser.add_argument("--points", type=int, help="grid points per axis when an axis gives no N")
    parser.add_argument("--psi-rd", type=float, help="rotor flux of the IM steady states, Wb (default: nominal)")
    parser.add_argument("--speed", type=float, nargs="+", help="electrical speed(s), rad/s (injection: default 0)")
    parser.add_argument("--axis", nargs="+", help="injection axes: d, q, f (field winding)")
    parser.add_argument(
        "--at", nargs="+", default=[], metavar="NAME=VALUE", help="operating point currents i_sd, i_sq, i_f (A)"
    )
    parser.add_argument("--no-numeric", action="store_true", help="skip the numeric full-order measures")
    parser.add_argument("--no-figures", action="store_true", help="write no PNG")
    parser.add_argument("--threads", type=int, help="worker threads of the numeric measures")
    parser.add_argument(
        "--scenario",
        default="im-sensorless-regeneration",
        help="closed-loop: the closed-loop scenario (name or file) giving the plant, controller, observers and "
        "lost-control rule (default: im-sensorless-regeneration)",
    )
    parser.add_argument("--observers", nargs="+", help="closed-loop: the scenario's observers to run (default: all)")
    parser.add_argument("--workers", type=int, help="closed-loop: worker processes (default: the cores)")
    parser.add_argument("--out", required=True, help="output directory")
    add_parameter_arguments(parser)


def _parse_envelope(
    items: Sequence[str], allowed: Mapping[str, str], points: int | None, defaults: Mapping[str, Axis]
) -> dict[str, Axis]:
    out: dict[str, Axis] = {}
    for item in items:
        name, sep, spec = item.partition("=")
        name = name.strip()
        parts = spec.split(":")
        if not sep or not name or len(parts) not in (2, 3):
            raise MapError(f"--envelope {item!r}: expected NAME=LO:HI or NAME=LO:HI:N")
        if name not in allowed:
            raise MapError(f"--envelope {item!r}: {name!r} is not an axis of this map (axes: {', '.join(allowed)})")
        if name in out:
            raise MapError(f"--envelope: {name!r} is given twice")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise MapError(f"--envelope {item!r}: the bounds must be numbers") from None
        try:
            n = int(parts[2]) if len(parts) == 3 else (points or defaults[name].n)
        except ValueError:
            raise MapError(f"--envelope {item!r}: the number of points must be an integer") from None
        if n < 2 or n > 4001:
            raise MapError(f"--envelope {item!r}: the number of points must be between 2 and 4001, got {n}")
        try:
            out[name] = Axis(name, lo, hi, n, allowed[name], log=defaults[name].log and lo > 0)
        except MapError as exc:
            raise MapError(f"--envelope {item!r}: {exc}") from None
    for name, ax in defaults.items():
        if name not in out:
            n = points if points else ax.n
            out[name] = Axis(name, ax.lo, ax.hi, n, ax.unit, ax.log)
    return out


def _parse_at(items: Sequence[str]) -> dict[str, float]:
    return parse_at(items, allowed=("i_sd", "i_sq", "i_f"), unit="A", error=MapError)


def _model(args: argparse.Namespace) -> tuple[Model, ParameterValues]:
    """The machine of the command line (library or model file) with the ``--param``/``--params`` values."""
    from ...machines import get_machine

    if args.model_file and args.machine:
        raise MapError("give either a library MACHINE or --model-file, not both")
    if args.model_file:
        model = load_model(args.model_file)
    elif args.machine:
        model = get_machine(args.machine)
    else:
        raise MapError("name a machine (e.g. 'driveobs map im --out DIR') or give --model-file")
    given = given_parameters(args)
    return apply_parameters(model, given), given


def _kind(args: argparse.Namespace, model: Model) -> str:
    """The map asked for (``--kind``, else the machine's default), refused when the machine is not of its kind."""
    if args.points is not None and not (2 <= args.points <= 4001):
        raise MapError(f"--points: expected 2..4001 points per axis, got {args.points}")
    if args.threads is not None and args.threads < 1:
        raise MapError(f"--threads: expected a positive number, got {args.threads}")
    if args.psi_rd is not None and not (math.isfinite(args.psi_rd) and args.psi_rd > 0):
        raise MapError(f"--psi-rd: the rotor flux must be a positive number of Wb, got {args.psi_rd}")
    is_im = isinstance(model.flux, InductionRoles)
    is_sm = isinstance(model.flux, SynchronousFlux)
    kind = args.kind or ("operating" if is_im else "injection" if is_sm else None)
    declared = "declares no [flux] table" if model.flux is None else f"declares [flux] kind = {model.flux.kind!r}"
    if kind is None:
        raise MapError(
            f"model {model.name!r} is neither an induction machine nor a synchronous machine; maps exist for those "
            f"(it {declared}; the maps find a machine's states through the roles of its [flux] table, see "
            "driveobs.flux)"
        )
    if kind == "operating" and not is_im:
        raise MapError(f'--kind operating: {model.name!r} is not an induction machine (it {declared}, not "induction")')
    if kind == "closed-loop" and not is_im:
        raise MapError(f"--kind closed-loop: {model.name!r} is not an induction machine")
    if kind in ("injection", "dq") and not is_sm:
        raise MapError(f'--kind {kind}: {model.name!r} is not a synchronous machine (it {declared}, not "synchronous")')
    return str(kind)


def _operating(args: argparse.Namespace, model: Model, at: Mapping[str, float]) -> ObservabilityMap:
    if args.speed or args.axis or at:
        raise MapError("--speed, --axis and --at apply to synchronous machines, not to the IM operating map")
    dw, dT = default_im_envelope(model, args.psi_rd)
    env = _parse_envelope(args.envelope, {"omega_e": "rad/s", "T_m": "N m"}, args.points, {"omega_e": dw, "T_m": dT})
    return im_operating_map(
        model,
        omega_e=env["omega_e"],
        T_m=env["T_m"],
        psi_rd=args.psi_rd,
        numeric=not args.no_numeric,
        threads=args.threads,
    )


def _dq(args: argparse.Namespace, model: Model, at: Mapping[str, float]) -> ObservabilityMap:
    if args.axis:
        raise MapError("--axis applies to the injection map")
    if args.speed is not None and len(args.speed) != 1:
        raise MapError("--speed: the dq map takes one speed")
    field = field_current(model)  # the field winding, found through the model's roles
    i_f = at.get("i_f")
    dd, dq = default_dq_envelope(
        model, i_f if i_f is not None else (nominal_value(model, field) if field is not None else None)
    )
    env = _parse_envelope(args.envelope, {"i_sd": "A", "i_sq": "A"}, args.points, {"i_sd": dd, "i_sq": dq})
    return sm_dq_map(
        model,
        i_sd=env["i_sd"],
        i_sq=env["i_sq"],
        omega=args.speed[0] if args.speed else None,
        i_f=i_f,
        numeric=not args.no_numeric,
        threads=args.threads,
    )


def _injection(args: argparse.Namespace, model: Model, at: Mapping[str, float]) -> ObservabilityMap:
    defaults = {
        "I_HF": Axis("I_HF", 0.0, default_amplitude(model), 11, "A"),
        "f_HF": Axis("f_HF", 50.0, 2000.0, 12, "Hz", log=True),
    }
    env = _parse_envelope(args.envelope, {"I_HF": "A", "f_HF": "Hz"}, args.points, defaults)
    return sm_injection_map(
        model,
        amplitude=env["I_HF"],
        frequency=env["f_HF"],
        axes=args.axis,
        speeds=tuple(args.speed) if args.speed else (0.0,),
        i_sd=at.get("i_sd"),
        i_sq=at.get("i_sq"),
        i_f=at.get("i_f"),
    )


def _closed_loop(args: argparse.Namespace, model: Model, at: Mapping[str, float]) -> ObservabilityMap:
    if args.speed or args.axis or at or args.psi_rd is not None or args.no_numeric or args.threads:
        raise MapError("--speed, --axis, --at, --psi-rd, --no-numeric and --threads do not apply to --kind closed-loop")
    if args.workers is not None and args.workers < 1:
        raise MapError(f"--workers: expected a positive number, got {args.workers}")
    dw, dT = default_closed_loop_envelope(args.scenario)
    env = _parse_envelope(
        args.envelope, {"omega_ref": "rad/s", "T_l": "N m"}, args.points, {"omega_ref": dw, "T_l": dT}
    )
    return closed_loop_map(args.scenario, env["omega_ref"], env["T_l"], observers=args.observers, workers=args.workers)


def run(args: argparse.Namespace) -> int:
    """``driveobs map``: compute the map and write ``map.parquet``, ``map.json`` and the figures."""
    model, given = _model(args)
    # the output folder is checked before anything is computed (map.png, map_omega_*.png: the figures)
    check_output_folder(
        args.out,
        files=("map.parquet", "map.json", "map.png"),
        inputs={"the model file": args.model_file, **given.files()},
    )
    kind = _kind(args, model)
    at = _parse_at(args.at)
    if kind == "closed-loop":
        if given:
            raise MapError(
                "--param/--params: the closed-loop map takes the plant's and the observers' parameters from its "
                "scenario (--scenario); write them there"
            )
        mp = _closed_loop(args, model, at)
    if kind not in ("operating", "closed-loop"):
        if args.psi_rd is not None:
            raise MapError("--psi-rd applies to the induction machine")
        if "i_f" in at and field_current(model) is None:  # i_f: the map's name of the field current
            raise MapError(f"--at i_f: {model.name!r} has no field winding")
    if kind != "closed-loop":
        build = {"operating": _operating, "dq": _dq, "injection": _injection}[kind]
        mp = build(args, model, at)
    mp.info["parameters"] = parameter_record(model, given, base=base_source(args.model_file), base_file=args.model_file)
    written = mp.write(args.out, figures=not args.no_figures)
    secs = mp.info.get("seconds", 0.0)
    print(f"{mp.kind} map of {mp.model}: {len(mp)} points in {secs:.2f} s -> " + ", ".join(str(p) for p in written))
    return 0
