"""``driveobs paper``: derive every analytic result of sections 2-4 and compare it with the paper.

The paper's results are a declarative table (:data:`RESULTS`): for each, the paper's equation label, what
is derived, the derivation (:mod:`driveobs.studies.paper.derive`), the printed form it is compared with
(:mod:`driveobs.studies.paper.reference`) and how it is compared. Each row is of one of two kinds:

``derived``
    the engine derives the result from a library model and it is compared with the print. A difference is
    a misprint of the paper only where the row names the entries the print gets wrong and the comparison
    finds exactly those (listed with the correct forms in ``docs/errata.md``); any other difference is a
    mismatch.
``definition``
    a check of definitions, not a result: a quantity the engine defines compared with the paper's
    definition of it (the five observability vectors, verified as results through the determinant identity
    of the ``*_identity`` rows instead), the scaled IM model against the change of variables it is built
    with, and printed forms that restate a result already compared (``delta_wrsm`` is ``D omega + N``).

Writes ``analysis.md`` (formulas in LaTeX, each with its equation label and outcome) and ``analysis.json``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Literal, TypeAlias

import sympy as sp

from ...atomic import write_text
from ...machines import get_machine
from ...model import Model
from ...observability.conditions import observability_vector
from ...observability.rank import generic_rank
from ...report.latex import latex
from ...version import __version__
from . import derive, reference
from .compare import Comparison, compare

__all__ = [
    "DC_RESULTS",
    "IM_RESULTS",
    "RESULTS",
    "SM_RESULTS",
    "Counts",
    "PaperReport",
    "PaperResult",
    "RankRow",
    "Result",
    "all_results",
    "evaluate",
    "generic_ranks",
    "paper_report",
    "write_report",
]

Form: TypeAlias = sp.Expr | sp.Matrix
Kind = Literal["derived", "definition"]
#: ``entries``: a matrix, entry by entry; ``expression``: one expression (or a vector compared as a whole)
By = Literal["entries", "expression"]


@dataclass(frozen=True)
class PaperResult:
    """One row of the table: a result of the paper, how the engine derives it and how it is compared.

    Attributes
    ----------
    key, section, equation, title
        Identifier, the paper's section, its equation label, and what is derived.
    machine
        The library model the comparison expands derived quantities with.
    derive
        The derivation (engine only), returning the derived form.
    printed
        The printed form, from :mod:`driveobs.studies.paper.reference`, written with the symbols of ``machine``.
    by
        How the two are compared (symbolically and at exact random points, see :func:`compare`).
    kind
        ``derived`` (a result) or ``definition`` (a check of definitions, see the module text).
    misprint
        Matrix entries (row, column, 1-based) that the print gets wrong (``docs/errata.md``).
    note, detail
        A fixed remark, and a remark computed by the engine when the row is derived.
    """

    key: str
    section: str
    equation: str
    title: str
    machine: str
    derive: Callable[[], Form]
    printed: Callable[[Model], Form]
    by: By
    kind: Kind = "derived"
    misprint: tuple[tuple[int, int], ...] = ()
    note: str = ""
    detail: Callable[[], str] | None = None


@dataclass(frozen=True)
class Result:
    """A row of :data:`RESULTS`, derived and compared."""

    row: PaperResult
    derived: Form
    paper: Form
    comparison: Comparison
    seconds: float  # the derivation (results shared by rows are derived, and timed, once)
    compare_seconds: float
    detail: str = ""

    @property
    def status(self) -> str:
        """``matched``; ``paper misprint`` when exactly the declared entries differ; else ``MISMATCH``."""
        if self.row.misprint:
            return "paper misprint" if self.comparison.mismatches == self.row.misprint else "MISMATCH"
        return "matched" if self.comparison.matched else "MISMATCH"

    @property
    def note(self) -> str:
        return "; ".join(t for t in (self.row.note, self.detail) if t)


# ----------------------------------------------------------------------------- printed forms on a model
def _printed_wrsm_matrix(m: Model) -> sp.Matrix:
    """Eq. obsv_matrix, its ``dI/dt`` replaced by the model's ``f(x, u)``."""
    return reference.wrsm_matrix(m).xreplace(derive.wrsm_current_derivatives())


