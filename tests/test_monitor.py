"""The online observability monitor: its causal derivative filter, sample-by-sample and batch agreement,
the flag's threshold and hysteresis, and the paper's situations (section 5)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from driveobs.machines import get_machine
from driveobs.monitor import (
    DerivativeFilter,
    MonitorConfig,
    MonitorError,
    ObservabilityMonitor,
    flag_spans,
    monitor_recording,
)
from driveobs.recording import Recording
from driveobs.simulation import (
    CurrentPI,
    FieldPI,
    ImposedSpeed,
    Injection,
    InputProfile,
    PiecewiseLinear,
    Sinusoid,
    simulate,
    v_over_f,
)

TS_SM = 1e-4
TS_IM = 5e-5


# ---------------------------------------------------------------------------------------------- filter
def test_filter_is_causal() -> None:
    """Changing the signal after sample k0 changes nothing up to k0 (bit for bit)."""
    rng = np.random.default_rng(0)
    u = rng.standard_normal(2000)
    filt = DerivativeFilter(1e-4, 2 * math.pi * 500)
    v1, d1 = filt.run(u)
    for k0 in (0, 1, 700, 1999):
        w = u.copy()
        w[k0 + 1 :] += rng.standard_normal(w.size - k0 - 1) * 10
        v2, d2 = filt.run(w)
        assert np.array_equal(v1[: k0 + 1], v2[: k0 + 1]) and np.array_equal(d1[: k0 + 1], d2[: k0 + 1])
        if k0 < 1999:
            assert d1[k0 + 1] != d2[k0 + 1]


def test_filter_slope_of_a_ramp_is_exact() -> None:
    Ts, wc = 1e-4, 2 * math.pi * 300
    filt = DerivativeFilter(Ts, wc)
    t = np.arange(3000) * Ts
    v, d = filt.run(3.0 + 7.0 * t)
    settled = t > 40 / wc  # the start-up transient decays as exp(-zeta omega_c t)
    np.testing.assert_allclose(d[settled], 7.0, rtol=1e-9)
    # the value lags the ramp by the documented delay 2 zeta / omega_c
    np.testing.assert_allclose(v[settled], 3.0 + 7.0 * (t[settled] - filt.delay), rtol=1e-9)
    assert filt.delay == pytest.approx(2 / math.sqrt(2) / wc)
    # a constant signal starts without transient
    v, d = filt.run(np.full(100, 2.5))
    assert np.all(v == 2.5) and np.all(d == 0.0)


def test_filter_has_the_documented_delay_and_bandwidth() -> None:
    """|H_v(j omega_c)| = 1/sqrt(2) (zeta = 1/sqrt(2)); at low frequency the derivative of a sine comes out
    delayed by 2 zeta / omega_c."""
    Ts, wc = 1e-5, 2 * math.pi * 200
    filt = DerivativeFilter(Ts, wc)
    t = np.arange(200_000) * Ts
    for w in (wc, 0.05 * wc):
        v, d = filt.run(np.sin(w * t))
        tail = t > 0.5
        s, c = np.sin(w * t[tail]), np.cos(w * t[tail])
        # projections on sin and cos give the amplitude and phase of each output
        av = 2 * np.mean(v[tail] * s) + 2j * np.mean(v[tail] * c)
        ad = 2 * np.mean(d[tail] * s) + 2j * np.mean(d[tail] * c)
        hv, hd = filt.response(w)
        assert abs(av) == pytest.approx(abs(hv), rel=2e-3)
        assert abs(ad) == pytest.approx(abs(hd), rel=2e-3)
        if w == wc:
            assert abs(av) == pytest.approx(1 / math.sqrt(2), rel=2e-3)
        else:  # the derivative is w cos(w (t - delay)): phase lag w * delay to first order
            lag = np.angle(ad / (1j * w))
            assert -lag == pytest.approx(w * filt.delay, rel=2e-3)
    assert filt.bandwidth == wc


def test_filter_settings_are_checked() -> None:
    with pytest.raises(MonitorError, match="omega_c"):
        DerivativeFilter(1e-4, -1.0)
    with pytest.raises(MonitorError, match="Nyquist"):
        DerivativeFilter(1e-4, 2 * math.pi * 6000)
    with pytest.raises(MonitorError, match="release"):
        MonitorConfig(Ts=1e-4, threshold=5.0, release=2.0)
    with pytest.raises(MonitorError, match="derivatives"):
        MonitorConfig(Ts=1e-4, derivatives="smooth")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------- simulations
def _wrsm_recording(t_end: float = 0.35) -> Recording:
    """Appendix WRSM at standstill (i_d = 2 A, i_q = 15 A, i_f = 4 A), 1 kHz field injection on [0.1, 0.2] s,
    then a speed ramp to 50 rad/s from 0.25 s (as the paper's scenario, section 5.1, shortened)."""
    model = get_machine("wrsm")
    cur = CurrentPI(
        2.0,
        15.0,
        1.0053,
        315.8,
        0.8796,
        276.3,
        v_max=100.0,
        decoupling=True,
        L_d=0.8e-3,
        L_q=0.7e-3,
        M_f=5.7e-3,
        v_init=(0.02, 0.15),
    )
    fld = FieldPI(4.0, 4250.0, 32500.0, v_init=26.0)
    speed = PiecewiseLinear((0.0, 0.25, 0.3, t_end), (0.0, 0.0, 50.0, 50.0))
    return simulate(
        model,
        t_end=t_end,
        Ts=TS_SM,
        substeps=2,
        x0={"i_sa": 2.0, "i_sb": 15.0, "i_f": 4.0},
        drivers=[ImposedSpeed(speed)],
        controllers=[cur, fld],
        injections=[Injection.sine("i_f_ref", 0.5, 1000.0, windows=((0.1, 0.2),))],
    )


def _im_recording() -> Recording:
    """Appendix IM with V/f voltages, 5 Hz then a ramp to 0 Hz (DC) on [0.3, 0.5] s, back to 5 Hz from 0.8 s."""
    f = PiecewiseLinear((0.0, 0.3, 0.5, 0.8, 1.0, 1.2), (5.0, 5.0, 0.0, 0.0, 5.0, 5.0))
    return simulate(
        get_machine("im"),
        t_end=1.2,
        Ts=TS_IM,
        x0={"T_r": 2.0, "psi_ra": 0.03},
        drivers=[v_over_f(f, v_per_hz=0.2, v_boost=0.9)],
    )


@pytest.fixture(scope="module")
def wrsm_rec() -> Recording:
    return _wrsm_recording()


@pytest.fixture(scope="module")
def im_rec() -> Recording:
    return _im_recording()


def _online(model_name: str, rec: Recording, cfg: MonitorConfig) -> tuple[dict[str, np.ndarray], ObservabilityMonitor]:
    model = get_machine(model_name)
    mon = ObservabilityMonitor(model, cfg)
    rows = []
    for k in range(len(rec)):
        x = {s: float(rec[s][k]) for s in model.state_names}
        u = {s: float(rec[s][k]) for s in model.input_names}
        rows.append(mon.update(float(rec.t[k]), x, u))
    return {key: np.array([r[key] for r in rows]) for key in rows[0]}, mon


@pytest.mark.parametrize("derivatives", ["filter", "model"])
def test_batch_and_sample_by_sample_agree_wrsm(wrsm_rec: Recording, derivatives: str) -> None:
    cfg = MonitorConfig(Ts=TS_SM, derivatives=derivatives)  # type: ignore[arg-type]
    batch = monitor_recording(wrsm_rec, get_machine("wrsm"), cfg)
    online, mon = _online("wrsm", wrsm_rec, cfg)
    for key in (
        "i_sd",
        "di_sd",
        "di_f",
        "psi_Od",
        "psi_Oq",
        "theta_O",
        "omega_O",
        "omega_minus_omega_O",
        "delta",
        "indicator",
        "flag",
    ):
        b = batch.indicators[key]
        np.testing.assert_allclose(online[key], b, rtol=1e-9, atol=1e-9 * max(1.0, float(np.max(np.abs(b)))))
    assert mon.spans == batch.spans
    assert mon.summary()["spans"] == batch.summary["spans"]


@pytest.mark.parametrize("derivatives", ["filter", "model"])
def test_batch_and_sample_by_sample_agree_im(im_rec: Recording, derivatives: str) -> None:
    cfg = MonitorConfig(Ts=TS_IM, derivatives=derivatives)  # type: ignore[arg-type]
    batch = monitor_recording(im_rec, get_machine("im"), cfg)
    short = Recording(im_rec.t[:6000], {s: im_rec[s][:6000] for s in im_rec.names})
    online, _ = _online("im", short, cfg)
    ref = monitor_recording(short, get_machine("im"), cfg)
    for key in ("omega_s", "omega_s_v", "darctan", "condition", "delta_y2", "indicator", "flag"):
        b = ref.indicators[key]
        np.testing.assert_allclose(online[key], b, rtol=1e-9, atol=1e-9 * max(1.0, float(np.nanmax(np.abs(b)))))
        # the batch over the whole recording begins with the same numbers: the monitor is causal
        np.testing.assert_allclose(batch.indicators[key][:6000], b, rtol=1e-12, atol=1e-300)


def test_monitor_is_causal(wrsm_rec: Recording) -> None:
    """A change of the currents after t = 0.15 s changes none of the indicators before it."""
    model = get_machine("wrsm")
    k0 = 1500
    changed = wrsm_rec.with_channels(
        {"i_sa": np.where(np.arange(len(wrsm_rec)) > k0, wrsm_rec["i_sa"] + 3.0, wrsm_rec["i_sa"])}
    )
    a = monitor_recording(wrsm_rec, model)
    b = monitor_recording(changed, model)
    for key, v in a.indicators.items():
        assert np.array_equal(v[: k0 + 1], b.indicators[key][: k0 + 1]), key
    assert not np.array_equal(a.indicators["omega_O"][k0 + 1 :], b.indicators["omega_O"][k0 + 1 :])


# ---------------------------------------------------------------------------------------------- the flag
def _spmsm_samples(omega: np.ndarray, Ts: float) -> tuple[np.ndarray, list[dict[str, float]], list[dict[str, float]]]:
    """Constant rotor-frame currents (i_d = 0, i_q = 5 A) on a given speed profile: omega_O = 0 exactly, so
    the indicator is omega itself."""
    t = np.arange(omega.size) * Ts
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * Ts)])
    ia, ib = -np.sin(theta) * 5.0, np.cos(theta) * 5.0
    xs = [{"i_sa": a, "i_sb": b, "omega": w, "theta": th} for a, b, w, th in zip(ia, ib, omega, theta)]
    us = [{"v_sa": 0.0, "v_sb": 0.0} for _ in xs]
    return t, xs, us


