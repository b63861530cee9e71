"""Benchmark of the symbolic core (issue 2, section 7): deriving the paper's results from scratch.

Each figure comes from a fresh Python process (no in-process caches), on this machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_SNIPPETS = {
    "wrsm_determinant_dq": (
        "from driveobs.machines import get_machine\n"
        "from driveobs.observability.matrix import observability_matrix\n"
        "from driveobs.observability.determinant import rotor_frame_determinant\n"
        "m = get_machine('wrsm')\n"
        "import time; t = time.perf_counter()\n"
        "rotor_frame_determinant(observability_matrix(m, 'i_sa:0 i_sb:0 i_f:0 i_sa:1 i_sb:1'))\n"
        "print(time.perf_counter() - t)\n"
    ),
    "im_generic_rank_all_parameters_unknown": (
        "from driveobs.machines import get_machine\n"
        "from driveobs.observability.rank import generic_rank\n"
        "m = get_machine('im').augment_parameters()\n"
        "import time; t = time.perf_counter()\n"
        "g = generic_rank(m)\n"
        "print(time.perf_counter() - t)\n"
        "assert g.n == 13\n"
    ),
    "im_6x6_determinant": (
        "from driveobs.machines import get_machine\n"
        "from driveobs.observability.matrix import observability_matrix\n"
        "from driveobs.observability.determinant import determinant\n"
        "m = get_machine('im_scaled')\n"
        "import time; t = time.perf_counter()\n"
        "determinant(observability_matrix(m, 'it_sa:0 it_sb:0 it_sa:1 it_sb:1 it_sa:2 it_sb:2'))\n"
        "print(time.perf_counter() - t)\n"
    ),
}


def _timed_snippet(code: str) -> float:
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def run() -> dict[str, object]:
    """Time ``driveobs paper`` end to end and the headline derivations, each in a fresh process."""
    results: dict[str, object] = {}
    for key, code in _SNIPPETS.items():
        results[f"{key}_s"] = round(min(_timed_snippet(code) for _ in range(2)), 3)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "driveobs.cli", "paper", "--out", tmp], check=True, capture_output=True)
        results["driveobs_paper_wall_s"] = round(time.perf_counter() - t0, 2)
        data = json.loads((Path(tmp) / "analysis.json").read_text())
    results["derivations_s"] = {r["key"]: r["seconds"] for r in data["results"]}
    results["derive_and_compare_total_s"] = data["total_seconds"]
    results["targets"] = {
        "driveobs_paper_wall_s": 20.0,
        "wrsm_determinant_dq_s": 3.0,
        "im_generic_rank_all_parameters_unknown_s": 1.0,
    }
    return results


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