def _printed_vector(machine: str, m: Model) -> sp.Matrix:
    return sp.Matrix(reference.observability_vectors(m, machine))


def _printed_vector_determinant(m: Model) -> sp.Expr:
    """The proposition's form of the determinant, built from the engine's observability vector of ``m``."""
    return reference.observability_vector_determinant(observability_vector(m))


def _printed_wrsm_D(m: Model) -> sp.Expr:
    return reference.wrsm_D_N(m)[0]


def _printed_wrsm_N(m: Model) -> sp.Expr:
    return reference.wrsm_D_N(m)[1]


def _printed_ipmsm_D(m: Model) -> sp.Expr:
    return reference.ipmsm_D_N(m)[0]


def _printed_ipmsm_N(m: Model) -> sp.Expr:
    return reference.ipmsm_D_N(m)[1]


def _no_difference(m: Model) -> sp.Matrix:
    return sp.zeros(len(m.state_names), 1)


def _printed_im_lie(m: Model) -> sp.Matrix:
    return reference.im_scaled_lie(m, derive.im_domega(m))


def _printed_im_matrix_y2(m: Model) -> sp.Matrix:
    return reference.im_scaled_matrix_y2(m, derive.im_domega(m))


def _printed_im_delta_y2(m: Model) -> sp.Expr:
    """Eq. delta_im on the scaled model: the unscaled fluxes ``psit/k_r`` and their derivatives ``f/k_r``."""
    k_r, f = m.sym("k_r"), dict(zip(m.state_names, m.f))
    psi = sp.Matrix([m.sym("psit_ra") / k_r, m.sym("psit_rb") / k_r])
    dpsi = sp.Matrix([f["psit_ra"] / k_r, f["psit_rb"] / k_r])
    return reference.im_delta_y2(m, psi, dpsi, derive.im_domega(m))


def _printed_im_slope(m: Model) -> sp.Expr:
    return reference.im_unobservability_slope(m, derive.im_line().psi_rd)


def _kalman_rank() -> str:
    return f"rank {derive.pm_dc_kalman()[1]} of 3 (Kalman criterion)"


def _series_dc_singular() -> str:
    return "singular set: " + ", ".join(derive.series_dc_singular())


def _physical_slope() -> str:
    return (
        f"with the physical torque 3/2 p k_r (psi x i) (model 'im') the slope is {sp.sstr(derive.im_line_slope('im'))}"
    )


# ------------------------------------------------------------------------------------------- the table
_RESTATES = "a printed form that restates {}: a check of definitions, counted once there"
_VECTOR = (
    "the engine's vector (position sensitivity of the stator flux, from the model's flux linkages) against the "
    "paper's definition: a check of definitions; the vector is verified by {}_identity"
)
_IDENTITY = (
    "the engine's determinant against the form built from the engine's observability vector, "
    "|Psi_O|^2 (omega/k - omega_O)/det(L_dq) with k = |Psi_O|^2/(Psi_O . Psi_O'){}"
)

