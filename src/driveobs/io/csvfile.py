"""CSV files (plain or gzip-compressed): read in blocks by pyarrow's streaming reader, written by pyarrow.

Layout read: optional comment lines (starting with the mapping's ``comment`` prefix, ``#`` by default),
one header line of column names, then one row per line. Empty lines are ignored; the cells
``"", NA, N/A, NaN, nan, -nan, null, NULL`` are missing values. The delimiter and the decimal mark come
from the mapping. A file whose first bytes are the gzip magic number is decompressed on the fly.

Files written by driveobs start with the comment line ``# driveobs: {...}`` (the channel names, units and
metadata, one line of ASCII JSON), then the header ``t,<channels>``; floats are written in the shortest
form that reads back to the same double, so a recording survives the round trip bit for bit.

When pyarrow refuses a block (a cell that is not a number, a row with the wrong number of fields), the
block is scanned again line by line to name the row, the line and the column.
"""

from __future__ import annotations

import csv
import gzip
import io
import zlib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, cast

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from .base import DEFAULT_LIMITS, SLACK_BYTES, RecordingFileError, TableSource, atomic_target, parse_native_info

if TYPE_CHECKING:
    from .base import Chunks, FloatArray, NativeInfo, ReadLimits

__all__ = ["CsvSource", "write_csv"]

_GZIP_MAGIC = b"\x1f\x8b"
_NATIVE_PREFIX = "# driveobs: "
#: cells read as missing values
NULL_VALUES = ["", "NA", "N/A", "NaN", "nan", "-nan", "null", "NULL"]
#: longest run of comment and header lines, bytes
MAX_HEADER_BYTES = 1 << 20


def _line_ends(partial: bytes, block: bytes) -> tuple[int, int, int | None]:
    r"""The line ends in ``block``, how many of them end a blank line (nothing, or a lone ``\r``, before the
    line end), and the index among them of the first blank one. ``partial`` is the unfinished line before
    ``block`` (its last two bytes at most)."""
    data = np.frombuffer(block, dtype=np.uint8)
    ends = np.flatnonzero(data == 10)
    if ends.size == 0:
        return 0, 0, None
    length = np.diff(ends, prepend=-1 - len(partial)) - 1
    blank = length == 0
    if b"\r" in block or partial.endswith(b"\r"):
        one = np.flatnonzero(length == 1)
        if one.size:
            at = ends[one] - 1
            cr = np.zeros(one.size, dtype=bool)
            inside = at >= 0
            cr[inside] = data[at[inside]] == 13
            cr[~inside] = partial.endswith(b"\r")
            blank[one] = cr
    count = int(np.count_nonzero(blank))
    return int(ends.size), count, (int(np.argmax(blank)) if count else None)