def test_flag_threshold_and_hysteresis() -> None:
    """Raised below the threshold, lowered only above the release level, and no chatter in between."""
    Ts = 1e-4
    t = np.arange(40_000) * Ts
    # standstill, up to 20 rad/s, down to 7.5 rad/s (between threshold 5 and release 10), up, down to 0
    omega = np.interp(t, [0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0], [0, 0, 20, 20, 7.5, 7.5, 20, 20, 0])
    # the RMS level's hysteresis alone (the windowed measure, which sees the speed's emf, is tested below)
    cfg = MonitorConfig(Ts=Ts, threshold=5.0, release=10.0, tau=1e-3, windowed=False)
    mon = ObservabilityMonitor(get_machine("spmsm"), cfg)
    tt, xs, us = _spmsm_samples(omega, Ts)
    out = [mon.update(float(ti), x, u) for ti, x, u in zip(tt, xs, us)]
    flag = np.array([o["flag"] for o in out])
    level = np.array([o["indicator"] for o in out])
    np.testing.assert_allclose(level[t > 0.01], np.abs(omega[t > 0.01]), atol=0.1)  # RMS of omega - 0
    spans = mon.spans
    assert len(spans) == 2
    (a0, a1), (b0, b1) = spans
    assert a0 == 0.0
    # lowered when the level passes 10 rad/s on the way up (omega = 10 at t = 0.75 s), not at 5 rad/s
    assert a1 == pytest.approx(0.75, abs=0.01)
    # through 7.5 rad/s (between the levels) it stays lowered; raised when the level falls below 5 rad/s
    assert not flag[(t > 2.0) & (t < 2.5)].any()
    assert b0 == pytest.approx(3.5 + 0.5 * 15 / 20, abs=0.01)
    assert b1 == pytest.approx(t[-1])
    assert flag_spans(t, flag) == spans
    # without hysteresis the same levels would chatter on a noisy signal at the threshold
    rng = np.random.default_rng(0)
    noisy = 5.0 + 0.5 * rng.standard_normal(t.size)
    mon2 = ObservabilityMonitor(
        get_machine("spmsm"), MonitorConfig(Ts=Ts, threshold=5.0, release=8.0, tau=1e-3, windowed=False)
    )
    _, xs2, us2 = _spmsm_samples(noisy, Ts)
    f2 = np.array([mon2.update(float(ti), x, u)["flag"] for ti, x, u in zip(t, xs2, us2)])
    assert np.count_nonzero(np.diff(f2)) <= 1


