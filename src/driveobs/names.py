"""Checks for every name that comes from a user's file or command line.

A name read from a model file, a mapping, a configuration or a scenario can reach generated code (kernel
and EKF modules), a file name or a folder name, and the terminal. It is checked *where it is read*, with a
message that names the file and the table, so that nothing downstream ever sees an unchecked string:

- :func:`check_identifier` for symbols and model names: a plain ASCII identifier (so two names cannot
  become the same Python identifier under Unicode normalisation, ``a`` and fullwidth ``ａ``), not a Python
  keyword, not a dunder, at most :data:`MAX_NAME_LENGTH` characters, not one of the caller's reserved names;
- :func:`check_label` for labels that become a folder or a file inside an output folder: ASCII letters,
  digits, ``_``, ``-`` and ``.``, not starting with ``.`` or ``-``, not a name the output layout uses itself;
- :func:`check_text` for free text that is printed (descriptions, units): no control characters (an ANSI
  escape in a unit could forge an "observable: yes" line on the terminal).
"""

from __future__ import annotations

import keyword
import re
import unicodedata
from collections.abc import Iterable

from .errors import DriveObsError

#: the longest name accepted for a symbol, a model or a label
MAX_NAME_LENGTH = 64
#: the longest free text (description, unit, reference) accepted
MAX_TEXT_LENGTH = 4096

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_LABEL = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*\Z")

#: file and folder names of the output layouts (``reproduce``, ``estimate``, ``map``): a label may not be one
RESERVED_LABELS: frozenset[str] = frozenset(
    {
        "summary.json",
        "recording.parquet",
        "estimates.parquet",
        "map.parquet",
        "analysis.json",
        "analysis.md",
        "figures",
        "report.html",
    }
)


def _shown(text: object) -> str:
    """``text`` for an error message: repr, shortened, control characters escaped by repr."""
    shown = repr(text)
    return shown if len(shown) <= 80 else shown[:77] + "..."


def check_identifier(name: object, where: str, *, reserved: Iterable[str] = ()) -> str:
    """Return ``name`` if it is a safe ASCII identifier, else raise a :class:`DriveObsError`.

    Parameters
    ----------
    name
        The name as read (any type: a non-string is refused).
    where
        Where it was read, e.g. ``"motor.toml: [model] states"``; starts the message.
    reserved
        Further names the caller refuses (names of generated code, functions of model files).
    """
    if not isinstance(name, str):
        raise DriveObsError(f"{where}: expected a name (a string), got {type(name).__name__} {_shown(name)}")
    if len(name) > MAX_NAME_LENGTH:
        raise DriveObsError(f"{where}: name {_shown(name)} is longer than {MAX_NAME_LENGTH} characters")
    if not _IDENTIFIER.match(name):
        raise DriveObsError(
            f"{where}: name {_shown(name)} is not an ASCII identifier "
            "(letters, digits and _, not starting with a digit)"
        )
    if keyword.iskeyword(name) or keyword.issoftkeyword(name):
        raise DriveObsError(f"{where}: name {name!r} is a Python keyword")
    if name.startswith("__"):
        raise DriveObsError(f"{where}: name {name!r} starts with '__' (reserved)")
    if name in set(reserved):
        raise DriveObsError(f"{where}: name {name!r} is reserved")
    return name


def check_label(label: object, where: str) -> str:
    """Return ``label`` if it may name a file or a folder inside an output folder, else raise.

    Refused: anything but ASCII letters, digits, ``_ - .``; a leading ``.`` or ``-`` (hidden files, ``..``,
    options); path separators; more than :data:`MAX_NAME_LENGTH` characters; the file names of the output
    layout itself (:data:`RESERVED_LABELS`).
    """
    if not isinstance(label, str):
        raise DriveObsError(f"{where}: expected a label (a string), got {type(label).__name__} {_shown(label)}")
    if not label:
        raise DriveObsError(f"{where}: the label is empty")
    if len(label) > MAX_NAME_LENGTH:
        raise DriveObsError(f"{where}: label {_shown(label)} is longer than {MAX_NAME_LENGTH} characters")
    if not _LABEL.match(label):
        raise DriveObsError(
            f"{where}: label {_shown(label)} may only contain ASCII letters, digits, '_', '-' and '.', "
            "and may not start with '.' or '-' (it names a file or folder)"
        )
    if label.lower() in RESERVED_LABELS:
        raise DriveObsError(f"{where}: label {label!r} is a file name of the output folder itself")
    return label


def check_text(text: object, where: str, *, max_length: int = MAX_TEXT_LENGTH) -> str:
    """Return ``text`` if it is printable free text (no control characters, bounded length), else raise."""
    if not isinstance(text, str):
        raise DriveObsError(f"{where}: expected a string, got {type(text).__name__} {_shown(text)}")
    if len(text) > max_length:
        raise DriveObsError(f"{where}: text is longer than {max_length} characters")
    for ch in text:
        if unicodedata.category(ch) in {"Cc", "Cf", "Cs", "Co", "Cn"} and ch not in "\t":
            raise DriveObsError(f"{where}: text {_shown(text)} contains the control character U+{ord(ch):04X}")
    return text


__all__ = ["MAX_NAME_LENGTH", "MAX_TEXT_LENGTH", "RESERVED_LABELS", "check_identifier", "check_label", "check_text"]
