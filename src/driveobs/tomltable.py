"""TOML files read table by table, with errors that name the file, the table, the key and its line.

Every configuration of driveobs (scenarios, mapping files, ``estimate`` configurations, ...) is a TOML
file whose keys are all checked: a value of the wrong type or out of range, a missing key and an unknown
key are refused with one line that says where, e.g.::

    scenarios/mine.toml: [ekf.ekf.tunings.paper] Q: expected 5 diagonal entries (state order: ...) (line 42)

:func:`read_toml` reads a file (size limit, UTF-8, TOML syntax) and :func:`parse_toml` a text; both return
the top-level :class:`Table`. A table hands out typed values by key (:meth:`Table.number`,
:meth:`Table.string`, :meth:`Table.matrix`, ...), sub-tables (:meth:`Table.table`, :meth:`Table.tables`)
and refuses the keys nobody asked for (:meth:`Table.done`). The error class is the caller's
(:class:`~driveobs.errors.ScenarioError`, :class:`~driveobs.errors.MappingError`, ...), so the CLI prints
it as ``driveobs: error: ...``.

:mod:`tomllib` gives no positions, so the line of a key is found by scanning the source text once, on the
first error: table headers ``[a.b]`` and arrays of tables ``[[a]]`` (counted, so ``[[figures]]`` number 4 is
``figures[4]``), dotted keys ``a.b = 1``, quoted keys ``"a b" = 1``, inline tables ``{ x = 1 }`` and the
elements of arrays, which may span lines. Strings (all four kinds) and comments are skipped, so a ``key =``
inside a string is not taken for a key.
"""

from __future__ import annotations

import bisect
import datetime
import math
import os
import re
import tomllib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypedDict, TypeVar, Unpack

import numpy as np

from .errors import DriveObsError
from .names import check_text

__all__ = [
    "MAX_TOML_BYTES",
    "REQUIRED",
    "Table",
    "TomlOptions",
    "TomlSource",
    "describe_plain",
    "describe_rich",
    "parse_toml",
    "read_toml",
    "toml_lines",
    "type_name",
]

#: the largest TOML file read, bytes (a configuration is a few tables; full matrices of 100 states fit)
MAX_TOML_BYTES = 1 << 20

Path_ = tuple[str | int, ...]
D = TypeVar("D")
S = TypeVar("S", bound=str)


class _Required:
    """The default of a key that must be given."""

    def __repr__(self) -> str:
        return "REQUIRED"


#: the default of a required key
REQUIRED: Any = _Required()


# ---------------------------------------------------------------------------------------------- value names
def type_name(value: Any) -> str:
    """The TOML type of ``value`` for a message: ``"a string"``, ``"an array"``, ``"a TOML datetime"``."""
    names = {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }
    return names.get(type(value), f"a TOML {type(value).__name__}")


def _shown(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def describe_plain(value: Any) -> str:
    """``a string 'six'``: the type and the value (shortened, control characters escaped by repr)."""
    return f"{type_name(value)} {_shown(value)}"


def describe_rich(value: Any) -> str:
    """``the string '2'``, ``a boolean (true)``, ``an array of 2``, ``a TOML date/time (1979-05-27)``."""
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, (datetime.datetime, datetime.date, datetime.time)):
        return f"a TOML date/time ({value.isoformat()})"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    if isinstance(value, str):
        return f"the string {repr(value) if len(value) <= 40 else repr(value[:37] + '...')}"
    return f"{type(value).__name__} {value!r:.40}"


def _key_shown(key: str) -> str:
    """A key as it appears in a message: as it is when it is printable ASCII, else its (escaped,
    shortened) repr."""
    return key if key.isascii() and key.isprintable() and len(key) <= 64 else repr(key[:64])


def _title(path: Path_) -> str:
    """``[figures[4].panels[0]]`` for the path ``("figures", 4, "panels", 0)``."""
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{_key_shown(part)}" if text else _key_shown(part))
    return f"[{text}]"


