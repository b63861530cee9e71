"""Reading and writing recordings (driveobs.io): exact round trips in every format (property tests), the
mapping file, every refused input with its message (file, column, row), opt-in repairs, chunked reading."""

from __future__ import annotations

import gzip
import math
import tempfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from driveobs.io import (
    MappingError,
    RecordingFileError,
    RecordingMapping,
    read_recording,
    read_recording_report,
    write_recording,
)
from driveobs.io.csvfile import write_csv
from driveobs.io.hdf5file import write_hdf5, write_mat73
from driveobs.io.matfile import write_mat5
from driveobs.io.parquetfile import write_parquet
from driveobs.recording import Recording


def _grid_t(n: int, step: float) -> NDArray[np.float64]:
    return np.arange(n, dtype=np.float64) * step


FORMATS = {"csv": ".csv", "csv.gz": ".csv.gz", "parquet": ".parquet", "mat": ".mat", "mat73": ".mat", "hdf5": ".h5"}


# ---------------------------------------------------------------------------------------------- round trips
_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
_printable = st.characters(exclude_categories=["Cs", "Cc", "Cf", "Co", "Cn"])  # readers refuse control characters
_names = st.text(alphabet=_printable, min_size=1, max_size=12).filter(lambda s: s != "t")
_json = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**53), 2**53) | _finite | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)


@st.composite
def recordings(draw: Any) -> Recording:
    n = draw(st.integers(1, 40))
    t = np.array(sorted(set(draw(st.lists(_finite, min_size=n, max_size=n)))), dtype=np.float64)
    if t.size == 0:
        t = np.array([0.0])
    names = draw(st.lists(_names, max_size=5, unique=True))
    channels = {name: np.array(draw(st.lists(_finite, min_size=t.size, max_size=t.size))) for name in names}
    units = {name: draw(st.text(alphabet=_printable, max_size=6)) for name in names}
    metadata = draw(st.dictionaries(st.text(max_size=8), _json, max_size=4))
    return Recording(t, channels, units, metadata)


def _roundtrip(rec: Recording, fmt: str) -> Recording:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"rec{FORMATS[fmt]}"
        write_recording(rec, path, format=fmt if fmt != "csv.gz" else None)
        return read_recording(path)


@pytest.mark.parametrize("fmt", list(FORMATS))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rec=recordings())
def test_roundtrip_is_exact(fmt: str, rec: Recording) -> None:
    back = _roundtrip(rec, fmt)
    assert back.equals(rec), (fmt, rec, back)
    # bit for bit (equals() compares with ==, under which -0.0 == 0.0)
    assert back.t.tobytes() == rec.t.tobytes()
    for name, values in rec.channels.items():
        assert back[name].tobytes() == values.tobytes()


def test_roundtrip_special_values_all_formats(tmp_path: Path) -> None:
    v = np.array([0.1, 1 / 3, 1e-300, 5e-324, -0.0, 1.7976931348623157e308, -2.5e-8, 123456789.123456789])
    rec = Recording(
        _grid_t(v.size, 0.25),
        {"i_sa": v, 'a, "quoted" name': v[::-1].copy(), "ω": v * 0.5},
        {"i_sa": "A", "ω": "rad/s"},
        {"seed": 1, "nested": {"x": [1, 2.5, None]}, "ü": "é"},
    )
    for fmt, ext in FORMATS.items():
        path = tmp_path / f"r_{fmt.replace('.', '_')}{ext}"
        write_recording(rec, path, format=fmt if fmt != "csv.gz" else None)
        back = read_recording(path)
        assert back.equals(rec), fmt
        assert back.names == rec.names
    assert (tmp_path / "r_csv_gz.csv.gz").read_bytes()[:2] == b"\x1f\x8b"


def test_mat73_is_a_matlab_file(tmp_path: Path) -> None:
    rec = Recording(_grid_t(4, 0.5), {"i_sa": np.arange(4.0), "bad name": np.ones(4)}, {"i_sa": "A"})
    path = write_recording(rec, tmp_path / "r.mat", format="mat73")
    head = path.read_bytes()[:128]
    assert head.startswith(b"MATLAB 7.3 MAT-file") and head[126:128] == b"IM"
    with h5py.File(path, "r") as f:
        assert f["i_sa"].shape == (1, 4)  # MATLAB's N x 1 column vector
        assert f["i_sa"].attrs["MATLAB_class"] == b"double"
        assert "ch1" in f  # "bad name" is not a MATLAB identifier


