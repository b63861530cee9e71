"""One C library from a model: the generated components in one header and one source file.

:func:`build_library` generates the components asked for (``"ekf"``: :func:`driveobs.codegen.ekf.generate_ekf`,
``"monitor"``: :func:`driveobs.codegen.monitor.generate_monitor`) with one prefix and one precision and joins
them into ``<prefix>.h`` (one include guard around every component's declarations) and ``<prefix>.c`` (which
includes ``<prefix>.h`` and ``math.h`` only). :func:`write_library` writes both files atomically
(:mod:`driveobs.atomic`): a failure leaves no half-written file behind.

Two models' libraries link into one program as long as their prefixes differ: every exported name, type,
enumerator and include guard starts with the prefix, nothing else is global.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..atomic import write_text
from ..errors import DriveObsError, GeneratedCodeError
from ..model import Model
from ..monitor import MonitorConfig
from ..version import __version__
from .component import CComponent, OpCount
from .cprint import Precision, check_prefix
from .monitor import Derivatives, MonitorLayout, generate_monitor, model_name

__all__ = ["COMPONENTS", "CLibrary", "build_library", "parse_components", "write_library"]

#: the components a library can hold, in the order they are written
COMPONENTS: tuple[str, ...] = ("ekf", "monitor")


@dataclass(frozen=True)
class CLibrary:
    """A generated library: ``header`` (``<prefix>.h``), ``source`` (``<prefix>.c``) and its components.

    Attributes
    ----------
    monitor
        The monitor's layout (the order of its arrays), if the library has a monitor.
    skipped
        ``(component, reason)`` of the components left out (``optional`` in :func:`build_library`).
    """

    prefix: str
    precision: Precision
    header: str
    source: str
    components: tuple[CComponent, ...]
    monitor: MonitorLayout | None = None
    skipped: tuple[tuple[str, str], ...] = ()

    @property
    def header_name(self) -> str:
        return f"{self.prefix}.h"

    @property
    def source_name(self) -> str:
        return f"{self.prefix}.c"

    def component(self, name: str) -> CComponent:
        for c in self.components:
            if c.name == name:
                return c
        raise GeneratedCodeError(f"codegen: the library {self.prefix!r} has no component {name!r}")

    @property
    def ops(self) -> OpCount:
        """The operations of one step of every component."""
        total = OpCount()
        for c in self.components:
            total = total + c.ops
        return total


def parse_components(text: str, where: str = "--what") -> tuple[str, ...]:
    """``"ekf,monitor"`` -> ``("ekf", "monitor")``: known names, none twice, at least one."""
    names = [t.strip() for t in str(text).split(",")]
    if not names or any(not n for n in names):
        raise GeneratedCodeError(f"{where} {text!r}: expected a comma-separated list of {', '.join(COMPONENTS)}")
    for n in names:
        if n not in COMPONENTS:
            raise GeneratedCodeError(f"{where}: unknown component {n!r} (known: {', '.join(COMPONENTS)})")
    if len(set(names)) != len(names):
        raise GeneratedCodeError(f"{where} {text!r}: a component is named twice")
    return tuple(n for n in COMPONENTS if n in names)


def _ekf(model: Model, prefix: str, precision: Precision, method: str) -> CComponent:
    from . import ekf

    return ekf.generate_ekf(model, prefix=prefix, precision=precision, method=method)  # type: ignore[arg-type]


def build_library(
    model: Model,
    *,
    prefix: str,
    what: Sequence[str] = COMPONENTS,
    precision: Precision = "double",
    method: str = "euler",
    derivatives: Derivatives = "filter",
    monitor_config: MonitorConfig | None = None,
    windowed: bool = True,
    window_max: int | None = None,
    optional: Sequence[str] = (),
) -> CLibrary:
    """Generate the components ``what`` of ``model`` and join them (see the module docstring).

    Parameters
    ----------
    model
        The model, with the parameter values the defaults carry (``<p>_monitor_default_params``).
    prefix
        The prefix of every exported name (:func:`~driveobs.codegen.cprint.check_prefix`).
    what
        Component names (:data:`COMPONENTS`).
    precision
        ``"double"`` or ``"float"``.
    method
        The EKF's discretisation (``"euler"`` or ``"rk4"``).
    derivatives
        The monitor's derivative source (``"filter"`` or ``"model"``).
    monitor_config
        The monitor settings of ``<p>_monitor_default_config`` (optional).
    windowed, window_max
        The monitor's windowed measure and the longest window its state holds
        (:func:`~driveobs.codegen.monitor.generate_monitor`).
    optional
        Components left out, with the reason in :attr:`CLibrary.skipped`, when ``model`` is not one they
        serve (e.g. the monitor for a DC machine); any other component's refusal is an error.
    """
    p = check_prefix(prefix)
    model_id = model_name(model)
    names = parse_components(",".join(what), "components")
    comps: list[CComponent] = []
    layout = None
    skipped: list[tuple[str, str]] = []
    for name in names:
        if name == "ekf":
            comps.append(_ekf(model, p, precision, method))
            continue
        try:
            code = generate_monitor(
                model,
                prefix=p,
                precision=precision,
                derivatives=derivatives,
                config=monitor_config,
                windowed=windowed,
                window_max=window_max,
            )
        except DriveObsError as exc:
            if name not in optional:
                raise
            skipped.append((name, str(exc)))
            continue
        comps.append(code.component)
        layout = code.layout
    if not comps:
        raise GeneratedCodeError(f"codegen: nothing to generate for model {model.name!r}: {skipped[0][1]}")
    guard = f"DRIVEOBS_{p}_h"
    head = [
        f"/* {p}.h: generated by driveobs {__version__} from model {model_id}; {precision} precision. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        *(c.header for c in comps),
        f"#endif /* {guard} */",
        "",
    ]
    src = [f"/* {p}.c: generated by driveobs {__version__} from model {model_id}. */", f'#include "{p}.h"', ""]
    for c in comps:
        own = f'#include "{c.header_name}"'
        lines = [ln for ln in c.source.splitlines() if ln.strip() != own]
        if any(ln.startswith("#include") and ln.strip() != "#include <math.h>" for ln in lines):
            raise GeneratedCodeError(f"codegen: the {c.name} component includes more than math.h")
        src += [f"/* ---- {c.name} ---- */", *lines, ""]
    return CLibrary(p, precision, "\n".join(head), "\n".join(src), tuple(comps), layout, tuple(skipped))


def write_library(lib: CLibrary, out: str | os.PathLike[str]) -> list[Path]:
    """Write ``out/<prefix>.h`` and ``out/<prefix>.c`` (each atomically); returns the paths."""
    folder = Path(out)
    paths = [folder / lib.header_name, folder / lib.source_name]
    write_text(paths[0], lib.header)
    write_text(paths[1], lib.source)
    return paths
