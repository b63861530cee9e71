"""The configuration of ``driveobs estimate``: the ``[analysis]``, ``[monitor]``, ``[[filter]]`` and ``[paper]``
tables of a TOML file as typed, frozen objects (read by :mod:`.reading`; the built-in files by :mod:`.defaults`)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...errors import EstimateError
from ...tomltable import parse_toml
from .reading import parse_config
from .specs import AnalysisSpec, FilterSpec

__all__ = ["EstimateConfig"]


@dataclass(frozen=True)
class EstimateConfig:
    """A configuration file of ``driveobs estimate`` (see the module docstring).

    Attributes
    ----------
    source
        Where it comes from, for messages.
    analysis
        Windows, reference, monitor.
    filters
        The EKFs, in order.
    paper
        The ``[paper]`` table (the paper's tuning and a note), copied into the summary.
    machine
        The ``machine`` key of ``[analysis]`` (the library model the file is written for), or ``None``.
    """

    source: str
    analysis: AnalysisSpec
    filters: tuple[FilterSpec, ...]
    paper: dict[str, Any] = field(default_factory=dict)
    machine: str | None = None

    @classmethod
    def from_toml(cls, text: str, *, source: str = "<config>") -> EstimateConfig:
        """Parse a configuration file's text (errors name the file and the key)."""
        analysis, filters, paper, machine = parse_config(
            parse_toml(text, source, EstimateError, what="configuration file")
        )
        return cls(source, analysis, filters, paper, machine)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> EstimateConfig:
        """Read a configuration file (at most 1 MiB of UTF-8 text; errors name the file)."""
        p = Path(path)
        if not p.is_file():
            raise EstimateError(f"{p}: no such configuration file")
        if p.stat().st_size > _MAX_CONFIG_BYTES:
            raise EstimateError(f"{p}: larger than {_MAX_CONFIG_BYTES} bytes; a configuration is a short file")
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise EstimateError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except OSError as exc:
            raise EstimateError(f"{p}: cannot be read ({exc.strerror or exc})") from None
        return cls.from_toml(text, source=str(p))


#: the largest configuration file read (a configuration is a few tables; full Q matrices of 100 states fit)
_MAX_CONFIG_BYTES = 1 << 20