def test_paper_situations_are_flagged(wrsm_rec: Recording, im_rec: Recording) -> None:
    """WRSM: flagged at standstill without injection, not during the 1 kHz field injection nor at speed.
    IM: flagged at zero stator frequency only."""
    t = wrsm_rec.t
    res = monitor_recording(wrsm_rec, get_machine("wrsm"))
    flag = res.indicators["flag"]
    assert flag[(t > 0.02) & (t < 0.1)].all()
    assert not flag[(t > 0.13) & (t < 0.2)].any()
    assert flag[(t > 0.24) & (t < 0.25)].all()  # raised again once the RMS (tau = 20 ms) has decayed
    assert not flag[t > 0.31].any()
    # the observability vector turns during the injection: omega_O clearly non-zero
    inj = (t > 0.12) & (t < 0.2)
    assert np.sqrt(np.mean(res.indicators["omega_O"][inj] ** 2)) > 5.0
    assert np.max(np.abs(res.indicators["omega_O"][(t > 0.02) & (t < 0.1)])) < 1e-6
    # the determinant Delta and omega - omega_O vanish together
    assert np.max(np.abs(res.indicators["delta"][(t > 0.02) & (t < 0.1)])) < 1e-6
    ti = im_rec.t
    r = monitor_recording(im_rec, get_machine("im"))
    f = r.indicators["flag"]
    assert not f[(ti > 0.1) & (ti < 0.3)].any() and not f[ti > 1.05].any()
    assert f[(ti > 0.55) & (ti < 0.8)].all()
    # omega_s from the flux and from the voltage agree in steady state (5 Hz)
    ss = (ti > 0.2) & (ti < 0.3)
    np.testing.assert_allclose(r.indicators["omega_s_v"][ss], 2 * math.pi * 5, rtol=1e-6)
    assert np.mean(r.indicators["omega_s"][ss]) == pytest.approx(2 * math.pi * 5, rel=2e-2)


