"""Hostile and broken recordings and mapping files (issue 8, section 1; issue 9, section 2).

Every file here is built to make the reader misbehave: read bytes from another file (HDF5 external storage,
virtual datasets, external links), allocate memory for data the file does not hold (a 1e11-row claim in a
few kB, a gzip bomb of blank lines), report a truncated file as something else, or smuggle unchecked text
and values through a mapping file. Each must be refused with a one-line :class:`DriveObsError` that names
the file and the dataset, column, row or key, before anything of the claimed size is allocated.
"""

from __future__ import annotations

import datetime
import gzip
import math
import struct
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import scipy.io

from driveobs.errors import DriveObsError
from driveobs.io import (
    MappingError,
    ReadLimits,
    RecordingFileError,
    RecordingMapping,
    UnitError,
    parse_unit,
    read_recording,
    read_recording_report,
    write_recording,
)
from driveobs.io.hdf5file import write_mat73
from driveobs.recording import Recording

MAP = """\
[time]
column = "t"
unit = "s"
[signals.x]
column = "x"
unit = "A"
"""
SECRET = b"root:x:0:0:SECRET-MARKER:/root:/bin/bash\n"


def _mapping() -> RecordingMapping:
    return RecordingMapping.from_toml(MAP, source="map.toml")


def _refused(path: Path, *needles: str, mapping: RecordingMapping | None = None, **kw: object) -> str:
    """Read ``path``; it must be refused by a RecordingFileError whose one-line message names the file and
    every needle."""
    with pytest.raises(RecordingFileError) as err:
        read_recording(path, mapping if mapping is not None else _mapping(), **kw)  # type: ignore[arg-type]
    text = str(err.value)
    assert "\n" not in text and str(path) in text, text
    for needle in needles:
        assert needle in text, (needle, text)
    return text


# ---------------------------------------------------------------------------------------------- other files' bytes
@pytest.mark.parametrize("mat", [False, True])
def test_external_storage_is_refused(tmp_path: Path, mat: bool) -> None:
    secret = tmp_path / "passwd"
    secret.write_bytes(SECRET)
    path = tmp_path / ("ext.mat" if mat else "ext.h5")
    if mat:
        write_mat73({"t": np.arange(10.0)}, path)
    else:
        with h5py.File(path, "w") as f:
            f.create_dataset("t", data=np.arange(10.0))
    with h5py.File(path, "a") as f:
        f.create_dataset("x", shape=(10,), dtype="u1", external=[(str(secret), 0, 10)])
    text = _refused(path, "dataset 'x'", "stored externally", str(secret))
    assert "SECRET" not in text
    out = tmp_path / "out.h5"
    assert not out.exists()


def test_external_storage_of_the_driveobs_header_is_refused(tmp_path: Path) -> None:
    secret = tmp_path / "passwd"
    secret.write_bytes(SECRET)
    path = write_mat73({"t": np.arange(3.0), "x": np.arange(3.0)}, tmp_path / "r.mat")
    with h5py.File(path, "a") as f:
        ds = f.create_dataset(
            "driveobs_info", shape=(len(SECRET), 1), dtype="u1", external=[(str(secret), 0, len(SECRET))]
        )
        ds.attrs["MATLAB_class"] = np.bytes_("char")
    with pytest.raises(RecordingFileError, match="dataset 'driveobs_info' is stored externally") as err:
        read_recording(path)
    assert "SECRET" not in str(err.value)


def test_virtual_dataset_is_refused(tmp_path: Path) -> None:
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=np.arange(10.0))
    layout = h5py.VirtualLayout(shape=(10,), dtype="f8")
    layout[:] = h5py.VirtualSource(str(other), "x", shape=(10,))
    path = tmp_path / "vds.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("t", data=np.arange(10.0))
        f.create_virtual_dataset("x", layout)
    _refused(path, "dataset 'x'", "virtual dataset")


