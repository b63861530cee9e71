"""Bench-like recordings: a simulated scenario turned into what a test bench would log (paper, section 6).

The paper's experiments (section 6) run the EKF offline on bench logs of a WRSM and an IM whose
parameters are "the same as those used in simulation with some uncertainty". This module makes such logs
from a simulation, with the imperfections a bench has, all seeded:

- **parameter mismatch**: the simulated "machine" has the appendix parameters times ``1 + e`` (the
  relative errors :attr:`BenchSpec.mismatch`), while the EKF's model keeps the appendix values;
- **inverter voltage error (dead time)**: the machine receives the commanded voltages plus, on each phase,
  ``-V_dt tanh(i_k / i_dt)`` (a smooth sign of the phase current: the residual dead-time error after
  compensation), while the log holds the commanded voltages (:func:`with_dead_time`);
- **sample jitter**: each sample is taken at ``t_k + delta_k`` (``delta_k`` normal, clipped at 4 standard
  deviations) instead of ``t_k``, and a logged time stamp, if any, shows it;
- **sensors** (:class:`Sensor`): gain error, offset, white noise, ADC quantisation and range for the
  currents; the measured position by an incremental encoder (counts of a mechanical revolution), the
  measured speed by a tachometer in rpm.

:func:`wrsm_bench` follows section 6.1 (the shaft driven by an external machine through standstill; around
t = 6 s the observability vector stops turning relative to the rotor, omega = omega_O = 0) and
:func:`im_bench` section 6.2 (V/f supply, a window with zero speed and zero stator frequency). Each returns
a :class:`BenchRecording`: the raw table a logger writes (integer ADC counts, mA, encoder counts, rpm...),
its mapping file (:mod:`driveobs.io.mapping`) and the true signals of the simulation. :func:`write_examples`
writes the shipped examples of ``examples/recordings`` (``python -m driveobs.studies.benchlike --out DIR``).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import NDArray

from ..errors import BenchError
from ..frames import inverse_clarke, inverse_park
from ..machines import get_machine
from ..machines.synchronous import WRSM_APPENDIX
from ..model import Model, Parameter, make_symbol
from ..recording import Recording
from ..simulation import (
    CurrentPI,
    FieldPI,
    ImposedSpeed,
    InputProfile,
    PiecewiseLinear,
    VoltageSource,
    simulate,
)
from ..simulation.control import VfAmplitude

__all__ = [
    "BenchError",
    "BenchRecording",
    "BenchSpec",
    "Sensor",
    "im_bench",
    "jittered",
    "with_dead_time",
    "write_examples",
    "wrsm_bench",
]

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------- sensors
@dataclass(frozen=True)
class Sensor:
    """A measurement chain: ``y = quantise(clip((1 + gain_error) x + offset + noise n))``, ``n ~ N(0, 1)``.

    Attributes
    ----------
    noise
        Standard deviation of the white noise, in the quantity's SI unit.
    offset
        Offset, SI unit.
    gain_error
        Relative gain error.
    lsb
        Quantisation step (one count of the ADC), SI unit; 0 for none.
    full_scale
        The reading saturates at ``+-full_scale`` (SI unit).
    """

    noise: float = 0.0
    offset: float = 0.0
    gain_error: float = 0.0
    lsb: float = 0.0
    full_scale: float = math.inf

    def read(self, x: FloatArray, rng: np.random.Generator) -> FloatArray:
        """The measured values (SI), quantised to multiples of ``lsb``."""
        y = (1.0 + self.gain_error) * np.asarray(x, dtype=float) + self.offset
        y = y + self.noise * rng.standard_normal(y.shape)
        y = np.clip(y, -self.full_scale, self.full_scale)
        if self.lsb > 0:
            y = np.rint(y / self.lsb) * self.lsb
        return np.asarray(y, dtype=np.float64)

    def counts(self, x: FloatArray, rng: np.random.Generator) -> NDArray[np.int64]:
        """The ADC counts ``round(y / lsb)`` (needs ``lsb > 0``)."""
        if not self.lsb > 0:
            raise BenchError("Sensor.counts needs a quantisation step lsb > 0")
        return np.rint(self.read(x, rng) / self.lsb).astype(np.int64)

    def describe(self) -> dict[str, float | None]:
        return {
            "noise": self.noise,
            "offset": self.offset,
            "gain_error": self.gain_error,
            "lsb": self.lsb,
            "full_scale": self.full_scale if math.isfinite(self.full_scale) else None,
        }


@dataclass(frozen=True)
class BenchSpec:
    """The imperfections of a bench (see the module docstring).

    Attributes
    ----------
    seed
        Seed of the :class:`numpy.random.Generator` for noise and jitter.
    mismatch
        Parameter name -> relative error of the machine with respect to the model (``p_machine =
        p_model (1 + e)``).
    dead_time_voltage
        ``V_dt``, V: amplitude of the voltage error per phase.
    dead_time_current
        ``i_dt``, A: current over which the error changes sign (``tanh(i / i_dt)``).
    jitter
        Standard deviation of the sampling instant, s.
    timestamp_lsb
        Resolution of the logged time stamps, s.
    """

    seed: int
    mismatch: Mapping[str, float] = field(default_factory=dict)
    dead_time_voltage: float = 0.0
    dead_time_current: float = 1.0
    jitter: float = 0.0
    timestamp_lsb: float = 1e-6

    def describe(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "mismatch": dict(self.mismatch),
            "dead_time_voltage": self.dead_time_voltage,
            "dead_time_current": self.dead_time_current,
            "jitter": self.jitter,
            "timestamp_lsb": self.timestamp_lsb,
        }


@dataclass(frozen=True)
class BenchRecording:
    """A bench-like log.

    Attributes
    ----------
    name
        File stem, e.g. ``"wrsm_bench"``.
    columns
        The raw table as the logger writes it (column -> values, integer or float).
    mapping
        The mapping file (TOML text) that turns the table into the model's signals.
    truth
        The simulation of the machine (true states, commanded inputs, set-points), on the nominal grid.
    spec
        The imperfections used.
    description
        What the scenario is.
    """

    name: str
    columns: dict[str, np.ndarray]
    mapping: str
    truth: Recording
    spec: BenchSpec
    description: str

    def write(self, directory: str | Path, formats: Sequence[str] = ("parquet",)) -> list[Path]:
        """Write the table in each format (``csv``, ``csv.gz``, ``parquet``, ``mat``, ``mat73``, ``hdf5``) and
        the mapping ``<name>.toml`` into ``directory``; returns the files."""
        from ..io.csvfile import write_csv
        from ..io.hdf5file import write_hdf5, write_mat73
        from ..io.matfile import write_mat5
        from ..io.parquetfile import write_parquet

        out = Path(directory)
        files: list[Path] = []
        comments = [
            f"{self.name}: bench-like recording made by driveobs.studies.benchlike (seed {self.spec.seed})",
            "see " + f"{self.name}.toml for the columns, units and scales",
        ]
        for fmt in formats:
            if fmt in ("csv", "csv.gz"):
                files.append(write_csv(self.columns, out / f"{self.name}.{fmt}", comments=comments))
            elif fmt == "parquet":
                files.append(write_parquet(self.columns, out / f"{self.name}.parquet"))
            elif fmt == "mat":
                files.append(write_mat5(self.columns, out / f"{self.name}.mat"))
            elif fmt == "mat73":
                files.append(write_mat73(self.columns, out / f"{self.name}_v73.mat"))
            elif fmt == "hdf5":
                files.append(write_hdf5(self.columns, out / f"{self.name}.h5", attrs={"comment": comments[0]}))
            else:
                raise BenchError(f"unknown format {fmt!r} (csv, csv.gz, parquet, mat, mat73, hdf5)")
        mapping = out / f"{self.name}.toml"
        mapping.write_text(self.mapping, encoding="utf-8")
        files.append(mapping)
        return files


# ---------------------------------------------------------------------------------------------- machine
def with_dead_time(
    model: Model,
    *,
    voltages: tuple[str, str] = ("v_sa", "v_sb"),
    currents: tuple[str, str] = ("i_sa", "i_sb"),
    V_dt: float = 0.0,
    i_dt: float = 1.0,
) -> Model:
    """``model`` fed by an inverter with a voltage error: the machine receives ``v + dv(i)``.

    On each phase ``k`` the error is ``dv_k = -V_dt tanh(i_k / i_dt)`` with the phase currents of the
    alpha-beta currents (inverse amplitude-invariant Clarke); ``dv_alpha, dv_beta`` is their Clarke
    transform. The new parameters ``V_dt`` (V) and ``i_dt`` (A) hold the values.

    Parameters
    ----------
    model
        A machine in the stationary frame.
    voltages, currents
        Names of the alpha-beta voltage inputs and current states.
    V_dt, i_dt
        Amplitude of the error and current over which it changes sign.
    """
    va, vb = model.sym(voltages[0]), model.sym(voltages[1])
    ia, ib = model.sym(currents[0]), model.sym(currents[1])
    V = make_symbol("V_dt", "nonnegative")
    I0 = make_symbol("i_dt", "positive")
    phases = (ia, -ia / 2 + sp.sqrt(3) / 2 * ib, -ia / 2 - sp.sqrt(3) / 2 * ib)
    d1, d2, d3 = (-V * sp.tanh(i / I0) for i in phases)
    dva = sp.Rational(2, 3) * (d1 - d2 / 2 - d3 / 2)
    dvb = (d2 - d3) / sp.sqrt(3)
    sub = {va: va + dva, vb: vb + dvb}
    params = (
        *model.parameters,
        Parameter("V_dt", V_dt, "V", "inverter voltage error per phase (dead time)", "nonnegative"),
        Parameter("i_dt", i_dt, "A", "current over which the inverter error changes sign"),
    )
    return Model(
        name=f"{model.name}_inverter",
        states=model.states,
        inputs=model.inputs,
        dynamics=tuple(sp.sympify(e).xreplace(sub) for e in model.dynamics),
        outputs=model.outputs,
        parameters=params,
        derived=model.derived,
        description=f"{model.description}, fed by an inverter with dead time",
        reference=model.reference,
    )


def _machine_params(plant: Model, mismatch: Mapping[str, float]) -> FloatArray:
    names = plant.parameter_names
    for k in mismatch:
        if k not in names:
            raise BenchError(f"mismatch: {k!r} is not a parameter of {plant.name!r} ({', '.join(names)})")
    values = plant.parameter_values
    return np.array([values[n] * (1.0 + mismatch.get(n, 0.0)) for n in names])


def jittered(t: FloatArray, x: FloatArray, delta: FloatArray) -> FloatArray:
    """``x`` sampled at ``t + delta`` instead of ``t`` (linear interpolation of the simulated trajectory)."""
    return np.asarray(np.interp(t + delta, t, x), dtype=np.float64)


def _jitter(spec: BenchSpec, n: int, rng: np.random.Generator) -> FloatArray:
    if spec.jitter <= 0:
        return np.zeros(n)
    return np.clip(spec.jitter * rng.standard_normal(n), -4 * spec.jitter, 4 * spec.jitter)


# ---------------------------------------------------------------------------------------------- WRSM
#: electrical speed of the WRSM's shaft (rad/s), driven by the external machine
WRSM_SPEED = ((0.0, 100.0), (3.0, 100.0), (5.5, 0.0), (6.5, 0.0), (7.5, -100.0), (8.0, -100.0))

WRSM_SPEC = BenchSpec(
    seed=61,
    mismatch={"R_s": 0.15, "L_d": -0.03, "L_q": 0.04, "R_f": 0.08, "L_f": -0.05, "M_f": 0.02},
    dead_time_voltage=0.01,
    dead_time_current=0.5,
    jitter=2e-6,
)

#: current sensors of the WRSM log: phases a, b, c and the field
WRSM_SENSORS = {
    "ia": Sensor(noise=0.05, offset=0.03, gain_error=0.004, lsb=1e-3, full_scale=200.0),
    "ib": Sensor(noise=0.05, offset=-0.02, gain_error=-0.003, lsb=1e-3, full_scale=200.0),
    "ic": Sensor(noise=0.05, offset=0.01, gain_error=0.002, lsb=1e-3, full_scale=200.0),
    "if": Sensor(noise=0.005, offset=0.004, gain_error=0.001, lsb=1e-3, full_scale=20.0),
}
WRSM_ENCODER_COUNTS = 4096
WRSM_SPEED_SENSOR = Sensor(noise=0.3, lsb=0.1)  # rpm

_WRSM_MAPPING = """\
# Mapping of {name}.* (bench-like WRSM log, paper section 6.1) onto the WRSM model's signals.
# The logger stamps each sample in microseconds (with the interrupt's jitter), writes the phase currents in
# mA, the commanded phase voltages in counts of 0.1 mV, the encoder's counts of the mechanical angle and the
# speed in counts of 0.1 rpm.

