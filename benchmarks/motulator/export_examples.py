"""Run motulator's sensorless 2.2-kW examples headless and export reference trajectories for driveobs' tests.

Runs in its own virtual environment (never in driveobs' one; motulator is not a dependency of driveobs)::

    python3 -m venv /work/venvs/motulator
    /work/venvs/motulator/bin/pip install motulator          # 0.5.0 was the version that installed
    MPLBACKEND=Agg /work/venvs/motulator/bin/python benchmarks/motulator/export_examples.py

Writes, into ``tests/data/motulator/`` (see ``benchmarks/motulator/README.md``):

- ``<example>.csv``: the closed-loop trajectory decimated to every ``DECIMATE``-th control sample;
- ``<example>_voltage.csv``: the stator voltage that motulator's converter applied in each control period
  (zero-order hold, stationary frame), at full rate over ``[0, VOLTAGE_WINDOW)``, for the open-loop check
  of the machine models.

The examples are those of motulator 0.5.0's documentation ("2.2-kW induction motor" with sensorless
current-vector control, "2.2-kW PMSM" with sensorless current-vector control, and "2.2-kW PMSM" with
square-wave signal injection, ``examples/drive/signal_inj/``), with their machine data, tuning, speed reference
and load torque. The signal-injection run is exported every 20th sample (5 ms) with the fundamental current
(the mean of two consecutive samples) and motulator's current reference, and without a voltage file.
``export_examples.py NAME ...`` exports only the named examples (default: all). The IM example's system model
is run with the example's own unsaturated inverse-Gamma alternative (the commented "uncomment to try" lines of
the example), because driveobs' induction machine is magnetically linear; the controller is the example's,
unchanged.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import motulator.drive.control.im as im_control
import motulator.drive.control.sm as sm_control
import numpy as np
from motulator.drive import model
from motulator.drive.utils import (
    BaseValues,
    InductionMachineInvGammaPars,
    InductionMachinePars,
    NominalValues,
    Sequence,
    SynchronousMachinePars,
)

import motulator

OUT = Path(__file__).resolve().parents[2] / "tests" / "data" / "motulator"
DECIMATE = 8  # 8 x 250 us = 2 ms between exported rows
VOLTAGE_WINDOW = 1.0  # s of full-rate voltages exported


class SampleLog:
    """Wraps the model's zero-order hold of the duty ratios to log, at every control sample, the sample time
    and the converter voltage applied over the coming period (after motulator's computational delay)."""

    def __init__(self, mdl: Any) -> None:
        self.mdl = mdl
        self.hold = mdl.pwm
        self.t: list[float] = []
        self.u: list[complex] = []
        mdl.pwm = self

    def __call__(self, T_s: float, d_c_abc: Any) -> tuple[Any, Any]:
        t_steps, q_cs = self.hold(T_s, d_c_abc)
        self.t.append(float(self.mdl.t0))
        self.u.append(complex(q_cs[0]) * self.mdl.converter.u_dc)
        return t_steps, q_cs


def at_samples(t_solver: np.ndarray, t_samples: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The solver output at the control sample instants (each sample instant is a solver point)."""
    j = np.searchsorted(t_solver, t_samples, side="left")
    j = np.minimum(j, t_solver.size - 1)
    gap = np.abs(t_solver[j] - t_samples)
    if gap.max() > 1e-12:
        raise RuntimeError(f"a sample instant is not a solver point (gap {gap.max():.3g} s)")
    return values[j]


def run(sim: Any, t_stop: float) -> tuple[SampleLog, float]:
    log = SampleLog(sim.mdl)
    t0 = time.perf_counter()
    sim.simulate(t_stop=t_stop)
    return log, time.perf_counter() - t0


def im_example() -> dict[str, Any]:
    """motulator 0.5.0 example "2.2-kW induction motor" (examples/drive/vector/plot_vector_ctrl_im_2kw.py),
    sensorless current-vector control, unsaturated inverse-Gamma system model."""
    nom = NominalValues(U=400, I=5, f=50, P=2.2e3, tau=14.6)
    base = BaseValues.from_nominal(nom, n_p=2)
    par = InductionMachineInvGammaPars(n_p=2, R_s=3.7, R_R=2.1, L_sgm=0.021, L_M=0.224)
    mdl_par = InductionMachinePars.from_inv_gamma_model_pars(par)
    machine = model.InductionMachine(mdl_par)
    mechanics = model.StiffMechanicalSystem(J=0.015)
    converter = model.VoltageSourceConverter(u_dc=540)
    mdl = model.Drive(converter, machine, mechanics)
    est = InductionMachineInvGammaPars(n_p=2, R_s=3.7, R_R=2.1, L_sgm=0.021, L_M=0.224)
    cfg = im_control.CurrentReferenceCfg(est, max_i_s=1.5 * base.i, nom_u_s=base.u, nom_w_s=base.w)
    ctrl = im_control.CurrentVectorControl(est, cfg, J=0.015, T_s=250e-6, sensorless=True)
    w_ref = 0.5 * base.w
    ctrl.ref.w_m = lambda t: (t > 0.2) * w_ref
    mdl.mechanics.tau_L = lambda t: (t > 0.75) * nom.tau
    sim = model.Simulation(mdl, ctrl)
    t_stop = 1.5
    log, wall = run(sim, t_stop)

    md, cd = sim.mdl.machine.data, sim.ctrl.data
    ts = np.asarray(log.t)
    i_ss = at_samples(md.t, ts, md.i_ss)
    psi_R = at_samples(md.t, ts, md.psi_Rs)
    w_m = par.n_p * at_samples(md.t, ts, sim.mdl.mechanics.data.w_M)
    g = mdl_par.L_s / (mdl_par.L_s + mdl_par.L_ell)
    columns = {
        "t": ts,
        "omega_e": w_m,
        "omega_e_ref": np.asarray(cd.ref.w_m, dtype=float),
        "omega_e_hat": np.asarray(cd.fbk.w_m, dtype=float),
        "T_l": np.asarray(mdl.mechanics.tau_L(ts), dtype=float),
        "i_sa": i_ss.real,
        "i_sb": i_ss.imag,
        "psi_Ra": psi_R.real,
        "psi_Rb": psi_R.imag,
        "theta_psi_hat": np.asarray(cd.fbk.theta_s, dtype=float),
    }
    info = {
        "example": "2.2-kW induction motor, sensorless current-vector control "
        "(motulator 0.5.0 examples/drive/vector/plot_vector_ctrl_im_2kw.py; system model: the example's unsaturated "
        "inverse-Gamma alternative)",
        "machine_inverse_gamma": {"n_p": 2, "R_s": 3.7, "R_R": 2.1, "L_sgm": 0.021, "L_M": 0.224, "J": 0.015},
        "machine_gamma": {"R_s": 3.7, "R_r": mdl_par.R_r, "L_ell": mdl_par.L_ell, "L_s": mdl_par.L_s, "gamma": g},
        "converter": {"u_dc": 540, "pwm": "zero-order hold of duty ratios", "delay_samples": 1},
        "control": {
            "T_s": 250e-6,
            "sensorless": True,
            "current_ctrl_alpha_c": 2 * np.pi * 200,
            "speed_ctrl_alpha_s": 2 * np.pi * 4,
            "observer": "reduced-order flux observer, alpha_o = 2 pi 40, k_o = (0.5 alpha + 0.2 |w_m|)/(alpha - j w_m)",
            "max_i_s": 1.5 * base.i,
            "nom_psi_R": cfg.nom_psi_R,
            "k_fw": cfg.k_fw,
            "k_u": cfg.k_u,
        },
        "speed_ref": f"(t > 0.2) * {w_ref!r} electrical rad/s (0.5 base.w)",
        "load_torque": f"(t > 0.75) * {nom.tau!r} N m",
        "t_stop": t_stop,
    }
    return {"name": "im_2kw_sensorless_cvc", "columns": columns, "log": log, "wall": wall, "info": info}


def pmsm_example() -> dict[str, Any]:
    """motulator 0.5.0 example "2.2-kW PMSM" (examples/drive/vector/plot_vector_ctrl_pmsm_2kw.py), sensorless
    current-vector control."""
    nom = NominalValues(U=370, I=4.3, f=75, P=2.2e3, tau=14)
    base = BaseValues.from_nominal(nom, n_p=3)
    mdl_par = SynchronousMachinePars(n_p=3, R_s=3.6, L_d=0.036, L_q=0.051, psi_f=0.545)
    machine = model.SynchronousMachine(mdl_par)
    mechanics = model.StiffMechanicalSystem(J=0.015)
    converter = model.VoltageSourceConverter(u_dc=540)
    mdl = model.Drive(converter, machine, mechanics)
    par = mdl_par
    cfg = sm_control.CurrentReferenceCfg(par, nom_w_m=base.w, max_i_s=1.5 * base.i)
    ctrl = sm_control.CurrentVectorControl(par, cfg, J=0.015, T_s=250e-6, sensorless=True)
    w_ref = 2 * base.w
    ctrl.ref.w_m = lambda t: (t > 0.2) * w_ref
    tau_l = 0.7 * nom.tau
    mdl.mechanics.tau_L = lambda t: (t > 0.8) * tau_l
    sim = model.Simulation(mdl, ctrl)
    t_stop = 1.4
    log, wall = run(sim, t_stop)

    md, cd = sim.mdl.machine.data, sim.ctrl.data
    ts = np.asarray(log.t)
    i_ss = at_samples(md.t, ts, md.i_ss)
    w_m = mdl_par.n_p * at_samples(md.t, ts, sim.mdl.mechanics.data.w_M)
    theta = np.angle(at_samples(md.t, ts, md.exp_j_theta_m))
    columns = {
        "t": ts,
        "omega_e": w_m,
        "omega_e_ref": np.asarray(cd.ref.w_m, dtype=float),
        "omega_e_hat": np.asarray(cd.fbk.w_m, dtype=float),
        "T_l": np.asarray(mdl.mechanics.tau_L(ts), dtype=float),
        "i_sa": i_ss.real,
        "i_sb": i_ss.imag,
        "theta_e": theta,
        "theta_e_hat": np.asarray(cd.fbk.theta_m, dtype=float),
    }
    info = {
        "example": "2.2-kW PMSM, sensorless current-vector control "
        "(motulator 0.5.0 examples/drive/vector/plot_vector_ctrl_pmsm_2kw.py)",
        "machine": {"n_p": 3, "R_s": 3.6, "L_d": 0.036, "L_q": 0.051, "psi_f": 0.545, "J": 0.015},
        "converter": {"u_dc": 540, "pwm": "zero-order hold of duty ratios", "delay_samples": 1},
        "control": {
            "T_s": 250e-6,
            "sensorless": True,
            "current_ctrl": "2DOF PI, alpha_c = 2 pi 200 (motulator default)",
            "speed_ctrl_alpha_s": 2 * np.pi * 4,
            "observer": "sm.Observer (Hinkkanen et al. 2018) defaults: alpha_o = 2 pi 40, "
            "k_o = 0.25 R_s (L_d + L_q)/(L_d L_q) + 0.2 |w_m|, k_f = 0",
            "max_i_s": 1.5 * base.i,
            "nom_w_m": base.w,
        },
        "speed_ref": f"(t > 0.2) * {w_ref!r} electrical rad/s (2 base.w, field weakening)",
        "load_torque": f"(t > 0.8) * {tau_l!r} N m",
        "t_stop": t_stop,
    }
    return {"name": "pmsm_2kw_sensorless_cvc", "columns": columns, "log": log, "wall": wall, "info": info}


def pmsm_injection_example() -> dict[str, Any]:
    """motulator 0.5.0 example "2.2-kW PMSM" with square-wave signal injection
    (examples/drive/signal_inj/plot_signal_inj_pmsm_2kw.py): sensorless current-vector control whose rotor angle
    comes from a PLL on the injected ``+-250 V`` d-axis square wave (``SignalInjectionControl``), low speed
    (``+-0.1 base.w``) with the rated load; no field weakening. The example unchanged."""
    nom = NominalValues(U=370, I=4.3, f=75, P=2.2e3, tau=14)
    base = BaseValues.from_nominal(nom, n_p=3)
    mdl_par = SynchronousMachinePars(n_p=3, R_s=3.6, L_d=0.036, L_q=0.051, psi_f=0.545)
    machine = model.SynchronousMachine(mdl_par)
    mechanics = model.StiffMechanicalSystem(J=0.015)
    converter = model.VoltageSourceConverter(u_dc=540)
    mdl = model.Drive(converter, machine, mechanics)
    par = mdl_par
    cfg = sm_control.CurrentReferenceCfg(par, nom_w_m=base.w, max_i_s=2 * base.i)
    ctrl = sm_control.SignalInjectionControl(par, cfg, J=0.015, T_s=250e-6)
    w_times = np.array([0, 0.25, 0.25, 0.375, 0.5, 0.625, 0.75, 0.75, 1]) * 4
    w_values = np.array([0, 0, 1, 1, 0, -1, -1, 0, 0]) * base.w * 0.1
    ctrl.ref.w_m = Sequence(w_times, w_values)
    l_times = np.array([0, 0.125, 0.125, 0.875, 0.875, 1]) * 4
    l_values = np.array([0, 0, 1, 1, 0, 0]) * nom.tau
    mdl.mechanics.tau_L = Sequence(l_times, l_values)
    sim = model.Simulation(mdl, ctrl)
    t_stop = 4.0
    log, wall = run(sim, t_stop)

    md, cd = sim.mdl.machine.data, sim.ctrl.data
    ts = np.asarray(log.t)
    i_ss = at_samples(md.t, ts, md.i_ss)
    # the fundamental current: the mean of two consecutive samples cancels the square wave's ripple (the
    # filter of motulator's SignalInjection, applied here in the stationary frame)
    i_fund = 0.5 * (i_ss + np.concatenate([i_ss[:1], i_ss[:-1]]))
    w_m = mdl_par.n_p * at_samples(md.t, ts, sim.mdl.mechanics.data.w_M)
    theta = np.angle(at_samples(md.t, ts, md.exp_j_theta_m))
    i_ref = np.asarray(cd.ref.i_s, dtype=complex)
    columns = {
        "t": ts,
        "omega_e": w_m,
        "omega_e_ref": np.asarray(cd.ref.w_m, dtype=float),
        "omega_e_hat": np.asarray(cd.fbk.w_m, dtype=float),
        "T_l": np.asarray([mdl.mechanics.tau_L(t) for t in ts], dtype=float),
        "i_sa": i_fund.real,
        "i_sb": i_fund.imag,
        "theta_e": theta,
        "theta_e_hat": np.asarray(cd.fbk.theta_m, dtype=float),
        "i_sd_ref": i_ref.real,
        "i_sq_ref": i_ref.imag,
    }
    info = {
        "example": "2.2-kW PMSM, sensorless current-vector control with square-wave signal injection "
        "(motulator 0.5.0 examples/drive/signal_inj/plot_signal_inj_pmsm_2kw.py)",
        "machine": {"n_p": 3, "R_s": 3.6, "L_d": 0.036, "L_q": 0.051, "psi_f": 0.545, "J": 0.015},
        "converter": {"u_dc": 540, "pwm": "zero-order hold of duty ratios", "delay_samples": 1},
        "control": {
            "T_s": 250e-6,
            "sensorless": True,
            "current_ctrl": "2DOF PI, alpha_c = 2 pi 200, fed the mean of two consecutive current samples",
            "current_ctrl_alpha_c": 2 * np.pi * 200,
            "speed_ctrl_alpha_s": 2 * np.pi * 4,
            "observer": "square-wave injection (Kim, Ha, Sul 2012), U_inj = 250 V on the estimated d axis, "
            "alternating every sample; PLL w_m = w_o err + int(w_o^2 err), w_o = 2 pi 40",
            "injection_amplitude": 250.0,
            "pll_w_o": 2 * np.pi * 40,
            "max_i_s": 2 * base.i,
            "nom_w_m": base.w,
            "current_reference": "MTPA (i_sd_ref, i_sq_ref columns: motulator's, estimated rotor frame)",
        },
        "speed_ref": {"times": w_times.tolist(), "values": w_values.tolist(), "interpolation": "linear"},
        "load_torque": {"times": l_times.tolist(), "values": l_values.tolist(), "interpolation": "linear"},
        "t_stop": t_stop,
        "columns_note": "i_sa, i_sb: the mean of the current samples k-1 and k (the injection's ripple removed)",
    }
    return {
        "name": "pmsm_2kw_signal_injection",
        "columns": columns,
        "log": log,
        "wall": wall,
        "info": info,
        "decimate": 20,  # 5 ms: 800 rows (the folder stays below 400 kB)
        "voltage_window": None,  # no open-loop voltage file (the PMSM's open loop is checked on the vector run)
        "fmt": "%.6g",
    }


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, SimpleNamespace):
        return _jsonable(vars(obj))
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if callable(obj):
        return "callable"
    return obj


def write(result: dict[str, Any]) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    cols = result["columns"]
    n = cols["t"].size
    decimate = int(result.get("decimate", DECIMATE))
    voltage_window = result.get("voltage_window", VOLTAGE_WINDOW)
    Ts = float(result["info"]["control"]["T_s"])
    t_stop = result["info"]["t_stop"]
    head = dict(result["info"])
    head.update(
        motulator_version=motulator.__version__ if hasattr(motulator, "__version__") else "0.5.0",
        python=sys.version.split()[0],
        numpy=np.__version__,
        samples=n,
        decimate=decimate,
        wall_time_s=round(result["wall"], 3),
        simulated_s_per_wall_s=round(t_stop / result["wall"], 4),
        units="SI; speeds and angles electrical (rad/s, rad); currents peak-valued space vectors in the "
        "stationary frame (amplitude-invariant), t = control sample instant (values at the sample)",
    )
    comment = "\n".join(
        [
            "motulator reference trajectory (exported by benchmarks/motulator/export_examples.py)",
            *json.dumps(_jsonable(head), indent=1).splitlines(),
        ]
    )
    rows = np.column_stack([np.asarray(v, dtype=float)[::decimate] for v in cols.values()])
    _savetxt(OUT / f"{result['name']}.csv", rows, list(cols), comment, str(result.get("fmt", "%.7g")))
    print(f"{result['name']}: {n} samples, wall {result['wall']:.2f} s, {t_stop / result['wall']:.3f} sim s/wall s")
    if voltage_window is None:
        return

    u = np.asarray(result["log"].u)
    k_end = round(voltage_window / Ts)
    volt_comment = "\n".join(
        [
            "motulator applied stator voltage, stationary frame, one row per control period k: the value held "
            f"on [k Ts, (k+1) Ts), Ts = {Ts!r} s, k = 0..{k_end - 1}",
            f"same run as {result['name']}.csv (motulator {head['motulator_version']})",
        ]
    )
    _savetxt(
        OUT / f"{result['name']}_voltage.csv",
        np.column_stack([u.real[:k_end], u.imag[:k_end]]),
        ["v_sa", "v_sb"],
        volt_comment,
        "%.7g",
    )


def _savetxt(path: Path, rows: np.ndarray, names: list[str], comment: str, fmt: str) -> None:
    with path.open("w") as fh:
        for line in comment.splitlines():
            fh.write(f"# {line}\n")
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, rows, delimiter=",", fmt=fmt)


EXAMPLES = {
    "im_2kw_sensorless_cvc": im_example,
    "pmsm_2kw_sensorless_cvc": pmsm_example,
    "pmsm_2kw_signal_injection": pmsm_injection_example,
}

if __name__ == "__main__":
    # the example names to export (default: all), e.g. ``export_examples.py pmsm_2kw_signal_injection``
    for name in sys.argv[1:] or list(EXAMPLES):
        if name not in EXAMPLES:
            raise SystemExit(f"unknown example {name!r}; known: {', '.join(EXAMPLES)}")
        write(EXAMPLES[name]())