# ---------------------------------------------------------------------------------------------- the source
class TomlSource:
    """One TOML document: its name for messages, its text (for the lines) and the caller's error class.

    Parameters
    ----------
    name
        The file name (or ``<mapping>``) that starts every message.
    text
        The source text, used to find the line of a key; ``None`` when there is none (parsed data).
    error
        The :class:`~driveobs.errors.DriveObsError` subclass raised.
    top_title
        How the top level is named in messages (``"(top level)"``, ``"[top level]"``).
    describe
        How a wrong value is shown (:func:`describe_plain` or :func:`describe_rich`).
    """

    def __init__(
        self,
        name: str,
        text: str | None,
        error: type[DriveObsError],
        *,
        top_title: str = "[top level]",
        describe: Callable[[Any], str] = describe_plain,
    ) -> None:
        self.name = name
        self.text = text
        self.error_class = error
        self.top_title = top_title
        self.describe = describe
        self._lines: dict[Path_, int] | None = None

    def line_of(self, path: Path_) -> int | None:
        """The line of ``path`` (a key, a table, an element) or of its nearest enclosing item found."""
        if self.text is None or not path:
            return None
        if self._lines is None:
            self._lines = toml_lines(self.text)
        for k in range(len(path), 0, -1):
            if path[:k] in self._lines:
                return self._lines[path[:k]]
        return None

    def error(
        self, path: Path_, key: str | None, message: str, *, at: Sequence[int] = (), title: str | None = None
    ) -> DriveObsError:
        """``<file>: [<table>] <key>[i][j]: <message> (line <n>)`` for the key ``key`` (its element ``at``) of
        the table at ``path``; the line is the element's, else the key's, else the table's."""
        shown = title if title is not None else (_title(path) if path else self.top_title)
        field = f" {_key_shown(key)}{''.join(f'[{i}]' for i in at)}" if key else ""
        line = self.line_of((*path, key, *at) if key else path)
        suffix = f" (line {line})" if line is not None else ""
        return self.error_class(f"{self.name}: {shown}{field}: {message}{suffix}")


# ---------------------------------------------------------------------------------------------- reading
class TomlOptions(TypedDict, total=False):
    """How a document is named in messages (keyword arguments of :func:`parse_toml` and :func:`read_toml`).

    Attributes
    ----------
    top_title
        The name of the top level (default ``"[top level]"``; scenarios say ``"(top level)"``).
    describe
        How a wrong value is shown: :func:`describe_plain` (default) or :func:`describe_rich`.
    what
        What the document is, in ``not a valid <what>`` (default ``"TOML document"``).
    parse_float
        :func:`tomllib.loads`'s hook for float literals (e.g. refusing digits beyond a limit); an exception it
        raises that is not a ``ValueError`` reaches the caller unchanged.
    """

    top_title: str
    describe: Callable[[Any], str]
    what: str
    parse_float: Callable[[str], Any]


def parse_toml(text: str, source: str, error: type[DriveObsError], **options: Unpack[TomlOptions]) -> Table:
    """The top-level :class:`Table` of the TOML ``text``; ``source`` names it in messages.

    Raises
    ------
    error
        ``<source>: not valid TOML (...)``, or ``not a valid <what> (...)`` for an integer of thousands of
        digits or arrays nested too deeply for the parser.
    """
    what = options.get("what", "TOML document")
    try:
        data = tomllib.loads(text, parse_float=options.get("parse_float", float))
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML ({exc})") from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise error(f"{source}: not a valid {what} ({exc})") from None
    except RecursionError:
        raise error(f"{source}: not a valid {what} (arrays or tables nested too deeply)") from None
    doc = TomlSource(
        source,
        text,
        error,
        top_title=options.get("top_title", "[top level]"),
        describe=options.get("describe", describe_plain),
    )
    return Table(data, doc, ())


def read_toml(
    path: str | os.PathLike[str],
    kind: str,
    error: type[DriveObsError],
    *,
    max_bytes: int = MAX_TOML_BYTES,
    **options: Unpack[TomlOptions],
) -> Table:
    """Read the TOML file ``path`` (a ``kind``: ``"scenario file"``, ``"mapping file"``, ...); ``options`` as
    for :func:`parse_toml`.

    Raises
    ------
    error
        If the file does not exist, is larger than ``max_bytes``, cannot be read, is not UTF-8 (the message
        gives the line of the first bad byte) or not valid TOML.
    """
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: no such {kind}")
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise error(f"{p}: the {kind} has {size} bytes, more than {max_bytes}")
        raw = p.read_bytes()
    except OSError as exc:
        raise error(f"{p}: cannot read the {kind} ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise error(
            f"{p}: line {line}: the {kind} is not UTF-8 text (byte {raw[exc.start]:#04x}); save it as UTF-8"
        ) from None
    return parse_toml(text, str(p), error, **options)


