"""``driveobs analyze``: the observability report of one model (library or TOML file).

The report is built in two stages:

1. **numeric, exact and fast** (always): the generic rank of the observability matrix from Taylor jets
   modulo a prime (:func:`~driveobs.observability.rank.generic_rank`), the kernel at generic points named
   in states and parameters (:func:`~driveobs.observability.rank.generic_kernel`) and, with ``at``, the
   rank and the singular values at a point. This answers in seconds also for models of 15 or more states.
2. **symbolic, within a time budget**: the printed Lie derivatives and matrix, the determinant of a square
   selection, its rotor-frame form, the singular set and the machine conditions. Symbolic expressions grow
   fast with the order (sympy cannot be interrupted), so this stage runs in a worker process that is
   stopped when the budget is used up, or when an expression exceeds :data:`MAX_SYMBOLIC_OPS`; whatever is
   not computed is reported as skipped, with the reason. The determinant is not computed at all when the
   generic rank of the selection is below its size: it is then identically zero.

Both stages work on the model's canonical form (:mod:`driveobs.observability.canonical`), so identities
between the allowed functions (``exp(a + b) = exp(a) exp(b)``, angle additions, ``log(a b)``) are seen by
both; a determinant that contradicts the generic rank is reported as an inconsistency of the engine, never
printed next to it.
"""

from __future__ import annotations

import math
import multiprocessing
import re
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from ..errors import AnalysisError, DriveObsError
from ..model import Model
from ..observability.canonical import canonical_model
from ..observability.matrix import Row, full_rows, parse_rows
from ..observability.rank import (
    GenericKernel,
    GenericRank,
    NumericRank,
    PointRank,
    generic_kernel,
    generic_rank,
    numeric_rank,
    rank_at,
)
from ..observability.taylor import program_for
from ..report.latex import latex

__all__ = ["DEFAULT_BUDGET", "MAX_ORDER", "MAX_SYMBOLIC_OPS", "Analysis", "Stage", "analyze", "max_order"]

#: default time budget (seconds) of the symbolic stage
DEFAULT_BUDGET = 10.0
#: absolute cap on the Lie-derivative order (the rank never needs more than ``n - 1``)
MAX_ORDER = 200
#: operations (as trees) of the symbolic Lie derivatives of one order beyond which the symbolic stage stops
#: (the library's largest, the WRSM's order 4, has about 66,000)
MAX_SYMBOLIC_OPS = 100_000


def max_order(n: int) -> int:
    """Highest ``--order`` accepted for ``n`` states: ``4 n`` (at least 8), at most :data:`MAX_ORDER`."""
    return min(MAX_ORDER, max(4 * n, 8))


@dataclass(frozen=True)
class Stage:
    """One part of the symbolic stage: ``status`` is ``"done"``, ``"skipped"`` (not needed or out of budget)
    or ``"failed"``; ``reason`` says why when it is not done."""

    name: str
    status: str
    reason: str = ""


