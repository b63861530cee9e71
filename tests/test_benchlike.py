"""Bench-like recordings (driveobs.studies.benchlike): seeded, read back through their mapping files into the true
signals within the sensors' errors, the inverter's dead time, the parameter mismatch, and the shipped
examples (small, readable in every shipped format, reproducible)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from driveobs.estimation import wrap_angle
from driveobs.frames import clarke, inverse_clarke
from driveobs.io import RecordingMapping, open_source, read_recording, read_recording_report
from driveobs.machines import get_machine
from driveobs.machines.induction import IM_APPENDIX
from driveobs.machines.synchronous import WRSM_APPENDIX
from driveobs.model import Model
from driveobs.studies.benchlike import (
    EXAMPLES,
    IM_SENSORS,
    IM_SPEC,
    WRSM_ENCODER_COUNTS,
    WRSM_SENSORS,
    WRSM_SPEC,
    BenchError,
    BenchRecording,
    Sensor,
    im_bench,
    jittered,
    main,
    with_dead_time,
    wrsm_bench,
)

EXAMPLES_DIR = Path(__file__).resolve().parent.parent / "examples" / "recordings"


@pytest.fixture(scope="module")
def wrsm_short() -> BenchRecording:
    return wrsm_bench(1.0)


@pytest.fixture(scope="module")
def im_short() -> BenchRecording:
    return im_bench(1.0)


def test_same_seed_same_log_other_seed_other_noise() -> None:
    a, b = wrsm_bench(0.05), wrsm_bench(0.05)
    assert list(a.columns) == list(b.columns)
    assert all(np.array_equal(a.columns[k], b.columns[k]) for k in a.columns)
    c = wrsm_bench(0.05, spec=dataclasses.replace(WRSM_SPEC, seed=7))
    assert not np.array_equal(a.columns["ia_mA"], c.columns["ia_mA"])
    assert np.array_equal(a.truth["i_sa"], c.truth["i_sa"])  # the machine is the same, only the noise differs


def test_wrsm_log_reads_back_into_the_true_signals(wrsm_short: BenchRecording, tmp_path: Path) -> None:
    bench = wrsm_short
    assert isinstance(bench.columns["ia_mA"], np.ndarray) and bench.columns["ia_mA"].dtype == np.int32
    files = bench.write(tmp_path, ("parquet",))
    rec, report = read_recording_report(files[0], files[-1])
    truth = bench.truth
    assert rec.names == ("i_sa", "i_sb", "i_f", "v_sa", "v_sb", "v_f", "theta", "omega")
    assert report.Ts == 1e-4 and report.samples == len(truth)
    # time stamps: the jitter (2 us, clipped at 8 us) and the 1 us resolution of the logger
    assert np.max(np.abs(rec.t - truth.t)) <= 8.5e-6
    # currents: offsets (<= 30 mA per phase), gain errors (<= 0.4 %), noise 50 mA, 1 mA steps, jitter
    for name in ("i_sa", "i_sb"):
        err = rec[name] - truth[name]
        assert abs(np.mean(err)) < 0.05 and 0.02 < np.std(err) < 0.1, name
    sensor = WRSM_SENSORS["if"]
    expected = sensor.offset + sensor.gain_error * np.mean(truth["i_f"])
    assert abs(np.mean(rec["i_f"] - truth["i_f"]) - expected) < 1e-3
    # commanded voltages, logged in steps of 0.1 mV (1 mV for v_f)
    assert np.max(np.abs(rec["v_sa"] - truth["v_sa"])) <= 0.5e-4 * 2 / 3 * 2 + 1e-12
    assert np.max(np.abs(rec["v_f"] - truth["v_f"])) <= 0.5e-3 + 1e-12
    # encoder: within one count of the mechanical angle (times p electrical), plus the jitter's motion
    p = WRSM_APPENDIX["p"]
    count = 2 * math.pi / WRSM_ENCODER_COUNTS * p
    err = wrap_angle(rec["theta"] - truth["theta"])
    motion = 8e-6 * np.max(np.abs(truth["omega"]))  # the sample is taken up to 8 us early or late
    assert np.all(err <= motion + 1e-9) and np.all(err >= -count - motion - 1e-9)
    assert np.max(np.abs(rec["omega"] - truth["omega"])) < 2 * math.pi / 60 * p * 2.0


def test_im_log_reads_back_into_the_true_signals(im_short: BenchRecording, tmp_path: Path) -> None:
    bench = im_short
    files = bench.write(tmp_path, ("hdf5",))
    rec = read_recording(files[0], files[-1])
    truth = bench.truth
    assert rec.names == ("i_sa", "i_sb", "v_sa", "v_sb", "omega_e")
    assert rec.t[0] == pytest.approx(4.0) and np.allclose(rec.t, truth.t, rtol=0, atol=1e-9)
    adc = bench.columns["ia_adc"]
    assert adc.dtype == np.int16 and adc.min() >= 0 and adc.max() <= 4095
    # two phase sensors; the third phase is minus their sum (balanced machine)
    ia = rec["i_sa"]
    ia_true = inverse_clarke(truth["i_sa"], truth["i_sb"])[0]
    assert abs(np.mean(ia - ia_true) - IM_SENSORS["ia"].offset) < 0.3
    assert np.max(np.abs(rec["v_sa"] - truth["v_sa"])) <= 0.5e-3 + 1e-12
    assert np.max(np.abs(rec["omega_e"] - truth["omega_e"])) < 5 * 0.2 * 2 * math.pi / 60 * IM_APPENDIX["p"]


def test_dead_time_model_adds_the_phase_voltage_error() -> None:
    base = get_machine("wrsm")
    model = with_dead_time(base, V_dt=0.5, i_dt=2.0)
    assert model.parameter_values["V_dt"] == 0.5 and model.input_names == base.input_names
    x = {"i_sa": 3.0, "i_sb": -1.0, "i_f": 4.0, "omega": 50.0, "theta": 0.7}
    u = {"v_sa": 1.0, "v_sb": -2.0, "v_f": 26.0}
    dv = [-0.5 * math.tanh(i / 2.0) for i in inverse_clarke(x["i_sa"], x["i_sb"])]
    dva, dvb, _ = clarke(*dv)
    u_applied = {"v_sa": u["v_sa"] + float(dva), "v_sb": u["v_sb"] + float(dvb), "v_f": u["v_f"]}

    def f(m: Model, xs: dict[str, float], us: dict[str, float]) -> np.ndarray:
        sub = {m.sym(k): v for k, v in {**xs, **us}.items()}
        sub.update({m.sym(p.name): p.value for p in m.parameters})
        return np.array([float(sp.N(m.expand(e).xreplace(sub))) for e in m.dynamics])

    assert np.allclose(f(model, x, u), f(base, x, u_applied), rtol=1e-12)
    zero = with_dead_time(base, V_dt=0.0)
    assert np.allclose(f(zero, x, u), f(base, x, u), rtol=1e-12)


def test_mismatch_is_applied_to_the_machine_and_recorded(wrsm_short: BenchRecording) -> None:
    params = wrsm_short.truth.metadata["machine_parameters"]
    assert params["R_s"] == pytest.approx(WRSM_APPENDIX["R_s"] * 1.15)
    assert params["M_f"] == pytest.approx(WRSM_APPENDIX["M_f"] * 1.02)
    assert params["V_dt"] == WRSM_SPEC.dead_time_voltage
    assert wrsm_short.truth.metadata["bench"]["mismatch"] == dict(WRSM_SPEC.mismatch)
    im = im_bench(0.01).truth.metadata["machine_parameters"]
    assert im["R_r"] == pytest.approx(IM_APPENDIX["R_r"] * (1 + IM_SPEC.mismatch["R_r"]))


def test_sensor_offset_gain_noise_quantisation_and_range() -> None:
    rng = np.random.default_rng(0)
    s = Sensor(offset=0.5, gain_error=0.1, lsb=0.25, full_scale=10.0)
    assert np.array_equal(s.read(np.array([0.0, 1.0, 100.0, -100.0]), rng), [0.5, 1.5, 10.0, -10.0])
    assert np.array_equal(s.counts(np.array([1.0]), rng), [6])
    noisy = Sensor(noise=1.0).read(np.zeros(20000), rng)
    assert np.std(noisy) == pytest.approx(1.0, rel=0.05)
    with pytest.raises(BenchError, match="lsb > 0"):
        Sensor().counts(np.zeros(2), rng)


def test_jitter_samples_between_the_simulated_points() -> None:
    t = np.arange(5, dtype=np.float64)
    x = np.asarray(t * 2.0, dtype=np.float64)
    assert np.allclose(jittered(t, x, np.array([0.0, 0.25, -0.25, 0.5, 0.0])), [0.0, 2.5, 3.5, 7.0, 8.0])


def test_bad_settings_refused() -> None:
    with pytest.raises(BenchError, match="'R_x' is not a parameter"):
        wrsm_bench(0.01, spec=dataclasses.replace(WRSM_SPEC, mismatch={"R_x": 0.1}))
    with pytest.raises(BenchError, match="duration must be in"):
        wrsm_bench(9.0)
    with pytest.raises(BenchError, match="must lie in"):
        im_bench(10.0)
    with pytest.raises(BenchError, match="unknown format"):
        wrsm_bench(0.01).write("/nonexistent", ("xlsx",))


# ---------------------------------------------------------------------------------------------- shipped
def test_shipped_examples_are_small_and_complete() -> None:
    files = sorted(EXAMPLES_DIR.iterdir())
    data = [f for f in files if f.suffix not in (".toml", ".md")]
    total = sum(f.stat().st_size for f in data)
    assert total < 4.0e6, f"{total / 1e6:.2f} MB"
    for name, formats in EXAMPLES.items():
        assert (EXAMPLES_DIR / f"{name}.toml").is_file()
        assert len(formats) >= 2
    assert {f.suffix for f in data} >= {".parquet", ".mat", ".gz", ".h5"}  # every format is shipped once


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_shipped_formats_agree_and_match_the_generator(name: str) -> None:
    mapping = RecordingMapping.load(EXAMPLES_DIR / f"{name}.toml")
    paths = [p for p in EXAMPLES_DIR.glob(f"{name}.*") if p.suffix != ".toml"]
    assert len(paths) == len(EXAMPLES[name])
    recs = [read_recording(p, mapping) for p in paths]
    for rec in recs[1:]:
        assert rec.names == recs[0].names and np.array_equal(rec.t, recs[0].t)
        assert all(np.array_equal(rec[c], recs[0][c]) for c in rec.names)
    fresh = (wrsm_bench if name == "wrsm_bench" else im_bench)()
    # the same simulation and noise (seeded): every logged column equal, up to one count here and there
    with open_source(paths[0]) as src:
        names = list(fresh.columns)
        got = {k: np.concatenate([c[k] for _, c in src.chunks(names, 1 << 20)]) for k in names}
    for k, v in fresh.columns.items():
        diff = np.abs(got[k] - v.astype(float))
        assert np.mean(diff > 0) < 1e-3 and np.max(diff) <= 1.0, k


def test_cli_writes_the_examples(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--out", str(tmp_path), "im_bench"]) == 0
    assert (tmp_path / "im_bench.toml").is_file() and (tmp_path / "im_bench.h5").is_file()
    assert "im_bench.csv.gz" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "nope"])