def test_flag_goes_into_the_recording_and_the_summary(wrsm_rec: Recording, tmp_path: Path) -> None:
    res = monitor_recording(wrsm_rec, get_machine("wrsm"))
    out = res.apply(wrsm_rec)
    for key in ("obs_omega_O", "obs_omega_minus_omega_O", "obs_psi_Od", "obs_delta", "obs_indicator", "obs_flag"):
        assert key in out
    assert out.unit("obs_omega_O") == "rad/s" and out.unit("obs_psi_Od") == "Wb"
    summary = out.metadata["observability_flag"]
    text = json.dumps(summary)
    assert json.loads(text)["spans"] == [[a, b] for a, b in res.spans]
    assert summary["threshold"] == 2 * math.pi and summary["release"] == pytest.approx(1.5 * 2 * math.pi)
    assert summary["filter"]["delay"] == pytest.approx(math.sqrt(2) / (2 * math.pi / (5 * TS_SM)))
    assert 0 < summary["raised_fraction"] < 1
    path = out.save_parquet(tmp_path / "monitored.parquet")
    back = Recording.load_parquet(path)
    assert np.array_equal(back["obs_flag"], out["obs_flag"])


def test_monitor_input_errors(wrsm_rec: Recording) -> None:
    model = get_machine("wrsm")
    mon = ObservabilityMonitor(model, MonitorConfig(Ts=TS_SM))
    with pytest.raises(MonitorError, match="theta"):
        mon.update(0.0, {"i_sa": 1.0, "i_sb": 0.0, "i_f": 4.0, "omega": 0.0}, {"v_sa": 0, "v_sb": 0, "v_f": 0})
    with pytest.raises(MonitorError, match="sampled every"):
        monitor_recording(wrsm_rec, model, MonitorConfig(Ts=2e-4))
    with pytest.raises(MonitorError, match="neither a synchronous"):
        ObservabilityMonitor(get_machine("series_dc"), MonitorConfig(Ts=1e-4))