[time]
column = "time_us"
unit = "us"
sample_time = 1e-4      # s: the nominal sample time; a stamp may deviate by the jitter
tolerance = 0.2         # of Ts: two stamps may each be 8 us off

[signals.i_s]           # phase currents -> i_sa, i_sb (amplitude-invariant Clarke)
phases = ["ia_mA", "ib_mA", "ic_mA"]
unit = "mA"

[signals.i_f]
column = "if_mA"
unit = "mA"

[signals.v_s]           # commanded phase voltages (counts of 0.1 mV) -> v_sa, v_sb
phases = ["va_01mV", "vb_01mV", "vc_01mV"]
unit = "mV"
scale = 0.1

[signals.v_f]
column = "vf_mV"
unit = "mV"

[signals.theta]         # measured electrical position (reference, not used by the EKF)
column = "encoder"
unit = "count"
counts_per_revolution = {cpr}
mechanical = true
pole_pairs = {p}

[signals.omega]         # measured electrical speed (reference), in counts of 0.1 rpm
column = "speed_01rpm"
unit = "rpm"
scale = 0.1
mechanical = true
pole_pairs = {p}

[metadata]
machine = "wrsm"
paper = "section 6.1"
"""


def wrsm_bench(
    duration: float = 8.0, *, spec: BenchSpec = WRSM_SPEC, name: str = "wrsm_bench", theta0: float = 1.0
) -> BenchRecording:
    """A bench-like log of the WRSM of section 6.1: shaft driven through standstill, dq current control.

    The external machine imposes the electrical speed :data:`WRSM_SPEED`: 100 rad/s until 3 s, a slow ramp
    down to standstill at 5.5 s, standstill until 6.5 s, then a ramp to -100 rad/s at 7.5 s. At standstill
    with constant currents the observability vector does not turn relative to the rotor (omega_O = 0 =
    omega), so around t = 6 s, as in the paper, the position is not observable. PI current control
    (appendix values, true position, decoupling) holds i_d = 2 A, i_q = 15 A, i_f = 4 A; the run starts in
    that steady state (currents at their set-points, integrators at ``R i``); i_q steps to 10 A at 2.25 s
    (the vector turns a little). Ts = 1e-4 s, the plant integrated with 4 RK4 steps per sample;
    theta(0) = ``theta0``.

    Parameters
    ----------
    duration
        Length, s (at most 8 s: the speed profile's end).
    spec
        Imperfections (default :data:`WRSM_SPEC`).
    name
        File stem.
    theta0
        True initial electrical position, rad.
    """
    if not 0 < duration <= WRSM_SPEED[-1][0]:
        raise BenchError(f"duration must be in (0, {WRSM_SPEED[-1][0]}] s, got {duration!r}")
    Ts = 1e-4
    model = get_machine("wrsm")
    plant = with_dead_time(model, V_dt=spec.dead_time_voltage, i_dt=spec.dead_time_current)
    p = _machine_params(plant, spec.mismatch)
    pv = model.parameter_values
    speed = PiecewiseLinear(tuple(a for a, _ in WRSM_SPEED), tuple(b for _, b in WRSM_SPEED))
    i_q = PiecewiseLinear((0.0, 2.25, 2.25, 8.0), (15.0, 15.0, 10.0, 10.0))
    i_d0, i_q0 = 2.0, 15.0
    cpi = CurrentPI.from_bandwidth(
        2 * math.pi * 200.0,
        R_s=pv["R_s"],
        L_d=pv["L_d"],
        L_q=pv["L_q"],
        i_d_ref=i_d0,
        i_q_ref=i_q,
        decoupling=True,
        M_f=pv["M_f"],
        v_max=40.0,
        v_init=(pv["R_s"] * i_d0, pv["R_s"] * i_q0),
    )
    # start in steady state at standstill: the currents at their set-points, the integrators at R i
    i_a0, i_b0 = inverse_park(i_d0, i_q0, theta0)
    w_f = 2 * math.pi * 20.0
    fpi = FieldPI(4.0, kp=pv["L_f"] * w_f, ki=pv["R_f"] * w_f, v_max=60.0, v_min=-60.0, v_init=pv["R_f"] * 4.0)
    truth = simulate(
        plant,
        t_end=duration,
        Ts=Ts,
        substeps=4,
        x0={"i_sa": float(i_a0), "i_sb": float(i_b0), "i_f": 4.0, "theta": theta0},
        drivers=[ImposedSpeed(speed)],
        controllers=[cpi, fpi],
        params=p,
        metadata={"bench": spec.describe(), "machine_parameters": dict(zip(plant.parameter_names, p.tolist()))},
    )
    rng = np.random.default_rng(spec.seed)
    t = truth.t
    n = t.size
    delta = _jitter(spec, n, rng)
    cols: dict[str, np.ndarray] = {}
    stamps = np.rint((t + delta) / spec.timestamp_lsb) * spec.timestamp_lsb
    cols["time_us"] = np.rint(stamps * 1e6).astype(np.int64)
    i_abc = inverse_clarke(jittered(t, truth["i_sa"], delta), jittered(t, truth["i_sb"], delta))
    for ph, values in zip(("ia", "ib", "ic"), i_abc, strict=True):
        cols[f"{ph}_mA"] = np.rint(WRSM_SENSORS[ph].read(values, rng) * 1e3).astype(np.int32)
    cols["if_mA"] = np.rint(WRSM_SENSORS["if"].read(jittered(t, truth["i_f"], delta), rng) * 1e3).astype(np.int32)
    v_abc = inverse_clarke(truth["v_sa"], truth["v_sb"])
    for ph, values in zip(("va", "vb", "vc"), v_abc, strict=True):  # in counts of 0.1 mV
        cols[f"{ph}_01mV"] = np.rint(values * 1e4).astype(np.int32)
    cols["vf_mV"] = np.rint(truth["v_f"] * 1e3).astype(np.int32)
    pp = int(WRSM_APPENDIX["p"])
    theta_m = jittered(t, truth["theta"], delta) / pp
    cols["encoder"] = (np.floor(theta_m / (2 * math.pi) * WRSM_ENCODER_COUNTS) % WRSM_ENCODER_COUNTS).astype(np.int32)
    rpm = jittered(t, truth["omega"], delta) / pp * 60.0 / (2 * math.pi)
    cols["speed_01rpm"] = np.rint(WRSM_SPEED_SENSOR.read(rpm, rng) * 10).astype(np.int32)
    text = _WRSM_MAPPING.format(name=name, cpr=WRSM_ENCODER_COUNTS, p=pp)
    desc = (
        "WRSM (appendix) with its shaft driven through standstill (section 6.1): speed "
        f"{list(WRSM_SPEED)} rad/s electrical; i_d = 2 A, i_q = 15 A then 10 A from 2.25 s, i_f = 4 A; "
        f"Ts = {Ts} s, {duration} s"
    )
    return BenchRecording(name, cols, text, truth, spec, desc)


# ---------------------------------------------------------------------------------------------- IM
#: the IM's stator frequency (Hz): zero (a DC voltage) on [6.5, 8] s
IM_FREQUENCY = ((0.0, 0.0), (1.0, 8.0), (5.5, 8.0), (6.5, 0.0), (8.0, 0.0), (9.0, 8.0), (12.0, 8.0))
#: load torque (N m): removed before the zero-frequency window, so that the rotor stops
IM_LOAD = ((0.0, 0.0), (4.5, 0.0), (4.5, 4.0), (5.5, 4.0), (5.5, 0.0), (9.5, 0.0), (9.5, 4.0), (12.0, 4.0))
#: the logger runs from this time on (the machine starts at t = 0 from standstill)
IM_LOG_START = 4.0
#: V/f law with boost: V = v_boost + v_per_hz |f| (peak phase voltage, V)
IM_V_PER_HZ = 0.157
IM_V_BOOST = 0.74

IM_SPEC = BenchSpec(
    seed=62,
    mismatch={"R_s": 0.02, "R_r": 0.05, "L_s": -0.01, "L_r": -0.01, "M": -0.015},
    dead_time_voltage=0.01,
    dead_time_current=5.0,
    jitter=1e-6,
)
#: two phase-current sensors (12-bit ADC centred on 2048, 0.4 A per count)
IM_ADC_LSB = 0.4
IM_ADC_ZERO = 2048
IM_SENSORS = {
    "ia": Sensor(noise=0.8, offset=1.2, gain_error=0.005, lsb=IM_ADC_LSB, full_scale=819.0),
    "ib": Sensor(noise=0.8, offset=-0.8, gain_error=-0.003, lsb=IM_ADC_LSB, full_scale=819.0),
}
IM_SPEED_SENSOR = Sensor(noise=0.2, lsb=0.01)  # rpm

_IM_MAPPING = """\
# Mapping of {name}.* (bench-like induction-machine log, paper section 6.2) onto the IM model's signals.
# The logger samples at a fixed rate (no time stamps), writes two phase currents as raw 12-bit ADC counts
# (0.4 A per count, zero at count 2048; the third phase is minus their sum), the commanded alpha-beta
# voltages in mV and the tachometer speed in counts of 0.01 rpm.

[time]
sample_time = 5e-5      # s
start = {start!r}         # s: the logger was started while the machine ran

[signals.i_s]           # two phase currents -> i_sa, i_sb (balanced three-phase machine)
phases = ["ia_adc", "ib_adc"]
balanced = true
unit = "A"
scale = {lsb}           # A per count
offset = {offset}       # A: -2048 counts

[signals.v_sa]
column = "v_alpha_mV"
unit = "mV"

[signals.v_sb]
column = "v_beta_mV"
unit = "mV"

[signals.omega_e]       # measured electrical speed (used by the EKF with speed measurement), 0.01 rpm
column = "speed_001rpm"
unit = "rpm"
scale = 0.01
mechanical = true
pole_pairs = {p}

[metadata]
machine = "im"
paper = "section 6.2"
"""


def _tiled(points: Sequence[tuple[float, float]], start: float, end: float) -> tuple[tuple[float, float], ...]:
    """The profile ``points`` until ``start``, then its part from ``start`` on repeated until ``end``."""
    head = [pt for pt in points if pt[0] < start]
    period = points[-1][0] - start
    at_start = float(np.interp(start, [a for a, _ in points], [b for _, b in points]))
    body = [(start, at_start)] + [pt for pt in points if pt[0] > start]
    out = list(head)
    k = 0
    while start + k * period < end:
        out.extend((a + k * period, b) for a, b in body)
        k += 1
    return tuple(out)


def im_bench(
    duration: float = 8.0,
    *,
    spec: BenchSpec = IM_SPEC,
    name: str = "im_bench",
    log_start: float = IM_LOG_START,
    repeat: bool = False,
) -> BenchRecording:
    """A bench-like log of the induction machine of section 6.2: V/f supply through zero frequency.

    The machine starts from standstill at t = 0; the stator frequency :data:`IM_FREQUENCY` ramps to 8 Hz,
    holds, ramps down to 0 at 6.5 s, stays at 0 (a DC voltage) until 8 s, and ramps back to 8 Hz at 9 s.
    The load :data:`IM_LOAD` is 4 N m on [4.5, 5.5) s and from 9.5 s, and zero before and during the
    zero-frequency window, so that the rotor comes to rest: zero speed and zero stator frequency, as in
    the paper. V/f amplitude with boost ``V = 0.74 V + 0.157 V/Hz |f|`` (rotor flux about 0.02 to
    0.03 Wb). Ts = 5e-5 s, two RK4 steps per sample. The log covers ``[log_start, log_start + duration]``
    (by default [4, 12] s, so that the paper's study window [5 s, 15 s] meets the zero-frequency window).

    Parameters
    ----------
    duration
        Length of the log, s.
    spec
        Imperfections (default :data:`IM_SPEC`).
    name
        File stem.
    log_start
        Time of the first logged sample, s (a multiple of the sample time).
    repeat
        Repeat the profiles' part from 4 s on (8 s long) as often as needed: a log of any length (the
        benchmark's recordings of millions of samples).
    """
    end = IM_FREQUENCY[-1][0]
    if not (duration > 0 and log_start >= 0 and (log_start + duration <= end + 1e-9 or repeat)):
        raise BenchError(
            f"the log [{log_start!r}, {log_start + duration!r}] s must lie in [0, {end}] s (or repeat=True)"
        )
    Ts = 5e-5
    model = get_machine("im_plant", torque="paper")  # the shipped recordings: the paper's torque (no 3/2)
    plant = with_dead_time(model, V_dt=spec.dead_time_voltage, i_dt=spec.dead_time_current)
    p = _machine_params(plant, spec.mismatch)
    f_points: tuple[tuple[float, float], ...] = IM_FREQUENCY
    load_points: tuple[tuple[float, float], ...] = IM_LOAD
    if repeat and log_start + duration > end:
        f_points = _tiled(IM_FREQUENCY, IM_LOG_START, log_start + duration)
        load_points = _tiled(IM_LOAD, IM_LOG_START, log_start + duration)
    f = PiecewiseLinear(tuple(a for a, _ in f_points), tuple(b for _, b in f_points))
    load = PiecewiseLinear(tuple(a for a, _ in load_points), tuple(b for _, b in load_points))
    source = VoltageSource(VfAmplitude(f, IM_V_PER_HZ, IM_V_BOOST), f)
    run = simulate(
        plant,
        t_end=log_start + duration,
        Ts=Ts,
        substeps=2,
        drivers=[source, InputProfile("T_l", load)],
        params=p,
        metadata={
            "bench": spec.describe(),
            "log_start": log_start,
            "machine_parameters": dict(zip(plant.parameter_names, p.tolist())),
        },
    )
    truth = run.window(log_start, log_start + duration)
    rng = np.random.default_rng(spec.seed)
    t = truth.t
    delta = _jitter(spec, t.size, rng)
    delta[0] = abs(delta[0])  # the interpolation holds no sample before the first
    cols: dict[str, np.ndarray] = {}
    i_abc = inverse_clarke(jittered(t, truth["i_sa"], delta), jittered(t, truth["i_sb"], delta))
    for ph, values in zip(("ia", "ib"), i_abc[:2], strict=True):
        cols[f"{ph}_adc"] = (IM_SENSORS[ph].counts(values, rng) + IM_ADC_ZERO).astype(np.int16)
    cols["v_alpha_mV"] = np.rint(truth["v_sa"] * 1e3).astype(np.int32)
    cols["v_beta_mV"] = np.rint(truth["v_sb"] * 1e3).astype(np.int32)
    pp = int(model.parameter_values["p"])
    rpm = jittered(t, truth["omega_e"], delta) / pp * 60.0 / (2 * math.pi)
    cols["speed_001rpm"] = np.rint(IM_SPEED_SENSOR.read(rpm, rng) * 100).astype(np.int32)
    text = _IM_MAPPING.format(
        name=name, lsb=IM_ADC_LSB, offset=-IM_ADC_ZERO * IM_ADC_LSB, p=pp, start=float(truth.t[0])
    )
    desc = (
        f"IM (appendix) on a V/f supply with boost through zero stator frequency (section 6.2): f = "
        f"{list(IM_FREQUENCY)} Hz, load {list(IM_LOAD)} N m; Ts = {Ts} s, logged on "
        f"[{log_start}, {log_start + duration}] s"
    )
    return BenchRecording(name, cols, text, truth, spec, desc)


# ---------------------------------------------------------------------------------------------- examples
#: the shipped examples: generator and formats
EXAMPLES = {"wrsm_bench": ("parquet", "mat"), "im_bench": ("csv.gz", "hdf5")}


def write_examples(directory: str | Path, *, names: Sequence[str] | None = None) -> list[Path]:
    """Write the shipped bench-like examples (:data:`EXAMPLES`) with their mapping files."""
    files: list[Path] = []
    makers: dict[str, Callable[[], BenchRecording]] = {"wrsm_bench": wrsm_bench, "im_bench": im_bench}
    for name in names or list(EXAMPLES):
        bench = makers[name]()
        files.extend(bench.write(directory, EXAMPLES[name]))
    return files


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m driveobs.studies.benchlike --out examples/recordings``: write the examples."""
    ap = argparse.ArgumentParser(prog="python -m driveobs.studies.benchlike", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="examples/recordings")
    ap.add_argument("names", nargs="*", help=f"examples to write (default all: {', '.join(EXAMPLES)})")
    args = ap.parse_args(argv)
    unknown = [n for n in args.names if n not in EXAMPLES]
    if unknown:
        ap.error(f"unknown example {unknown[0]!r} (one of {', '.join(EXAMPLES)})")
    for path in write_examples(args.out, names=args.names or None):
        print(f"{path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
