"""The figures of ``driveobs estimate``, drawn through :func:`driveobs.report.figures.time_figure` once
everything has run: the paper's section-6.1 figures for a synchronous machine, its section-6.2 figures for the
induction machine, and the errors against the recording's true states."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from ...errors import EstimateError
from ...flux import SynchronousFlux
from ...frames import wrap_angle
from ...monitor import stator_voltages
from ...report.figures import Line, time_figure
from .context import Figure, Run

__all__ = ["figure", "im_figures", "sm_figures"]

Span = tuple[float, float]
Panel = tuple[str, list[Line]]
COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple")
STYLES = ("-", "--", ":", "-.")
SHADE_LABEL = "observability not guaranteed (flag)"


def figure(name: str, title: str, panels: Sequence[Panel], span: Span, shade: Sequence[Span]) -> list[Figure]:
    """The figure ``name`` of the panels that have a line (none when no panel has one), the flag's spans
    ``shade`` shaded."""
    kept = [p for p in panels if p[1]]
    if not kept:
        return []
    draw = functools.partial(
        time_figure,
        title=title,
        panels=kept,
        span=span,
        shade=list(shade),
        shade_label=SHADE_LABEL,
    )
    return [(name, draw)]


# ---------------------------------------------------------------------------------------------- synchronous
class _SyncLines:
    """The lines of the synchronous figures: measured and estimated speed and position, errors, and
    ``omega - omega_O`` along each filter's estimates (and from the measured signals)."""

    def __init__(self, run: Run, measured: bool) -> None:
        self.run, self.measured = run, measured
        self.rec, self.t = run.rec, run.rec.t
        roles = run.filters[0].model.flux
        if not isinstance(roles, SynchronousFlux):
            raise EstimateError(f"model {run.filters[0].model.name!r} declares no synchronous-machine roles")
        #: the model's angle, speed and field-current states (its declared roles)
        self.angle_state, self.speed_state = roles.angle, roles.speed
        self.field_state = roles.rotor_currents[0] if roles.rotor_currents else None

    def _colour(self, k: int) -> str:
        return COLOURS[k % len(COLOURS)]

    def speed(self) -> list[Line]:
        rec, t = self.rec, self.t
        out = (
            [Line(t, rec[self.speed_state], r"$\omega$ measured", "black", width=1.4)]
            if self.speed_state in rec
            else []
        )
        for k, f in enumerate(self.run.filters):
            w = self.run.estimates[f.spec.label].state(self.speed_state)
            out.append(Line(t, w, rf"$\hat\omega$ ({f.spec.label})", self._colour(k), "--"))
        return out

    def theta(self) -> list[Line]:
        rec, t, est = self.rec, self.t, self.run.estimates
        if self.angle_state not in rec:
            return [
                Line(
                    t,
                    est[f.spec.label].state(self.angle_state),
                    rf"$\hat\theta$ ({f.spec.label})",
                    self._colour(k),
                    "--",
                    wrapped=True,
                )
                for k, f in enumerate(self.run.filters)
            ]
        shown = np.mod(rec[self.angle_state], 2 * math.pi)
        out = [Line(t, shown, r"$\theta$ measured", "black", width=1.4, breaks=True)]
        # each estimate is drawn as the same angle taken within pi of the measured one (no wrap noise)
        for k, f in enumerate(self.run.filters):
            y = shown + wrap_angle(est[f.spec.label].state(self.angle_state) - rec[self.angle_state])
            label = rf"$\hat\theta$ ({f.spec.label}), within $\pi$ of the measured"
            out.append(Line(t, y, label, self._colour(k), "--", breaks=True))
        return out

    def error(self, state: str, symbol: str) -> list[Line]:
        if state not in self.rec:
            return []
        out = []
        for k, f in enumerate(self.run.filters):
            err = self.run.estimates[f.spec.label].state(state) - self.rec[state]
            if state == self.angle_state:
                err = wrap_angle(err)
            out.append(Line(self.t, err, rf"{symbol} error ({f.spec.label})", self._colour(k)))
        return out

    def q(self) -> list[Line]:
        ind, t = self.run.indicators, self.t
        out = [
            Line(
                t,
                ind[f.spec.label]["omega_minus_omega_O"],
                rf"$\hat\omega - \hat\omega_\mathcal{{O}}$ ({f.spec.label} estimates)",
                self._colour(k),
                width=0.6,
            )
            for k, f in enumerate(self.run.filters)
        ]
        if self.measured:
            label = r"$\omega - \omega_\mathcal{O}$ (measured signals)"
            out.append(
                Line(
                    t,
                    ind["measured"]["omega_minus_omega_O"],
                    label,
                    "black",
                    width=1.0,
                    zorder=3.0,
                )
            )
        return out

    def currents(self) -> list[Line]:
        if not self.measured:
            return []
        m, t = self.run.indicators["measured"], self.t
        out = [
            Line(t, m["i_sd"], r"$i_{sd}$", "tab:blue"),
            Line(t, m["i_sq"], r"$i_{sq}$", "tab:orange"),
        ]
        if self.field_state is not None and self.field_state in self.rec:
            out.append(Line(t, self.rec[self.field_state], f"${_tex(self.field_state)}$", "tab:green"))
        return out