@pytest.mark.parametrize("name", ["ipmsm", "spmsm", "syrm", "hesm"])
def test_determinant_is_the_observability_vector_condition(name: str) -> None:
    """For the brushless machines Delta = |Psi_O|^2 / (L_d L_q) (omega - omega_O) exactly (eqs. delta_ipmsm,
    delta_spmsm, delta_syrm); for the HESM Delta vanishes with omega - omega_O up to the factor of
    eq. approx_wrsm. Checked at random states and voltages, with the model's own derivatives."""
    model = get_machine(name)
    rng = np.random.default_rng(4)
    N = 400
    nominal = {v.name: v.nominal for v in (*model.states, *model.inputs)}
    ch = {s: rng.uniform(-3, 3, N) * nominal[s] for s in (*model.state_names, *model.input_names)}
    rec = Recording(np.linspace(0.0, (N - 1) * 1e-4, N), ch)
    res = monitor_recording(rec, model, MonitorConfig(Ts=1e-4, derivatives="model"))
    ind = res.indicators
    q = ind["omega_minus_omega_O"]
    if name == "hesm":
        assert np.all(np.sign(ind["delta"]) == np.sign(q))
        return
    p = model.parameter_values
    L_d, L_q = (p["L_d"], p["L_q"]) if "L_d" in p else (p["L_0"], p["L_0"])
    expected = (ind["psi_Od"] ** 2 + ind["psi_Oq"] ** 2) / (L_d * L_q) * q
    np.testing.assert_allclose(ind["delta"], expected, rtol=1e-8, atol=1e-10 * np.max(np.abs(expected)))
    online, _ = _online(name, rec, MonitorConfig(Ts=1e-4, derivatives="model"))
    np.testing.assert_allclose(online["delta"], ind["delta"], rtol=1e-10, atol=1e-12 * np.max(np.abs(expected)))


