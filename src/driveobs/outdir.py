"""The output folder of a command, checked before anything runs.

``estimate``, ``reproduce`` and ``map`` write a fixed layout into ``--out DIR``. :func:`check_output_folder`
is called before any computation, so that a bad ``--out`` fails in a second rather than after the whole
run, and so that a run never replaces one of its own inputs:

- ``DIR`` must be a folder or not exist yet; the nearest existing folder on its path must be writable (it
  is probed with a temporary file, which is removed; nothing else is created before the run has passed
  every check);
- no planned output file may be an existing folder, and no planned sub-folder an existing file;
- no input file (recording, mapping, configuration, model file, parameter file, scenario) may resolve to a
  planned output or lie inside a planned output sub-folder: compared after resolving symbolic links
  (:meth:`pathlib.Path.resolve`) and by identity of the file (:func:`os.path.samefile`, which also catches
  hard links). ``estimate DIR/recording.parquet --out DIR`` is refused instead of replacing the recording.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from .atomic import OutputError

__all__ = ["check_output_folder"]


def _same(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _inside(path: Path, folder: Path) -> bool:
    return path.resolve().is_relative_to(folder.resolve())


def check_output_folder(
    out: str | os.PathLike[str],
    *,
    files: Iterable[str] = (),
    folders: Iterable[str] = (),
    inputs: Mapping[str, str | os.PathLike[str] | None] | None = None,
    option: str = "--out",
) -> Path:
    """Check that a run can write ``files`` and ``folders`` (relative to ``out``) without harm.

    Parameters
    ----------
    out
        The output folder.
    files
        The files the run will write, relative to ``out`` (e.g. ``"summary.json"``, ``"ekf/estimates.parquet"``).
    folders
        Sub-folders whose whole content the run writes (e.g. ``"figures"``).
    inputs
        What the run reads: description (``"the recording"``, ``"--config"``) -> path (``None`` is skipped).
    option
        The option's name, for messages.

    Returns
    -------
    Path
        ``out`` as a :class:`~pathlib.Path` (not created: the run creates it when it writes).

    Raises
    ------
    OutputError
        With one line naming the path and the reason.
    """
    target = Path(out)
    if target.exists() and not target.is_dir():
        raise OutputError(f"{option} {target}: is a file, not a folder")
    existing = target
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{option} {target}: {existing} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".driveobs-probe.", suffix=".tmp", dir=existing)
    except OSError as exc:
        raise OutputError(f"{option} {target}: cannot write in {existing} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)
    planned_files = [target / f for f in files]
    planned_folders = [target / d for d in folders]
    for p in planned_files:
        if p.is_dir():
            raise OutputError(f"{option} {target}: {p} is a folder, but the run writes a file of that name")
        for parent in p.relative_to(target).parents:
            q = target / parent
            if q != target and q.exists() and not q.is_dir():
                raise OutputError(f"{option} {target}: {q} is a file, but the run writes the folder {q}")
    for d in planned_folders:
        if d.exists() and not d.is_dir():
            raise OutputError(f"{option} {target}: {d} is a file, but the run writes the folder {d}")
    for what, path in (inputs or {}).items():
        if path is None:
            continue
        src = Path(path)
        for p in planned_files:
            if _same(src, p):
                raise OutputError(
                    f"{option} {target}: {what} {src} would be overwritten by the output {p}: "
                    "choose another output folder"
                )
        for d in planned_folders:
            if _inside(src, d):
                raise OutputError(
                    f"{option} {target}: {what} {src} lies in the output folder {d}, which the run "
                    "writes: choose another output folder"
                )
    return target
