"""Benchmark of ``driveobs analyze`` on published identifiability benchmarks (issue 9, section 7).

Each model of ``tests/test_engine_published.py`` is exported as a TOML model file and analysed by the CLI
in a fresh process with its parameters unknown, with the default symbolic budget (10 s) and with
``--budget 0`` (rank, kernel and cross-check only). Before the budget existed, ``analyze`` gave no answer
within 400 s on the 11-state Goodwin and pharmacokinetic models (measured on this machine).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
MODELS = {
    "goodwin": "b,c,alpha,beta,gama,delta,sigma",
    "pharmacokinetic": "a1,a2,ka,kc,n,b1,b2",
    "hiv_immune": "lm,d,beta,a,k,u,c,q,b,h",
    "seir": "beta,sigma,gamma,k",
    "lotka_volterra": "a,b,c,d",
}


def run() -> dict[str, object]:
    sys.path.insert(0, str(HERE.parent / "tests"))
    import test_engine_published as published
    from driveobs.modelfile import model_to_toml

    results: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, unknown in MODELS.items():
            path = Path(tmp) / f"{name}.toml"
            path.write_text(model_to_toml(getattr(published, name)()), encoding="utf-8")
            for budget in ("10", "0"):
                t0 = time.perf_counter()
                out = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "driveobs.cli",
                        "analyze",
                        "--model-file",
                        str(path),
                        "--unknown",
                        unknown,
                        "--budget",
                        budget,
                        "--format",
                        "json",
                    ],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                wall = round(time.perf_counter() - t0, 2)
                data = json.loads(out.stdout)
                results[f"{name}_budget_{budget}"] = {
                    "n": data["n"],
                    "rank": data["rank"],
                    "wall_s": wall,
                    "skipped": [s["name"] for s in data["symbolic_stages"] if s["status"] != "done"],
                }
    results["before_s"] = {"goodwin": "> 400 (killed)", "hiv_immune_two_outputs": 0.1}
    results["targets"] = {"every model, --budget 0, wall_s": 10.0, "every model, default budget, wall_s": 15.0}
    return results


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
