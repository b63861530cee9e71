"""The stages of a run of ``driveobs estimate``: wall time, CPU time (all threads) and peak memory of each."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

__all__ = ["StageTime", "Stages"]


@dataclass(frozen=True)
class StageTime:
    """One stage of a run (``summary.json``: ``stages``).

    Attributes
    ----------
    stage
        ``read``, ``setup``, ``ekf:<label>``, ``indicators``, ``self-checks``, ``write``.
    wall_s, cpu_s
        Wall time and CPU time of the process (every thread), s.
    peak_rss_bytes
        Peak resident memory, bytes (Linux ``VmHWM``), or ``None`` where it cannot be read.
    peak_is_per_stage
        Whether the peak was reset at the start of the stage (else it is the process's peak so far).
    """

    stage: str
    wall_s: float
    cpu_s: float
    peak_rss_bytes: int | None
    peak_is_per_stage: bool


def _peak_rss() -> int | None:
    """Peak resident memory of this process since the last reset, bytes (Linux ``VmHWM``)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


class Stages:
    """The stages of one run, in order: ``with stages("name"): ...`` times one (the peak memory is per stage
    where Linux lets us reset it)."""

    def __init__(self) -> None:
        self.items: list[StageTime] = []

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        reset = _reset_peak()
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            self.items.append(StageTime(name, wall, cpu, _peak_rss(), reset))