@dataclass(frozen=True)
class Analysis:
    """Everything ``driveobs analyze`` reports."""

    model: Model
    rows: tuple[Row, ...]
    order: int
    generic: GenericRank
    kernel: GenericKernel | None
    lie: tuple[sp.Expr, ...] | None
    matrix: sp.Matrix | None
    determinant: sp.Expr | None
    determinant_dq: sp.Expr | None
    conditions: tuple[str, ...]
    nonvanishing: tuple[str, ...]
    machine_conditions: tuple[str, ...]
    point: PointRank | None
    partial: bool
    stages: tuple[Stage, ...] = ()
    unknown: tuple[str, ...] = ()
    budget: float = DEFAULT_BUDGET
    cross_check: NumericRank | None = None

    def _kernel_json(self) -> dict[str, object] | None:
        k = self.kernel
        if k is None:
            return None
        unknown = set(self.unknown)
        return {
            "dimension": k.dimension,
            "method": k.method,
            "unobservable_states": [s for s in k.unobservable if s not in unknown],
            "unidentifiable_parameters": [s for s in k.unobservable if s in unknown],
            "identifiable_parameters": [s for s in self.unknown if s not in k.unobservable],
            "basis": [list(b) for b in k.basis],
            "symmetries": list(k.symmetries),
            "identifiable_combinations": list(k.combinations),
        }

    def _cross_check_json(self) -> dict[str, object] | None:
        c = self.cross_check
        if c is None:
            return None
        return {"rank": c.rank, "method": c.method, "digits": c.digits, "tolerance": c.tolerance}

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {
            "model": self.model.name,
            "states": list(self.model.state_names),
            "inputs": list(self.model.input_names),
            "outputs": list(self.model.output_names),
            "n": self.model.n,
            "unknown_parameters": list(self.unknown),
            "order": self.order,
            "rows": [r.label for r in self.rows],
            "rank": self.generic.rank,
            "observable": self.generic.observable,
            "order_needed": self.generic.order,
            "rank_profile": list(self.generic.profile),
            "rank_method": self.generic.method,
            "error_probability": self.generic.error_probability,
            "constant_inputs": self.generic.constant_inputs,
            "rank_cross_check": self._cross_check_json(),
            "kernel": self._kernel_json(),
            "determinant": sp.sstr(self.determinant) if self.determinant is not None else None,
            "determinant_rotor_frame": sp.sstr(self.determinant_dq) if self.determinant_dq is not None else None,
            "conditions": list(self.conditions) + list(self.machine_conditions),
            "nonvanishing_factors": list(self.nonvanishing),
            "symbolic_budget_s": self.budget,
            "symbolic_stages": [{"name": s.name, "status": s.status, "reason": s.reason} for s in self.stages],
        }
        if self.lie is not None:
            out["lie_derivatives"] = [sp.sstr(e) for e in self.lie]
        if self.point is not None:
            p = self.point
            out.update(
                rank_at=p.rank,
                order_at=p.order,
                observable_at=p.observable,
                sigma_min=p.sigma_min,
                sigma_max=p.sigma_max,
                condition_number=p.condition_number if math.isfinite(p.condition_number) else None,
                tolerance=p.tolerance,
                column_scale=list(p.column_scale),
                row_scaling=p.row_scaling,
                rank_profile_at=list(p.profile),
                singular_values=list(p.singular_values),
            )
        return out

    def to_text(self) -> str:
        m = self.model
        g = self.generic
        lines = [
            f"model {m.name}: {m.description}" if m.description else f"model {m.name}",
            f"  states  x = [{', '.join(m.state_names)}]",
            f"  inputs  u = [{', '.join(m.input_names)}]",
            f"  outputs y = [{', '.join(m.output_names)}]",
        ]
        if self.unknown:
            lines.append(f"  unknown parameters (constant states): {', '.join(self.unknown)}")
        lines += [
            f"rows ({'partial' if self.partial else f'full, orders 0..{self.order}'}): "
            + ", ".join(r.label for r in self.rows),
            f"generic rank {g.rank} of {m.n} ({'observable' if g.observable else 'NOT observable'}), "
            f"reached at order {g.order}; rank by order {list(g.profile)}",
            f"  method {g.method}, {'constant' if g.constant_inputs else 'time-varying'} inputs, "
            f"error probability <= {g.error_probability:.1e}"
            + (
                f"; the same rank in {self.cross_check.digits}-digit floating point at a random real point"
                if self.cross_check is not None
                else ""
            ),
        ]
        k = self.kernel
        if k is not None and k.dimension:
            unknown = set(self.unknown)
            states = [s for s in k.unobservable if s not in unknown]
            params = [s for s in k.unobservable if s in unknown]
            lines.append(f"kernel of dimension {k.dimension} ({k.method})")
            if states:
                lines.append(f"unobservable states (nonzero in the kernel at generic points): {', '.join(states)}")
            if params:
                lines.append(f"unidentifiable parameters: {', '.join(params)}")
            for i, b in enumerate(k.basis):
                lines.append(f"  kernel vector {i + 1} involves: {', '.join(b)}")
            for s in k.symmetries:
                lines.append(f"  symmetry: {s}")
            if k.combinations:
                lines.append("  identifiable combinations: " + ", ".join(k.combinations))
        if self.unknown:
            ident = [p for p in self.unknown if k is None or p not in k.unobservable]
            if ident:
                lines.append(f"identifiable parameters: {', '.join(ident)}")
        if self.determinant is not None:
            lines.append(f"determinant: {sp.sstr(self.determinant)}")
        if self.determinant_dq is not None:
            lines.append(f"determinant (rotor frame): {sp.sstr(self.determinant_dq)}")
        if self.conditions:
            lines.append("observability not guaranteed where: " + "; ".join(self.conditions))
        if self.nonvanishing:
            lines.append("factors that cannot vanish: " + "; ".join(self.nonvanishing))
        for c in self.machine_conditions:
            lines.append(f"machine condition: {c}")
        for st in self.stages:
            if st.status != "done":
                lines.append(f"{st.name}: {st.status} ({st.reason})")
        if self.point is not None:
            p = self.point
            lines.append(
                f"at the point: rank {p.rank} of {p.n} ({'observable' if p.observable else 'NOT observable'}), "
                f"reached at order {p.order}; sigma_min {p.sigma_min:.3e}, condition number "
                f"{p.condition_number:.3e} (tolerance {p.tolerance:g}, columns scaled by nominal values, rows "
                f"to unit norm)"
            )
        return "\n".join(lines)

    def to_latex(self) -> str:
        parts = [f"% driveobs analyze {self.model.name}"]
        if self.lie is not None:
            for r, e in zip(self.rows, self.lie):
                parts.append(f"% {r.label}\n\\[ {latex(e)} \\]")
        if self.matrix is not None:
            parts.append(f"\\[ \\mathcal{{O}} = {latex(self.matrix)} \\]")
        if self.determinant is not None:
            parts.append(f"\\[ \\Delta = {latex(self.determinant)} \\]")
        if self.determinant_dq is not None:
            parts.append(f"\\[ \\Delta_{{dq}} = {latex(self.determinant_dq)} \\]")
        for s in self.stages:
            if s.status != "done":
                parts.append(f"% {s.name}: {s.status} ({s.reason})")
        return "\n".join(parts)