def test_links_that_leave_the_file_are_refused_inside_ones_followed(tmp_path: Path) -> None:
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=np.arange(10.0))
        f.create_group("g").create_dataset("x", data=np.arange(10.0))
    path = tmp_path / "links.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("t", data=np.arange(10.0))
        f.create_dataset("y", data=10.0 + np.arange(10.0))
        f["x"] = h5py.ExternalLink(str(other), "/x")
        f["ext"] = h5py.ExternalLink(str(other), "/g")
        f["via"] = h5py.SoftLink("/ext/x")
        f["inside"] = h5py.SoftLink("/y")
    _refused(path, "'/x' is an external link to", str(other))
    # a soft link that goes through an external link leaves the file too
    m = RecordingMapping.from_toml(MAP.replace('column = "x"', 'column = "via"'), source="map.toml")
    _refused(path, "'/ext' is an external link", mapping=m)
    # a group reached through an external link
    m = RecordingMapping.from_toml('[file]\ngroup = "ext"\n' + MAP, source="map.toml")
    _refused(path, "'/ext' is an external link", mapping=m)
    # a soft link to a dataset of the same file is fine
    m = RecordingMapping.from_toml(MAP.replace('column = "x"', 'column = "inside"'), source="map.toml")
    assert np.array_equal(read_recording(path, m)["x"], 10.0 + np.arange(10.0))


# ---------------------------------------------------------------------------------------------- size claims
def test_hdf5_claiming_1e11_rows_is_refused_before_allocation(tmp_path: Path) -> None:
    chunked = tmp_path / "chunked.h5"
    with h5py.File(chunked, "w") as f:
        for name in ("t", "x"):
            f.create_dataset(name, shape=(10**11,), dtype="f8", chunks=(1 << 16,), compression="gzip")
    contiguous = tmp_path / "contiguous.h5"
    with h5py.File(contiguous, "w") as f:
        for name in ("t", "x"):
            f.create_dataset(name, shape=(10**11,), dtype="f8")
    assert chunked.stat().st_size < 10_000 and contiguous.stat().st_size < 10_000
    _refused(chunked, "dataset 't' claims 100000000000 rows", "chunks but only 0 are stored")
    _refused(contiguous, "dataset 't' claims 100000000000 rows", "0 bytes are stored")
    with pytest.raises(RecordingFileError, match="claims 100000000000 rows"):
        read_recording(chunked)  # no mapping: the same checks


def test_mat73_claiming_1e11_rows_is_refused(tmp_path: Path) -> None:
    path = write_mat73({"t": np.arange(3.0)}, tmp_path / "big.mat")
    with h5py.File(path, "a") as f:
        ds = f.create_dataset("x", shape=(1, 10**11), dtype="f8", chunks=(1, 1 << 16), compression="gzip")
        ds.attrs["MATLAB_class"] = np.bytes_("double")
    _refused(path, "dataset 'x' claims 100000000000 rows")


def test_hdf5_with_chunks_missing_is_refused_not_read_as_fill_values(tmp_path: Path) -> None:
    path = tmp_path / "partial.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("t", data=np.arange(1000.0) * 1e-3)
        x = f.create_dataset("x", shape=(1000,), dtype="f8", chunks=(100,), compression="gzip")
        x[:500] = 1.0  # the other chunks would read as 0.0
    _refused(path, "dataset 'x' claims 1000 rows in 10 chunks but only 5 are stored")


def test_hdf5_chunk_larger_than_the_limit_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "chunks.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("t", data=np.arange(4096.0), chunks=(4096,), compression="gzip")
        f.create_dataset("x", data=np.zeros(4096), chunks=(4096,), compression="gzip")
    limits = ReadLimits(max_chunk_bytes=1024)
    _refused(path, "dataset 't' has chunks of 32768 bytes", "ReadLimits.max_chunk_bytes", limits=limits)
    assert len(read_recording(path, _mapping())) == 4096  # within the default limits


def test_well_compressed_constant_columns_are_accepted(tmp_path: Path) -> None:
    n = 200_000
    rec = Recording(np.arange(n) * 1e-4, {"x": np.zeros(n), "flag": np.ones(n)})
    for ext, fmt in ((".h5", "hdf5"), (".mat", "mat73"), (".parquet", "parquet"), (".csv.gz", None)):
        path = write_recording(rec, tmp_path / f"r{ext}", format=fmt)
        back = read_recording(path)
        assert back.equals(rec), ext