def test_monitor_from_the_ekf_estimate(wrsm_rec: Recording) -> None:
    """The indicators from the EKF's estimates (position estimated from 1 rad off, paper's tuning of section
    5.1): standstill without injection flagged, the injection not; the estimate's flag agrees with the
    true one once the filter has converged."""
    from driveobs.estimation import EKFConfig, run_ekf

    model = get_machine("wrsm")
    x0 = np.array([wrsm_rec["i_sa"][0], wrsm_rec["i_sb"][0], wrsm_rec["i_f"][0], 0.0, 1.0])
    cfg = EKFConfig(Q=[1, 1, 1, 200, 5], R=[1, 1, 1], P0=np.eye(5), x0=x0, Ts=TS_SM, method="rk4")
    u = np.stack([wrsm_rec[s] for s in model.input_names], axis=1)
    y = np.stack([wrsm_rec[s] for s in model.output_names], axis=1)
    est = run_ekf(model, wrsm_rec.t, u, y, cfg)
    res = monitor_recording(wrsm_rec, model, estimate=est)
    assert res.summary["source"] == "estimate"
    t, flag = wrsm_rec.t, res.indicators["flag"]
    assert flag[(t > 0.02) & (t < 0.1)].all()
    assert not flag[(t > 0.13) & (t < 0.2)].any()
    true = monitor_recording(wrsm_rec, model).indicators["flag"]
    assert np.mean(flag[t > 0.12] == true[t > 0.12]) > 0.97


# ---------------------------------------------------------------------------------------------- injection (section 5)
TS_INJ = 250e-6  # 4 kHz: the square wave at half the sample rate is 2 kHz
F_INJ = 0.5 / TS_INJ


def _standstill(name: str, injection: bool, t_end: float = 0.2) -> Recording:
    """A PMSM at standstill (theta = 0.5 rad), 0.1 V on the beta axis; with ``injection`` a +-1 V square wave
    at half the sample rate on the alpha axis (a sine at f_s/2 sampled at its peaks: +1, -1, ... held over each
    sample)."""
    v_a = Sinusoid(1.0, F_INJ, math.pi / 2) if injection else 0.0
    return simulate(
        get_machine(name),
        t_end=t_end,
        Ts=TS_INJ,
        x0={"theta": 0.5},
        drivers=[ImposedSpeed(0.0), InputProfile("v_sa", v_a), InputProfile("v_sb", 0.1)],
    )


def _ekf_from_one_radian(name: str, rec: Recording) -> tuple[Any, np.ndarray]:
    from driveobs.estimation import EKFConfig, run_ekf

    model = get_machine(name)
    x0 = np.array([rec["i_sa"][0], rec["i_sb"][0], 0.0, rec["theta"][0] + 1.0])
    cfg = EKFConfig(Q=[1e-2, 1e-2, 1.0, 1e-4], R=[1e-4, 1e-4], P0=[1, 1, 10, 4], x0=x0, Ts=TS_INJ, method="rk4")
    u = np.stack([rec["v_sa"], rec["v_sb"]], axis=1)
    y = np.stack([rec["i_sa"], rec["i_sb"]], axis=1)
    est = run_ekf(model, rec.t, u, y, cfg)
    return est, np.angle(np.exp(1j * (est.state("theta") - rec["theta"])))


def test_the_derivative_bandwidth_follows_the_injection() -> None:
    """Three times the injected frequency when that stays below 0.8 Nyquist; else the default, and the summary
    says that the filter cannot pass the injection."""
    assert MonitorConfig(Ts=1e-4).filter.omega_c == pytest.approx(2 * math.pi / 5e-4)  # a fifth of 10 kHz
    cfg = MonitorConfig(Ts=1e-4, injection_frequency=1000.0)
    assert cfg.filter.omega_c == pytest.approx(2 * math.pi * 3000.0) and "passes" in cfg.bandwidth_choice
    fast = MonitorConfig(Ts=TS_INJ, injection_frequency=F_INJ)
    assert fast.filter.omega_c == pytest.approx(2 * math.pi / (5 * TS_INJ)) and "cannot pass" in fast.bandwidth_choice
    assert fast.window_samples >= round(4 / F_INJ / TS_INJ)
    with pytest.raises(MonitorError, match="Nyquist"):
        MonitorConfig(Ts=TS_INJ, injection_frequency=3000.0)