# ------------------------------------------------------------------------------------- symbolic stage
def _size(exprs: Sequence[sp.Basic], limit: int) -> int:
    """Operations of ``exprs`` written out as trees (what sympy's algorithms pay for), counted in linear
    time over the distinct subexpressions; the count saturates just above ``limit``."""
    memo: dict[sp.Basic, int] = {}

    def size(e: sp.Basic) -> int:
        # iterative post-order: deep expressions must not overflow Python's stack
        stack: list[tuple[sp.Basic, bool]] = [(e, False)]
        while stack:
            node, ready = stack.pop()
            if node in memo:
                continue
            if ready or not node.args:
                memo[node] = min(limit + 1, 1 + sum(memo[a] for a in node.args))
                continue
            stack.append((node, True))
            stack.extend((a, False) for a in node.args if a not in memo)
        return memo[e]

    return min(limit + 1, sum(size(e) for e in exprs))


def _is_finite_text(text: str) -> bool:
    return re.search(r"\b(zoo|nan|oo)\b", text) is None


@dataclass(frozen=True)
class _Job:
    model: Model
    rows: tuple[Row, ...]
    constant_inputs: bool
    square: bool
    full_rank: bool  # generic rank of the selection == its number of rows
    want_lie: bool
    max_ops: int
    machine_note: str = ""