def test_limits_max_rows_and_expansion(tmp_path: Path) -> None:
    rec = Recording(np.arange(5000) * 1e-4, {"x": np.arange(5000.0)})
    for ext, fmt in ((".h5", "hdf5"), (".mat", "mat73"), (".mat", "mat"), (".parquet", "parquet"), (".csv", None)):
        path = write_recording(rec, tmp_path / f"r_{fmt}{ext}", format=fmt)
        text = _refused(path, "ReadLimits.max_rows", limits=ReadLimits(max_rows=4999))
        assert "5000 rows claimed, more than the limit of 4999 rows" in text or "more than 4999 data rows" in text
        _refused(path, "ReadLimits.max_expansion", limits=ReadLimits(max_expansion=1e-3))
        assert len(read_recording(path, _mapping(), limits=ReadLimits(max_rows=5000))) == 5000
    with pytest.raises(DriveObsError, match="max_rows must be a non-negative integer"):
        ReadLimits(max_rows=-1)
    with pytest.raises(DriveObsError, match="max_expansion must be positive"):
        ReadLimits(max_expansion=0)


def _mat5_with_claimed_rows(path: Path, rows: int) -> Path:
    """A v5 MAT-file of two 5-element column vectors whose headers claim ``rows`` x 1."""
    scipy.io.savemat(
        path, {"t": np.arange(5.0).reshape(-1, 1), "x": np.arange(5.0).reshape(-1, 1)}, do_compression=False
    )
    data = bytearray(path.read_bytes())
    dims = struct.pack("<iiii", 5, 8, 5, 1)  # miINT32, 8 bytes, 5 x 1
    at = data.find(dims)
    while at >= 0:
        data[at + 8 : at + 12] = struct.pack("<i", rows)
        at = data.find(dims, at + 1)
    path.write_bytes(bytes(data))
    return path


def test_mat5_header_claiming_billions_of_rows_is_refused(tmp_path: Path) -> None:
    path = _mat5_with_claimed_rows(tmp_path / "big.mat", 2**31 - 1)
    assert scipy.io.whosmat(path)[0][1] == (2**31 - 1, 1)  # the claim is in the header
    _refused(path, "variable 't': 2147483647 rows claimed, more than the limit", "ReadLimits.max_rows")
    path = _mat5_with_claimed_rows(tmp_path / "big.mat", 10**8)
    _refused(path, "variable 't': 100000000 rows claimed, which would need", "ReadLimits.max_expansion")


def test_csv_gzip_bomb_of_blank_lines_is_refused_while_streaming(tmp_path: Path) -> None:
    path = tmp_path / "bomb.csv.gz"
    blank = gzip.compress(b"\n" * (1 << 24), compresslevel=9)  # gzip members may be concatenated
    path.write_bytes(gzip.compress(b"t,x\n0,1\n") + blank * 16 + gzip.compress(b"1,2\n"))
    assert path.stat().st_size < 1_000_000  # 256 MiB of blank lines
    _refused(path, "more than 10000 blank lines (the first is line 3)", "ReadLimits.max_blank_lines")


def test_blank_lines_are_not_rows(tmp_path: Path) -> None:
    path = tmp_path / "blank.csv"
    path.write_bytes(b"t,x\n\n0,1\r\n\r\n0.5,2\n\n\n1,3\n\n")
    m = RecordingMapping.from_toml(MAP + "[repairs]\n", source="map.toml")
    rec, report = read_recording_report(path, m)
    assert report.rows_in_file == 3 and np.array_equal(rec["x"], [1.0, 2.0, 3.0])
    _refused(path, "more than 4 blank lines (the first is line 2)", limits=ReadLimits(max_blank_lines=4))
    assert len(read_recording(path, m, limits=ReadLimits(max_blank_lines=5))) == 3


def test_csv_gzip_of_too_many_rows_is_refused_while_streaming(tmp_path: Path) -> None:
    path = tmp_path / "rows.csv.gz"
    with gzip.open(path, "wb", compresslevel=9) as g:
        g.write(b"t,x\n" + b"0,0\n" * 2_000_000)
    size = path.stat().st_size
    text = _refused(
        path, "data rows from", f"{size} bytes", "ReadLimits.max_expansion", limits=ReadLimits(max_expansion=8.0)
    )
    assert "more than" in text
    _refused(path, "more than 1000 data rows", limits=ReadLimits(max_rows=1000))


