"""``driveobs paper``: derive every analytic result of sections 2-4 and compare it with the paper.

Writes ``analysis.md`` (formulas in LaTeX, each with its equation label and whether it matched) and
``analysis.json``. A result that differs from the print is a misprint of the paper when the engine's
form is confirmed independently (listed in ``docs/errata.md``); the report shows both.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import sympy as sp

from ..atomic import write_text
from ..machines import get_machine
from ..model import Model
from ..observability.rank import generic_rank
from . import derive, reference
from .compare import Comparison, compare


@dataclass(frozen=True)
class Result:
    """One analytic result: derived by the engine, compared with the print."""

    key: str
    section: str
    equation: str
    title: str
    derived: sp.Expr | sp.Matrix
    paper: sp.Expr | sp.Matrix | None
    comparison: Comparison | None
    seconds: float
    note: str = ""
    erratum: bool = False
    extra: dict[str, str] = field(default_factory=dict)

    @property
    def status(self) -> str:
        if self.comparison is None:
            return "derived"
        if self.comparison.matched:
            return "matched"
        return "paper misprint" if self.erratum else "MISMATCH"


_LATEX_NAMES = {
    "i_sa": r"i_{s\alpha}",
    "i_sb": r"i_{s\beta}",
    "v_sa": r"v_{s\alpha}",
    "v_sb": r"v_{s\beta}",
    "psi_ra": r"\psi_{r\alpha}",
    "psi_rb": r"\psi_{r\beta}",
    "it_sa": r"\tilde{i}_{s\alpha}",
    "it_sb": r"\tilde{i}_{s\beta}",
    "psit_ra": r"\tilde{\psi}_{r\alpha}",
    "psit_rb": r"\tilde{\psi}_{r\beta}",
    "di_sd": r"\dot{i}_{sd}",
    "di_sq": r"\dot{i}_{sq}",
    "di_f": r"\dot{i}_f",
    "di_sa": r"\dot{i}_{s\alpha}",
    "di_sb": r"\dot{i}_{s\beta}",
    "dv_sa": r"\dot{v}_{s\alpha}",
    "dv_sb": r"\dot{v}_{s\beta}",
    "omega_e": r"\omega_e",
    "tau_r": r"\tau_r",
    "L_sigma": r"L_\sigma",
    "R_sigma": r"R_\sigma",
    "psi_r": r"\psi_r",
    "psi_rd": r"\psi_{rd}",
    "T_m": "T_m",
    "T_r": "T_r",
    "T_l": "T_l",
}


def _display(e: sp.Expr | sp.Matrix) -> sp.Expr | sp.Matrix:
    """A readable form for the report: small expressions simplified (the comparison used the raw ones)."""
    if isinstance(e, sp.MatrixBase):
        return e.applyfunc(_display)
    if len(sp.sstr(e)) > 300:
        return e
    return sp.factor(e)


def latex(e: sp.Expr | sp.Matrix) -> str:
    e = _display(e)
    names = {s: _LATEX_NAMES[s.name] for s in e.free_symbols if isinstance(s, sp.Symbol) and s.name in _LATEX_NAMES}
    return sp.latex(e, symbol_names=names)


def _timed(fn: Callable[[], object]) -> tuple[object, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _result(
    key: str,
    section: str,
    equation: str,
    title: str,
    derive_fn: Callable[[], object],
    paper_fn: Callable[[], object] | None,
    model: Model | None,
    note: str = "",
    erratum: bool = False,
) -> Result:
    derived, dt = _timed(derive_fn)
    paper = paper_fn() if paper_fn is not None else None
    comp = compare(derived, paper, model) if paper is not None else None  # type: ignore[arg-type]
    return Result(key, section, equation, title, derived, paper, comp, dt, note, erratum)  # type: ignore[arg-type]


def _zero() -> sp.Expr:
    return sp.Integer(0)


def _vector(machine: str) -> sp.Matrix:
    return sp.Matrix(derive.sm_vector(machine))


def _paper_vector(model: Model, machine: str) -> sp.Matrix:
    return sp.Matrix(reference.observability_vectors(model, machine))


def all_results() -> list[Result]:
    """Every analytic result of sections 2-4, derived and compared."""
    pm, sdc = get_machine("pm_dc"), get_machine("series_dc")
    wr, he = get_machine("wrsm"), get_machine("hesm")
    ip, spm, sy = get_machine("ipmsm"), get_machine("spmsm"), get_machine("syrm")
    ims, imv = get_machine(derive.IM_SCALED), get_machine(derive.IM_SCALED_SPEED)
    im = get_machine(derive.IM)
    R: list[Result] = []
    add = R.append
    # ---- section 2.3
    add(
        _result(
            "pm_dc_matrix",
            "2.3.1",
            "O_y^PMDC",
            "PM-DC observability matrix",
            derive.pm_dc_matrix,
            lambda: reference.pm_dc_matrix(pm),
            pm,
        )
    )
    add(
        _result(
            "pm_dc_kalman",
            "2.3.1",
            "O_y^PMDC (Kalman)",
            "PM-DC Kalman matrix [C; CA; CA^2]",
            lambda: derive.pm_dc_kalman()[0],
            lambda: reference.pm_dc_matrix(pm),
            pm,
            note="rank " + str(derive.pm_dc_kalman()[1]) + " of 3 (Kalman criterion)",
        )
    )
    add(
        _result(
            "pm_dc_determinant",
            "2.3.1",
            "Delta_y^PMDC",
            "PM-DC determinant",
            derive.pm_dc_determinant,
            lambda: reference.pm_dc_determinant(pm),
            pm,
        )
    )
    add(
        _result(
            "series_dc_lie",
            "2.3.2",
            "h, L_f h, L_f^2 h",
            "S-DC output derivatives (constant v, as printed)",
            derive.series_dc_lie,
            lambda: reference.series_dc_lie(sdc),
            sdc,
            note="with a time-varying v, L_f^2 h gains dv/L, which leaves the matrix unchanged",
        )
    )
    add(
        _result(
            "series_dc_matrix",
            "2.3.2",
            "O_y^SDC",
            "S-DC observability matrix",
            derive.series_dc_matrix,
            lambda: reference.series_dc_matrix(sdc),
            sdc,
            erratum=True,
            note="entry (3,1): the print has K(3K i_a^2 - T_l)/(J L); the derivative of L_f^2 h is "
            "K(3K i_a^2 - T_l - f_v Omega)/(J L) (friction term dropped in the print)",
        )
    )
    add(
        _result(
            "series_dc_determinant",
            "2.3.2",
            "Delta_y^SDC",
            "S-DC determinant",
            derive.series_dc_determinant,
            lambda: reference.series_dc_determinant(sdc),
            sdc,
            note="singular set: " + ", ".join(derive.series_dc_singular()),
        )
    )
    # ---- section 3
    add(
        _result(
            "wrsm_matrix",
            "3.2",
            "obsv_matrix",
            "WRSM first-order matrix (6x5)",
            derive.wrsm_matrix,
            lambda: reference.wrsm_matrix(wr).xreplace(derive.wrsm_current_derivatives()),
            wr,
            note="the printed matrix is written with dI/dt; it is compared with dI/dt = f(x, u) of the model",
        )
    )
    add(
        _result(
            "wrsm_delta",
            "3.4",
            "delta_wrsm",
            "WRSM determinant in the rotor frame",
            lambda: derive.sm_delta("wrsm"),
            lambda: reference.wrsm_delta(wr),
            wr,
        )
    )
    D, N = derive.sm_D_N("wrsm")  # from the determinant derived (and timed) just above
    Dp, Np = reference.wrsm_D_N(wr)
    add(_result("wrsm_D", "3.2", "wrsm_determinant_d", "WRSM: D of Delta = D omega + N", lambda: D, lambda: Dp, wr))
    add(_result("wrsm_N", "3.2", "wrsm_determinant_n", "WRSM: N of Delta = D omega + N", lambda: N, lambda: Np, wr))
    add(
        _result(
            "wrsm_factor",
            "3.4",
            "approx_wrsm",
            "WRSM: Delta = 0 <=> omega = k omega_O, factor k",
            lambda: derive.sm_factor("wrsm"),
            lambda: reference.wrsm_approximation_factor(wr),
            wr,
            note="k = -N/(D omega_O), derived; the paper takes k ~ 1",
        )
    )
    add(
        _result(
            "hesm_delta",
            "3.4",
            "remark HESM",
            "HESM determinant: eq. delta_wrsm with Psi_Od + psi_r",
            lambda: derive.sm_delta("hesm"),
            lambda: reference.wrsm_delta(he, he.sym("psi_r")),
            he,
        )
    )
    for mach, mod in (("wrsm", wr), ("hesm", he), ("ipmsm", ip), ("spmsm", spm), ("syrm", sy)):
        add(
            _result(
                f"{mach}_vector",
                "3.4",
                "observability vector",
                f"{mach.upper()} observability vector (d, q)",
                partial(_vector, mach),
                partial(_paper_vector, mod, mach),
                mod,
            )
        )
    add(
        _result(
            "ipmsm_delta",
            "3.4",
            "delta_ipmsm",
            "IPMSM determinant",
            lambda: derive.sm_delta("ipmsm"),
            lambda: reference.ipmsm_delta(ip),
            ip,
        )
    )
    Di, Ni = derive.sm_D_N("ipmsm")
    Dip, Nip = reference.ipmsm_D_N(ip)
    add(_result("ipmsm_D", "3.3", "ipmsm_determinant_d", "IPMSM/SyRM: D", lambda: Di, lambda: Dip, ip))
    add(_result("ipmsm_N", "3.3", "ipmsm_determinant_n", "IPMSM/SyRM: N", lambda: Ni, lambda: Nip, ip))
    add(
        _result(
            "spmsm_determinant",
            "3.3",
            "spmsm_determinant",
            "SPMSM determinant (with psi_sd)",
            lambda: derive.sm_delta("spmsm"),
            lambda: reference.spmsm_determinant(spm),
            spm,
        )
    )
    add(
        _result(
            "spmsm_delta",
            "3.4",
            "delta_spmsm",
            "SPMSM determinant",
            lambda: derive.sm_delta("spmsm"),
            lambda: reference.spmsm_delta(spm),
            spm,
        )
    )
    add(
        _result(
            "syrm_delta",
            "3.4",
            "delta_syrm",
            "SyRM determinant",
            lambda: derive.sm_delta("syrm"),
            lambda: reference.syrm_delta(sy),
            sy,
        )
    )
    for mach, mod in (("ipmsm", ip), ("spmsm", spm), ("syrm", sy)):
        add(
            _result(
                f"{mach}_identity",
                "3.4",
                "proposition (observability vector)",
                f"{mach.upper()}: Delta - |Psi_O|^2/(L_d L_q) (omega - d theta_O/dt)",
                partial(derive.sm_omega_identity, mach),
                _zero,
                mod,
            )
        )
    # ---- section 4
    add(
        _result(
            "im_scaled_model",
            "4.1",
            "ss_im_2",
            "Scaled IM model minus the change of variables of ss_im",
            derive.im_scaled_model_check,
            lambda: sp.zeros(6, 1),
            ims,
        )
    )
    add(
        _result(
            "im_matrix_y1",
            "4.3",
            "O_y1^IM",
            "IM matrix with speed measured",
            derive.im_matrix_y1,
            lambda: reference.im_scaled_matrix_y1(imv),
            imv,
        )
    )
    add(
        _result(
            "im_delta_y1",
            "4.3",
            "cond_obsv_im_w",
            "IM determinant with speed measured",
            derive.im_delta_y1,
            lambda: reference.im_delta_y1(imv),
            imv,
        )
    )
    dom = derive.im_domega(ims)
    add(
        _result(
            "im_lie",
            "4.4",
            "h, L_f h, L_f^2 h",
            "IM output derivatives (scaled, time-varying voltage)",
            derive.im_scaled_lie,
            lambda: reference.im_scaled_lie(ims, dom),
            ims,
        )
    )
    add(
        _result(
            "im_matrix_y2",
            "4.4",
            "IM_obsv_matrix",
            "IM matrix without speed (entries d11..f22)",
            derive.im_matrix_y2,
            lambda: reference.im_scaled_matrix_y2(ims, dom),
            ims,
            erratum=True,
            note="entry (6,5) = f21: the print has -(a + 2/tau_r) psi~_ra; the derivative is "
            "-(a - 2/tau_r) psi~_ra (compare f11 = ... + (a - 2/tau_r) psi~_rb)",
        )
    )
    k_r = ims.sym("k_r")
    f = dict(zip(ims.state_names, ims.f))
    psi = sp.Matrix([ims.sym("psit_ra") / k_r, ims.sym("psit_rb") / k_r])
    dpsi = sp.Matrix([f["psit_ra"] / k_r, f["psit_rb"] / k_r])
    add(
        _result(
            "im_delta_y2",
            "4.4",
            "delta_im",
            "IM determinant without speed",
            derive.im_delta_y2,
            lambda: reference.im_delta_y2(ims, psi, dpsi, dom),
            ims,
        )
    )
    tau_r, J, p = im.syms("tau_r J p")
    add(
        _result(
            "im_arctan",
            "4.4",
            "cond_obsv_im",
            "Delta_y2 / ((1 + tau_r^2 omega_e^2)|Psi_r|^2 (d/dt arctan(tau_r omega_e) + omega_s))",
            derive.im_arctan_ratio,
            lambda: p * im.sym("k_r") ** 2 / (J * tau_r**2),
            im,
            note="a positive constant: Delta_y2 = 0 exactly on the arctan condition",
        )
    )
    line = derive.im_line()
    add(
        _result(
            "im_line",
            "4.4",
            "unobservability line",
            "IM: omega_e / T_m on omega_s = 0 (slope)",
            lambda: line.slope,
            lambda: reference.im_unobservability_slope(im, line.psi_rd),
            im,
            note=f"the paper's torque p k_r (psi x i) (model {derive.IM}); with the physical torque "
            f"3/2 p k_r (psi x i) (model 'im') the slope is {sp.sstr(derive.im_line('im').slope)}",
        )
    )
    return R


@dataclass(frozen=True)
class RankRow:
    machine: str
    n: int
    rank: int
    order: int
    rank_constant_inputs: int
    order_constant_inputs: int
    seconds: float
    error_probability: float


def generic_ranks() -> list[RankRow]:
    """Full-order generic ranks of the library (beyond the paper's partial matrices)."""
    rows = []
    for name in (
        "pm_dc",
        "series_dc",
        "wrsm",
        "wrsm_mech",
        "hesm",
        "ipmsm",
        "ipmsm_mech",
        "spmsm",
        "spmsm_mech",
        "syrm",
        "im",
        "im_speed",
    ):
        m = get_machine(name)
        t0 = time.perf_counter()
        g = generic_rank(m)
        gc = generic_rank(m, constant_inputs=True)
        rows.append(
            RankRow(name, m.n, g.rank, g.order, gc.rank, gc.order, time.perf_counter() - t0, g.error_probability)
        )
    m = get_machine("im").augment_parameters()
    t0 = time.perf_counter()
    g = generic_rank(m)
    rows.append(
        RankRow(
            "im + all 7 parameters as states",
            m.n,
            g.rank,
            g.order,
            -1,
            -1,
            time.perf_counter() - t0,
            g.error_probability,
        )
    )
    return rows


def write_report(out: Path) -> dict[str, object]:
    """Derive everything, write ``analysis.md`` and ``analysis.json`` into ``out`` (atomically)."""
    t0 = time.perf_counter()
    results = all_results()
    ranks = generic_ranks()
    total = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    data: dict[str, object] = {
        "results": [
            {
                "key": r.key,
                "section": r.section,
                "equation": r.equation,
                "title": r.title,
                "status": r.status,
                "matched": r.comparison.matched if r.comparison else None,
                "symbolic": r.comparison.symbolic if r.comparison else None,
                "numeric": r.comparison.numeric if r.comparison else None,
                "mismatched_entries": list(r.comparison.mismatches) if r.comparison else [],
                "derived": sp.sstr(r.derived),
                "paper": sp.sstr(r.paper) if r.paper is not None else None,
                "latex": latex(r.derived),
                "note": r.note,
                "seconds": round(r.seconds, 4),
            }
            for r in results
        ],
        "generic_ranks": [rr.__dict__ for rr in ranks],
        "total_seconds": round(total, 3),
    }
    md = _markdown(results, ranks, total)
    _atomic_write(out / "analysis.json", json.dumps(data, indent=2))
    _atomic_write(out / "analysis.md", md)
    return data


def _atomic_write(path: Path, text: str) -> None:
    write_text(path, text)


def _markdown(results: list[Result], ranks: list[RankRow], total: float) -> str:
    lines = [
        "# Observability of Sensorless Electric Drives: the analytic results, derived by driveobs",
        "",
        "Every formula below was derived by the engine from the library models (Lie derivatives, observability",
        "matrices, determinants, rotor-frame rewriting), then compared with the printed formula symbolically",
        "(the difference simplifies to 0) and numerically at random points. Symbols: `di_sd` is di_sd/dt;",
        "`it`, `psit` are the paper's scaled (tilde) variables.",
        "",
        f"{sum(r.status == 'matched' for r in results)} of {len(results)} results match the print; "
        f"{sum(r.status == 'paper misprint' for r in results)} are misprints of the paper (see docs/errata.md); "
        f"{sum(r.status == 'MISMATCH' for r in results)} unexplained mismatches. Total time {total:.1f} s.",
        "",
        "| section | equation | result | status | time (s) |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(f"| {r.section} | `{r.equation}` | {r.title} | {r.status} | {r.seconds:.2f} |")
    lines.append("")
    for r in results:
        lines += [f"## {r.section} {r.title}", "", f"Paper: eq. `{r.equation}`. Status: **{r.status}**.", ""]
        lines += ["Derived:", "", "$$", latex(r.derived), "$$", ""]
        if r.comparison is not None and not r.comparison.matched and r.paper is not None:
            lines += ["As printed:", "", "$$", latex(r.paper), "$$", ""]
            if r.comparison.mismatches:
                lines.append("Differing entries (row, column): " + ", ".join(map(str, r.comparison.mismatches)))
                lines.append("")
        if r.note:
            lines += [f"Note: {r.note}", ""]
    lines += [
        "## Beyond the paper: full-order generic ranks",
        "",
        "Rank of the full observability matrix (orders 0..n-1), exact arithmetic modulo 2^31-1 at random points,",
        "with time-varying inputs and with constant inputs; `order` is the Lie-derivative order that reaches it.",
        "",
        "| model | n | rank | order | rank (constant inputs) | order | time (s) | error probability bound |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for rr in ranks:
        rc = "-" if rr.rank_constant_inputs < 0 else str(rr.rank_constant_inputs)
        oc = "-" if rr.order_constant_inputs < 0 else str(rr.order_constant_inputs)
        lines.append(
            f"| {rr.machine} | {rr.n} | {rr.rank} | {rr.order} | {rc} | {oc} | {rr.seconds:.3f} | "
            f"{rr.error_probability:.1e} |"
        )
    lines.append("")
    return "\n".join(lines)