def _symbolic_stages(job: _Job) -> Iterator[tuple[str, Any]]:
    """The symbolic stage, step by step: ``(name, value)`` items, ``("skipped"|"failed", (name, reason))``."""
    from ..observability.determinant import determinant, rotor_frame_determinant, singular_set
    from ..observability.lie import lie_derivatives
    from ..observability.matrix import observability_matrix

    model = job.model
    K = max(r.order for r in job.rows)
    if job.want_lie or (job.square and job.full_rank):
        previous = 0
        for k in range(K + 1):
            size = _size(list(lie_derivatives(model, k, job.constant_inputs)[k]), job.max_ops)
            # the next order grows by about the same factor as this one: stop before computing it
            guess = size * size // previous if previous and k < K else 0
            if size > job.max_ops or guess > job.max_ops:
                what = f"have more than {job.max_ops}" if size > job.max_ops else f"would have about {guess}"
                yield (
                    "skipped",
                    (
                        "Lie derivatives",
                        f"expression size limit: the Lie derivatives of order {k + (size <= job.max_ops)} {what} "
                        f"operations (limit {job.max_ops} operations)",
                    ),
                )
                return
            previous = max(size, 1)
        obs = observability_matrix(model, job.rows, constant_inputs=job.constant_inputs)
        if job.want_lie:
            yield "lie", (tuple(obs.functions), obs.matrix)
    if not job.square:
        return
    if not job.full_rank:
        yield "determinant", sp.Integer(0)
        yield "skipped", ("determinant", "not computed: the generic rank is below the size of the matrix, so it is 0")
        return
    det = sp.factor(determinant(obs))
    yield "determinant", det
    det_dq = None
    from ..flux import SynchronousFlux

    if isinstance(model.flux, SynchronousFlux) and model.u.rows == model.h.rows:
        try:
            det_dq = rotor_frame_determinant(obs)
            yield "determinant_dq", det_dq
        except AnalysisError as exc:
            yield "skipped", ("rotor-frame determinant", str(exc))
    ss = singular_set(det_dq if det_dq is not None else det, model)
    yield "singular", (ss.conditions + ss.parameter_conditions, tuple(sp.sstr(f) for f, _ in ss.nonvanishing))


def _machine_stages(model: Model, note: str = "") -> Iterator[tuple[str, Any]]:
    """The machine conditions derived from the roles the model declares (paper, sections 3.4 and 4.4)."""
    from ..flux import InductionRoles, SynchronousFlux
    from ..observability import conditions as cond

    roles = model.flux
    lines: list[str] = []
    if roles is None:
        yield (
            "skipped",
            (
                "machine conditions",
                note
                or "the model declares no machine roles (a [flux] table, see driveobs.flux); the determinant and "
                "the generic rank are the answer",
            ),
        )
    elif isinstance(roles, SynchronousFlux):
        try:
            v = cond.observability_vector(model)
            lines.append(
                f"{roles.speed} != omega_O = d/dt atan2(Psi_Oq, Psi_Od), Psi_Od = {sp.sstr(v.psi_Od)}, "
                f"Psi_Oq = {sp.sstr(v.psi_Oq)}"
            )
        except AnalysisError as exc:
            yield "skipped", ("observability vector", str(exc))
    elif isinstance(roles, InductionRoles):
        try:
            ic = cond.induction_conditions(model)
            text = f"omega_s + d/dt arctan(tau_r {roles.speed}) = {sp.sstr(ic.condition)} != 0 (paper eq. cond_obsv_im)"
            try:
                line = cond.unobservability_line(ic)
                text += f"; unobservability line {roles.speed} = {sp.sstr(line.slope)}*T_m"
            except AnalysisError as exc:
                yield "skipped", ("unobservability line", str(exc))
            lines.append(text)
        except AnalysisError as exc:
            yield "skipped", ("induction-machine condition", str(exc))
    yield "machine", tuple(lines)


def _worker(conn: Any, job: _Job) -> None:  # pragma: no cover - runs in the forked worker
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops this worker itself
    stage = "machine conditions"
    try:
        for item in _machine_stages(job.model, job.machine_note):
            conn.send(item)
        stage = "symbolic stage"
        for item in _symbolic_stages(job):
            conn.send(item)
    except RecursionError:
        conn.send(("failed", (stage, "expression too deeply nested for sympy")))
    except DriveObsError as exc:
        conn.send(("failed", (stage, str(exc))))
    except Exception as exc:  # reported to the user as a failed stage, never hidden
        conn.send(("failed", (stage, f"sympy: {type(exc).__name__}: {exc}")))
    conn.send(("end", None))
    conn.close()