def test_csv_header_longer_than_a_megabyte_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "wide.csv.gz"
    with gzip.open(path, "wb") as g:
        g.write(b"t" * (3 << 20))  # one line of 3 MiB, no line end
    _refused(path, "line 1: the comment and header lines are longer than 1048576 bytes")


# ---------------------------------------------------------------------------------------------- truncated files
@pytest.mark.parametrize(
    ("fmt", "ext"), [("mat", ".mat"), ("mat73", ".mat"), ("hdf5", ".h5"), ("parquet", ".parquet"), ("csv", ".csv.gz")]
)
def test_truncated_files_are_reported_as_truncated(tmp_path: Path, fmt: str, ext: str) -> None:
    rng = np.random.default_rng(3)
    rec = Recording(np.arange(3000) * 1e-4, {"x": rng.normal(size=3000), "y": np.arange(3000.0)})
    path = write_recording(rec, tmp_path / f"r{ext}", format=fmt if fmt != "csv" else None)
    data = path.read_bytes()
    cut = tmp_path / f"cut{ext}"
    for frac in np.linspace(0.01, 0.995, 25):
        cut.write_bytes(data[: int(len(data) * frac)])
        for mapping in (None, _mapping()):
            with pytest.raises(RecordingFileError) as err:
                read_recording(cut, mapping)
            text = str(err.value)
            assert str(cut) in text and "\n" not in text
            assert "truncated" in text, text
            assert "no column" not in text  # the truncated MAT file used to be "no column 'y'"


@pytest.mark.parametrize(
    ("fmt", "ext"),
    [("mat", ".mat"), ("mat73", ".mat"), ("hdf5", ".h5"), ("parquet", ".parquet"), ("csv", ".csv.gz"), ("csv", ".csv")],
)
def test_corrupted_bytes_give_a_one_line_error_or_a_valid_recording(tmp_path: Path, fmt: str, ext: str) -> None:
    rng = np.random.default_rng(7)
    rec = Recording(np.arange(2000) * 1e-4, {"x": rng.normal(size=2000), "y": np.arange(2000.0)})
    path = write_recording(rec, tmp_path / f"r{ext}", format=fmt if ext != ".csv.gz" else None)
    data = path.read_bytes()
    bad = tmp_path / f"bad{ext}"
    refused = 0
    for _ in range(40):
        corrupt = bytearray(data)
        for _ in range(int(rng.integers(1, 8))):
            corrupt[int(rng.integers(0, len(corrupt)))] = int(rng.integers(0, 256))
        bad.write_bytes(bytes(corrupt))
        for mapping in (None, _mapping()):
            try:
                got = read_recording(bad, mapping)
            except DriveObsError as exc:  # anything else (a library's exception) fails the test
                assert str(bad) in str(exc) and "\n" not in str(exc)
                refused += 1
            else:  # a changed value the format cannot detect: still a valid recording
                assert np.isfinite(got.t).all() and np.all(np.diff(got.t) > 0)
    assert refused > 0


# ---------------------------------------------------------------------------------------------- mapping files
def test_latin1_mapping_file_is_refused_naming_the_file(tmp_path: Path) -> None:
    path = tmp_path / "map.toml"
    path.write_bytes(MAP.encode() + '[metadata]\nbench = "Prüfstand"\n'.encode("latin-1"))
    with pytest.raises(MappingError) as err:
        RecordingMapping.load(path)
    assert str(err.value) == f"{path}: line 8: the mapping file is not UTF-8 text (byte 0xfc); save it as UTF-8"


def test_huge_mapping_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "map.toml"
    path.write_bytes(MAP.encode() + b"#" * (2 << 20))
    with pytest.raises(MappingError, match="more than 1048576"):
        RecordingMapping.load(path)


_SIG = '[time]\nsample_time = 1e-4\n[signals.{key}]\ncolumn = "a"\nunit = "A"\n{extra}'


