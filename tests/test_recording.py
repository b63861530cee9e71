"""Recording: validation, DataFrame and Parquet round trips, atomic writes, selection and windows."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from driveobs.errors import DriveObsError
from driveobs.recording import MissingChannelError, Recording, RecordingError


def make() -> Recording:
    t = np.arange(6) * 1e-4
    return Recording(
        t,
        {"i_sa": np.sin(1e3 * t), "omega": np.full(6, 100.0), "theta": 100.0 * t},
        {"i_sa": "A", "omega": "rad/s", "theta": "rad"},
        {"model": "wrsm", "Ts": 1e-4, "seed": 7, "drivers": [{"type": "imposed_speed"}]},
    )


def test_construction_copies_and_freezes() -> None:
    values = np.ones(3)
    rec = Recording(np.array([0.0, 1.0, 2.0]), {"x": values})
    values[0] = 5.0
    assert rec.channel("x")[0] == 1.0
    with pytest.raises(ValueError):
        rec.channel("x")[0] = 2.0
    with pytest.raises(AttributeError):
        rec.t = np.zeros(3)  # type: ignore[misc]
    assert rec.units == {"x": ""}
    assert rec.unit("t") == "s"


@pytest.mark.parametrize(
    ("t", "channels", "match"),
    [
        ([0.0, 1.0, 1.0], {"x": [1, 2, 3]}, r"'t'.*strictly increasing.*t\[2\]"),
        ([0.0, 2.0, 1.0], {"x": [1, 2, 3]}, r"'t'.*strictly increasing"),
        ([0.0, np.nan], {"x": [1, 2]}, r"'t'.*non-finite"),
        ([], {}, r"'t'.*at least one sample"),
        ([0.0, 1.0], {"i_sa": [1.0, 2.0, 3.0]}, r"'i_sa': 3 samples, but t has 2"),
        ([0.0, 1.0], {"i_sb": [1.0, np.inf]}, r"'i_sb': non-finite value inf at sample 1"),
        ([0.0, 1.0], {"v": [[1.0], [2.0]]}, r"'v': expected a 1-D array"),
        ([0.0, 1.0], {"w": ["a", "b"]}, r"'w': values must be numbers"),
        ([0.0, 1.0], {"t": [1.0, 2.0]}, r"'t' is reserved"),
    ],
)
def test_validation_names_the_channel(t: list[float], channels: dict[str, object], match: str) -> None:
    with pytest.raises(RecordingError, match=match):
        Recording(np.asarray(t, dtype=float), channels)  # type: ignore[arg-type]


def test_units_and_metadata_are_checked() -> None:
    with pytest.raises(RecordingError, match="'nope', which is not a channel"):
        Recording(np.array([0.0]), {"x": [1.0]}, {"nope": "A"})
    with pytest.raises(RecordingError, match="metadata 'when'"):
        Recording(np.array([0.0]), {"x": [1.0]}, metadata={"when": object()})
    with pytest.raises(RecordingError, match="metadata 'bad'"):
        Recording(np.array([0.0]), {"x": [1.0]}, metadata={"bad": float("nan")})
    assert issubclass(RecordingError, DriveObsError)


def test_missing_channel_error_names_it_and_lists_the_others() -> None:
    rec = make()
    with pytest.raises(MissingChannelError, match=r"no channel 'i_f'.*i_sa, omega, theta"):
        rec.channel("i_f")
    with pytest.raises(KeyError):
        rec["i_f"]


def test_dataframe_round_trip_keeps_order_units_metadata() -> None:
    rec = make()
    df = rec.to_dataframe()
    assert list(df.columns) == ["t", "i_sa", "omega", "theta"]
    np.testing.assert_array_equal(df["theta"].to_numpy(), rec.channel("theta"))
    back = Recording.from_dataframe(df)
    assert back.equals(rec)
    plain = pd.DataFrame({"t": [0.0, 0.5], "b": [1, 2], "a": [3.0, 4.0]})
    rec2 = Recording.from_dataframe(plain, units={"a": "V"}, metadata={"source": "bench"})
    assert rec2.names == ("b", "a") and rec2.units == {"b": "", "a": "V"}
    assert rec2.channel("b").dtype == np.float64


def test_from_dataframe_errors() -> None:
    with pytest.raises(RecordingError, match="no column 't'"):
        Recording.from_dataframe(pd.DataFrame({"x": [1.0]}))
    with pytest.raises(RecordingError, match="'label': column has non-numeric dtype"):
        Recording.from_dataframe(pd.DataFrame({"t": [0.0], "label": ["a"]}))


def test_parquet_round_trip_is_exact(tmp_path: Path) -> None:
    rec = make()
    rng = np.random.default_rng(3)
    rec = rec.with_channels({"noise": rng.normal(size=6) * 1e-300}, {"noise": "A"})
    path = rec.save_parquet(tmp_path / "sub" / "recording.parquet")
    back = Recording.load_parquet(path)
    assert back.equals(rec)
    assert back.names == rec.names
    assert back.metadata["drivers"] == [{"type": "imposed_speed"}]
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata
    assert json.loads(meta[b"driveobs.units"])["omega"] == "rad/s"
    assert [p.name for p in path.parent.iterdir()] == ["recording.parquet"]


def test_failed_save_leaves_the_old_file_and_no_temporary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import pyarrow.parquet as pq

    target = tmp_path / "rec.parquet"
    make().save_parquet(target)
    before = target.read_bytes()

    def broken(table: object, where: str, **kw: object) -> None:
        Path(where).write_bytes(b"PAR1 half")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", broken)
    other = make().with_metadata(model="other")
    with pytest.raises(DriveObsError, match=r"rec\.parquet: cannot be written .*disk full"):
        other.save_parquet(target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["rec.parquet"]


def test_load_errors(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no such file"):
        Recording.load_parquet(tmp_path / "missing.parquet")
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(RecordingError, match="not a readable Parquet file"):
        Recording.load_parquet(bad)
    no_t = tmp_path / "no_t.parquet"
    pd.DataFrame({"x": [1.0]}).to_parquet(no_t)
    with pytest.raises(RecordingError, match="no column 't'"):
        Recording.load_parquet(no_t)


def test_select_and_window() -> None:
    rec = make()
    sel = rec.select(["theta", "i_sa"])
    assert sel.names == ("theta", "i_sa") and sel.units == {"theta": "rad", "i_sa": "A"}
    with pytest.raises(MissingChannelError, match="'psi'"):
        rec.select(["psi"])
    win = rec.window(1e-4, 3e-4)
    np.testing.assert_array_equal(win.t, rec.t[1:4])
    np.testing.assert_array_equal(win.channel("theta"), rec.channel("theta")[1:4])
    with pytest.raises(RecordingError, match="after t1"):
        rec.window(1.0, 0.5)
    with pytest.raises(RecordingError, match="no sample in"):
        rec.window(1.0, 2.0)


def test_with_channels_replaces_in_place_and_appends() -> None:
    rec = make()
    new = rec.with_channels({"omega": np.zeros(6), "i_d": np.ones(6)}, {"i_d": "A"})
    assert new.names == ("i_sa", "omega", "theta", "i_d")
    assert new.units["omega"] == "rad/s" and new.units["i_d"] == "A"
    assert rec.channel("omega")[0] == 100.0