def _run_symbolic(job: _Job, budget: float) -> Iterator[tuple[str, Any]]:
    """Run the symbolic stage in a worker process; stop it at ``budget`` seconds."""
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_worker, args=(send, job), daemon=True)  # type: ignore[attr-defined]
    start = time.monotonic()
    proc.start()
    send.close()
    try:
        while True:
            remaining = budget - (time.monotonic() - start)
            if remaining <= 0 or not recv.poll(remaining):
                yield "timeout", None
                return
            try:
                item = recv.recv()
            except EOFError:
                yield "failed", ("symbolic stage", f"the worker process ended unexpectedly (exit code {proc.exitcode})")
                return
            if item[0] == "end":
                return
            yield item
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(5)
        recv.close()


# ------------------------------------------------------------------------------------------- analysis
def analyze(
    model: Model,
    *,
    order: int | None = None,
    rows: str | Sequence[str] | None = None,
    constant_inputs: bool = False,
    at: Mapping[str, float] | None = None,
    symbolic: bool | None = None,
    parameters: str = "generic",
    arithmetic: str = "modp",
    tol: float = 1e-9,
    unknown: Sequence[str] = (),
    budget: float = DEFAULT_BUDGET,
    max_ops: int = MAX_SYMBOLIC_OPS,
) -> Analysis:
    """Observability analysis of ``model``.

    Parameters
    ----------
    model
        The model.
    order
        Highest Lie-derivative order of the full matrix (default ``n - 1``, at most :func:`max_order`).
    rows
        A partial matrix (``"i_sa:0 i_sb:0 i_sa:1"``) instead of the full one.
    constant_inputs
        Inputs constant (no input derivatives).
    at
        A point (every state and input by name; input derivatives default to 0): adds the rank, the
        smallest singular value and the condition number there.
    symbolic
        Print the symbolic Lie derivatives and matrix (default: when the selection is square or of order
        <= 2). The determinant of a square selection is always attempted.
    parameters, arithmetic
        Of the generic rank (see :func:`~driveobs.observability.rank.generic_rank`).
    tol
        Relative singular-value tolerance of the rank at the point.
    unknown
        Parameters treated as unknown constants (states with zero derivative): the report says which of
        them, or which combinations, the outputs identify.
    budget
        Seconds for the symbolic stage (0: skip it); what does not finish in time is reported as skipped.
    max_ops
        Size limit (distinct operations) of the symbolic Lie derivatives of one order.
    """
    if not math.isfinite(budget) or budget < 0:
        raise AnalysisError(f"the symbolic time budget must be a finite number of seconds >= 0, got {budget!r}")
    unknown = tuple(unknown)
    original = model
    model = _augmented(model, unknown)
    if order is not None:
        _check_order(order, model)
    partial = rows is not None
    sel = _selection(model, rows, order)
    K = max(r.order for r in sel)
    g = generic_rank(
        model,
        constant_inputs=constant_inputs,
        rows=sel if partial else None,
        max_order=None if partial else K,
        parameters=parameters,
        arithmetic=arithmetic,
    )
    stages: list[Stage] = []
    check = _cross_check(model, g, sel if partial else None, stages)
    kernel = _kernel(model, g, sel if partial else None, stages)
    point = rank_at(model, at, order=order, rows=sel if partial else None, tol=tol) if at is not None else None

    note = _UNKNOWN_ROLES_NOTE if unknown and original.flux is not None else ""
    sym = _symbolic_stage(model, sel, g, constant_inputs, symbolic, max_ops, budget, note)
    stages[:0] = [st for st in sym.stages if st.status == "done"]
    stages += [st for st in sym.stages if st.status != "done"]
    det, conds = sym.determinant, sym.conditions
    if det is not None:
        det, conds = _check_determinant(det, conds, g, len(sel), parameters, model)
    return Analysis(
        model,
        sel,
        K,
        g,
        kernel,
        sym.lie,
        sym.matrix,
        det,
        sym.determinant_dq,
        conds,
        sym.nonvanishing,
        sym.machine,
        point,
        partial,
        tuple(stages),
        unknown,
        budget,
        check,
    )