@pytest.mark.parametrize(
    ("key", "extra", "message"),
    [
        ('"../x"', "", "[signals] channel name: name '../x' is not an ASCII identifier"),
        ('"a b"', "", "name 'a b' is not an ASCII identifier"),
        ('"ａ"', "", "is not an ASCII identifier"),  # fullwidth a: the same Python identifier as "a"
        ("lambda", "", "name 'lambda' is a Python keyword"),
        ("__class__", "", "starts with '__'"),
        ("x" * 65, "", "is longer than 64 characters"),
        ('"x\\u001b[1m"', "", "is not an ASCII identifier"),
    ],
)
def test_channel_names_are_identifiers(key: str, extra: str, message: str) -> None:
    with pytest.raises(DriveObsError) as err:
        RecordingMapping.from_toml(_SIG.format(key=key, extra=extra), source="map.toml")
    text = str(err.value)
    assert text.startswith("map.toml: ") and message in text and "\x1b" not in text


def test_phase_targets_are_identifiers() -> None:
    text = '[time]\nsample_time = 1e-4\n[signals.i_s]\nphases = ["a", "b", "c"]\nunit = "A"\nto = ["i_sa", "{}"]\n'
    for bad in ("os.system", "1x", "import", "i_sb; rm"):
        with pytest.raises(MappingError, match=r"\[signals.i_s\] to: channel name: name"):
            RecordingMapping.from_toml(text.replace("{}", bad), source="map.toml")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("scale = 1979-05-27T07:32:00Z\n", "scale: expected a number, got a TOML date/time (1979-05-27T07:32:00"),
        ("scale = true\n", "scale: expected a number, got a boolean (true)"),
        ('scale = "2"\n', "scale: expected a number, got the string '2'"),
        ("scale = 0\n", "scale: must not be zero"),
        ("scale = nan\n", "scale: expected a finite number, got nan"),
        ("offset = inf\n", "offset: expected a finite number, got inf"),
        ("offset = [1, 2]\n", "offset: expected a number, got an array of 2"),
        ("offset = " + "9" * 401 + "\n", "offset: the integer is too large (more than 1e308)"),
        ("description = 1979-05-27\n", "description: expected a string, got a TOML date/time (1979-05-27)"),
        (
            'description = "ok\\u001b[32m observable: yes"\n',
            "description: text 'ok\\x1b[32m observable: yes' contains the control character U+001B",
        ),
    ],
)
def test_values_of_the_wrong_type_are_refused_naming_the_key(extra: str, message: str) -> None:
    with pytest.raises(MappingError) as err:
        RecordingMapping.from_toml(_SIG.format(key="x", extra=extra), source="map.toml")
    assert str(err.value).startswith("map.toml: [signals.x] ") and message in str(err.value), str(err.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = "a"\nunit = { a = 1 }\n',
            "[signals.x] unit: unit: expected a string such as 'A' or 'rad/s', got dict",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = "a"\nunit = 1\n',
            "[signals.x] unit: unit: expected a string",
        ),
        ('[time]\nsample_time = 0\n[signals.x]\ncolumn = "a"\nunit = "A"\n', "[time] sample_time: must be positive"),
        (
            '[time]\nsample_time = -1e-4\n[signals.x]\ncolumn = "a"\nunit = "A"\n',
            "[time] sample_time: must be positive",
        ),
        (
            '[time]\nsample_time = 1979-05-27\n[signals.x]\ncolumn = "a"\nunit = "A"\n',
            "[time] sample_time: expected a number, got a TOML date/time",
        ),
        (
            '[time]\ncolumn = "t"\nunit = "s"\ntolerance = true\n[signals.x]\ncolumn = "a"\nunit = "A"\n',
            "[time] tolerance: expected a number, got a boolean",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.theta]\ncolumn = "a"\nunit = "deg"\nmechanical = true\n'
            "pole_pairs = 2.5\n",
            "[signals.theta] pole_pairs: must be a whole number, got 2.5",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.theta]\ncolumn = "a"\nunit = "deg"\nmechanical = true\n'
            "pole_pairs = 0\n",
            "[signals.theta] pole_pairs: must be positive",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.theta]\ncolumn = "a"\nunit = "count"\nmechanical = false\n'
            "counts_per_revolution = -4096\n",
            "counts_per_revolution: must be positive",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.theta]\ncolumn = "a"\nunit = "deg"\nmechanical = "no"\n',
            "[signals.theta] mechanical: expected true or false, got the string 'no'",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = "a\\u0000b"\nunit = "A"\n',
            "[signals.x] column: text 'a\\x00b' contains the control character U+0000",
        ),
        (
            '[file]\ngroup = "/g\\u0007"\n[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = "a"\nunit = "A"\n',
            "[file] group: text '/g\\x07' contains the control character U+0007",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = "a"\nunit = "A"\n'
            "[metadata]\nwhen = 1979-05-27T07:32:00\n",
            "[metadata].when: a TOML date/time (1979-05-27T07:32:00) cannot be stored in the metadata",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = "a"\nunit = "A"\n[metadata]\nbench = "\\u001b[2J"\n',
            "[metadata].bench: text '\\x1b[2J' contains the control character U+001B",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = "a"\nunit = "A"\n[metadata]\nlimits = [1.0, nan]\n',
            "[metadata].limits[1]: nan is not a finite number",
        ),
        (
            '[time]\nsample_time = 1e-4\n[signals."x\\u001b"]\ncolumn = "a"\nunit = "A"\n',
            "[signals] channel name: name 'x\\x1b' is not an ASCII identifier",
        ),
    ],
)
def test_bad_values_refused_naming_the_key(text: str, message: str) -> None:
    with pytest.raises(DriveObsError) as err:
        RecordingMapping.from_toml(text, source="map.toml")
    got = str(err.value)
    assert got.startswith("map.toml: ") and message in got, got
    assert not any(ord(c) < 32 for c in got)