def test_mat5_readable_by_scipy(tmp_path: Path) -> None:
    rec = Recording(_grid_t(3, 0.5), {"v_sa": np.array([1.0, 2.0, 3.0])}, {"v_sa": "V"})
    path = write_recording(rec, tmp_path / "r.mat")
    data = scipy.io.loadmat(path)
    assert data["v_sa"].shape == (3, 1)
    assert np.array_equal(data["t"].ravel(), rec.t)


def test_writes_are_atomic(tmp_path: Path) -> None:
    rec = Recording(np.arange(3.0), {"x": np.arange(3.0)})
    write_recording(rec, tmp_path / "r.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]  # no temporary left
    with pytest.raises(RecordingFileError, match="cannot tell the format from the name"):
        write_recording(rec, tmp_path / "r.xlsx")
    with pytest.raises(RecordingFileError, match="cannot write format 'xlsx'"):
        write_recording(rec, tmp_path / "r.dat", format="xlsx")


# ---------------------------------------------------------------------------------------------- mappings
def _write_text(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


BENCH_CSV = """\
# a bench log
time_ms,ia_mA,ib_mA,ic_mA,enc,speed_rpm,vdc
0.0,1000,-500,-500,0,600.0,48
0.1,0,866.0254037844386,-866.0254037844386,1024,600.0,48
0.2,-1000,500,500,2048,600.0,48
0.3,0,-866.0254037844386,866.0254037844386,3072,600.0,48
"""

BENCH_MAP = """\
[time]
column = "time_ms"
unit = "ms"

[signals.i_s]
phases = ["ia_mA", "ib_mA", "ic_mA"]
unit = "mA"

[signals.theta]
column = "enc"
unit = "count"
counts_per_revolution = 4096
mechanical = true
pole_pairs = 2

[signals.omega]
column = "speed_rpm"
unit = "rpm"
mechanical = true
pole_pairs = 2

[signals.theta_m]
column = "enc"
unit = "count"
counts_per_revolution = 4096
mechanical = true

[metadata]
bench = "test"
"""


def test_mapping_converts_units_clarke_and_pole_pairs(tmp_path: Path) -> None:
    csv = _write_text(tmp_path / "log.csv", BENCH_CSV)
    rec, report = read_recording_report(csv, _write_text(tmp_path / "m.toml", BENCH_MAP))
    assert rec.names == ("i_sa", "i_sb", "theta", "omega", "theta_m")
    assert np.allclose(rec.t, [0.0, 1e-4, 2e-4, 3e-4], rtol=0, atol=1e-15)
    # a balanced set of amplitude 1 A: the amplitude-invariant Clarke gives a unit vector turning by 90 deg
    assert np.allclose(rec["i_sa"], [1.0, 0.0, -1.0, 0.0], atol=1e-12)
    assert np.allclose(rec["i_sb"], [0.0, 1.0, 0.0, -1.0], atol=1e-12)
    # 1024 counts of 4096 per mechanical turn, 2 pole pairs: pi electrical
    assert np.allclose(rec["theta"], [0.0, math.pi, 2 * math.pi, 3 * math.pi])
    assert np.allclose(rec["theta_m"], [0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
    assert np.allclose(rec["omega"], 600.0 * 2 * math.pi / 60 * 2)
    assert rec.units == {"i_sa": "A", "i_sb": "A", "theta": "rad", "omega": "rad/s", "theta_m": "rad"}
    assert rec.metadata["bench"] == "test" and rec.metadata["Ts"] == pytest.approx(1e-4)
    assert report.rows_in_file == 4 and report.samples == 4 and report.format == "csv"
    assert report.signals["i_sa"]["transform"].startswith("Clarke")
    assert rec.metadata["read"]["mapping"].endswith("m.toml")


def test_mapping_balanced_two_phases_scale_offset_sample_time(tmp_path: Path) -> None:
    path = write_parquet(
        {
            "a": np.array([2148, 1948], dtype=np.int16),
            "b": np.array([2048, 2148], dtype=np.int16),
            "v": np.array([1500, -1500], dtype=np.int32),
        },
        tmp_path / "x.parquet",
    )
    m = RecordingMapping.from_toml("""
[time]
sample_time = 5e-5
start = 4.0
[signals.i_s]
phases = ["a", "b"]
balanced = true
unit = "A"
scale = 0.4
offset = -819.2
[signals.v_sa]
column = "v"
unit = "mV"
""")
    rec = read_recording(path, m)
    a = np.array([40.0, -40.0])
    b = np.array([0.0, 40.0])
    assert np.allclose(rec["i_sa"], a) and np.allclose(rec["i_sb"], (a + 2 * b) / math.sqrt(3))
    assert np.allclose(rec["v_sa"], [1.5, -1.5])
    assert np.allclose(rec.t, [4.0, 4.0 + 5e-5])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[time]\nsample_time = 1e-4\n", "[signals] is missing"),
        ("[signals.x]\ncolumn = 'a'\nunit = 'A'\n", "[time] is missing"),
        (
            "[time]\ncolumn = 't'\nunit = 's'\n[signals.x]\ncolumn = 'a'\nunit = 'furlong'\n",
            "unit 'furlong' has the dimension [length]",
        ),
        ("[time]\ncolumn = 't'\nunit = 'A'\n[signals.x]\ncolumn = 'a'\nunit = 'A'\n", "'A' is not a unit of time"),
        (
            "[time]\nsample_time = 1e-4\n[signals.theta]\ncolumn = 'a'\nunit = 'deg'\n",
            "[signals.theta] mechanical: missing",
        ),
        (
            "[time]\nsample_time = 1e-4\n[signals.theta]\ncolumn = 'a'\nunit = 'deg'\nmechanical = true\n",
            "[signals.theta] pole_pairs: missing: a mechanical column feeds an electrical channel 'theta'",
        ),
        (
            "[time]\nsample_time = 1e-4\n[signals.theta]\ncolumn = 'a'\nunit = 'count'\nmechanical = false\n",
            "counts_per_revolution: missing",
        ),
        (
            "[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = 'a'\nunit = 'A'\ncolum = 'b'\n",
            "[signals.x] colum: unknown key",
        ),
        (
            "[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = 'a'\nunit = 'A'\npole_pairs = 2\n",
            "only for angles and speeds",
        ),
        ("[time]\nsample_time = 1e-4\n[signals.i_s]\nphases = ['a', 'b']\nunit = 'A'\n", "need balanced = true"),
        (
            "[time]\nsample_time = 1e-4\n[signals.i_s]\nphases = ['a', 'b', 'c']\nunit = 'A'\n"
            "[signals.i_sa]\ncolumn = 'd'\nunit = 'A'\n",
            "makes channel 'i_sa', already made by [signals.i_s]",
        ),
        ("[time]\nsample_time = -1\n[signals.x]\ncolumn = 'a'\nunit = 'A'\n", "sample_time: must be positive"),
        (
            "[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = 'a'\nunit = 'A'\n[repairs]\ndrop_leading_rows = -2\n",
            "drop_leading_rows: expected a non-negative integer",
        ),
        ("[time\nsample_time = 1e-4\n", "not valid TOML"),
        ("[time]\nsample_time = 1e-4\n[signals.x]\ncolumn = 'a'\nunit = 'A'\n[extra]\n", "extra: unknown key"),
    ],
)
def test_bad_mapping_refused_with_the_key(text: str, message: str) -> None:
    with pytest.raises(MappingError) as err:
        RecordingMapping.from_toml(text, source="map.toml")
    assert str(err.value).startswith("map.toml: ")
    assert message in str(err.value)


def test_mapping_file_not_found(tmp_path: Path) -> None:
    with pytest.raises(MappingError, match="no such mapping file"):
        RecordingMapping.load(tmp_path / "nope.toml")


# ---------------------------------------------------------------------------------------------- refusals
SIMPLE_MAP = """\
[time]
column = "t_s"
unit = "s"
sample_time = 0.1
{tolerance}
[signals.x]
column = "x"
unit = "A"
{repairs}
"""


def _simple(
    tmp_path: Path, rows: list[str], *, header: str = "t_s,x,y", repairs: str = "", tolerance: str = ""
) -> tuple[Path, RecordingMapping]:
    csv = _write_text(tmp_path / "data.csv", header + "\n" + "\n".join(rows) + "\n")
    m = RecordingMapping.from_toml(SIMPLE_MAP.format(repairs=repairs, tolerance=tolerance), source="map.toml")
    return csv, m


def _grid(n: int, x: Any = None) -> list[str]:
    return [f"{k * 0.1!r},{k if x is None else x(k)},{-k}" for k in range(n)]


def test_missing_column_named_with_suggestions(tmp_path: Path) -> None:
    csv, _ = _simple(tmp_path, _grid(3))
    m = RecordingMapping.from_toml(
        SIMPLE_MAP.format(repairs="", tolerance="").replace('"x"', '"X1"'), source="map.toml"
    )
    with pytest.raises(RecordingFileError) as err:
        read_recording(csv, m)
    text = str(err.value)
    assert str(csv) in text and "no column 'X1'" in text and "[signals.x]" in text and "map.toml" in text
    assert "did you mean 'x'" in text and "the file has: 't_s', 'x', 'y'" in text


def test_duplicated_column_refused(tmp_path: Path) -> None:
    csv, m = _simple(tmp_path, ["0.0,1,2,3", "0.1,1,2,3"], header="t_s,x,y,x")
    with pytest.raises(
        RecordingFileError,
        match=r"column 'x' \(mapping map.toml, \[signals.x\]\) appears 2 times "
        r"\(columns 2, 4\)",
    ):
        read_recording(csv, m)


def test_non_numeric_cell_names_column_row_and_line(tmp_path: Path) -> None:
    rows = _grid(10)
    rows[6] = "0.6,abc,-6"
    csv, m = _simple(tmp_path, rows)
    with pytest.raises(RecordingFileError) as err:
        read_recording(csv, m)
    assert str(err.value) == f"{csv}: column 'x', row 7 (line 8): 'abc' is not a number"


def test_missing_value_refused_then_repaired(tmp_path: Path) -> None:
    rows = _grid(6)
    rows[3] = "0.30000000000000004,,-3"
    csv, m = _simple(tmp_path, rows)
    with pytest.raises(RecordingFileError) as err:
        read_recording(csv, m)
    assert f"{csv}: column 'x', row 4 (line 5): missing value (empty cell or NaN)" in str(err.value)
    assert "interpolate_single_missing = true" in str(err.value)
    csv, m = _simple(tmp_path, rows, repairs="[repairs]\ninterpolate_single_missing = true")
    rec, report = read_recording_report(csv, m)
    assert rec["x"][3] == 3.0
    assert report.repairs == ({"repair": "interpolated a missing sample", "column": "x", "rows": [4], "count": 1},)


def test_nan_text_is_missing_and_two_in_a_row_are_refused(tmp_path: Path) -> None:
    rows = _grid(8)
    rows[2] = "0.2,NaN,-2"
    rows[3] = "0.30000000000000004,nan,-3"
    csv, m = _simple(tmp_path, rows, repairs="[repairs]\ninterpolate_single_missing = true")
    with pytest.raises(
        RecordingFileError,
        match=r"column 'x', row 3 \(line 4\): missing values in consecutive rows "
        r"3 and 4: only single missing samples are interpolated",
    ):
        read_recording(csv, m)


def test_missing_value_at_the_edge_is_refused(tmp_path: Path) -> None:
    rows = _grid(4)
    rows[0] = "0.0,,0"
    csv, m = _simple(tmp_path, rows, repairs="[repairs]\ninterpolate_single_missing = true")
    with pytest.raises(RecordingFileError, match=r"row 1 .*edge of the data"):
        read_recording(csv, m)


def test_infinite_value_refused(tmp_path: Path) -> None:
    rows = _grid(5)
    rows[4] = "0.4,inf,-4"
    csv, m = _simple(tmp_path, rows)
    with pytest.raises(RecordingFileError, match=r"column 'x', row 5 \(line 6\): infinite value inf"):
        read_recording(csv, m)


def test_time_not_increasing_refused(tmp_path: Path) -> None:
    rows = _grid(5)
    rows[3] = "0.2,3,-3"
    csv, m = _simple(tmp_path, rows)
    with pytest.raises(RecordingFileError) as err:
        read_recording(csv, m)
    assert f"{csv}: column 't_s', row 4 (line 5): time 0.2 s does not come after 0.2 s" in str(err.value)


def test_sample_time_varying_beyond_tolerance_refused(tmp_path: Path) -> None:
    rows = [f"{t!r},{k},0" for k, t in enumerate([0.0, 0.1, 0.2, 0.33, 0.4])]
    csv, m = _simple(tmp_path, rows)
    with pytest.raises(
        RecordingFileError,
        match=r"column 't_s', row 4 \(line 5\): time step t\[3\] - t\[2\] = "
        r"0.13.* s differs from the sample time Ts = 0.1 s",
    ):
        read_recording(csv, m)
    csv, m = _simple(tmp_path, rows, tolerance="tolerance = 0.35")
    _rec, report = read_recording_report(csv, m)
    assert report.max_step_deviation == pytest.approx(0.3)


def test_gap_refused_and_single_missing_step_inserted(tmp_path: Path) -> None:
    rows = [f"{t!r},{10 * t!r},0" for t in [0.0, 0.1, 0.2, 0.4, 0.5]]
    csv, m = _simple(tmp_path, rows)
    with pytest.raises(
        RecordingFileError,
        match=r"row 4 \(line 5\): gap: 1 sample\(s\) missing between rows 3 and 4 "
        r"\(t = 0.2 .. 0.4 s",
    ):
        read_recording(csv, m)
    csv, m = _simple(tmp_path, rows, repairs="[repairs]\ninterpolate_single_missing = true")
    rec, report = read_recording_report(csv, m)
    assert np.allclose(rec.t, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    assert np.allclose(rec["x"], [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    assert report.repairs[0]["repair"].startswith("inserted a missing sample") and report.repairs[0]["rows"] == [3]
    rows = [f"{t!r},1,0" for t in [0.0, 0.1, 0.4, 0.5]]  # two missing: never filled
    csv, m = _simple(tmp_path, rows, repairs="[repairs]\ninterpolate_single_missing = true")
    with pytest.raises(RecordingFileError, match=r"gap: 2 sample\(s\) missing"):
        read_recording(csv, m)


def test_drop_leading_rows_skips_junk_and_is_reported(tmp_path: Path) -> None:
    rows = ["junk,junk,junk", "0.05,oops,1", *_grid(4)]
    csv, m = _simple(tmp_path, rows)
    with pytest.raises(RecordingFileError, match=r"row 1 .*'junk' is not a number"):
        read_recording(csv, m)
    csv, m = _simple(tmp_path, rows, repairs="[repairs]\ndrop_leading_rows = 2")
    rec, report = read_recording_report(csv, m)
    assert np.allclose(rec["x"], [0, 1, 2, 3]) and report.rows_in_file == 6 and report.samples == 4
    assert report.repairs[0] == {"repair": "dropped leading rows", "rows": [1, 2], "count": 2}


def test_truncated_csv_refused(tmp_path: Path) -> None:
    text = "t_s,x,y\n" + "\n".join(_grid(200)) + "\n"
    m = RecordingMapping.from_toml(SIMPLE_MAP.format(repairs="", tolerance=""))
    csv = _write_text(tmp_path / "data.csv", text[: len(text) - 10])  # cut inside the last row: fields missing
    with pytest.raises(
        RecordingFileError,
        match=r"row 200 \(line 201\) has 1 field\(s\), the header has 3; the file "
        r"ends there: it looks truncated",
    ):
        read_recording(csv, m)
    csv = _write_text(tmp_path / "data.csv", text[: len(text) - 3])  # cut inside the last value
    with pytest.raises(
        RecordingFileError,
        match=r"the last line \(line 201\) has no line end: the file looks "
        r"truncated",
    ):
        read_recording(csv, m)


def test_truncated_binary_files_refused(tmp_path: Path) -> None:
    rec = Recording(_grid_t(5000, 1e-4), {"x": np.random.default_rng(0).normal(size=5000)})
    for fmt, ext, text in (
        ("parquet", ".parquet", "not a readable Parquet file"),
        ("hdf5", ".h5", "not a readable HDF5 file"),
        ("mat", ".mat", "truncated MAT file: it ends inside its variable number"),
        ("mat73", ".mat", "not a readable MAT v7.3 file"),
    ):
        path = write_recording(rec, tmp_path / f"r_{fmt}{ext}", format=fmt)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        with pytest.raises(RecordingFileError, match=text) as err:
            read_recording(path)
        assert str(path) in str(err.value), fmt


def test_truncated_gzip_csv_refused(tmp_path: Path) -> None:
    rec = Recording(_grid_t(2000, 1e-4), {"x": np.arange(2000.0)})
    path = write_recording(rec, tmp_path / "r.csv.gz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingFileError, match="not a readable CSV file"):
        read_recording(path)


def test_foreign_file_without_mapping_needs_t(tmp_path: Path) -> None:
    csv = _write_text(tmp_path / "x.csv", "time,x\n0,1\n")
    with pytest.raises(RecordingFileError, match=r"not written by driveobs and no column 't' .*give a mapping file"):
        read_recording(csv)
    csv = _write_text(tmp_path / "y.csv", "t,x\n0,1\n0.5,2\n")
    rec = read_recording(csv)
    assert rec.names == ("x",) and np.array_equal(rec["x"], [1.0, 2.0])


def test_parquet_text_column_names_the_row(tmp_path: Path) -> None:
    path = tmp_path / "s.parquet"
    pq.write_table(pa.table({"t_s": [0.0, 0.1, 0.2], "x": ["1.5", "2", "oops"]}), path)
    m = RecordingMapping.from_toml(SIMPLE_MAP.format(repairs="", tolerance=""))
    with pytest.raises(RecordingFileError, match=r"column 'x', row 3: 'oops' is not a number"):
        read_recording(path, m)


def test_parquet_null_and_timestamp_columns(tmp_path: Path) -> None:
    path = tmp_path / "n.parquet"
    stamps = pa.array(np.datetime64("2024-01-01", "us") + np.array([0, 100, 200, 300]).astype("timedelta64[us]"))
    pq.write_table(pa.table({"ts": stamps, "x": pa.array([1.0, None, 3.0, 4.0])}), path)
    m = RecordingMapping.from_toml("""
[time]
column = "ts"
unit = "s"
[signals.x]
column = "x"
unit = "A"
[repairs]
interpolate_single_missing = true
""")
    rec = read_recording(path, m)
    assert np.allclose(rec.t, [0.0, 1e-4, 2e-4, 3e-4]) and np.allclose(rec["x"], [1.0, 2.0, 3.0, 4.0])


def test_hdf5_lengths_and_text_datasets(tmp_path: Path) -> None:
    path = tmp_path / "h.h5"
    with h5py.File(path, "w") as f:
        f["g/t_s"] = np.arange(4) * 0.1
        f["g/x"] = np.arange(3.0)
        f["g/y"] = np.array([b"a", b"b", b"c", b"d"])
    m = RecordingMapping.from_toml(SIMPLE_MAP.format(repairs="", tolerance="") + '\n[file]\ngroup = "g"\n')
    with pytest.raises(RecordingFileError, match=r"dataset 'x' has 3 rows but 't_s' has 4"):
        read_recording(path, m)
    m2 = RecordingMapping.from_toml(
        SIMPLE_MAP.format(repairs="", tolerance="").replace('"x"', '"y"') + '\n[file]\ngroup = "g"\n'
    )
    with pytest.raises(RecordingFileError, match=r"column 'y', row 1: 'a' is not a number"):
        read_recording(path, m2)
    m3 = RecordingMapping.from_toml(SIMPLE_MAP.format(repairs="", tolerance="") + '\n[file]\ngroup = "nope"\n')
    with pytest.raises(RecordingFileError, match=r"no group 'nope'"):
        read_recording(path, m3)


def test_hdf5_compound_table_and_mat_struct(tmp_path: Path) -> None:
    table = np.zeros(3, dtype=[("t_s", "f8"), ("x", "i2")])
    table["t_s"] = [0.0, 0.1, 0.2]
    table["x"] = [5, 6, 7]
    path = tmp_path / "c.h5"
    with h5py.File(path, "w") as f:
        f["log"] = table
    m = RecordingMapping.from_toml(SIMPLE_MAP.format(repairs="", tolerance="") + '\n[file]\ngroup = "/log"\n')
    assert np.array_equal(read_recording(path, m)["x"], [5.0, 6.0, 7.0])
    mat = tmp_path / "s.mat"
    scipy.io.savemat(mat, {"bench": {"t_s": np.array([[0.0], [0.1]]), "x": np.array([[1.0], [2.0]])}})
    m = RecordingMapping.from_toml(SIMPLE_MAP.format(repairs="", tolerance="") + '\n[file]\ngroup = "bench"\n')
    assert np.array_equal(read_recording(mat, m)["x"], [1.0, 2.0])


def test_unknown_format_and_missing_file(tmp_path: Path) -> None:
    odd = tmp_path / "data.bin"
    odd.write_bytes(b"\x00\x01\x02")
    with pytest.raises(RecordingFileError, match="cannot tell the file format"):
        read_recording(odd)
    with pytest.raises(RecordingFileError, match="no such file"):
        read_recording(tmp_path / "absent.csv")


def test_european_csv(tmp_path: Path) -> None:
    csv = _write_text(tmp_path / "eu.csv", "t_s;x;y\n0;1,5;2\n0,1;2,5;3\n")
    m = RecordingMapping.from_toml(
        SIMPLE_MAP.format(repairs="", tolerance="") + '\n[file]\ndelimiter = ";"\ndecimal = ","\n'
    )
    rec = read_recording(csv, m)
    assert np.allclose(rec["x"], [1.5, 2.5]) and np.allclose(rec.t, [0.0, 0.1])


# ---------------------------------------------------------------------------------------------- chunks
def test_chunked_reading_equals_whole_reading(tmp_path: Path) -> None:
    n = 5003
    rng = np.random.default_rng(3)
    cols = {"t_s": np.arange(n) * 0.1, "x": rng.normal(size=n), "y": rng.integers(-99, 99, n).astype(np.int32)}
    cols["x"][[17, 2500, 4999]] = np.nan  # isolated missing samples, one of them at a block boundary
    write_csv(cols, tmp_path / "big.csv")
    write_parquet(cols, tmp_path / "big.parquet")
    write_hdf5(cols, tmp_path / "big.h5")
    write_mat5(cols, tmp_path / "big.mat")
    write_mat73(cols, tmp_path / "big73.mat")
    m = RecordingMapping.from_toml(
        SIMPLE_MAP.format(repairs="[repairs]\ninterpolate_single_missing = true", tolerance="")
    )
    ref = None
    for name in ("big.csv", "big.parquet", "big.h5", "big.mat", "big73.mat"):
        for chunk in (2500, 7, 1 << 20):
            rec = read_recording(tmp_path / name, m, chunk_rows=chunk)
            if ref is None:
                ref = rec
            assert np.array_equal(rec.t, ref.t) and np.array_equal(rec["x"], ref["x"]), (name, chunk)
    assert ref is not None
    assert ref["x"][2500] == pytest.approx(0.5 * (cols["x"][2499] + cols["x"][2501]))


def test_recording_adopt_takes_the_arrays_without_copies() -> None:
    from driveobs.recording import RecordingError

    t, x = _grid_t(5, 0.1), np.arange(5.0)
    rec = Recording.adopt(t, {"x": x}, {"x": "A"}, {"k": 1})
    assert rec["x"] is x and rec.t is t and not x.flags.writeable
    assert rec.equals(Recording(t, {"x": x}, {"x": "A"}, {"k": 1}))
    with pytest.raises(RecordingError, match="float64 numpy arrays"):
        Recording.adopt(np.arange(3.0), {"x": np.arange(3)})  # type: ignore[dict-item]
    with pytest.raises(RecordingError, match="strictly increasing"):
        Recording.adopt(np.array([0.0, 0.0]), {})


def test_gzip_detected_by_content(tmp_path: Path) -> None:
    path = tmp_path / "plain_name.csv"
    path.write_bytes(gzip.compress(b"t,x\n0,1\n1,2\n"))
    assert np.array_equal(read_recording(path)["x"], [1.0, 2.0])