_W = r"speed $\omega$ (rad/s, electrical)"
_TH = r"position $\theta$ (rad, electrical, mod $2\pi$)"
_ETH = r"position error $\hat\theta - \theta$ (rad)"
_EW = r"speed error $\hat\omega - \omega$ (rad/s)"
_Q = r"$\omega - \omega_\mathcal{O}$ (rad/s)"


def sm_figures(run: Run, window: Span, zoom: Span | None, spans: Sequence[Span], measured: bool) -> list[Figure]:
    """The figures of the synchronous analysis (the paper's figures omega_est_exp_wrsm, theta_exp_wrsm,
    theta_er_exp_wrsm, omega_o_exp_wrsm and the zoom omega_er_exp_6_wrsm, theta_er_exp_6_wrsm, omega_o_6_wrsm;
    plus the dq currents i_dqf_exp_wrsm)."""
    lines = _SyncLines(run, measured)
    e_th, e_w, q = (
        lines.error(lines.angle_state, r"$\theta$"),
        lines.error(lines.speed_state, r"$\omega$"),
        lines.q(),
    )
    table: list[tuple[str, str, list[Panel], Span]] = [
        (
            "currents_dq",
            "Measured currents in the dq frame (measured position; paper figure i_dqf_exp_wrsm)",
            [(r"current (A)", lines.currents())],
            window,
        ),
        (
            "speed",
            "Rotor speed, measured and estimated (paper figure omega_est_exp_wrsm)",
            [(_W, lines.speed())],
            window,
        ),
        (
            "position",
            "Rotor position, measured and estimated (paper figure theta_exp_wrsm)",
            [(_TH, lines.theta())],
            window,
        ),
        (
            "position_error",
            "Position estimation error (paper figure theta_er_exp_wrsm)",
            [(_ETH, e_th)],
            window,
        ),
        (
            "omega_minus_omega_O",
            "Rotor speed minus the observability vector's (paper figure omega_o_exp_wrsm)",
            [(_Q, q)],
            window,
        ),
    ]
    if zoom is not None:
        z = f"[{zoom[0]:g} s, {zoom[1]:g} s]"
        table += [
            (
                "zoom_speed_error",
                f"Speed estimation error on {z} (paper figure omega_er_exp_6_wrsm)",
                [(_EW, e_w)],
                zoom,
            ),
            (
                "zoom_position_error",
                f"Position estimation error on {z} (paper figure theta_er_exp_6_wrsm)",
                [(_ETH, e_th)],
                zoom,
            ),
            (
                "zoom_omega_minus_omega_O",
                f"Rotor speed minus the observability vector's on {z} (paper figure omega_o_6_wrsm)",
                [(_Q, q)],
                zoom,
            ),
            (
                "zoom",
                f"Estimation errors and omega - omega_O on {z} (the paper's figure on [5 s, 7 s])",
                [(_EW, e_w), (_ETH, e_th), (_Q, q)],
                zoom,
            ),
        ]
    return [fig for name, title, panels, span in table for fig in figure(name, title, panels, span, spans)]


