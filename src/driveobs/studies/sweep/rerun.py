"""``driveobs sweep SPEC --out D --rerun RUN``: one run of the sweep alone, with its signals.

The run's axis values and noise seed come from the design (:mod:`.design`), so the rerun is the run of the
sweep: its row (``D/run-<RUN>/row.json``) equals the dataset's row of that run (tested). Written::

    D/run-<RUN>/row.json                    the run's row (axes, seed, metrics)
    D/run-<RUN>/recording.parquet           the plant's recording
    D/run-<RUN>/<ekf label>/estimates.parquet   t, every estimated state, P_<state>
"""

from __future__ import annotations

from pathlib import Path

from ...atomic import atomic_path
from ...errors import SweepError
from ...estimation import Estimate
from ...jsonfile import write_json
from .design import design
from .registry import get_study
from .spec import SweepSpec
from .study import RunDetail

__all__ = ["rerun", "rerun_detail"]


def rerun_detail(spec: SweepSpec, run: int) -> RunDetail:
    """Run ``run`` of ``spec`` alone (no files written)."""
    plan = design(spec)
    if not 0 <= run < plan.n_runs:
        raise SweepError(f"--rerun {run}: the sweep has the runs 0 to {plan.n_runs - 1}")
    return get_study(spec).run_detail(plan.rows(range(run, run + 1))[0])


def rerun(spec: SweepSpec, out: str | Path, run: int) -> Path:
    """Run ``run`` of ``spec`` alone into ``out/run-<run>/`` (see the module docstring); returns that folder."""
    detail = rerun_detail(spec, run)
    folder = Path(out) / f"run-{run}"
    write_json(folder / "row.json", detail.row)
    if detail.recording is not None:
        detail.recording.save_parquet(folder / "recording.parquet")
    for label, est in detail.estimates.items():
        _write_estimate(est, folder / label / "estimates.parquet")
    return folder


def _write_estimate(est: Estimate, path: Path) -> None:
    """``t``, every estimated state and ``P_<state>``, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pandas(est.to_frame(), preserve_index=False), tmp)
