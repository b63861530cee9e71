"""Analyse your own machine from a TOML model file (paper section 2.3.2, the series DC machine).

Writes ``my_series_dc.toml`` (your machine: equations, outputs, parameters with units), loads it as any
user would, prints the observability analysis (generic rank, determinant, the singular set ``i_a = 0``),
and plots the smallest singular value of the scaled observability matrix along the armature current: it
vanishes at ``i_a = 0`` only, where the determinant ``-K^2 i_a^2/(J L^2)`` does.

Run: ``python examples/own_machine.py OUT [--small]``; figures in ``OUT/``.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from driveobs import analyze, load_model, rank_at

MODEL = """
[model]
name = "my_series_dc"
states = ["i_a", "Omega", "T_l"]
inputs = ["v"]
[dynamics]
i_a = "(v - R*i_a - K*i_a*Omega)/L"
Omega = "(K*i_a**2 - T_l - f_v*Omega)/J"
T_l = "0"
[outputs]
i_a = "i_a"
[parameters]
R = { value = 0.5, unit = "ohm" }
L = { value = 0.01, unit = "H" }
K = { value = 0.05, unit = "V s/rad/A" }
J = { value = 0.01, unit = "kg m^2" }
f_v = { value = 1e-4, unit = "N m s/rad", constraint = "nonnegative" }
"""

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("out", type=Path)
parser.add_argument("--small", action="store_true", help="fewer points (CI)")
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)
(args.out / "my_series_dc.toml").write_text(MODEL)
model = load_model(args.out / "my_series_dc.toml")
print(analyze(model).to_text())

currents = np.linspace(-2.0, 2.0, 41 if args.small else 401)
sigma = [rank_at(model, {"i_a": i, "Omega": 50.0, "T_l": 0.1, "v": 30.0}).sigma_min for i in currents]
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.semilogy(currents, np.maximum(sigma, 1e-18))
ax.set(xlabel="i_a (A)", ylabel="sigma_min (scaled)", title="Series DC: observability along i_a")
ax.axvline(0.0, color="r", ls="--", lw=1, label="singular set i_a = 0")
ax.legend()
fig.tight_layout()
fig.savefig(args.out / "sigma_min_along_i_a.png", dpi=120)
print(f"figure -> {args.out / 'sigma_min_along_i_a.png'}")
