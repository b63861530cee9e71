"""``driveobs estimate``: the paper's experimental analyses (section 6) on a recording, measured or simulated.

``driveobs estimate RECORDING --mapping MAP.toml --machine wrsm|im | --model-file M.toml --config EKF.toml
--out DIR`` reads the recording (:mod:`driveobs.io`; the mapping names the columns), runs the EKF(s) of the
configuration open loop over it (:func:`driveobs.estimation.run_ekf`), computes the observability
indicators (:func:`driveobs.monitor.monitor_recording` for synchronous machines; for the induction machine the
monitor's definitions with ``derivatives = "model"`` evaluated here, block by block, about five times faster
than the monitor, which also evaluates ``Delta_y2``: the same numbers, tested) and writes, like
``driveobs reproduce``:

- ``DIR/recording.parquet``: the recording as read (SI units, the model's symbols);
- ``DIR/<label>/estimates.parquet``: ``t``, every estimated state, ``P_<state>`` (its variance);
- ``DIR/indicators.parquet`` (from the measured signals, when the recording has every state) and
  ``DIR/<label>/indicators.parquet`` (from each filter's estimates);
- ``DIR/figures/*.png`` and ``DIR/summary.json`` (the read report, the tunings, the metrics, the stages'
  wall times and peak memory: ``read``, ``ekf:<label>``, ``indicators``, ``self-checks``, ``write``; the Parquet
  files are written by two threads while the figures are drawn, all within ``write``).

Self-checks (``summary.json``: ``consistency``, ``prediction``, ``truth``, ``warnings``, ``untrusted_filters``):
every filter's normalised innovation squared per window against its chi-square bounds
(:mod:`driveobs.estimation.consistency`), the posterior residual ``y - h(x_hat)`` against ``R`` and against the
measured signal itself (independent of the tuning: the paper's ``R = 1e10 I`` makes the chi-square tests blind),
the forward-Euler bias at the recording's sample time (``rho Ts / 2`` per time constant, with what RK4 would give),
and, where the recording carries true states, every estimate against them (RMS and largest error, angles
wrapped; figure ``truth_errors``). A filter whose model does not fit the recording is warned on stderr and in
the summary, and ``driveobs estimate`` exits with 1 (the outputs are written).

Synchronous machines (section 6.1, WRSM): measured versus estimated speed and position, the position error,
``omega - omega_O`` (the image of the determinant), and the same three on a zoom window (the paper's
[5 s, 7 s]). The summary gives the spans where the monitor raises "observability not guaranteed", the
position and speed errors there (at the start, at the end, the change: is the error corrected?), and the
position error binned by ``|omega - omega_O|`` (does it follow the relative speed?).

Induction machine (section 6.2): two EKFs, with and without the speed measured; the one with the speed is
the reference for the flux and the torque, as in the paper (neither is measured). Figures of the stator
voltages, the rotor fluxes, the load torque and the speed on the study window (the paper's [5 s, 15 s]),
and the indicator; the summary gives the differences between the two filters in the zero-stator-frequency
spans and where the machine is observable.

The EKF runs on the regular grid ``t_0 + k Ts``; logged time stamps may deviate from it within the
mapping's tolerance (the summary says by how much). A recording whose sample time is not the filter's is
refused. Errors are :class:`~driveobs.errors.DriveObsError` (the CLI prints one line, exit code 2);
nothing is written before every filter has run, and every file is written to a temporary name first.
:func:`estimate` returns the typed summary (:class:`~driveobs.studies.estimate.summary.EstimateSummary`);
``summary.json`` holds its :meth:`~driveobs.studies.estimate.summary.EstimateSummary.to_json`.

The configuration (``--config EKF.toml``; without it the built-in configuration of the machine, shipped as
``driveobs/configs/<machine>.toml`` and printed by ``--print-config``, :func:`default_config`; for a machine
without one ``--print-config`` prints a template of its states and outputs, :func:`config_template`)::

    [analysis]
    start = 2.5               # s: the filters start here (x0 "measured" is read here); default: the start
    window = [5.0, 15.0]      # study window, s (default: the whole recording; clipped to it, with a note)
    zoom = [5.0, 7.0]         # synchronous machines: the zoomed figures
    reference = "with-speed"  # induction machine: the filter whose flux and torque are the reference
    settle = 0.5              # s after the start and after each unobservable span before "observable"
    core_level = 1.0          # rad/s: the cores of the unobservable spans (see AnalysisSpec)
    core_smoothing = 0.01     # s
    core_min_duration = 0.1   # s

    [monitor]                 # driveobs.monitor.MonitorConfig (derivatives, threshold, release, tau,
                              # injection_frequency, window, window_threshold, window_release)
    threshold = 6.283185307179586
    tau = 0.02

    [[filter]]
    label = "ekf"
    outputs = ["i_sa", "i_sb", "i_f"]   # measured outputs (default: the model's)
    Ts = 1e-4
    q_kind = "discrete"                 # or "continuous" (Q_d = Q Ts)
    method = "euler"                    # or "rk4"
    Q = [1.0, 1.0, 1.0, 200.0, 5.0]     # a diagonal, or a full matrix as a list of rows
    R = [1.0, 1.0, 1.0]
    P0 = [1.0, 1.0, 1.0, 100.0, 10.0]
    x0 = { i_sa = "measured", i_sb = "measured", i_f = "measured", omega = 0.0, theta = 0.0 }
    x0_offset = { theta = 1.0 }         # optional: added to x0 (the measured value plus an offset)

    [paper]                   # optional: the paper's own tuning, shown side by side in the summary
    note = "..."

Every key is checked where it is read (type, sign, square matrices, unknown keys; a TOML date-time is
refused with the file, the table and the key); filter labels name folders and are checked with
:func:`driveobs.names.check_label`. The output folder is checked before the recording is read
(:func:`driveobs.outdir.check_output_folder`: not a file, writable, and no input file among the outputs).
The model's parameter values come from the library or the model file, ``--params FILE.toml`` and
``--param NAME=VALUE`` (:mod:`driveobs.params`); ``summary.json`` lists every value used with its unit and
source (``parameters``) and says when the library's (paper appendix) values are used. Where an indicator is
undefined (NaN) is said once, in ``summary.json`` (``undefined_indicators``, with the time spans).

The package, one job per module: :mod:`.config` and :mod:`.specs` (the configuration's types), :mod:`.reading`
(reading it from its TOML tables), :mod:`.defaults` (the built-in configurations and the template),
:mod:`.prepare` (the recording, its grid and windows, each filter's model and EKF configuration),
:mod:`.run` (the run: filters, indicators, self-checks, writing), :mod:`.synchronous` and :mod:`.induction`
(the section-6.1 and 6.2 analyses), :mod:`.spans` (sample ranges and one-pass error statistics),
:mod:`.checks` and :mod:`.prediction` (the self-checks), :mod:`.figures`, :mod:`.write` (the Parquet files),
:mod:`.summary` (the typed summary and its JSON), :mod:`.stages` (time and memory per stage), :mod:`.cli`.
"""

from __future__ import annotations

from ...errors import EstimateError
from .cli import add_arguments, run
from .config import EstimateConfig
from .defaults import builtin_machines, config_template, default_config
from .run import estimate
from .specs import AnalysisSpec, FilterSpec
from .summary import EstimateSummary

__all__ = [
    "AnalysisSpec",
    "EstimateConfig",
    "EstimateError",
    "EstimateSummary",
    "FilterSpec",
    "add_arguments",
    "builtin_machines",
    "config_template",
    "default_config",
    "estimate",
    "run",
]