# ---------------------------------------------------------------------------------------------- induction
def _tex(name: str) -> str:
    """A symbol's name as LaTeX (``psi_ra`` -> ``\\psi_{ra}``)."""
    import sympy as sp

    return str(sp.latex(sp.Symbol(name)))


def im_figures(
    run: Run,
    ref: str,
    window: Span,
    spans: Sequence[Span],
    names: tuple[str, str, str, tuple[str, ...]],
) -> list[Figure]:
    """The figures of the induction analysis (the paper's v_sab_exp_im_30, psi_ra_est_exp_im,
    psi_rb_est_exp_im, cr_esti_exp_im, omega_est_exp_im; the stator frequency and the condition); ``names``:
    the rotor-flux states, the speed and the load states of the model (its roles)."""
    rec, t, est, ind = run.rec, run.rec.t, run.estimates, run.indicators
    look = {f.spec.label: (COLOURS[k % 4], STYLES[k % 4]) for k, f in enumerate(run.filters)}
    units = {v.name: v.unit for v in run.filters[0].model.states}

    def states(*state_names: str, measured: bool = False) -> list[Line]:
        out = []
        for name in state_names:
            if measured and name in rec:
                out.append(Line(t, rec[name], f"${_tex(name)}$ measured", "black", width=1.4))
            hat = rf"$\hat{{{_tex(name)}}}$"
            out += [Line(t, est[lab].state(name), f"{hat} ({lab})", *look[lab]) for lab in look]
        return out

    def axis(*state_names: str) -> str:
        unit = units[state_names[0]] if state_names else ""
        return f"{', '.join(f'${_tex(n)}$' for n in state_names)} ({unit or '1'})"

    fa, fb, speed, loads = names
    va, vb = stator_voltages(run.filters[0].model)
    voltages = (
        [
            Line(t, rec[va], f"${_tex(va)}$", "tab:blue"),
            Line(t, rec[vb], f"${_tex(vb)}$", "tab:orange"),
        ]
        if va in rec and vb in rec
        else []
    )
    omega_s = [
        Line(
            t,
            ind[ref]["omega_s_v"],
            r"$\omega_s$ from the voltage frequency",
            "0.6",
            width=0.5,
            zorder=1.0,
        )
        for _ in (0,)
        if "omega_s_v" in ind[ref]
    ]
    omega_s += [Line(t, ind[lab]["omega_s"], rf"$\omega_s$ ({lab} estimates)", *look[lab]) for lab in look]
    condition = [Line(t, ind[lab]["condition"], f"condition ({lab} estimates)", *look[lab]) for lab in look]
    table: list[tuple[str, str, list[Panel]]] = [
        (
            "voltages",
            "Stator voltages in the stationary frame (paper figure v_sab_exp_im_30)",
            [(r"voltage (V)", voltages)],
        ),
        (
            fa,
            "Rotor flux estimation, alpha axis (paper figure psi_ra_est_exp_im)",
            [(axis(fa), states(fa))],
        ),
        (
            fb,
            "Rotor flux estimation, beta axis (paper figure psi_rb_est_exp_im)",
            [(axis(fb), states(fb))],
        ),
        (
            "load_torque",
            "Load (resistant) torque estimation (paper figure cr_esti_exp_im)",
            [(axis(*loads), states(*loads))],
        ),
        (
            "speed",
            "Rotor speed estimation (paper figure omega_est_exp_im)",
            [(axis(speed), states(speed, measured=True))],
        ),
        (
            "omega_s",
            "Stator frequency (observability condition of the IM: omega_s != 0)",
            [
                (r"$\omega_s$ (rad/s)", omega_s),
                (
                    r"$\frac{d}{dt}\arctan(\tau_r\omega_e) + \omega_s$ (rad/s)",
                    condition,
                ),
            ],
        ),
    ]
    return [fig for name, title, panels in table for fig in figure(name, title, panels, window, spans)]