#: why the machine conditions are not derived for a model whose parameters became states
_UNKNOWN_ROLES_NOTE = (
    "not derived with --unknown: the unknown parameters become states, and the machine's roles "
    "(its [flux] table) are stated for the machine with known parameters"
)


def _selection(model: Model, rows: str | Sequence[str] | None, order: int | None) -> tuple[Row, ...]:
    """The rows analysed: ``rows`` parsed, or the full matrix up to ``order``; within the order limit."""
    sel = parse_rows(rows, model) if rows is not None else full_rows(model, order)
    K = max(r.order for r in sel)
    limit = max_order(model.n)
    if limit < K:
        raise AnalysisError(f"--rows: the order {K} is above the order limit {limit} for {model.n} states")
    return tuple(sel)


def _augmented(model: Model, unknown: tuple[str, ...]) -> Model:
    """``model`` with the ``unknown`` parameters as constant states (``model`` itself if there are none)."""
    if not unknown:
        return model
    bad = [u for u in unknown if u not in model.parameter_names]
    if bad:
        known = ", ".join(model.parameter_names) or "none"
        raise AnalysisError(f"--unknown {bad[0]!r}: not a parameter of {model.name!r} (parameters: {known})")
    if len(set(unknown)) != len(unknown):
        raise AnalysisError("--unknown: a parameter is named twice")
    # the augmented model is a Model: the state-count limit of driveobs.limits applies to it as well
    return model.augment_parameters(unknown)


def _check_order(order: int, model: Model) -> None:
    if order < 0:
        raise AnalysisError("--order must be >= 0")
    if order > max_order(model.n):
        raise AnalysisError(
            f"--order {order}: above the order limit {max_order(model.n)} for {model.n} states "
            f"(4 n, at most {MAX_ORDER}); the generic rank never needs more than n - 1 = {model.n - 1}"
        )


def _cross_check(model: Model, g: GenericRank, rows: Sequence[Row] | None, stages: list[Stage]) -> NumericRank | None:
    """The generic rank again in floating point at a random real point; a disagreement is an engine error,
    unless the model uses ``abs`` (whose sign region the exact engine draws at random). Appends to ``stages``
    what is skipped or failed."""
    check: NumericRank | None = None
    try:
        check = numeric_rank(model, g, rows=rows)
    except AnalysisError as exc:
        stages.append(Stage("numeric cross-check", "skipped", str(exc)))
    if check is None or check.rank == g.rank:
        return check
    if any(node.kind == "abs" for node in program_for(model).nodes):
        # abs(a) is a different analytic function on each side of a = 0: the ranks may differ by region
        stages.append(
            Stage(
                "numeric cross-check",
                "failed",
                f"rank {check.rank} at a random real point, {g.rank} exact: the model uses abs, whose sign region "
                "the exact engine draws at random; the rank depends on the region",
            )
        )
        return None
    raise AnalysisError(
        f"engine inconsistency on model {model.name!r}: the generic rank is {g.rank} ({g.method}) but "
        f"{check.rank} in {check.digits}-digit floating point at a random real point; an identity between the "
        "model's functions is not seen by the exact engine; please report this model"
    )


def _kernel(model: Model, g: GenericRank, rows: Sequence[Row] | None, stages: list[Stage]) -> GenericKernel | None:
    """The kernel at generic points, or None (and a skipped stage appended to ``stages``) where it cannot be had."""
    try:
        return generic_kernel(model, g, rows=rows)
    except AnalysisError as exc:
        stages.append(Stage("kernel", "skipped", str(exc)))
        return None