DC_RESULTS: tuple[PaperResult, ...] = (
    PaperResult(
        key="pm_dc_matrix",
        section="2.3.1",
        equation="O_y^PMDC",
        title="PM-DC observability matrix",
        machine="pm_dc",
        derive=derive.pm_dc_matrix,
        printed=reference.pm_dc_matrix,
        by="entries",
    ),
    PaperResult(
        key="pm_dc_kalman",
        section="2.3.1",
        equation="O_y^PMDC (Kalman)",
        title="PM-DC Kalman matrix [C; CA; CA^2]",
        machine="pm_dc",
        derive=derive.pm_dc_kalman_matrix,
        printed=reference.pm_dc_matrix,
        by="entries",
        kind="definition",
        note="the printed O_y^PMDC again, by the Kalman route (for a linear model the rank criterion is Kalman's, "
        "remark of section 2.2): " + _RESTATES.format("pm_dc_matrix"),
        detail=_kalman_rank,
    ),
    PaperResult(
        key="pm_dc_determinant",
        section="2.3.1",
        equation="Delta_y^PMDC",
        title="PM-DC determinant",
        machine="pm_dc",
        derive=derive.pm_dc_determinant,
        printed=reference.pm_dc_determinant,
        by="expression",
    ),
    PaperResult(
        key="series_dc_lie",
        section="2.3.2",
        equation="h, L_f h, L_f^2 h",
        title="S-DC output derivatives (constant v, as printed)",
        machine="series_dc",
        derive=derive.series_dc_lie,
        printed=reference.series_dc_lie,
        by="entries",
        note="with a time-varying v, L_f^2 h gains dv/L, which leaves the matrix unchanged",
    ),
    PaperResult(
        key="series_dc_matrix",
        section="2.3.2",
        equation="O_y^SDC",
        title="S-DC observability matrix",
        machine="series_dc",
        derive=derive.series_dc_matrix,
        printed=reference.series_dc_matrix,
        by="entries",
        misprint=((3, 1),),
        note="entry (3,1): the print has K(3K i_a^2 - T_l)/(J L); the derivative of L_f^2 h is "
        "K(3K i_a^2 - T_l - f_v Omega)/(J L) (friction term dropped in the print)",
    ),
    PaperResult(
        key="series_dc_determinant",
        section="2.3.2",
        equation="Delta_y^SDC",
        title="S-DC determinant",
        machine="series_dc",
        derive=derive.series_dc_determinant,
        printed=reference.series_dc_determinant,
        by="expression",
        detail=_series_dc_singular,
    ),
)


def _vector_row(machine: str) -> PaperResult:
    return PaperResult(
        key=f"{machine}_vector",
        section="3.4",
        equation="observability vector",
        title=f"{machine.upper()} observability vector (d, q)",
        machine=machine,
        derive=partial(derive.sm_vector_matrix, machine),
        printed=partial(_printed_vector, machine),
        by="entries",
        kind="definition",
        note=_VECTOR.format(machine),
    )


def _identity_row(machine: str, wound: bool) -> PaperResult:
    return PaperResult(
        key=f"{machine}_identity",
        section="3.4",
        equation="proposition (observability vector)",
        title=f"{machine.upper()}: Delta = |Psi_O|^2 (omega/k - d theta_O/dt)/det(L_dq)",
        machine=machine,
        derive=partial(derive.sm_delta, machine),
        printed=_printed_vector_determinant,
        by="expression",
        note=_IDENTITY.format(", Psi_O' at fixed rotor currents" if wound else " (k = 1: brushless)"),
    )


