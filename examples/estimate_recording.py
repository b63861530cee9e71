"""Estimate position and speed on a bench recording with a mapping file (paper section 6.1, the WRSM).

The shipped recording ``recordings/wrsm_bench.parquet`` holds raw channels (phase currents in mA, voltages
in 0.1 mV, an encoder); ``recordings/wrsm_bench.toml`` maps them to the model's signals (Clarke transform,
units, scale). ``driveobs estimate`` runs the EKF of ``configs/wrsm-6.1.toml`` and the monitor, and
compares the estimates with the encoder: around the standstill at t = 6 s, where ``omega = omega_O``, the
position error is not corrected, while it stays small where the machine is observable.

Run: ``python examples/estimate_recording.py OUT [--small]``; ``OUT/figures/*.png``, ``OUT/summary.json``.
"""

import argparse
import json
from pathlib import Path

from driveobs.cli import main

HERE = Path(__file__).resolve().parent
parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("out", type=Path)
parser.add_argument("--small", action="store_true", help="accepted for the gallery test (the recording is 8 s)")
args = parser.parse_args()

code = main(
    [
        "estimate",
        str(HERE / "recordings" / "wrsm_bench.parquet"),
        "--mapping",
        str(HERE / "recordings" / "wrsm_bench.toml"),
        "--machine",
        "wrsm",
        "--config",
        str(HERE / "configs" / "wrsm-6.1.toml"),
        "--zoom",
        "5",
        "7",
        "--out",
        str(args.out),
    ]
)
summary = json.loads((args.out / "summary.json").read_text())
ekf = summary["metrics"]["filters"]["ekf"]
print(f"position error RMS where observable: {ekf['observable']['theta_error_rms']:.3g} rad")
for core in ekf["unobservable_cores"]:
    print(f"where omega = omega_O, t = {core['t']}: mean |position error| {core['theta_error_mean_abs']:.3g} rad")
print(f"monitor spans (observability not guaranteed): {summary['metrics']['unobservable_spans']}")
raise SystemExit(code)