@dataclass
class _Symbolic:
    """What the symbolic stage delivered (None or empty where it did not), and its stages: the ``done`` ones
    in the order expected, then those skipped or failed in the order they were reported."""

    lie: tuple[sp.Expr, ...] | None = None
    matrix: sp.Matrix | None = None
    determinant: sp.Expr | None = None
    determinant_dq: sp.Expr | None = None
    conditions: tuple[str, ...] = ()
    nonvanishing: tuple[str, ...] = ()
    machine: tuple[str, ...] = ()
    stages: list[Stage] = field(default_factory=list)


def _symbolic_stage(
    model: Model,
    sel: tuple[Row, ...],
    g: GenericRank,
    constant_inputs: bool,
    symbolic: bool | None,
    max_ops: int,
    budget: float,
    note: str,
) -> _Symbolic:
    """The symbolic stage of :func:`analyze` on the canonical form of ``model``: the Lie derivatives (when
    ``symbolic``, by default for a square selection or one of order <= 2), the determinant of a square
    selection, the machine conditions (``note``: why they are not derived, if so)."""
    square = len(sel) == model.n
    want_lie = symbolic if symbolic is not None else (square or max(r.order for r in sel) <= 2)
    full_rank = g.rank == len(sel)
    return _collect_symbolic(
        lambda: _Job(canonical_model(model), sel, constant_inputs, square, full_rank, want_lie, max_ops, note),
        budget,
        want_lie=want_lie,
        square=square,
    )


def _collect_symbolic(job: Callable[[], _Job], budget: float, *, want_lie: bool, square: bool) -> _Symbolic:
    """Run the symbolic stage (:func:`_run_symbolic`) of the job ``job()`` within ``budget`` seconds and collect
    its items; with a budget of 0 the job is not even built."""
    expected = ["machine conditions"]
    if want_lie:
        expected.insert(0, "Lie derivatives")
    if square:
        expected.insert(len(expected) - 1, "determinant")
    out = _Symbolic()
    if budget == 0:
        out.stages += [Stage(name, "skipped", "symbolic stage not run (time budget 0 s)") for name in expected]
        return out
    done: set[str] = set()
    for kind, value in _run_symbolic(job(), budget):
        if kind == "lie":
            out.lie, out.matrix = value
            done.add("Lie derivatives")
        elif kind == "determinant":
            out.determinant = value
            done.add("determinant")
        elif kind == "determinant_dq":
            out.determinant_dq = value
        elif kind == "singular":
            out.conditions, out.nonvanishing = value
        elif kind == "machine":
            out.machine = value
            done.add("machine conditions")
        elif kind in ("skipped", "failed"):
            name, reason = value
            out.stages.append(Stage(name, kind, reason))
            done.add(name)
        elif kind == "timeout":
            out.stages += [
                Stage(name, "skipped", f"time budget of {budget:g} s used up (raise it with --budget)")
                for name in expected
                if name not in done
            ]
    for name in expected:
        if name in done and not any(s.name == name for s in out.stages):
            out.stages.insert(0, Stage(name, "done"))
    return out


def _check_determinant(
    det: sp.Expr, conds: tuple[str, ...], g: GenericRank, size: int, parameters: str, model: Model
) -> tuple[sp.Expr, tuple[str, ...]]:
    """The determinant must agree with the generic rank; the singular set must be finite."""
    if det == 0:
        conds = ("everywhere (the determinant is identically zero)",)
        if parameters == "generic" and g.rank == size:
            raise AnalysisError(
                f"engine inconsistency on model {model.name!r}: the determinant is identically zero but the generic "
                f"rank is {g.rank} of {size}; please report this model"
            )
    elif parameters == "generic" and g.rank < size:
        raise AnalysisError(
            f"engine inconsistency on model {model.name!r}: the generic rank is {g.rank} of {size} but the "
            f"determinant is not identically zero ({sp.sstr(det)[:200]}); please report this model"
        )
    bad = [c for c in conds if not _is_finite_text(c)]
    if bad:
        raise AnalysisError(
            f"engine inconsistency on model {model.name!r}: the singular set {bad[0]!r} is not finite; please report "
            "this model"
        )
    return det, conds