SM_RESULTS: tuple[PaperResult, ...] = (
    PaperResult(
        key="wrsm_matrix",
        section="3.2",
        equation="obsv_matrix",
        title="WRSM first-order matrix (6x5)",
        machine="wrsm",
        derive=derive.wrsm_matrix,
        printed=_printed_wrsm_matrix,
        by="entries",
        note="the printed matrix is written with dI/dt; it is compared with dI/dt = f(x, u) of the model",
    ),
    PaperResult(
        key="wrsm_D",
        section="3.2",
        equation="wrsm_determinant_d",
        title="WRSM: D of Delta = D omega + N",
        machine="wrsm",
        derive=partial(derive.sm_D, "wrsm"),
        printed=_printed_wrsm_D,
        by="expression",
        note="the engine's rotor-frame determinant, split in omega",
    ),
    PaperResult(
        key="wrsm_N",
        section="3.2",
        equation="wrsm_determinant_n",
        title="WRSM: N of Delta = D omega + N",
        machine="wrsm",
        derive=partial(derive.sm_N, "wrsm"),
        printed=_printed_wrsm_N,
        by="expression",
    ),
    PaperResult(
        key="ipmsm_D",
        section="3.3",
        equation="ipmsm_determinant_d",
        title="IPMSM/SyRM: D",
        machine="ipmsm",
        derive=partial(derive.sm_D, "ipmsm"),
        printed=_printed_ipmsm_D,
        by="expression",
    ),
    PaperResult(
        key="ipmsm_N",
        section="3.3",
        equation="ipmsm_determinant_n",
        title="IPMSM/SyRM: N",
        machine="ipmsm",
        derive=partial(derive.sm_N, "ipmsm"),
        printed=_printed_ipmsm_N,
        by="expression",
    ),
    PaperResult(
        key="spmsm_determinant",
        section="3.3",
        equation="spmsm_determinant",
        title="SPMSM determinant (with psi_sd)",
        machine="spmsm",
        derive=partial(derive.sm_delta, "spmsm"),
        printed=reference.spmsm_determinant,
        by="expression",
    ),
    *(_vector_row(machine) for machine in ("wrsm", "hesm", "ipmsm", "spmsm", "syrm")),
    PaperResult(
        key="wrsm_delta",
        section="3.4",
        equation="delta_wrsm",
        title="WRSM determinant in the rotor frame",
        machine="wrsm",
        derive=partial(derive.sm_delta, "wrsm"),
        printed=reference.wrsm_delta,
        by="expression",
        kind="definition",
        note="D omega + N with psi_sd = L_d i_sd + M_f i_f, psi_sq = L_q i_sq: " + _RESTATES.format("wrsm_D, wrsm_N"),
    ),
    PaperResult(
        key="wrsm_factor",
        section="3.4",
        equation="approx_wrsm",
        title="WRSM: Delta = 0 <=> omega = k omega_O, factor k",
        machine="wrsm",
        derive=partial(derive.sm_factor, "wrsm"),
        printed=reference.wrsm_approximation_factor,
        by="expression",
        note="k = -N/(D omega_O), derived; the paper takes k ~ 1",
    ),
    PaperResult(
        key="hesm_delta",
        section="3.4",
        equation="remark HESM",
        title="HESM determinant: eq. delta_wrsm with Psi_Od + psi_r",
        machine="hesm",
        derive=partial(derive.sm_delta, "hesm"),
        printed=reference.hesm_delta,
        by="expression",
    ),
    PaperResult(
        key="ipmsm_delta",
        section="3.4",
        equation="delta_ipmsm",
        title="IPMSM determinant",
        machine="ipmsm",
        derive=partial(derive.sm_delta, "ipmsm"),
        printed=reference.ipmsm_delta,
        by="expression",
        kind="definition",
        note="D omega + N with psi_sd = L_d i_sd + psi_r, psi_sq = L_q i_sq: " + _RESTATES.format("ipmsm_D, ipmsm_N"),
    ),
    PaperResult(
        key="spmsm_delta",
        section="3.4",
        equation="delta_spmsm",
        title="SPMSM determinant",
        machine="spmsm",
        derive=partial(derive.sm_delta, "spmsm"),
        printed=reference.spmsm_delta,
        by="expression",
        kind="definition",
        note="eq. spmsm_determinant with psi_sd = L_0 i_sd + psi_r: " + _RESTATES.format("spmsm_determinant"),
    ),
    PaperResult(
        key="syrm_delta",
        section="3.4",
        equation="delta_syrm",
        title="SyRM determinant",
        machine="syrm",
        derive=partial(derive.sm_delta, "syrm"),
        printed=reference.syrm_delta,
        by="expression",
    ),
    *(
        _identity_row(machine, wound)
        for machine, wound in (("wrsm", True), ("hesm", True), ("ipmsm", False), ("spmsm", False), ("syrm", False))
    ),
)