def test_injection_at_standstill_is_seen_and_constant_current_stays_flagged() -> None:
    """IPMSM at standstill: with the 2 kHz square wave the EKF converges from 1 rad within 5 ms and the monitor,
    from the EKF's estimates, does not flag (the windowed measure sees the injection) whereas omega - omega_O
    alone, filtered, would cry wolf; without injection (constant current once settled) the flag stays."""
    model = get_machine("ipmsm")
    cfg = MonitorConfig(Ts=TS_INJ, injection_frequency=F_INJ)
    rec = _standstill("ipmsm", injection=True)
    est, err = _ekf_from_one_radian("ipmsm", rec)
    t = rec.t
    assert abs(err[0]) == pytest.approx(1.0) and abs(err[round(5e-3 / TS_INJ)]) < 0.1
    assert np.max(np.abs(err[t > 0.02])) < 1e-3
    res = monitor_recording(rec, model, cfg, estimate=est)
    ind = res.indicators
    settled = t > cfg.window_samples * TS_INJ + 0.01
    assert not np.any(ind["flag"][settled] == 1.0)
    assert np.min(ind["sigma_window"][settled]) > 10 * cfg.window_threshold
    # the instantaneous condition is only sufficient: it does not see the injection (its RMS stays low)
    assert np.max(ind["indicator"][settled]) < cfg.threshold
    alone = monitor_recording(rec, model, dataclasses.replace(cfg, windowed=False), estimate=est)
    assert np.all(alone.indicators["flag"][settled] == 1.0)
    assert res.summary["necessary_sufficient"]["sigma_window"].startswith("necessary")
    assert "cannot pass" in res.summary["filter_bandwidth_choice"]
    # no injection: once the current has settled (L/R = 25 ms) nothing sees the position: flagged
    still = _standstill("ipmsm", injection=False, t_end=0.3)
    r2 = monitor_recording(still, model, MonitorConfig(Ts=TS_INJ))
    late = still.t > 0.15
    assert np.all(r2.indicators["flag"][late] == 1.0)
    assert np.max(r2.indicators["sigma_window"][late]) < MonitorConfig(Ts=TS_INJ).window_threshold


def test_spmsm_at_standstill_stays_flagged_whatever_the_injection() -> None:
    """The SPMSM is unobservable at standstill (section 3.4): the windowed measure is zero under injection too,
    and the EKF indeed does not correct its 1 rad error."""
    rec = _standstill("spmsm", injection=True, t_end=0.1)
    _, err = _ekf_from_one_radian("spmsm", rec)
    assert np.min(np.abs(err)) > 0.9
    res = monitor_recording(rec, get_machine("spmsm"), MonitorConfig(Ts=TS_INJ, injection_frequency=F_INJ))
    assert np.all(res.indicators["flag"][rec.t > 0.02] == 1.0)
    assert np.max(res.indicators["sigma_window"]) < 1e-9


def test_a_model_without_flux_linkages_uses_the_windowed_measure_and_says_why() -> None:
    model = dataclasses.replace(get_machine("ipmsm"), flux=None, name="ipmsm_without_flux")
    rec = _standstill("ipmsm", injection=True, t_end=0.1)
    res = monitor_recording(rec, model, MonitorConfig(Ts=TS_INJ, injection_frequency=F_INJ))
    assert "omega_O" not in res.indicators and "delta" not in res.indicators
    assert res.summary["indicator"] == "sigma_window"
    reason = res.summary["skipped"]["psi_O, theta_O, omega_O, omega_minus_omega_O"]
    assert "flux linkages" in reason
    assert not np.any(res.indicators["flag"][rec.t > 0.03] == 1.0)
    still = _standstill("ipmsm", injection=False, t_end=0.3)
    r2 = monitor_recording(still, model, MonitorConfig(Ts=TS_INJ))
    assert np.all(r2.indicators["flag"][still.t > 0.15] == 1.0)
    # sample by sample: the same numbers
    mon = ObservabilityMonitor(model, MonitorConfig(Ts=TS_INJ, injection_frequency=F_INJ))
    rows = [
        mon.update(
            float(rec.t[k]),
            {s: float(rec[s][k]) for s in model.state_names},
            {s: float(rec[s][k]) for s in model.input_names},
        )
        for k in range(len(rec))
    ]
    np.testing.assert_allclose([r["sigma_window"] for r in rows], res.indicators["sigma_window"], rtol=1e-7, atol=1e-10)
    np.testing.assert_array_equal([r["flag"] for r in rows], res.indicators["flag"])
    assert mon.spans == res.spans


