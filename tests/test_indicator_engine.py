"""The monitor as the one indicator engine: what reproduce, estimate and maps call (driveobs.monitor)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from driveobs.frames import park
from driveobs.machines import get_machine
from driveobs.monitor import (
    DerivativeFilter,
    MonitorConfig,
    MonitorError,
    induction_indicators,
    model_signals,
    monitor_recording,
    synchronous_indicators,
    voltage_frequency,
)
from driveobs.simulation import ImposedSpeed, InputProfile, PiecewiseLinear, Sinusoid, simulate, v_over_f
from driveobs.studies.reproduce import indicators


@pytest.fixture(scope="module")
def spmsm_rec():  # type: ignore[no-untyped-def]
    """SPMSM on an open-loop rotating voltage (20 Hz, 5 V) while the speed ramps (no noise: the recording is
    the truth)."""
    m = get_machine("spmsm")
    speed = PiecewiseLinear((0.0, 0.05, 0.1), (0.0, 80.0, 120.0))
    volts = [InputProfile("v_sa", Sinusoid(5.0, 20.0, math.pi / 2)), InputProfile("v_sb", Sinusoid(5.0, 20.0))]
    return simulate(m, t_end=0.1, Ts=1e-5, x0={"i_sa": 1.0}, drivers=[ImposedSpeed(speed), *volts])


def test_model_signals_are_the_derivatives_of_the_rotor_frame_currents(spmsm_rec) -> None:  # type: ignore[no-untyped-def]
    """``di_sd, di_sq`` from the model's ``f`` (with the rotation term) equal the numerical derivative of the
    Park-rotated simulated currents."""
    m = get_machine("spmsm")
    rec = spmsm_rec
    x = {s: rec[s] for s in m.state_names}
    u = {s: rec[s] for s in m.input_names}
    sig = model_signals(m, x, u)
    i_d, i_q = park(rec["i_sa"], rec["i_sb"], rec["theta"])
    assert np.array_equal(sig["i_sd"], i_d) and np.array_equal(sig["i_sq"], i_q)
    t = rec.t
    for name, v in (("di_sd", i_d), ("di_sq", i_q)):
        num = np.gradient(v, t)[2:-2]
        scale = float(np.max(np.abs(num)))
        assert scale > 1.0
        assert np.max(np.abs(sig[name][2:-2] - num)) < 0.02 * scale, name


def test_reproduce_evaluates_the_monitors_indicators(spmsm_rec) -> None:  # type: ignore[no-untyped-def]
    """``driveobs.studies.reproduce.indicators`` and ``monitor_recording`` (derivatives from the model, the states'
    currents) give the same observability-vector indicators."""
    m = get_machine("spmsm")
    rec = spmsm_rec
    ours = indicators("observability_vector", m, {s: rec[s] for s in m.state_names}, {s: rec[s] for s in m.input_names})
    ref = monitor_recording(
        rec,
        m,
        MonitorConfig(Ts=1e-5, derivatives="model", windowed=False),
        measured={o: o for o in m.output_names},
        determinant=False,
    )
    for k in ("psi_Od", "psi_Oq", "theta_O", "omega_O", "omega_minus_omega_O"):
        assert np.allclose(ours[k], ref.indicators[k], rtol=1e-12, atol=1e-12, equal_nan=True), k
    # omega_O of a PMSM at constant flux: Psi_O turns with the rotor, omega - omega_O is the slip of Psi_O only
    assert np.all(np.isfinite(ours["omega_minus_omega_O"][10:]))


def test_synchronous_indicators_refuse_a_model_without_flux_linkages() -> None:
    import dataclasses

    bare = dataclasses.replace(get_machine("spmsm"), name="bare", flux=None)
    with pytest.raises(MonitorError, match="bare"):
        synchronous_indicators(bare, {"i_sd": 1.0, "i_sq": 1.0, "di_sd": 0.0, "di_sq": 0.0, "omega": 1.0})


def test_induction_indicators_in_blocks_and_their_definition() -> None:
    """The IM indicators do not depend on the block size; ``condition = darctan + omega_s``; a zero flux gives
    NaN for ``omega_s`` (never 0); an unknown name is refused."""
    m = get_machine("im")
    rec = simulate(
        m,
        t_end=0.05,
        Ts=5e-5,
        x0={"T_r": 2.0},
        drivers=[v_over_f(PiecewiseLinear((0.0, 0.05), (5.0, 5.0)), v_per_hz=0.2, v_boost=0.9)],
    )
    sig = {s: rec[s] for s in (*m.state_names, *m.input_names)}
    whole = induction_indicators(m, sig, chunk=1 << 20)
    small = induction_indicators(m, sig, chunk=7)
    assert set(whole) == {"omega_s", "darctan", "condition", "omega_r", "T_m", "delta_y2"}
    for k in whole:
        assert np.array_equal(whole[k], small[k], equal_nan=True), k
    assert np.allclose(whole["condition"], whole["darctan"] + whole["omega_s"], equal_nan=True)
    assert math.isnan(whole["omega_s"][0])  # the flux starts at zero
    assert np.all(np.isfinite(whole["omega_s"][10:]))
    sub = induction_indicators(m, sig, determinant=False, quantities=("condition",))
    assert list(sub) == ["condition"] and np.array_equal(sub["condition"], whole["condition"], equal_nan=True)
    with pytest.raises(MonitorError, match="delta_y2"):
        induction_indicators(m, sig, determinant=False, quantities=("delta_y2",))


def test_voltage_frequency_of_a_rotating_voltage() -> None:
    """A voltage vector turning at 2 pi 7 rad/s: ``omega_s_v`` is that speed once the filter has settled."""
    Ts = 1e-4
    t = np.arange(4000) * Ts
    w = 2 * math.pi * 7.0
    filt = DerivativeFilter(Ts, 2 * math.pi * 200.0)
    ws = voltage_frequency(3.0 * np.cos(w * t), 3.0 * np.sin(w * t), filt)
    assert np.allclose(ws[1000:], w, rtol=1e-3)
    assert np.all(np.isnan(voltage_frequency(np.zeros(5), np.zeros(5), filt)))