IM_RESULTS: tuple[PaperResult, ...] = (
    PaperResult(
        key="im_scaled_model",
        section="4.1",
        equation="ss_im_2",
        title="Scaled IM model minus the change of variables of ss_im",
        machine=derive.IM_SCALED,
        derive=derive.im_scaled_model_check,
        printed=_no_difference,
        by="entries",
        kind="definition",
        note="the library builds the scaled model with this change of variables: a check of definitions",
    ),
    PaperResult(
        key="im_matrix_y1",
        section="4.3",
        equation="O_y1^IM",
        title="IM matrix with speed measured",
        machine=derive.IM_SCALED_SPEED,
        derive=derive.im_matrix_y1,
        printed=reference.im_scaled_matrix_y1,
        by="entries",
    ),
    PaperResult(
        key="im_delta_y1",
        section="4.3",
        equation="cond_obsv_im_w",
        title="IM determinant with speed measured",
        machine=derive.IM_SCALED_SPEED,
        derive=derive.im_delta_y1,
        printed=reference.im_delta_y1,
        by="expression",
    ),
    PaperResult(
        key="im_lie",
        section="4.4",
        equation="h, L_f h, L_f^2 h",
        title="IM output derivatives (scaled, time-varying voltage)",
        machine=derive.IM_SCALED,
        derive=derive.im_scaled_lie,
        printed=_printed_im_lie,
        by="entries",
    ),
    PaperResult(
        key="im_matrix_y2",
        section="4.4",
        equation="IM_obsv_matrix",
        title="IM matrix without speed (entries d11..f22)",
        machine=derive.IM_SCALED,
        derive=derive.im_matrix_y2,
        printed=_printed_im_matrix_y2,
        by="entries",
        misprint=((6, 5),),
        note="entry (6,5) = f21: the print has -(a + 2/tau_r) psi~_ra; the derivative is "
        "-(a - 2/tau_r) psi~_ra (compare f11 = ... + (a - 2/tau_r) psi~_rb)",
    ),
    PaperResult(
        key="im_delta_y2",
        section="4.4",
        equation="delta_im",
        title="IM determinant without speed",
        machine=derive.IM_SCALED,
        derive=derive.im_delta_y2,
        printed=_printed_im_delta_y2,
        by="expression",
    ),
    PaperResult(
        key="im_arctan",
        section="4.4",
        equation="cond_obsv_im",
        title="Delta_y2 / ((1 + tau_r^2 omega_e^2)|Psi_r|^2 (d/dt arctan(tau_r omega_e) + omega_s))",
        machine=derive.IM,
        derive=derive.im_arctan_ratio,
        printed=reference.im_arctan_ratio,
        by="expression",
        note="a positive constant: Delta_y2 = 0 exactly on the arctan condition",
    ),
    PaperResult(
        key="im_line",
        section="4.4",
        equation="unobservability line",
        title="IM: omega_e / T_m on omega_s = 0 (slope)",
        machine=derive.IM,
        derive=derive.im_line_slope,
        printed=_printed_im_slope,
        by="expression",
        note=f"the paper's torque p k_r (psi x i) (model {derive.IM})",
        detail=_physical_slope,
    ),
)

#: every analytic result of sections 2-4, in the paper's order
RESULTS: tuple[PaperResult, ...] = DC_RESULTS + SM_RESULTS + IM_RESULTS


# ---------------------------------------------------------------------------------- deriving the table
def evaluate(row: PaperResult) -> Result:
    """Derive ``row`` (timed), build its printed form and compare the two."""
    t0 = time.perf_counter()
    derived = row.derive()
    seconds = time.perf_counter() - t0
    is_matrix = isinstance(derived, sp.MatrixBase)
    if is_matrix != (row.by == "entries"):
        raise TypeError(f"paper result {row.key!r}: compared by {row.by} but derived a {type(derived).__name__}")
    model = get_machine(row.machine)
    paper = row.printed(model)
    t1 = time.perf_counter()
    comparison = compare(derived, paper, model)
    compare_seconds = time.perf_counter() - t1
    detail = row.detail() if row.detail is not None else ""
    return Result(row, derived, paper, comparison, seconds, compare_seconds, detail)


