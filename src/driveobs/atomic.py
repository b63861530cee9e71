"""Atomic file writing: a reader never sees a half-written file, and a failure leaves nothing behind.

Every output of driveobs (Parquet, JSON, PNG, TOML, Markdown) is written through :func:`atomic_path`: the
writer fills a temporary file in the target's own folder (so that the final rename stays on one file
system), the file is flushed to disk (``fsync``), then :func:`os.replace` puts it in place in one step. On
*any* failure, :class:`KeyboardInterrupt` included, the temporary file is removed and the target is left as
it was. An :class:`OSError` (folder not writable, disk full, the target is a folder) becomes an
:class:`OutputError` naming the file.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

__all__ = ["TEMP_SUFFIX", "OutputError", "atomic_path", "move_into_place", "write_bytes", "write_text"]

#: suffix of the temporary files (they also start with ``.``, so they are hidden)
TEMP_SUFFIX = ".tmp"


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """``with atomic_path(target) as tmp:`` write the file ``tmp``; on success it replaces ``target``.

    The parent folder is created if needed. ``tmp`` is an empty file in the same folder, named
    ``.<target name>.<random>.tmp``; writers that want a file name (pyarrow, matplotlib, h5py) get one.

    Raises
    ------
    OutputError
        If the folder cannot be created or written, or ``target`` is an existing folder; the message names
        the file and the reason. Any other exception of the writer propagates unchanged; in every case the
        temporary file is removed.
    """
    target = Path(path)
    if target.is_dir():
        raise OutputError(f"{target}: is a folder; cannot write a file there")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TEMP_SUFFIX, dir=target.parent)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write here ({exc.strerror or exc})") from None
    tmp = Path(name)
    try:
        os.close(fd)
        yield tmp
        _fsync(tmp)
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{target}: cannot be written ({exc.strerror or exc})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`); returns the path."""
    target = Path(path)
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
    return target


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_path`); returns the path."""
    return write_bytes(path, text.encode("utf-8"))


def move_into_place(staged: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """Put the finished file ``staged`` (written with :func:`atomic_path` into a staging folder of the same
    file system, e.g. while a run was still computing) at ``path`` in one step; the folder is created.

    Raises
    ------
    OutputError
        If it cannot be moved; the message names the file and the reason.
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staged, target)
    except OSError as exc:
        raise OutputError(f"{target}: cannot be written ({exc.strerror or exc})") from None
    return target
