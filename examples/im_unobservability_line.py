"""The induction machine's unobservability line and its observability map (paper section 4.4).

Derives the line ``omega_s = 0`` in the (omega_e, T_m) plane from the library IM's equations (the slope
``-2 R_r/(3 p psi_rd^2)`` with the physical torque; the paper's print, without the 3/2, is ``im_paper``),
evaluates it for the machine's parameters, then computes the map of the IM condition
``d/dt arctan(tau_r omega_e) + omega_s`` and of the numeric smallest singular value over an operating
envelope: both vanish on the line, where the machine without a speed sensor is not observable.

Run: ``python examples/im_unobservability_line.py OUT [--small]``; ``OUT/map.png``, ``map.json``, ``map.parquet``.
"""

import argparse
import json
from pathlib import Path

import sympy as sp

from driveobs import get_machine, induction_conditions, unobservability_line
from driveobs.cli import main

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("out", type=Path)
parser.add_argument("--small", action="store_true", help="a coarse grid (CI)")
args = parser.parse_args()

for name in ("im", "im_paper"):
    model = get_machine(name)
    line = unobservability_line(induction_conditions(model))
    print(f"{name}: omega_e = {sp.simplify(line.slope)} * T_m")

n = 9 if args.small else 61
envelope = [f"omega_e=-40:40:{n}", f"T_m=-20:20:{n}"]
code = main(["map", "im", "--envelope", *envelope, "--out", str(args.out)] + (["--no-numeric"] if args.small else []))
info = json.loads((args.out / "map.json").read_text())["info"]
slope = info["unobservability_line"]["slope"]
print(f"for the library IM at psi_rd = {info['psi_rd']} Wb: slope {slope:.4g} rad/s per N m")
print(f"map -> {args.out / 'map.png'}")
raise SystemExit(code)