def all_results(rows: tuple[PaperResult, ...] = RESULTS) -> list[Result]:
    """Every analytic result of sections 2-4 (:data:`RESULTS`), derived and compared."""
    return [evaluate(row) for row in rows]


@dataclass(frozen=True)
class Counts:
    """What ``driveobs paper`` found, by kind (a misprint is a derived result too)."""

    derived: int  # results derived by the engine and compared with the print
    matched: int  # of them, equal to the print
    misprints: int  # of them, misprints of the paper (docs/errata.md)
    definition_checks: int
    definitions_agreeing: int
    mismatches: int  # of every kind

    @classmethod
    def of(cls, results: list[Result]) -> Counts:
        derived = [r for r in results if r.row.kind == "derived"]
        checks = [r for r in results if r.row.kind == "definition"]
        return cls(
            derived=len(derived),
            matched=sum(r.status == "matched" for r in derived),
            misprints=sum(r.status == "paper misprint" for r in derived),
            definition_checks=len(checks),
            definitions_agreeing=sum(r.status == "matched" for r in checks),
            mismatches=sum(r.status == "MISMATCH" for r in results),
        )

    def summary(self) -> str:
        return (
            f"{self.derived} results derived: {self.matched} matched, {self.misprints} paper misprints; "
            f"{self.definition_checks} checks of definitions, {self.definitions_agreeing} agree; "
            f"{self.mismatches} mismatches"
        )


# ------------------------------------------------------------------------------- beyond the paper
@dataclass(frozen=True)
class RankRow:
    """The full-order generic rank of one library model, with inputs time-varying and constant (-1: not
    computed)."""

    machine: str
    n: int
    rank: int
    order: int
    rank_constant_inputs: int
    order_constant_inputs: int
    seconds: float
    error_probability: float


_RANK_MODELS = (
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
)


def generic_ranks() -> list[RankRow]:
    """Full-order generic ranks of the library (beyond the paper's partial matrices)."""
    rows = []
    for name in _RANK_MODELS:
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


# ------------------------------------------------------------------------------------------- report
def _json_result(r: Result) -> dict[str, object]:
    c = r.comparison
    return {
        "key": r.row.key,
        "section": r.row.section,
        "equation": r.row.equation,
        "title": r.row.title,
        "kind": r.row.kind,
        "compared": r.row.by,
        "status": r.status,
        "matched": c.matched,
        "symbolic": c.symbolic,
        "numeric": c.numeric,
        "mismatched_entries": list(c.mismatches),
        "declared_misprints": list(r.row.misprint),
        "derived": sp.sstr(r.derived),
        "paper": sp.sstr(r.paper),
        "latex": latex(r.derived),
        "paper_latex": latex(r.paper),
        "note": r.note,
        "seconds": round(r.seconds, 4),
        "compare_seconds": round(r.compare_seconds, 4),
    }


@dataclass(frozen=True)
class PaperReport:
    """What ``driveobs paper`` derived: every result compared, the counts, the library's generic ranks."""

    results: tuple[Result, ...]
    ranks: tuple[RankRow, ...]
    total_seconds: float

    @property
    def counts(self) -> Counts:
        return Counts.of(list(self.results))

    @property
    def summary(self) -> str:
        return self.counts.summary()

    def to_json(self) -> dict[str, object]:
        """The content of ``analysis.json``."""
        return {
            "counts": asdict(self.counts),
            "summary": self.summary,
            "results": [_json_result(r) for r in self.results],
            "generic_ranks": [asdict(rr) for rr in self.ranks],
            "total_seconds": round(self.total_seconds, 3),
            "driveobs_version": __version__,
        }

    def to_markdown(self) -> str:
        """The content of ``analysis.md``."""
        return _markdown(list(self.results), list(self.ranks), self.counts, self.total_seconds)