# ---------------------------------------------------------------------------------------------- tables
class Table:
    """A TOML table being read: typed values by key, sub-tables, and unknown keys refused at :meth:`done`.

    A getter marks its key as used; with a ``default`` an absent key gives the default as it is (not
    checked), without one it is refused as required. Every error names the file, the table, the key and the
    key's line (:meth:`TomlSource.error`).

    Parameters
    ----------
    data
        The parsed table (anything else is refused: ``expected a table``).
    source
        The document.
    path
        Where the table is: ``()`` for the top level, ``("figures", 4, "panels", 0)``.
    title
        How the table is named in messages, instead of ``[figures[4].panels[0]]``.
    """

    def __init__(self, data: Any, source: TomlSource, path: Path_, *, title: str | None = None) -> None:
        self.source = source
        self.path = path
        self.title = title
        if not isinstance(data, dict):
            raise source.error(path, None, f"expected a table, got {source.describe(data)}", title=title)
        self.data: dict[str, Any] = dict(data)
        self.used: set[str] = set()

    # -------------------------------------------------------------- basics
    def error(self, key: str | None, message: str, *, at: Sequence[int] = ()) -> DriveObsError:
        """The caller's error for ``key`` (its element ``key[at[0]][at[1]]``) of this table, or for the
        table itself when ``key`` is ``None``."""
        return self.source.error(self.path, key, message, at=at, title=self.title)

    def child_error(self, key: str, message: str) -> DriveObsError:
        """An error about the table or array ``key`` as a whole (``[windows]: window name 'w' is used twice``)."""
        return self.source.error((*self.path, key), None, message)

    def has(self, key: str) -> bool:
        """Whether the key is given."""
        return key in self.data

    def __iter__(self) -> Iterator[str]:
        """The keys, in file order (a copy: the table may be read while iterating)."""
        return iter(list(self.data))

    def raw(self, key: str, default: Any = REQUIRED) -> Any:
        """The value as parsed (marks the key used)."""
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            raise self.error(key, "is required")
        return default

    def wrap(self, key: str | None, build: Callable[[], D]) -> D:
        """``build()``, with a :class:`DriveObsError` of the library turned into this file's error naming
        the key (an error of this file's class passes unchanged)."""
        try:
            return build()
        except DriveObsError as exc:
            if isinstance(exc, self.source.error_class):
                raise
            raise self.error(key, str(exc)) from None

    def done(self, allowed: Sequence[str] | None = None) -> None:
        """Refuse a key that no getter asked for: ``unknown key (allowed: ...)``.

        Parameters
        ----------
        allowed
            The keys listed in the message (default: the keys asked for).
        """
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            listed = list(allowed) if allowed is not None else sorted(self.used)
            hint = f" (allowed: {', '.join(map(_key_shown, listed))})" if listed else " (this table takes no keys)"
            raise self.error(unknown[0], f"unknown key{hint}")

    # -------------------------------------------------------------- scalars
    def value_number(
        self,
        key: str,
        v: Any,
        *,
        at: Sequence[int] = (),
        positive: bool = False,
        nonnegative: bool = False,
        allow_inf: bool = False,
    ) -> float:
        """``v`` (the value of ``key``, or its element ``at``) as a float: a TOML integer or float, finite
        (unless ``allow_inf``), and positive or not negative when asked."""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"expected a number, got {self.source.describe(v)}", at=at)
        try:
            x = float(v)
        except OverflowError:  # an integer of hundreds of digits
            raise self.error(key, "the integer is too large (more than 1e308)", at=at) from None
        if math.isnan(x) or (math.isinf(x) and not allow_inf):
            raise self.error(key, f"expected a finite number, got {v!r}", at=at)
        if positive and not x > 0:
            raise self.error(key, f"must be positive, got {v!r}", at=at)
        if nonnegative and not x >= 0:
            raise self.error(key, f"must not be negative, got {v!r}", at=at)
        return x

    def number(
        self,
        key: str,
        default: D = REQUIRED,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        allow_inf: bool = False,
    ) -> float | D:
        """A number (see :meth:`value_number`)."""
        if key not in self.data and default is not REQUIRED:
            self.used.add(key)
            return default
        v = self.raw(key)
        return self.value_number(key, v, positive=positive, nonnegative=nonnegative, allow_inf=allow_inf)

    def integer(self, key: str, default: D = REQUIRED, *, minimum: int | None = None) -> int | D:
        """A TOML integer (``2.0`` is refused), at least ``minimum``."""
        if key not in self.data and default is not REQUIRED:
            self.used.add(key)
            return default
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"expected an integer, got {self.source.describe(v)}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be at least {minimum}, got {v}")
        return v

    def count(self, key: str, default: D = REQUIRED) -> int | D:
        """A positive whole number, written ``2`` or ``2.0``."""
        v = self.number(key, default, positive=True)
        if isinstance(v, float):
            if v != int(v):
                raise self.error(key, f"must be a whole number, got {v!r}")
            return int(v)
        return v

    def string(
        self, key: str, default: D = REQUIRED, *, choices: Sequence[str] = (), multiline: bool = False
    ) -> str | D:
        """A string of printable text (:func:`driveobs.names.check_text`; line breaks only when
        ``multiline``), one of ``choices`` when they are given."""
        if key not in self.data and default is not REQUIRED:
            self.used.add(key)
            return default
        v = self.raw(key)
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {self.source.describe(v)}")
        try:
            for line in v.split("\n") if multiline else (v,):
                check_text(line, "text")
        except DriveObsError as exc:
            raise self.error(key, str(exc).removeprefix("text: ")) from None
        if choices and v not in choices:
            raise self.error(key, f"must be one of {', '.join(repr(c) for c in choices)}, got {_shown(v)}")
        return v

    def choice(self, key: str, choices: Sequence[S], default: S = REQUIRED) -> S:
        """One of the strings ``choices``, typed as they are (a tuple of literals gives a literal)."""
        if key not in self.data and default is not REQUIRED:
            self.used.add(key)
            return default
        v = self.string(key, choices=choices)
        return next(c for c in choices if c == v)

    def boolean(self, key: str, default: D = REQUIRED) -> bool | D:
        """``true`` or ``false``."""
        if key not in self.data and default is not REQUIRED:
            self.used.add(key)
            return default
        v = self.raw(key)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {self.source.describe(v)}")
        return v

    def checked(self, key: str, value: D, check: Callable[[D, str], Any], what: str) -> D:
        """``value`` if ``check(value, what)`` passes (:func:`~driveobs.names.check_label`,
        :func:`~driveobs.names.check_identifier`), else this file's error naming ``key``."""
        try:
            check(value, what)
        except DriveObsError as exc:
            raise self.error(key, str(exc).removeprefix(f"{what}: ")) from None
        return value

    # -------------------------------------------------------------- arrays
    def strings(self, key: str, default: D = REQUIRED, *, nonempty: bool = False) -> tuple[str, ...] | D:
        """An array of strings of printable text (each not empty when ``nonempty``)."""
        if key not in self.data and default is not REQUIRED:
            self.used.add(key)
            return default
        v = self.raw(key)
        if not (isinstance(v, list) and all(isinstance(x, str) and (x or not nonempty) for x in v)):
            what = "non-empty strings" if nonempty else "strings"
            raise self.error(key, f"expected an array of {what}, got {self.source.describe(v)}")
        for i, x in enumerate(v):
            try:
                check_text(x, "text")
            except DriveObsError as exc:
                raise self.error(key, str(exc).removeprefix("text: "), at=(i,)) from None
        return tuple(v)

    def numbers(self, key: str, default: D = REQUIRED, *, size: int | None = None) -> tuple[float, ...] | D:
        """An array of finite numbers, of ``size`` entries when it is given."""
        if key not in self.data and default is not REQUIRED:
            self.used.add(key)
            return default
        v = self.raw(key)
        if not isinstance(v, list):
            raise self.error(key, f"expected an array of numbers, got {self.source.describe(v)}")
        out = tuple(self.value_number(key, x, at=(i,)) for i, x in enumerate(v))
        if size is not None and len(out) != size:
            raise self.error(key, f"expected {size} numbers, got {len(out)}")
        return out

    def spans(self, key: str) -> tuple[tuple[float, float], ...]:
        """An array of ``[t0, t1]`` pairs with ``t1 > t0`` (default: none)."""
        v = self.raw(key, [])
        if not isinstance(v, list):
            raise self.error(key, f"expected an array of [t0, t1] pairs, got {self.source.describe(v)}")
        out = []
        for i, w in enumerate(v):
            if not isinstance(w, list) or len(w) != 2:
                raise self.error(key, f"expected [t0, t1] in s, got {self.source.describe(w)}", at=(i,))
            a, b = (self.value_number(key, x, at=(i, j)) for j, x in enumerate(w))
            if b <= a:
                raise self.error(key, f"end {b!r} s is not after start {a!r} s", at=(i,))
            out.append((a, b))
        return tuple(out)

    def diagonal_or_matrix(
        self, key: str, size: int | None = None, *, order: str = ""
    ) -> tuple[float, ...] | tuple[tuple[float, ...], ...]:
        """A diagonal (an array of numbers) or a square matrix (an array of rows), as written.

        Parameters
        ----------
        size
            The number of rows (and of diagonal entries) required, or ``None`` for any square size.
        order
            What the rows are, for messages: ``"(state order: i_sa, i_sb, ...)"``.
        """
        v = self.raw(key)
        hint = f" {order}" if order else ""
        if not isinstance(v, list) or not v:
            want = f"the diagonal ({size} numbers) or the {size} x {size} matrix" if size else "a diagonal or rows"
            raise self.error(key, f"expected {want}{hint}, got {self.source.describe(v)}")
        rows = [isinstance(r, list) for r in v]
        if any(rows) and not all(rows):
            raise self.error(key, "mixes numbers and rows; give a diagonal or a list of rows")
        n = len(v) if size is None else size
        if not any(rows):
            if len(v) != n:
                raise self.error(key, f"expected {n} diagonal entries{hint}, got {len(v)}")
            return tuple(self.value_number(key, x, at=(i,)) for i, x in enumerate(v))
        if len(v) != n:
            raise self.error(key, f"expected a {n} x {n} matrix{hint}, got {len(v)} rows")
        for i, r in enumerate(v):
            if len(r) != n:
                raise self.error(key, f"row {i + 1} has {len(r)} entries; a {n} x {n} matrix needs {n} (square)")
        return tuple(tuple(self.value_number(key, x, at=(i, j)) for j, x in enumerate(r)) for i, r in enumerate(v))

    def matrix(
        self,
        key: str,
        size: int | None = None,
        *,
        order: str = "",
        symmetric: bool = False,
        positive_definite: bool = False,
    ) -> tuple[tuple[float, ...], ...]:
        """A square matrix given as its diagonal or its rows (:meth:`diagonal_or_matrix`), as rows;
        symmetric and positive definite when asked."""
        given = self.diagonal_or_matrix(key, size, order=order)
        if given and isinstance(given[0], tuple):
            rows: tuple[tuple[float, ...], ...] = given  # type: ignore[assignment]
        else:
            diag: tuple[float, ...] = given  # type: ignore[assignment]
            rows = tuple(tuple(d if i == j else 0.0 for j in range(len(diag))) for i, d in enumerate(diag))
        a = np.array(rows)
        if (symmetric or positive_definite) and not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
            raise self.error(key, "the matrix is not symmetric")
        if positive_definite and np.min(np.linalg.eigvalsh(a)) <= 0:
            raise self.error(key, "the matrix is not positive definite")
        return rows

    # -------------------------------------------------------------- sub-tables
    def table(self, key: str, default: D = REQUIRED, *, title: str | None = None) -> Table | D:
        """The sub-table ``key`` (``[a.key]`` or an inline table)."""
        if key not in self.data and default is not REQUIRED:
            self.used.add(key)
            return default
        return Table(self.raw(key), self.source, (*self.path, key), title=title)

    def tables(self, key: str) -> list[Table]:
        """The array of tables ``key`` (``[[key]]``; default: none)."""
        v = self.raw(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.error(key, f"expected an array of tables ([[{key}]]), got {self.source.describe(v)}")
        return [Table(x, self.source, (*self.path, key, i)) for i, x in enumerate(v)]

    def subtable(self, key: str, data: Any, *, at: Sequence[int] = ()) -> Table:
        """``data`` (the value of ``key``, or its element ``at``) as a table, e.g. a profile given as an
        inline table."""
        return Table(data, self.source, (*self.path, key, *at))

    def items(self) -> Iterator[tuple[str, Any]]:
        """``(key, value)`` in file order (the keys are not marked used)."""
        return iter(self.data.items())


# ---------------------------------------------------------------------------------------------- lines
_BARE = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")
_BARE_KEY = re.compile(r"[A-Za-z0-9_\-]+")
_BLANK = re.compile(r"[ \t]*(?:#[^\n]*)?")
_BLANK_LINES = re.compile(r"(?:[ \t\r\n]+|#[^\n]*)*")
_BASIC_STRING = re.compile(r'"(?:[^"\\\n]|\\.)*"?')
_SCALAR = re.compile(r"[^,\]}\n#]*")
_ESCAPES = {"b": "\b", "t": "\t", "n": "\n", "f": "\f", "r": "\r", '"': '"', "\\": "\\", "e": "\x1b"}


def toml_lines(text: str) -> dict[Path_, int]:
    """The line (from 1) of every table, key and array element of a valid TOML ``text``, by path.

    ``[[figures]]`` number ``k`` (from 0) is ``("figures", k)``; its key ``file`` is ``("figures", k, "file")``;
    element ``i`` of an array ``t`` is ``(..., "t", i)``. Nesting too deep for the scanner's recursion leaves
    the deepest items out (their messages then give the line of the enclosing key).
    """
    scanner = _Scanner(text)
    try:
        scanner.document()
    except RecursionError:
        # nested deeper than Python's recursion limit: the lines found up to there are kept, and the deeper
        # items' messages give the line of their enclosing key (tomllib itself refuses such nesting first)
        return dict(scanner.lines)
    return scanner.lines


class _Scanner:
    """Walks a valid TOML text and records where each item starts; it never fails on odd input (it stops)."""

    def __init__(self, text: str) -> None:
        self.s = text
        self.i = 0
        self.newlines = [m.start() for m in re.finditer("\n", text)]
        self.lines: dict[Path_, int] = {}
        self.arrays: dict[Path_, int] = {}

    @property
    def line(self) -> int:
        """The line (from 1) of the current position."""
        return bisect.bisect_right(self.newlines, self.i - 1) + 1

    def peek(self, k: int = 0) -> str:
        j = self.i + k
        return self.s[j] if j < len(self.s) else ""

    def advance(self, n: int = 1) -> None:
        self.i = min(self.i + n, len(self.s))

    def jump(self, pattern: re.Pattern[str]) -> None:
        """Advance over the match of ``pattern`` here (possibly empty)."""
        m = pattern.match(self.s, self.i)
        if m is not None:
            self.i = m.end()

    def blank(self, newlines: bool) -> None:
        """Skip spaces and a comment (and line breaks and further comments when ``newlines``)."""
        self.jump(_BLANK_LINES if newlines else _BLANK)

    def document(self) -> None:
        current: Path_ = ()
        while True:
            self.blank(True)
            if self.i >= len(self.s):
                return
            start = self.i
            if self.peek() == "[":
                array = self.peek(1) == "["
                self.advance(2 if array else 1)
                keys = self.key()
                self.blank(False)
                self.advance(2 if array else 1)
                if keys:
                    current = self.header(keys, array)
            else:
                line = self.line
                keys = self.key()
                self.blank(False)
                if keys and self.peek() == "=":
                    self.advance()
                    self.record(current, keys, line)
                    self.value((*current, *keys))
            self.blank(False)
            if self.i == start:  # not TOML after all: step over the character
                self.advance()

    def header(self, keys: list[str], array: bool) -> Path_:
        resolved: Path_ = ()
        for k in keys[:-1]:
            resolved = (*resolved, k)
            self.lines.setdefault(resolved, self.line)
            if resolved in self.arrays:
                resolved = (*resolved, self.arrays[resolved] - 1)
        resolved = (*resolved, keys[-1])
        if array:
            self.lines.setdefault(resolved, self.line)
            index = self.arrays.get(resolved, 0)
            self.arrays[resolved] = index + 1
            resolved = (*resolved, index)
        self.lines[resolved] = self.line
        return resolved

    def record(self, table: Path_, keys: list[str], line: int) -> None:
        for k in range(1, len(keys)):
            self.lines.setdefault((*table, *keys[:k]), line)
        self.lines[(*table, *keys)] = line

    def key(self) -> list[str]:
        """A dotted key ``a."b c".'d'``."""
        parts: list[str] = []
        while True:
            self.blank(False)
            c = self.peek()
            if c == '"':
                parts.append(self.basic_string())
            elif c == "'":
                end = self.s.find("'", self.i + 1)
                end = len(self.s) if end < 0 else end
                parts.append(self.s[self.i + 1 : end])
                self.advance(end + 1 - self.i)
            elif c in _BARE and c:
                start = self.i
                self.jump(_BARE_KEY)
                parts.append(self.s[start : self.i])
            else:
                return parts
            self.blank(False)
            if self.peek() != ".":
                return parts
            self.advance()

    def basic_string(self) -> str:
        """A one-line basic string at ``"`` with its escapes decoded."""
        self.advance()
        out: list[str] = []
        while self.i < len(self.s) and self.peek() not in '"\n':
            c = self.peek()
            if c == "\\":
                e = self.peek(1)
                if e in ("u", "U"):
                    width = 4 if e == "u" else 8
                    digits = self.s[self.i + 2 : self.i + 2 + width]
                    ok = len(digits) == width and all(d in "0123456789abcdefABCDEF" for d in digits)
                    out.append(chr(int(digits, 16)) if ok and int(digits, 16) <= 0x10FFFF else "")
                    self.advance(2 + width)
                else:
                    out.append(_ESCAPES.get(e, e))
                    self.advance(2)
            else:
                out.append(c)
                self.advance()
        self.advance()
        return "".join(out)

    def skip_string(self) -> None:
        """Any string value: basic, literal, multi-line basic or multi-line literal."""
        quote = self.peek()
        if self.s.startswith(quote * 3, self.i):
            end = self.i + 3
            while True:  # the closing quotes: not escaped (an odd run of backslashes before them)
                end = self.s.find(quote * 3, end)
                if end < 0:
                    end = len(self.s)
                    break
                k = end
                while quote == '"' and k > self.i + 3 and self.s[k - 1] == "\\":
                    k -= 1
                if (end - k) % 2 == 0:
                    break
                end += 1
            end += 3
            for _ in range(2):  # one or two quotes just before the closing ones belong to the string
                if self.s.startswith(quote, end):
                    end += 1
            self.advance(end - self.i)
        elif quote == '"':
            self.jump(_BASIC_STRING)
        else:
            end = self.s.find("'", self.i + 1)
            self.advance((len(self.s) if end < 0 else end) + 1 - self.i)

    def value(self, path: Path_) -> None:
        self.blank(False)
        c = self.peek()
        if c in ('"', "'"):
            self.skip_string()
        elif c == "[":
            self.advance()
            index = 0
            while True:
                self.blank(True)
                if self.peek() in ("]", ""):
                    self.advance()
                    return
                start = self.i
                self.lines[(*path, index)] = self.line
                self.value((*path, index))
                self.blank(True)
                if self.peek() == ",":
                    self.advance()
                    index += 1
                elif self.i == start:
                    self.advance()
        elif c == "{":
            self.advance()
            while True:
                self.blank(True)
                if self.peek() in ("}", ""):
                    self.advance()
                    return
                start, line = self.i, self.line
                keys = self.key()
                self.blank(False)
                if keys and self.peek() == "=":
                    self.advance()
                    self.record(path, keys, line)
                    self.value((*path, *keys))
                self.blank(True)
                if self.peek() == "," or self.i == start:
                    self.advance()
        else:
            self.jump(_SCALAR)
