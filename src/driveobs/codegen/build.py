"""Compile generated C with the system compiler and load it with :mod:`ctypes` (tests and benchmarks).

The flags are the issue's: ``-std=c99 -Wall -Wextra -Werror -pedantic -O2`` (a warning is a failure), plus
``-fPIC -shared`` to load the result. Nothing here is needed on the controller: it checks and measures the
generated code on the host.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import GeneratedCodeError

#: the strict flags every generated source must compile with
CFLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")
_FILE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*\.[ch]\Z")


def find_compiler() -> str | None:
    """The system C compiler (``$CC``, ``cc`` or ``gcc`` on the PATH), or None."""
    for name in (os.environ.get("CC", ""), "cc", "gcc"):
        if name and (path := shutil.which(name)):
            return path
    return None


@dataclass(frozen=True)
class Build:
    """The result of :func:`build`.

    Attributes
    ----------
    directory
        Where the sources, objects and the library are.
    library
        The shared object.
    objects
        ``<name>.c`` -> its object file.
    stack_usage
        ``function -> bytes`` from ``-fstack-usage`` (empty if not asked for).
    """

    directory: Path
    library: Path
    objects: dict[str, Path]
    stack_usage: dict[str, int]

    def load(self) -> ctypes.CDLL:
        """The library, loaded."""
        return ctypes.CDLL(str(self.library))


def _run(cmd: Sequence[str], what: str) -> None:
    proc = subprocess.run(list(cmd), capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        detail = (proc.stderr or proc.stdout).strip().splitlines()[:20]
        raise GeneratedCodeError(f"{what} failed ({' '.join(cmd[:1])} exit {proc.returncode}):\n" + "\n".join(detail))


def _stack_usage(directory: Path) -> dict[str, int]:
    """``function -> bytes`` of every ``.su`` file (lines ``file:line:col:name  bytes  kind``)."""
    out: dict[str, int] = {}
    for su in sorted(directory.glob("*.su")):
        for line in su.read_text().splitlines():
            parts = line.split("\t")
            if len(parts) >= 2 and parts[1].strip().isdigit():
                out[parts[0].rsplit(":", 1)[-1]] = int(parts[1])
    return out


def build(
    files: Mapping[str, str],
    directory: Path,
    *,
    name: str = "generated",
    flags: Sequence[str] = (),
    stack_usage: bool = False,
) -> Build:
    """Write ``files`` (file name -> text) to ``directory``, compile every ``.c`` and link one shared object.

    Parameters
    ----------
    files
        Headers and sources (plain file names, no folders).
    directory
        An existing folder (e.g. a test's ``tmp_path``); the build writes only there.
    name
        The library is ``lib<name>.so``.
    flags
        Further compiler flags (e.g. ``-march=native``), after :data:`CFLAGS`.
    stack_usage
        Compile with ``-fstack-usage`` and read the per-function stack bytes.

    Raises
    ------
    GeneratedCodeError
        If there is no compiler, a file name is not plain, or compiling fails (the compiler's first lines).
    """
    cc = find_compiler()
    if cc is None:
        raise GeneratedCodeError("no C compiler (cc or gcc) on the PATH")
    if not re.fullmatch(r"[A-Za-z0-9_]+", name):
        raise GeneratedCodeError(f"library name {name!r} is not made of letters, digits and _")
    directory = Path(directory)
    for fname, text in files.items():
        if not _FILE.match(fname):
            raise GeneratedCodeError(f"file name {fname!r} is not a plain .c or .h name")
        (directory / fname).write_text(text)
    objects: dict[str, Path] = {}
    extra = [*flags, *(("-fstack-usage",) if stack_usage else ())]
    for fname in files:
        if fname.endswith(".c"):
            obj = directory / (fname[:-2] + ".o")
            _run([cc, *CFLAGS, *extra, "-fPIC", "-c", str(directory / fname), "-o", str(obj)], f"compiling {fname}")
            objects[fname] = obj
    lib = directory / f"lib{name}.so"
    _run([cc, "-shared", *flags, "-o", str(lib), *map(str, objects.values()), "-lm"], f"linking {lib.name}")
    return Build(directory, lib, objects, _stack_usage(directory) if stack_usage else {})


__all__ = ["CFLAGS", "Build", "build", "find_compiler"]