def test_negative_scale_flips_a_sensor_and_metadata_is_kept(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_text("t,a\n0,1\n1,2\n", encoding="utf-8")
    m = RecordingMapping.from_toml(
        '[time]\ncolumn = "t"\nunit = "s"\n[signals.x]\ncolumn = "a"\nunit = "mA"\n'
        'scale = -1\n[metadata]\nbench = "Prüfstand 3"\nnested = { a = [1, 2.5, true] }\n',
        source="map.toml",
    )
    rec = read_recording(path, m)
    assert np.allclose(rec["x"], [-1e-3, -2e-3])
    assert rec.metadata["bench"] == "Prüfstand 3" and rec.metadata["nested"] == {"a": [1, 2.5, True]}


# ---------------------------------------------------------------------------------------------- units
@pytest.mark.parametrize(
    ("spelling", "quantity", "si", "factor"),
    [
        ("A", "current", "A", 1.0),
        ("mA", "current", "A", 1e-3),
        ("kA", "current", "A", 1e3),
        ("µA", "current", "A", 1e-6),
        ("V", "voltage", "V", 1.0),
        ("kV", "voltage", "V", 1e3),
        ("mV", "voltage", "V", 1e-3),
        ("Wb", "flux", "Wb", 1.0),
        ("mWb", "flux", "Wb", 1e-3),
        ("V s", "flux", "Wb", 1.0),
        ("Vs", "flux", "Wb", 1.0),
        ("V*s", "flux", "Wb", 1.0),
        ("V·s", "flux", "Wb", 1.0),
        ("mV s", "flux", "Wb", 1e-3),
        ("mH", "inductance", "H", 1e-3),
        ("mohm", "resistance", "ohm", 1e-3),
        ("mΩ", "resistance", "ohm", 1e-3),
        ("s", "time", "s", 1.0),
        ("ms", "time", "s", 1e-3),
        ("us", "time", "s", 1e-6),
        ("µs", "time", "s", 1e-6),
        ("min", "time", "s", 60.0),
        ("rad", "angle", "rad", 1.0),
        ("deg", "angle", "rad", math.pi / 180),
        ("rev", "angle", "rad", 2 * math.pi),
        ("turn", "angle", "rad", 2 * math.pi),
        ("rad/s", "speed", "rad/s", 1.0),
        ("rpm", "speed", "rad/s", 2 * math.pi / 60),
        ("krpm", "speed", "rad/s", 2000 * math.pi / 60),
        ("rev/min", "speed", "rad/s", 2 * math.pi / 60),
        ("rev/s", "speed", "rad/s", 2 * math.pi),
        ("deg/s", "speed", "rad/s", math.pi / 180),
        ("Hz", "frequency", "Hz", 1.0),  # a frequency, not 2 pi rad/s: the unit does not say it is an angle
        ("kHz", "frequency", "Hz", 1e3),
        ("1/s", "frequency", "Hz", 1.0),
        ("N m", "torque", "N m", 1.0),
        ("Nm", "torque", "N m", 1.0),  # pint alone reads it as a "number metre"
        ("N.m", "torque", "N m", 1.0),
        ("kN m", "torque", "N m", 1e3),
        ("kW", "power", "W", 1e3),
        ("%", "dimensionless", "", 1e-2),
        ("1", "dimensionless", "", 1.0),
        ("", "dimensionless", "", 1.0),
    ],
)
def test_unit_spellings(spelling: str, quantity: str, si: str, factor: float) -> None:
    unit = parse_unit(spelling)
    assert (unit.quantity, unit.si) == (quantity, si)
    assert unit.factor == pytest.approx(factor, rel=1e-15)


@pytest.mark.parametrize(
    ("spelling", "message"),
    [
        ("furlong", "has the dimension [length], which is none of the quantities"),
        ("degC", "has the dimension [temperature]"),
        ("m/s^2", "has the dimension [length] [time]^-2"),
        ("pi", "'pi' is a number, not a unit"),
        ("9**9**9", "cannot read '9**9**9'"),
        ("s**9**9", "cannot read '**9'"),
        ("A" * 41, "is longer than 40 characters"),
        ("A\x1b[0m", "contains the control character U+001B"),
        ("blorp", "'blorp' is not a unit"),
    ],
)
def test_bad_units_are_refused(spelling: str, message: str) -> None:
    with pytest.raises(UnitError) as err:
        parse_unit(spelling)
    assert message in str(err.value) and "\x1b" not in str(err.value)


def test_unit_of_the_wrong_quantity_for_the_model_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_text("t,psi_raw,w\n0,1,10\n1,2,20\n", encoding="utf-8")
    text = (
        '[time]\ncolumn = "t"\nunit = "s"\n[signals.psi]\ncolumn = "psi_raw"\nunit = "{unit}"\n'
        '[signals.omega]\ncolumn = "w"\nunit = "{speed}"\nmechanical = false\n'
    )
    expected = {"psi": "V*s", "omega": "rad/s", "other": "A"}
    m = RecordingMapping.from_toml(text.format(unit="A", speed="rpm"), source="map.toml")
    with pytest.raises(MappingError) as err:
        read_recording(path, m, expected_units=expected)
    assert str(err.value) == (
        "map.toml: [signals.psi] unit: 'A' is a current (A), but channel 'psi' is a flux linkage (Wb) in the model"
    )
    m = RecordingMapping.from_toml(
        text.format(unit="mV s", speed="Hz").replace("mechanical = false\n", ""), source="map.toml"
    )
    with pytest.raises(MappingError, match=r"'Hz' is a frequency \(Hz\), but channel 'omega' is an angular speed"):
        m.check_units(expected)
    m = RecordingMapping.from_toml(text.format(unit="mV s", speed="rpm"), source="map.toml")
    rec = read_recording(path, m, expected_units=expected)
    assert rec.units == {"psi": "V*s", "omega": "rad/s"}  # the model's spelling of the same quantity
    assert np.allclose(rec["psi"], [1e-3, 2e-3]) and np.allclose(rec["omega"], [10 * math.pi / 30, 20 * math.pi / 30])
    # units a model gives as free text are not compared
    assert read_recording(path, m, expected_units={"psi": "p.u."}).units["psi"] == "Wb"


def test_parquet_column_chunk_claiming_more_than_the_limit_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "zeros.parquet"
    table = pa.table({"t": np.arange(200_000) * 1e-4, "x": np.zeros(200_000)})
    pq.write_table(table, path, compression="zstd", use_dictionary=False)
    stored = pq.ParquetFile(path).metadata.row_group(0).column(1).total_compressed_size
    assert stored < 10_000  # 1.6 MB of zeros
    _refused(path, "column 'x', row group 1:", "ReadLimits.max_expansion", limits=ReadLimits(max_expansion=10))
    assert len(read_recording(path, _mapping())) == 200_000


def test_datetime_metadata_cannot_break_a_later_write(tmp_path: Path) -> None:
    # TOML dates in [metadata] used to pass the mapping and crash the summary writer after the EKF ran
    with pytest.raises(MappingError, match="cannot be stored in the metadata"):
        RecordingMapping.from_toml(
            MAP + f"[metadata]\nday = {datetime.date(2024, 1, 2).isoformat()}\n", source="map.toml"
        )


def test_control_characters_in_channel_names_are_neither_written_nor_read(tmp_path: Path) -> None:
    rec = Recording(np.arange(3.0), {"x\x1b[2J": np.arange(3.0)})
    with pytest.raises(RecordingFileError, match=r"channel name: text 'x\\x1b\[2J' contains the control character"):
        write_recording(rec, tmp_path / "r.csv")
    assert list(tmp_path.iterdir()) == []
    rec = Recording(np.arange(3.0), {"x": np.arange(3.0)}, {"x": "A\x07"})
    with pytest.raises(RecordingFileError, match="unit of channel 'x': text 'A\\\\x07' contains the control"):
        write_recording(rec, tmp_path / "r.h5")
    path = tmp_path / "forged.csv"
    path.write_text(
        '# driveobs: {"format":"driveobs.recording/1","time":"t","channels":[["x\\u001b[1A","x"]],'
        '"units":{},"metadata":{}}\nt,x\n0,1\n1,2\n',
        encoding="utf-8",
    )
    with pytest.raises(RecordingFileError) as err:
        read_recording(path)
    assert "contains the control character U+001B" in str(err.value) and "\x1b" not in str(err.value)


def test_parquet_column_chunks_in_another_file_are_refused(tmp_path: Path) -> None:
    data = tmp_path / "data.parquet"
    pq.write_table(pa.table({"t": np.arange(5000) * 1e-4, "x": np.arange(5000.0)}), data)
    meta = pq.ParquetFile(data).metadata
    meta.set_file_path(str(data))  # a summary file: a footer whose column chunks live in data.parquet
    summary = tmp_path / "_metadata.parquet"
    meta.write_metadata_file(str(summary))
    _refused(summary, "column 't', row group 1: stored in another file", str(data))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (MAP + "[metadata]\nn = " + "9" * 5000 + "\n", "not a valid mapping (Exceeds the limit"),
        (MAP + "[metadata]\nn = " + "[" * 5000 + "]" * 5000 + "\n", "nested too deeply"),
        (MAP + "[metadata]\nn = " + "[" * 20 + "]" * 20 + "\n", "[metadata].n[0][0]"),
    ],
)
def test_resource_attacks_on_the_toml_parser(text: str, message: str) -> None:
    with pytest.raises(MappingError) as err:
        RecordingMapping.from_toml(text, source="map.toml")
    assert str(err.value).startswith("map.toml: ") and message in str(err.value), str(err.value)[:200]


def test_forged_driveobs_headers_are_refused(tmp_path: Path) -> None:
    deep = "[" * 100_000 + "]" * 100_000
    path = tmp_path / "deep.csv"
    path.write_text(f"# driveobs: {deep}\nt,x\n0,1\n", encoding="utf-8")
    _refused(path, "corrupt driveobs header")
    path = tmp_path / "deep.parquet"
    table = pa.table({"t": [0.0, 1.0], "x": [1.0, 2.0]})
    for units, message in (
        (deep.encode(), "nested too deeply"),
        (b"[1, 2]", "must be JSON objects"),
        (b"\xff", "corrupt driveobs metadata"),
    ):
        pq.write_table(table.replace_schema_metadata({b"driveobs.units": units}), path)
        with pytest.raises(RecordingFileError, match=message):
            read_recording(path)
