"""C code for a drive controller: the EKF step and the observability monitor of the WRSM (sections 3.4, 5.1).

``driveobs codegen`` writes ``wrsm.h`` / ``wrsm.c`` (C99, no allocation, one function per sample, generated
from the same symbolic model as everything else) with the settings of ``configs/wrsm-6.1.toml``. Then,
where a C compiler is found, the controller stub ``controller/main.c`` is compiled against it and run: it
feeds one sample at standstill with constant currents to the monitor, which must answer "observability
not guaranteed" (``omega = omega_O``), and exits 0 when it does.

Run: ``python examples/codegen_c.py OUT [--small]``; ``OUT/wrsm.h``, ``OUT/wrsm.c``, ``OUT/controller``.
"""

import argparse
import shutil
import subprocess
from pathlib import Path

from driveobs.cli import main

HERE = Path(__file__).resolve().parent
parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("out", type=Path)
parser.add_argument("--small", action="store_true", help="accepted for the gallery test (the same work)")
args = parser.parse_args()

config = HERE / "configs" / "wrsm-6.1.toml"  # the EKF's method and the monitor's settings, as for estimate
if main(["codegen", "wrsm", "--what", "ekf,monitor", "--config", str(config), "--out", str(args.out)]) != 0:
    raise SystemExit("driveobs codegen failed")
compiler = shutil.which("cc") or shutil.which("gcc")
if compiler is None:
    print("no C compiler found: the sources are written, the controller stub is not compiled")
    raise SystemExit(0)
exe = args.out / "controller"
cmd = [compiler, "-std=c99", "-O2", "-Wall", f"-I{args.out}", str(HERE / "controller" / "main.c")]
subprocess.run([*cmd, str(args.out / "wrsm.c"), "-lm", "-o", str(exe)], check=True)
code = subprocess.run([str(exe)]).returncode
print(f"{exe}: exit {code} ({'flag raised at standstill, as it must be' if code == 0 else 'unexpected answer'})")
raise SystemExit(code)
