"""Observability maps over an operating envelope: where a drive becomes weak, and what injection recovers.

Three maps, each a grid of steady operating points derived from the machine's own model (no formula of the
paper is typed in: steady states are solved by sympy from the model's equations, indicators come from
:mod:`driveobs.observability.conditions`, numeric measures from :mod:`driveobs.observability.measures` and
the Gramian from :mod:`driveobs.observability.gramian`):

``im_operating_map`` (induction machine, the ``(omega_e, T_m)`` plane, section 4.4)
    At each point the rotating steady state with the rotor flux ``psi_rd`` (flux along alpha at ``t = 0``,
    turning at the stator frequency ``omega_s``), solved from ``dPsi_r/dt = omega_s J_2 Psi_r``,
    ``dI_s/dt = omega_s J_2 I_s``, ``domega_e/dt = 0`` and the torque ``T_m``. Measures: the paper's
    indicator ``d/dt arctan(tau_r omega_e) + omega_s`` (eq. ``cond_obsv_im``; ``omega_s`` in steady
    state), ``Delta_y2`` (eq. ``delta_im``) and the smallest singular value and condition number of the
    full observability matrix (orders 0..5, the voltage derivatives of the rotating phasor). The
    unobservability line ``omega_e = -(R_r/p) T_m / psi_rd^2`` (derived by
    :func:`~driveobs.observability.conditions.unobservability_line`) is drawn over them: the paper's
    figure ``obsv_line_im``, computed.
``sm_dq_map`` (synchronous machines at speed, the ``(i_sd, i_sq)`` plane)
    The steady state with constant rotor-frame currents at electrical speed ``omega``: the observability
    vector ``|Psi_O|``, the rotor-frame determinant ``Delta`` (eqs. ``delta_wrsm``...``delta_syrm``) and the
    numeric measures. The currents where ``Psi_O`` vanishes are marked.
``sm_injection_map`` (synchronous machines at standstill and low speed)
    A high-frequency current ``I_HF sin(2 pi f_HF t)`` added on the d axis, the q axis or the field winding
    (WRSM, HESM) of an ideal current control around ``(i_sd, i_sq, i_f)``; the voltages are those the model
    needs (its inverse dynamics). Measures over one window length for every frequency (whole injection
    periods, about ``periods`` periods of the lowest frequency): the smallest
    eigenvalue of the empirical observability Gramian (per second of window, scaled units), the least
    observable direction, and the RMS of ``omega - omega_O`` (the observability-vector condition of
    section 3.4). The map tells how much injection amplitude and frequency recover observability.

A map is written by :meth:`ObservabilityMap.write` as ``DIR/map.parquet`` (one column per axis under its
symbol name, one per measure), ``DIR/map.json`` (axes, units, settings) and PNG figures. The command line
``driveobs map MACHINE --envelope NAME=LO:HI[:N] ... --out DIR`` is :func:`add_arguments` and :func:`run`.

The package, one job per module: :mod:`~driveobs.studies.maps.axis` (the grid's axes),
:mod:`~driveobs.studies.maps.grid` (the map, ``map.parquet`` and ``map.json``, what the maps share),
:mod:`~driveobs.studies.maps.im`, :mod:`~driveobs.studies.maps.sm` and :mod:`~driveobs.studies.maps.injection`
(the three maps), :mod:`~driveobs.studies.maps.figures` (their PNGs) and :mod:`~driveobs.studies.maps.command`
(``driveobs map``).
The command line builds its parser from this package: matplotlib, numba and the observability engine are
imported where they are used, so that ``driveobs --help`` and the other commands stay quick.
"""

from __future__ import annotations

from .command import add_arguments, run
from .grid import Axis, AxisSummary, MapError, MapSummary, ObservabilityMap
from .im import default_im_envelope, im_operating_map, im_operating_points, im_steady_state
from .injection import sm_injection_map
from .sm import default_dq_envelope, sm_dq_map, sm_steady_state

__all__ = [
    "Axis",
    "AxisSummary",
    "MapError",
    "MapSummary",
    "ObservabilityMap",
    "add_arguments",
    "default_dq_envelope",
    "default_im_envelope",
    "im_operating_map",
    "im_operating_points",
    "im_steady_state",
    "run",
    "sm_dq_map",
    "sm_injection_map",
    "sm_steady_state",
]
