"""The paper's WRSM at standstill with a high-frequency field-current injection (paper section 5.1).

Runs the study ``wrsm-standstill-hf`` (simulation compiled from the symbolic WRSM, PI current control, the
EKF started 1 rad off, the observability vector from the true and the estimated signals, the monitor), then
compares the position error of each named window: it stays at 1 rad at standstill without injection
(``omega = omega_O``: the determinant vanishes) and drops within milliseconds once ``i_f`` carries the
1 kHz injection, which turns the observability vector. Figures and ``summary.json`` go to ``OUT/``.

Run: ``python examples/wrsm_field_injection.py OUT [--small]`` (about 5 s either way).
"""

import argparse
import json
from pathlib import Path

from driveobs.studies.reproduce import run_scenario, write_run
from driveobs.studies.scenario import load_scenario

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("out", type=Path)
parser.add_argument("--small", action="store_true", help="accepted for the gallery test; the study is short")
args = parser.parse_args()

scenario = load_scenario("wrsm-standstill-hf")
run = run_scenario(scenario, progress=False)
files = write_run(run, args.out)  # recording, estimates, indicators, summary.json, figures/*.png
summary = json.loads((args.out / "summary.json").read_text())
for name, window in summary["windows"].items():
    theta = window["errors"]["ekf"]["theta"]
    print(f"{name:28s} t = {window['t']}: position error RMS {theta['rms']:.3g} rad, max {theta['max']:.3g} rad")
print("\n".join(str(f) for f in files if f.suffix == ".png"))