def test_undefined_indicators_are_nan_and_the_flag_undefined_not_zero() -> None:
    """A synchronous reluctance machine at zero current: Psi_O = 0, omega_O undefined. The indicator is NaN, never 0;
    with the windowed measure off the flag is undefined there (a third state, counted with its span), and
    the recording channel says -1 and leaves the undefined indicator out."""
    N = 400
    t = np.arange(N) * 1e-4
    zero = t < 0.02  # zero current, then 5 A on q (Psi_O = psi_r then: defined)
    ia = np.where(zero, 0.0, -5.0 * np.sin(0.3))
    ib = np.where(zero, 0.0, 5.0 * np.cos(0.3))
    ch = {
        "i_sa": ia,
        "i_sb": ib,
        "omega": np.zeros(N),
        "theta": np.full(N, 0.3),
        "v_sa": np.zeros(N),
        "v_sb": np.zeros(N),
    }
    # a machine without magnets (psi_r = 0): Psi_O = L_Delta i_sd + j L_Delta i_sq vanishes at zero current
    syrm = get_machine("syrm")
    rec = Recording(t, {k: v for k, v in ch.items() if k in (*syrm.state_names, *syrm.input_names)})
    cfg = MonitorConfig(Ts=1e-4, derivatives="model", windowed=False)
    res = monitor_recording(rec, syrm, cfg)
    w = res.indicators["omega_O"]
    assert np.all(np.isnan(w[zero])) and np.all(np.isfinite(w[~zero]))
    f = res.indicators["flag"]
    assert np.all(np.isnan(f[zero])) and np.all(np.isin(f[~zero], (0.0, 1.0)))
    und = res.summary["undefined"]
    assert und["samples"] == int(zero.sum()) and und["spans"] == [[0.0, pytest.approx(0.02)]]
    out = res.apply(rec)
    assert "obs_omega_O" not in out and set(np.unique(out["obs_flag"])) <= {-1.0, 0.0, 1.0}
    assert np.all(out["obs_flag"][zero] == -1.0)
    assert out.metadata["observability_flag"]["not_written"]["omega_O"]["undefined_samples"] == int(zero.sum())
    # sample by sample: NaN too, the same flag
    mon = ObservabilityMonitor(syrm, cfg)
    rows = [
        mon.update(
            float(t[k]),
            {s: float(rec[s][k]) for s in syrm.state_names},
            {s: float(rec[s][k]) for s in syrm.input_names},
        )
        for k in range(N)
    ]
    assert all(math.isnan(r["omega_O"]) for r, z in zip(rows, zero) if z)
    np.testing.assert_array_equal([r["flag"] for r in rows], f)
    assert mon.undefined_spans == [(0.0, pytest.approx(0.02))]


def test_windowed_measure_in_blocks_is_the_same() -> None:
    """The batch evaluates the windowed measure in blocks of bounded memory: the same windows as one block."""
    from driveobs.monitor import _windowed, _windowed_batch

    model = get_machine("ipmsm")
    rec = _standstill("ipmsm", injection=True, t_end=0.1)
    w = _windowed(model)
    assert not isinstance(w, str)
    X = np.stack([rec[s] for s in model.state_names], axis=1)
    U = np.stack([rec[s] for s in model.input_names], axis=1)
    small = _windowed_batch(w, model, X, U, None, 37, chunk=50)
    whole = _windowed_batch(w, model, X, U, None, 37, chunk=1 << 20)
    np.testing.assert_allclose(small[0], whole[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(small[1], whole[1], rtol=0, atol=1e-12)
    assert np.max(whole[1]) > 0.1  # the injection is seen