def _is_gzip(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(2) == _GZIP_MAGIC


def _open_binary(path: Path, gz: bool) -> IO[bytes]:
    if gz:
        return cast(IO[bytes], gzip.open(path, "rb"))
    return open(path, "rb")


class CsvSource(TableSource):
    """A CSV file as a :class:`~driveobs.io.base.TableSource`.

    Parameters
    ----------
    path
        The file (``.csv`` or gzip-compressed).
    delimiter, decimal, comment
        Field separator, decimal mark, and the prefix of comment lines before the header.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        delimiter: str = ",",
        decimal: str = ".",
        comment: str = "#",
        limits: ReadLimits = DEFAULT_LIMITS,
    ) -> None:
        self.path = Path(path)
        self.format = "csv"
        self.delimiter, self.decimal, self.comment = delimiter, decimal, comment
        self.limits = limits
        if not self.path.is_file():
            raise RecordingFileError(f"{self.path}: no such file")
        try:
            self._gz = _is_gzip(self.path)
            self._scan_header()
            self._count_rows()
        except (OSError, EOFError, gzip.BadGzipFile, zlib.error) as exc:
            raise RecordingFileError(f"{self.path}: not a readable CSV file, truncated or corrupt ({exc})") from None

    # ------------------------------------------------------------------ header
    def _scan_header(self) -> None:
        offset = 0
        line_no = 0
        native: NativeInfo | None = None
        pending = ""
        with _open_binary(self.path, self._gz) as fh:
            while True:
                raw = fh.readline(MAX_HEADER_BYTES + 1)
                if not raw:
                    raise RecordingFileError(f"{self.path}: no header line (the file is empty)")
                line_no += 1
                offset += len(raw)
                if len(raw) > MAX_HEADER_BYTES or offset > MAX_HEADER_BYTES:
                    raise RecordingFileError(
                        f"{self.path}: line {line_no}: the comment and header lines are longer "
                        f"than {MAX_HEADER_BYTES} bytes: not a CSV recording"
                    )
                try:
                    text = raw.decode("utf-8-sig" if line_no == 1 else "utf-8")
                except UnicodeDecodeError as exc:
                    raise RecordingFileError(
                        f"{self.path}: line {line_no} is not UTF-8 text (byte "
                        f"{raw[exc.start]:#04x} at column {exc.start + 1})"
                    ) from None
                if not pending:
                    if self.comment and text.startswith(self.comment):
                        if text.startswith(_NATIVE_PREFIX):
                            native = parse_native_info(text[len(_NATIVE_PREFIX) :], str(self.path))
                        continue
                    if not text.strip():
                        continue
                pending += text
                if pending.count('"') % 2 == 0:  # a quoted name may hold a line break
                    break
        header = next(csv.reader(io.StringIO(pending), delimiter=self.delimiter), [])
        self.columns = tuple(h.strip() if native is None else h for h in header)
        self._data_offset = offset
        self._header_lines = line_no
        self.native = native
        # pyarrow gets unique names; a repeated name is refused by the reader when it is used
        seen: dict[str, int] = {}
        unique: list[str] = []
        for name in self.columns:
            k = seen.get(name, 0)
            seen[name] = k + 1
            unique.append(name if k == 0 else f"{name}\x00{k}")
        self._unique = unique

    def _count_rows(self) -> None:
        """Count the data rows (non-blank lines) while streaming, within :attr:`limits`.

        The line ends of each block are found with numpy, and blank lines told by the distance between two.
        Counting stops, with an error naming the file, as soon as the blank lines, the rows, or the bytes the
        rows would need exceed the limits.
        """
        limits = self.limits
        size_on_disk = self.path.stat().st_size
        allowed_rows = min(limits.max_rows, int(limits.max_expansion * (size_on_disk + SLACK_BYTES) / 8))
        lines = 0  # line ends seen
        blank = 0
        first_blank: int | None = None
        partial = b""  # the unfinished line (its last two bytes at most)
        size = 0
        last = b"\n"
        with _open_binary(self.path, self._gz) as fh:
            fh.seek(self._data_offset)
            while True:
                block = fh.read(1 << 24)
                if not block:
                    break
                size += len(block)
                n_lines, k, first = _line_ends(partial, block)
                if k:
                    if first_blank is None:
                        assert first is not None
                        first_blank = lines + first
                    blank += k
                    if blank > limits.max_blank_lines:
                        raise RecordingFileError(
                            f"{self.path}: more than {limits.max_blank_lines} blank lines (the first is line "
                            f"{self._header_lines + first_blank + 1}); a recording has one row per line "
                            "(ReadLimits.max_blank_lines)"
                        )
                lines += n_lines
                cut = block.rfind(b"\n")
                partial = (block[cut + 1 :] if cut >= 0 else partial + block)[-2:]
                last = block[-1:]
                if lines - blank > allowed_rows:
                    self._too_many(lines - blank, size_on_disk)
        self.ends_with_newline = last == b"\n"
        rows = lines - blank
        if not self.ends_with_newline and size:
            rows += 1
        if rows > allowed_rows:
            self._too_many(rows, size_on_disk)
        self.n_rows = rows
        self.blank_lines = blank
        self._data_bytes = size

    def _too_many(self, rows: int, size_on_disk: int) -> None:
        limits = self.limits
        if rows > limits.max_rows:
            raise RecordingFileError(f"{self.path}: more than {limits.max_rows} data rows (ReadLimits.max_rows)")
        raise RecordingFileError(
            f"{self.path}: more than {rows - 1} data rows from {size_on_disk} bytes: the arrays would need more "
            f"than {limits.max_expansion:g} times the size of the file (ReadLimits.max_expansion)"
        )

    def _line_offset(self, skip_lines: int) -> int:
        """Byte offset (in the decompressed data) after ``skip_lines`` lines of data."""
        offset = self._data_offset
        if skip_lines <= 0:
            return offset
        with _open_binary(self.path, self._gz) as fh:
            fh.seek(offset)
            skipped = 0
            while skipped < skip_lines:
                raw = fh.readline()
                if not raw:
                    break
                offset += len(raw)
                if raw.strip(b"\r\n"):  # blank lines are not rows
                    skipped += 1
        return offset

    # ------------------------------------------------------------------ reading
    def _stream(self, offset: int) -> Any:
        if self._gz:
            stream = pa.CompressedInputStream(pa.OSFile(str(self.path)), "gzip")
            remaining = offset
            while remaining > 0:
                got = stream.read(min(remaining, 1 << 24))
                if not got:
                    break
                remaining -= len(got)
            return stream
        f = pa.OSFile(str(self.path))
        f.seek(offset)
        return f

    def chunks(self, names: Sequence[str], chunk_rows: int, skip_rows: int = 0) -> Chunks:
        index = {n: self.columns.index(n) for n in names}
        wanted = [self._unique[index[n]] for n in names]
        per_row = max(8.0, self._data_bytes / max(self.n_rows, 1))
        block = int(min(max(chunk_rows * per_row, 1 << 20), 1 << 26))
        read_opts = pacsv.ReadOptions(column_names=self._unique, block_size=block, use_threads=True)
        parse_opts = pacsv.ParseOptions(delimiter=self.delimiter, newlines_in_values=False)
        conv_opts = pacsv.ConvertOptions(
            include_columns=wanted,
            column_types={w: pa.float64() for w in wanted},
            decimal_point=self.decimal,
            null_values=NULL_VALUES,
            strings_can_be_null=True,
            quoted_strings_can_be_null=True,
        )
        row = skip_rows
        try:
            stream = self._stream(self._line_offset(skip_rows))
        except (OSError, EOFError, zlib.error, pa.ArrowException) as exc:
            raise RecordingFileError(
                f"{self.path}: cannot read the data after row {row} (truncated or corrupt file?): {exc}"
            ) from None
        try:
            try:
                reader = pacsv.open_csv(
                    stream, read_options=read_opts, parse_options=parse_opts, convert_options=conv_opts
                )
                for batch in reader:
                    n = batch.num_rows
                    if n == 0:
                        continue
                    if not self.ends_with_newline and row + n >= self.n_rows:
                        raise self._unterminated()
                    out: dict[str, FloatArray] = {}
                    for name, w in zip(names, wanted, strict=True):
                        col = batch.column(w).to_numpy(zero_copy_only=False)
                        out[name] = np.ascontiguousarray(col, dtype=np.float64)
                    yield row, out
                    row += n
            except (pa.ArrowInvalid, pa.ArrowException) as exc:
                raise self._locate(row, names, str(exc)) from None
        finally:
            stream.close()

    # ------------------------------------------------------------------ messages
    def _lines(self) -> Iterator[tuple[int, int, list[str]]]:
        """``(data row, line number, fields)`` of every non-empty line of data, by Python's csv module."""
        with _open_binary(self.path, self._gz) as fh:
            fh.seek(self._data_offset)
            text = io.TextIOWrapper(fh, encoding="utf-8", newline="")
            reader = csv.reader(text, delimiter=self.delimiter)
            row = 0
            try:
                for fields in reader:
                    line = self._header_lines + reader.line_num
                    if not fields:
                        continue
                    yield row, line, fields
                    row += 1
            except csv.Error as exc:
                raise RecordingFileError(f"{self.path}: line {self._header_lines + reader.line_num}: {exc}") from None
            except UnicodeDecodeError as exc:
                raise RecordingFileError(
                    f"{self.path}: after line {self._header_lines + reader.line_num}: not UTF-8 text ({exc.reason})"
                ) from None
            except (OSError, EOFError, zlib.error) as exc:
                raise RecordingFileError(
                    f"{self.path}: after line {self._header_lines + reader.line_num}: truncated or corrupt ({exc})"
                ) from None

    def _unterminated(self) -> RecordingFileError:
        last = self._header_lines
        for _, line, _fields in self._lines():
            last = line
        return RecordingFileError(
            f"{self.path}: the last line (line {last}) has no line end: the file looks truncated "
            "(if it is complete, end it with a newline)"
        )

    def where(self, row: int) -> str:
        for r, line, _ in self._lines():
            if r == row:
                return f"row {row + 1} (line {line})"
        return f"row {row + 1}"

    def _parse_cell(self, text: str) -> bool:
        """Whether pyarrow reads ``text`` as a number or a missing value (Python's float() is more lenient)."""
        if text in NULL_VALUES:
            return True
        if "_" in text:
            return False
        if self.decimal != ".":
            if "." in text:
                return False
            text = text.replace(self.decimal, ".")
        try:
            float(text)
        except ValueError:
            return False
        return True

    def _locate(self, first_row: int, names: Sequence[str], arrow_message: str) -> RecordingFileError:
        """The error for the first bad row at or after ``first_row`` (pyarrow refused that block)."""
        n_cols = len(self.columns)
        index = {n: self.columns.index(n) for n in names}
        last_line = None
        for row, line, fields in self._lines():
            last_line = line
            if row < first_row:
                continue
            if len(fields) != n_cols:
                hint = ""
                if row == self.n_rows - 1 or (row >= self.n_rows - 2 and not self.ends_with_newline):
                    hint = "; the file ends there: it looks truncated"
                return RecordingFileError(
                    f"{self.path}: row {row + 1} (line {line}) has {len(fields)} field(s), the header has {n_cols}"
                    f"{hint}"
                )
            for name, k in index.items():
                cell = fields[k].strip()
                if not self._parse_cell(cell):
                    return RecordingFileError(
                        f"{self.path}: column {name!r}, row {row + 1} (line {line}): {cell[:40]!r} is not a number"
                    )
        where = f" (last line {last_line})" if last_line else ""
        return RecordingFileError(f"{self.path}: cannot read the data after row {first_row}{where}: {arrow_message}")


def write_csv(
    columns: Mapping[str, np.ndarray], path: str | Path, *, comments: Sequence[str] = (), compress: bool | None = None
) -> Path:
    """Write columns as a CSV file, atomically.

    Parameters
    ----------
    columns
        Name -> 1-D numeric array, all of the same length; integers stay integers, floats are written in
        the shortest form that reads back to the same double.
    path
        The file; ``compress=None`` compresses with gzip when the name ends in ``.gz``.
    comments
        Lines written first, each prefixed with ``# ``.
    """
    target = Path(path)
    gz = target.name.endswith(".gz") if compress is None else compress
    table = pa.table({name: pa.array(np.asarray(v)) for name, v in columns.items()})
    head = "".join(f"# {c}\n" for c in comments).encode("utf-8")
    with atomic_target(target) as tmp:
        sink: Any = pa.OSFile(str(tmp), "wb")
        if gz:
            sink = pa.CompressedOutputStream(sink, "gzip")
        try:
            sink.write(head)
            pacsv.write_csv(table, sink, write_options=pacsv.WriteOptions(quoting_style="needed"))
        finally:
            sink.close()
    return target