def paper_report() -> PaperReport:
    """Derive and compare every result of :data:`RESULTS`, and the library's generic ranks."""
    t0 = time.perf_counter()
    results = all_results()
    ranks = generic_ranks()
    return PaperReport(tuple(results), tuple(ranks), time.perf_counter() - t0)


def write_report(out: Path) -> PaperReport:
    """Derive everything, write ``analysis.md`` and ``analysis.json`` into ``out`` (each atomically)."""
    report = paper_report()
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "analysis.json", json.dumps(report.to_json(), indent=2))
    write_text(out / "analysis.md", report.to_markdown())
    return report


_INTRO = [
    "# Observability of Sensorless Electric Drives: the analytic results, derived by driveobs",
    "",
    "Every formula below was derived by the engine from the library models (Lie derivatives, observability",
    "matrices, determinants, rotor-frame rewriting), then compared with the printed formula symbolically",
    "(the difference simplifies to 0) and numerically at random exact points. Symbols: `di_sd` is di_sd/dt;",
    "`it`, `psit` are the paper's scaled (tilde) variables.",
    "",
    "A *result* is derived by the engine and compared with the print. A *check of definitions* compares what",
    "the engine defines with the paper's definition of it (the observability vectors, which are verified as",
    "results through the determinant identity of the `*_identity` rows), the scaled IM model with the change",
    "of variables it is built with, or a printed form that restates a result already compared.",
    "",
]


def _summary_lines(counts: Counts, total: float) -> list[str]:
    return [
        f"{counts.derived} results are derived: {counts.matched} match the print; {counts.misprints} are misprints "
        f"of the paper (see docs/errata.md). {counts.definition_checks} further comparisons are checks of "
        f"definitions ({counts.definitions_agreeing} agree). {counts.mismatches} unexplained mismatches. "
        f"Total time {total:.1f} s.",
        "",
    ]


def _table(results: list[Result], kind: Kind, heading: str) -> list[str]:
    lines = [
        f"## {heading}",
        "",
        "| section | equation | result | status | derivation (s) | comparison (s) |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        if r.row.kind == kind:
            title = r.row.title.replace("|", "\\|")  # a table cell
            lines.append(
                f"| {r.row.section} | `{r.row.equation}` | {title} | {r.status} | {r.seconds:.2f} | "
                f"{r.compare_seconds:.2f} |"
            )
    return [*lines, ""]


def _details(r: Result) -> list[str]:
    what = "Result" if r.row.kind == "derived" else "Check of definitions"
    lines = [
        f"### {r.row.section} {r.row.title}",
        "",
        f"{what}; paper: eq. `{r.row.equation}`. Status: **{r.status}**.",
        "",
        "Derived:",
        "",
        "$$",
        latex(r.derived),
        "$$",
        "",
    ]
    if not r.comparison.matched:
        lines += ["As printed:", "", "$$", latex(r.paper), "$$", ""]
        if r.comparison.mismatches:
            lines += ["Differing entries (row, column): " + ", ".join(map(str, r.comparison.mismatches)), ""]
    if r.note:
        lines += [f"Note: {r.note}", ""]
    return lines


def _rank_lines(ranks: list[RankRow]) -> list[str]:
    lines = [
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
    return [*lines, ""]


def _markdown(results: list[Result], ranks: list[RankRow], counts: Counts, total: float) -> str:
    lines = [*_INTRO, *_summary_lines(counts, total)]
    lines += _table(results, "derived", "Results derived by the engine")
    lines += _table(results, "definition", "Checks of definitions")
    lines += ["## The formulas", ""]
    for r in results:
        lines += _details(r)
    lines += _rank_lines(ranks)
    return "\n".join(lines)
