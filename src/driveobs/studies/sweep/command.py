"""``driveobs sweep SPEC.toml --out D [--scheduler ADDRESS] [--workers N] [--resume] [--rerun RUN]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ...errors import SweepError

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``driveobs sweep``."""
    parser.add_argument("spec", help="the sweep file (TOML): base study, axes, metrics, analysis")
    parser.add_argument("--out", required=True, help="output folder (the Parquet dataset, summary, figures)")
    parser.add_argument("--scheduler", help="address of a running Dask scheduler, e.g. tcp://host:8786")
    parser.add_argument(
        "--workers", type=int, help="worker processes of the local cluster (default: one per core; 0: no Dask)"
    )
    parser.add_argument("--resume", action="store_true", help="complete an interrupted sweep in --out")
    parser.add_argument("--rerun", type=int, metavar="RUN", help="rerun one run alone into OUT/run-RUN/ (its signals)")
    parser.add_argument("--no-analysis", action="store_true", help="only the dataset (no summary, no figures)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the command; 0 on success (errors are :class:`~driveobs.errors.DriveObsError`)."""
    from .analysis import event_name, write_analysis
    from .execute import run_sweep
    from .load import load_sweep

    spec = load_sweep(args.spec)
    out = Path(args.out)
    if args.rerun is not None:
        from .rerun import rerun

        path = rerun(spec, out, args.rerun)
        print(f"driveobs sweep: run {args.rerun} written to {path}", file=sys.stderr)
        return 0
    if args.workers is not None and args.workers < 0:
        raise SweepError(f"--workers: must be 0 (no Dask) or a number of worker processes, got {args.workers}")
    res = run_sweep(
        spec, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume, progress=not args.quiet
    )
    done = sum(i.runs for i in res.infos)
    print(
        f"driveobs sweep: {done} runs in {res.seconds:.1f} s ({res.runs_per_second:.2f} runs/s); "
        f"{res.n_runs} of {res.n_runs} in {out / 'runs'}",
        file=sys.stderr,
    )
    if not args.no_analysis:
        summary = write_analysis(spec, out)
        key = event_name(spec)  # diverged, or lost_control for a closed loop
        counts = {k: {"runs": v["runs"], "fraction": v["fraction"]} for k, v in summary[key].items()}
        print(json.dumps({key: counts, "runs": summary["runs"]}), file=sys.stderr)
    return 0
