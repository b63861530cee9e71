"""A Monte-Carlo sweep of the sensorless IM filter under parameter mismatch, noise and load (section 5.2).

Takes the shipped sweep file ``sweeps/im-mismatch.toml`` (the section-5.2 EKF without speed sensor, +-20 %
on R_s, R_r, L_s, L_r, M, current noise, load torque and stator frequency drawn from one seeded Latin
hypercube), with fewer runs, and runs it with ``driveobs sweep``: every run's metrics go to a Parquet
dataset, and the analysis draws where in the (T_m, omega_e) plane the filter diverges, next to the
unobservability line ``omega_s = 0`` of section 4.4. ``OUT/sweep/`` holds the dataset, summary and figures.

Run: ``python examples/sweep.py OUT [--small] [--runs N]`` (Dask's local cluster unless ``--small``).
"""

import argparse
import re
from pathlib import Path

from driveobs.cli import main

HERE = Path(__file__).resolve().parent
parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("out", type=Path)
parser.add_argument("--small", action="store_true", help="6 runs in this process (CI)")
parser.add_argument("--runs", type=int, default=200, help="number of runs (default 200; the file has 10,000)")
args = parser.parse_args()

runs = 6 if args.small else args.runs
spec = (HERE / "sweeps" / "im-mismatch.toml").read_text()
spec, n = re.subn(r"(?m)^runs = \d+$", f"runs = {runs}", spec)
if n != 1:
    raise SystemExit("examples/sweeps/im-mismatch.toml: no 'runs = N' line to change")
spec = re.sub(r"(?m)^chunk = \d+$", f"chunk = {max(1, min(50, runs // 4))}", spec)
args.out.mkdir(parents=True, exist_ok=True)
(args.out / "sweep.toml").write_text(spec)
workers = ["--workers", "0"] if args.small else []
code = main(["sweep", str(args.out / "sweep.toml"), "--out", str(args.out / "sweep"), "--quiet", *workers])
print("\n".join(str(p) for p in sorted((args.out / "sweep").rglob("*.png"))))
raise SystemExit(code)
