"""The discrete extended Kalman filter of the paper's figure ``ekf`` (section 2.1), generic over any model.

For a model ``dx/dt = f(x, u)``, ``y = h(x)`` sampled every ``Ts`` seconds with the inputs held over the
sample (zero-order hold), each step ``k >= 1`` does

* prediction: ``x_k|k-1 = F_d(x_k-1|k-1, u_k-1)`` with the forward-Euler or RK4 transition of
  :mod:`driveobs.kernels`, ``P_k|k-1 = F P_k-1|k-1 F^T + Q_d`` with ``F`` the Jacobian of that transition
  (``I + Ts df/dx`` for Euler, the exact RK4 derivative otherwise);
* correction with ``y_k``: ``H = dh/dx(x_k|k-1)``, ``S = H P H^T + R``, ``K = P H^T S^-1`` (Cholesky
  solve, no matrix inverse), ``x_k|k = x_k|k-1 + K (y_k - h(x_k|k-1))`` and the Joseph form
  ``P_k|k = (I - K H) P_k|k-1 (I - K H)^T + K R K^T``, kept exactly symmetric;
* the filter's self-check: the normalised innovation squared ``nu^T S^-1 nu = |L^-1 nu|^2`` of the
  innovation ``nu = y_k - h(x_k|k-1)``, from the Cholesky factor ``L`` of ``S`` already at hand (a forward
  substitution, ``p^2/2`` flops), returned as :attr:`Estimate.nis` and summarised per window against its
  chi-square bounds by :mod:`driveobs.estimation.consistency`.

Step ``k = 0`` is the correction of the prior ``(x0, P0)`` at ``t[0]`` with ``y[0]``, so ``x_hat[k]`` is the
estimate of ``x(t[k])`` from ``y[0..k]``. ``Q`` is per sample (``q_kind="discrete"``, as in the paper's
figure) or a continuous spectral density (``q_kind="continuous"``, ``Q_d = Q Ts``; see DESIGN.md).

The whole filter loop is compiled with numba, once per model structure, and cached on disk next to the
model's kernels (:func:`driveobs.kernels.load_generated_module`). By default the step is generated as
straight-line scalar code from the model's own expressions (:func:`ekf_module`, ``"unrolled"``): the
structural zeros and ones of ``df/dx`` and ``dh/dx`` drop out of the matrix products, and every quantity
that depends only on the parameters, ``Ts``, ``Q`` and ``R`` is computed once before the time loop. A
fixed loop over the kernels' in-place functions (``"loop"``) serves large models and cross-checks the
generated step. The unrolled step is a printing of :func:`driveobs.estimation.plan.ekf_plan`, the
language-neutral plan that :mod:`driveobs.codegen.ekf` prints as C99 for a controller. Positive
definiteness of ``P`` is checked at every step (the pivots of its LDL^T
factorisation); of ``S``, by its Cholesky factorisation.

The filter runs open loop over recorded arrays (the observer never feeds a controller).
"""

from __future__ import annotations

import hashlib
import math
import re
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from ..errors import EstimationError
from ..frames import wrap_angle
from ..kernels import (
    Kernels,
    SourcePolicy,
    code_printer,
    compile_model,
    load_generated_module,
    module_doc,
    source_digest,
    source_policy,
)
from ..model import Model
from .plan import STATUS_CODES, Assign, Op, ekf_plan

if TYPE_CHECKING:
    import pandas as pd


QKind = Literal["discrete", "continuous"]
Method = Literal["euler", "rk4"]

#: bump when the loop's meaning changes (the text of the loop is part of the key anyway)
EKF_VERSION = "driveobs-ekf-2"

_STATUS = {
    1: "the state estimate became NaN or infinite",
    2: "the covariance P is no longer positive definite",
    3: "the innovation covariance S = H P H^T + R is not positive definite",
}

#: the Cholesky test and the gain solve of the generated filters (the EKF here, the UKF of driveobs.observers.kalman)
CHOLESKY_SOURCE = """
@numba.njit(cache=True, error_model="numpy")
def chol_ok(A, L, n):
    \"\"\"Lower Cholesky factor of the n x n leading block of A into L; False if A is not positive definite.\"\"\"
    for j in range(n):
        s = A[j, j]
        for l in range(j):
            s -= L[j, l] * L[j, l]
        if not (s > 0.0 and s < math.inf):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for l in range(j):
                s -= L[i, l] * L[j, l]
            L[i, j] = s / d
    return True


@numba.njit(cache=True, error_model="numpy")
def gain_rows(A, Ls, K, z, n, ny):
    \"\"\"K = A S^-1 for S = Ls Ls^T (Ls lower Cholesky), row by row: Ls z = A[i], Ls^T K[i] = z.\"\"\"
    for i in range(n):
        for r in range(ny):
            s = A[i, r]
            for c in range(r):
                s -= Ls[r, c] * z[c]
            z[r] = s / Ls[r, r]
        for r in range(ny - 1, -1, -1):
            s = z[r]
            for c in range(r + 1, ny):
                s -= Ls[c, r] * K[i, c]
            K[i, r] = s / Ls[r, r]


"""

_GENERIC = (
    CHOLESKY_SOURCE
    + """
@numba.njit(cache=True, error_model="numpy")
def abt_into(A, B, out):
    \"\"\"out = A B^T for A (r, l), B (c, l), out (r, c).\"\"\"
    for i in range(A.shape[0]):
        for j in range(B.shape[0]):
            s = 0.0
            for l in range(A.shape[1]):
                s += A[i, l] * B[j, l]
            out[i, j] = s


@numba.njit(cache=True, error_model="numpy")
def sym_abt_plus_into(A, B, C, out):
    \"\"\"out = C + A B^T for a product known to be symmetric: the upper triangle, mirrored.\"\"\"
    for i in range(A.shape[0]):
        for j in range(i, B.shape[0]):
            s = C[i, j]
            for l in range(A.shape[1]):
                s += A[i, l] * B[j, l]
            out[i, j] = s
            out[j, i] = s


@numba.njit(cache=True, error_model="numpy")
def ekf_filter_generic(u, y, x0, P0, Qd, R, p, dt, rk4, every, x_out, Pd_out, nis_out):
    \"\"\"Run the EKF over y (nsteps, NY) with inputs u (nsteps, M); returns (status, step).

    Stores x, diag(P) and the normalised innovation squared e^T S^-1 e of every ``every``-th step in x_out,
    Pd_out, nis_out; status 0 and step nsteps on success.
    \"\"\"
    nsteps = y.shape[0]
    x = np.empty(N)
    P = np.empty((N, N))
    for i in range(N):
        x[i] = x0[i]
        for j in range(N):
            P[i, j] = P0[i, j]
    xp = np.empty(N)
    F = np.empty((N, N))
    T = np.empty((N, N))
    Pp = np.empty((N, N))
    C = np.empty((N, N))
    Lp = np.empty((N, N))
    hx = np.empty(NY)
    e = np.empty(NY)
    z = np.empty(NY)
    H = np.empty((NY, N))
    PHt = np.empty((N, NY))
    K = np.empty((N, NY))
    KR = np.empty((N, NY))
    D = np.empty((N, NY))
    S = np.empty((NY, NY))
    Ls = np.empty((NY, NY))
    wv = np.empty((2, N))
    wm = np.empty((3, N, N))
    for k in range(nsteps):
        # prediction
        if k == 0:
            for i in range(N):
                xp[i] = x[i]
                for j in range(N):
                    Pp[i, j] = P[i, j]
        else:
            if rk4:
                stepjac_rk4_into(x, u[k - 1], p, dt, xp, F, wv, wm)
            else:
                stepjac_euler_into(x, u[k - 1], p, dt, xp, F, wv)
            abt_into(F, P, T)  # T = F P (P is exactly symmetric)
            sym_abt_plus_into(T, F, Qd, Pp)  # Pp = T F^T + Qd
        for i in range(N):
            if not math.isfinite(xp[i]):
                return STATE_NOT_FINITE, k
        # correction
        hj_into(xp, p, hx, H)
        abt_into(Pp, H, PHt)  # PHt = Pp H^T
        sym_abt_plus_into(H, PHt.T, R, S)  # S = H PHt + R
        if not chol_ok(S, Ls, NY):
            return S_NOT_PD, k
        gain_rows(PHt, Ls, K, z, N, NY)  # K = PHt S^-1
        nis = 0.0
        for r in range(NY):
            e[r] = y[k, r] - hx[r]
        for r in range(NY):  # NIS = |Ls^-1 e|^2
            s = e[r]
            for c in range(r):
                s -= Ls[r, c] * z[c]
            z[r] = s / Ls[r, r]
            nis += z[r] * z[r]
        for i in range(N):
            s = xp[i]
            for r in range(NY):
                s += K[i, r] * e[r]
            x[i] = s
        # Joseph form P = (I - K H) Pp (I - K H)^T + K R K^T, evaluated as
        # C = (I - K H) Pp = Pp - K PHt^T, D = C H^T, P = C - D K^T + (K R) K^T (upper triangle, mirrored)
        for i in range(N):
            for j in range(N):
                s = Pp[i, j]
                for r in range(NY):
                    s -= K[i, r] * PHt[j, r]
                C[i, j] = s
        for i in range(N):
            for r in range(NY):
                s = 0.0
                t = 0.0
                for l in range(N):
                    s += C[i, l] * H[r, l]
                for c in range(NY):
                    t += K[i, c] * R[c, r]
                D[i, r] = s
                KR[i, r] = t
        for i in range(N):
            for j in range(i, N):
                s = C[i, j]
                for r in range(NY):
                    s += (KR[i, r] - D[i, r]) * K[j, r]
                P[i, j] = s
                P[j, i] = s
        for i in range(N):
            if not math.isfinite(x[i]):
                return STATE_NOT_FINITE, k
        if not chol_ok(P, Lp, N):
            return P_NOT_PD, k
        if k % every == 0:
            row = k // every
            for i in range(N):
                x_out[row, i] = x[i]
                Pd_out[row, i] = P[i, i]
            nis_out[row] = nis
    return OK, nsteps


@numba.njit(cache=True, error_model="numpy")
def ekf_filter_euler(u, y, x0, P0, Qd, R, p, dt, every, x_out, Pd_out, nis_out):
    return ekf_filter_generic(u, y, x0, P0, Qd, R, p, dt, False, every, x_out, Pd_out, nis_out)


@numba.njit(cache=True, error_model="numpy")
def ekf_filter_rk4(u, y, x0, P0, Qd, R, p, dt, every, x_out, Pd_out, nis_out):
    return ekf_filter_generic(u, y, x0, P0, Qd, R, p, dt, True, every, x_out, Pd_out, nis_out)
"""
)

_BATCH_ONE = """

@numba.njit(cache=True, error_model="numpy"{options})
def ekf_batch_{kind}_{{m}}(u, y, x0s, P0s, Qds, Rs, ps, dt, every, x_out, Pd_out, nis_out, status, where):
    \"\"\"{doc}\"\"\"
    for b in {loop}(x0s.shape[0]):
        i = np.int64(b)
        st, kk = ekf_filter_{{m}}(
            u[min(i, u.shape[0] - 1)], y[min(i, y.shape[0] - 1)], x0s[i], P0s[min(i, P0s.shape[0] - 1)],
            Qds[min(i, Qds.shape[0] - 1)], Rs[min(i, Rs.shape[0] - 1)], ps[min(i, ps.shape[0] - 1)],
            dt, every, x_out[i], Pd_out[i], nis_out[i],
        )
        status[i] = st
        where[i] = kk
"""
#: the batch loops over ``ekf_filter_{m}``: one after the other, and spread over threads
_BATCH = _BATCH_ONE.format(
    options="",
    kind="serial",
    doc="Filters b = 0..B-1 one after the other; arguments with a leading dimension 1 are shared.",
    loop="range",
) + _BATCH_ONE.format(
    options=", parallel=True",
    kind="parallel",
    doc="As ekf_batch_serial_{m}, the filters spread over threads (numba.prange).",
    loop="numba.prange",
)

_STATUS_CODES = "".join(f"{name} = {code}\n" for name, code in STATUS_CODES.items())

#: above this many states the filter loop is not unrolled (code size grows as n^3)
UNROLL_MAX_STATES = 12


def _unrolled_doc(method: str) -> str:
    """Docstring of a generated ``ekf_filter_<method>`` (fixed text: no name of the model enters the source)."""
    return f"EKF (figure ekf of the paper), {method} prediction, unrolled; see driveobs/estimation/ekf.py."


def _python_ops(pr: Any, ops: Sequence[Op]) -> list[str]:
    """Python lines of a plan's operations (a failed check returns its status and the step ``_k``)."""
    lines: list[str] = []
    for op in ops:
        if isinstance(op, Assign):
            lines.append(f"{pr.doprint(op.target)} = {pr.doprint(op.expr)}")
            continue
        if op.kind == "positive":
            (d,) = (pr.doprint(v) for v in op.values)
            # one branch per check ("&", not "and": each short-circuit is one more block for numba to compile)
            lines.append(f"if not (({d} > 0.0) & ({d} < math.inf)):")
        else:
            lines.append(f"if not ({' & '.join(f'math.isfinite({pr.doprint(v)})' for v in op.values)}):")
        lines.append(f"    return {op.status}, _k")
    return lines


def _unrolled_filter(model: Model, method: str) -> str:
    """Source of ``ekf_filter_<method>``: the whole EKF step (:func:`~driveobs.estimation.plan.ekf_plan`) as
    straight-line scalar numba code for ``model``."""
    plan = ekf_plan(model, method)
    m = plan.model
    pr, names = code_printer(m)
    n, ny, upper = plan.n, plan.ny, plan.upper
    lines = [
        "",
        "",
        '@numba.njit(cache=True, error_model="numpy")',
        f"def ekf_filter_{method}(_a_u, _a_y, _a_x0, _a_P0, _a_Q, _a_R, _a_p, _dt, _a_every, _a_xout, _a_pdout, "
        "_a_nis):",
        f'    """{_unrolled_doc(method)}"""',
    ]
    lines += [f"    {names[v]} = _a_p[{i}]" for i, v in enumerate(m.parameter_names)]
    lines += [f"    _Q{i}_{j} = _a_Q[{i}, {j}]" for i, j in upper]
    lines += [f"    _R{i}_{j} = _a_R[{i}, {j}]" for i in range(ny) for j in range(i, ny)]
    lines += [f"    {line}" for line in _python_ops(pr, plan.pre)]
    lines += [f"    {names[v]} = _a_x0[{i}]" for i, v in enumerate(m.state_names)]
    lines += [f"    _P{i}_{j} = _a_P0[{i}, {j}]" for i, j in upper]
    lines += [
        "    _nsteps = _a_y.shape[0]",
        "    for _k in range(_nsteps):",
        "        if _k == 0:",
    ]
    lines += [f"            _xp{i} = {names[v]}" for i, v in enumerate(m.state_names)]
    lines += [f"            _Pp{i}_{j} = _P{i}_{j}" for i, j in upper]
    lines += ["        else:"]
    lines += [f"            {names[v]} = _a_u[_k - 1, {i}]" for i, v in enumerate(m.input_names)]
    lines += [f"            {line}" for line in _python_ops(pr, plan.predict)]
    lines += [f"        {line}" for line in _python_ops(pr, [plan.predicted_finite])]
    lines += [f"        _y{r} = _a_y[_k, {r}]" for r in range(ny)]
    lines += [f"        {line}" for line in _python_ops(pr, plan.correct)]
    lines += ["        if _k % _a_every == 0:", "            _row = _k // _a_every"]
    lines += [f"            _a_xout[_row, {i}] = {names[v]}" for i, v in enumerate(m.state_names)]
    lines += [f"            _a_pdout[_row, {i}] = _P{i}_{i}" for i in range(n)]
    lines += ["            _a_nis[_row] = _nis"]
    lines += ["    return OK, _nsteps"]
    return "\n".join(lines) + "\n"


Implementation = Literal["auto", "unrolled", "loop"]
_METHODS = ("euler", "rk4")
_EKF_MODULES: dict[tuple[str, str, str], ModuleType] = {}
_EKF_LOCK = threading.Lock()


class EKFModule:
    """The compiled EKF loops of one model and implementation (see :func:`ekf_module`).

    One generated module per prediction method ``m`` (``euler``, ``rk4``), generated, written to the cache
    and imported on the first use of one of its functions ``ekf_filter_<m>``, ``ekf_batch_serial_<m>``,
    ``ekf_batch_parallel_<m>`` (attributes of this object): a program that filters with the Euler
    prediction never generates nor compiles the RK4 one.
    """

    def __init__(self, kernels: Kernels, implementation: str) -> None:
        self.kernels = kernels
        self.implementation = implementation

    def method_module(self, method: str) -> ModuleType:
        """The generated module of ``method`` (generated and imported on first use)."""
        if method not in _METHODS:
            raise EstimationError(f"method must be 'euler' or 'rk4', got {method!r}")
        return _method_module(self.kernels, self.implementation, method)

    def __getattr__(self, name: str) -> Any:
        prefix, _, method = name.rpartition("_")
        if prefix not in ("ekf_filter", "ekf_batch_serial", "ekf_batch_parallel") or method not in _METHODS:
            raise AttributeError(name)
        return getattr(self.method_module(method), name)


def ekf_module(kernels: Kernels, implementation: Implementation = "auto") -> EKFModule:
    """The compiled EKF loops for the model of ``kernels`` (generated, cached on disk, memoised).

    ``implementation``: ``"unrolled"`` generates the whole step as straight-line scalar code from the
    model's expressions (structural zeros of the Jacobians skipped, constant subexpressions hoisted out of
    the time loop); ``"loop"`` is one fixed loop over the kernels' in-place functions; ``"auto"`` unrolls
    up to :data:`UNROLL_MAX_STATES` states. Both give the same filter to rounding.

    Functions: ``ekf_filter_<m>(u, y, x0, P0, Qd, R, p, dt, every, x_out, Pd_out, nis_out) -> (status, step)``
    and ``ekf_batch_serial_<m>`` / ``ekf_batch_parallel_<m>`` (leading filter dimension, plus ``status`` and
    ``where`` outputs) for ``m`` in ``euler``, ``rk4``; each method's module is generated on first use
    (:class:`EKFModule`).
    """
    impl = implementation
    if impl == "auto":
        impl = "unrolled" if kernels.n <= UNROLL_MAX_STATES else "loop"
    if impl not in ("unrolled", "loop"):
        raise EstimationError(f"implementation must be 'auto', 'unrolled' or 'loop', got {implementation!r}")
    return EKFModule(kernels, impl)


def _method_module(kernels: Kernels, impl: str, method: str) -> ModuleType:
    """The generated EKF module of one model, implementation and prediction method (memoised, cached)."""
    with _EKF_LOCK:
        module = _EKF_MODULES.get((kernels.key, impl, method))
        if module is None:
            key = hashlib.sha256(
                "\n".join([kernels.key, EKF_VERSION, source_digest(__file__), impl, method]).encode("utf-8")
            ).hexdigest()
            safe = re.sub(r"[^A-Za-z0-9_]", "_", kernels.model.name)[:30]
            name = f"driveobs_ekf_{safe}_{impl}_{method}_{key[:20]}"
            doc = module_doc(f"EKF ({impl}, {method} prediction) of one model", EKF_VERSION, key)
            batch = _BATCH.format(m=method)
            imported = ["N", "NY", "hj_into", "stepjac_euler_into", "stepjac_rk4_into"]

            def source() -> str:
                head = f'"""{doc}"""\nimport math\n\nimport numba\nimport numpy as np\n\n'
                if impl == "loop":
                    head += f"from {kernels.module_name} import {', '.join(imported)}\n"
                    body = _GENERIC
                else:
                    body = _unrolled_filter(kernels.model, method)
                return head + "\n" + _STATUS_CODES + body + batch

            def policy() -> SourcePolicy:
                """What the generated module may contain: the templates, the model's checked identifiers,
                fixed text (built only when the module is generated)."""
                _, names = code_printer(kernels.model.expand_derived())
                return source_policy(
                    [_GENERIC, _STATUS_CODES, batch],
                    identifiers=[*names.values(), *imported, f"ekf_filter_{method}"],
                    strings=[doc, _unrolled_doc(method)],
                    modules=[kernels.module_name] if impl == "loop" else [],
                )

            module = load_generated_module(name, source, key=key, policy=policy)
            _EKF_MODULES[(kernels.key, impl, method)] = module
        return module


# ---------------------------------------------------------------------------------------------- config
def _spd(name: str, value: Any, *, size: int | None = None) -> np.ndarray:
    """``value`` as a symmetric positive definite float matrix (a vector is its diagonal, a number a 1 x 1
    matrix); errors name it."""
    a = np.array(value, dtype=float)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    if a.ndim == 1:
        a = np.diag(a)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise EstimationError(f"{name} must be a square matrix (or the vector of its diagonal), got shape {a.shape}")
    if size is not None and a.shape[0] != size:
        raise EstimationError(f"{name} must be {size} x {size}, got {a.shape[0]} x {a.shape[1]}")
    if not np.all(np.isfinite(a)):
        raise EstimationError(f"{name} has NaN or infinite entries")
    scale = float(np.max(np.abs(a))) if a.size else 0.0
    if not np.allclose(a, a.T, rtol=1e-12, atol=1e-14 * scale):
        raise EstimationError(f"{name} is not symmetric")
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        eig = float(np.min(np.linalg.eigvalsh(a))) if a.size else math.nan
        raise EstimationError(f"{name} is not positive definite (smallest eigenvalue {eig:.3g})") from None
    a = 0.5 * (a + a.T)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False, init=False)
class EKFConfig:
    """Tuning and set-up of one EKF (the paper's figure ``ekf``).

    Matrices may be given as array-likes (a vector is the diagonal of the matrix); they are stored as
    read-only float arrays after the checks (symmetric, positive definite, finite, consistent sizes).

    Attributes
    ----------
    Q
        Process noise covariance, ``(n, n)`` symmetric positive definite. Per sample if
        ``q_kind == "discrete"`` (the paper's convention), a spectral density if ``"continuous"``
        (``Q_d = Q Ts``). Units: state units squared (per sample, or per second).
    R
        Measurement noise covariance ``(ny, ny)``, in output units squared.
    P0
        Initial estimation-error covariance ``(n, n)``.
    x0
        Initial state estimate ``(n,)`` in SI units.
    Ts
        Sample time in s (the time step of the recording).
    q_kind
        ``"discrete"`` or ``"continuous"``.
    method
        Discretisation of the prediction: ``"euler"`` (forward Euler, ``F = I + Ts df/dx``) or ``"rk4"``.
    label
        Name of the filter (e.g. ``"with-speed"``); used in messages and result folders.
    """

    Q: np.ndarray
    R: np.ndarray
    P0: np.ndarray
    x0: np.ndarray
    Ts: float
    q_kind: QKind
    method: Method
    label: str

    def __init__(
        self,
        Q: npt.ArrayLike,
        R: npt.ArrayLike,
        P0: npt.ArrayLike,
        x0: npt.ArrayLike,
        Ts: float,
        q_kind: QKind = "discrete",
        method: Method = "euler",
        label: str = "ekf",
    ) -> None:
        where = f"EKF {label!r}"
        object.__setattr__(self, "label", str(label))
        if q_kind not in ("discrete", "continuous"):
            raise EstimationError(f"{where}: q_kind must be 'discrete' or 'continuous', got {q_kind!r}")
        if method not in ("euler", "rk4"):
            raise EstimationError(f"{where}: method must be 'euler' or 'rk4', got {method!r}")
        object.__setattr__(self, "q_kind", q_kind)
        object.__setattr__(self, "method", method)
        try:
            ts = float(Ts)
        except (TypeError, ValueError):
            ts = math.nan
        if not (math.isfinite(ts) and ts > 0):
            raise EstimationError(f"{where}: the sample time Ts must be a positive number of seconds, got {Ts!r}")
        object.__setattr__(self, "Ts", ts)
        try:
            object.__setattr__(self, "Q", _spd("Q", Q))
            object.__setattr__(self, "R", _spd("R", R))
            object.__setattr__(self, "P0", _spd("P0", P0))
        except EstimationError as exc:
            raise EstimationError(f"{where}: {exc}") from None
        x0 = np.array(x0, dtype=float)
        if x0.ndim != 1:
            raise EstimationError(f"{where}: x0 must be a vector, got shape {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise EstimationError(f"{where}: x0 has NaN or infinite entries")
        x0.setflags(write=False)
        object.__setattr__(self, "x0", x0)
        n = x0.shape[0]
        for name in ("Q", "P0"):
            mat = getattr(self, name)
            if mat.shape != (n, n):
                raise EstimationError(f"{where}: {name} must be {n} x {n} like x0, got {mat.shape[0]} x {mat.shape[1]}")

    @property
    def Q_discrete(self) -> np.ndarray:
        """The per-sample process noise covariance ``Q_d`` (``Q`` or ``Q Ts``)."""
        return self.Q * self.Ts if self.q_kind == "continuous" else self.Q

    def check(self, kernels: Kernels) -> None:
        """Check the sizes against a model; errors name the matrix."""
        where = f"EKF {self.label!r} for model {kernels.model.name!r}"
        n, ny = kernels.n, kernels.ny
        if self.x0.shape[0] != n:
            raise EstimationError(f"{where}: x0 has {self.x0.shape[0]} entries, the model has {n} states")
        for name, size in (("Q", n), ("P0", n), ("R", ny)):
            mat = getattr(self, name)
            if mat.shape != (size, size):
                what = "states" if name != "R" else "outputs"
                raise EstimationError(
                    f"{where}: {name} must be {size} x {size} (the model has {size} {what}), "
                    f"got {mat.shape[0]} x {mat.shape[1]}"
                )


# ---------------------------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class Estimate:
    """The output of one EKF run.

    Attributes
    ----------
    t
        Sample times ``(N,)`` in s.
    x_hat
        Corrected state estimates ``x_k|k`` ``(N, n)`` in SI units.
    P_diag
        Diagonal of ``P_k|k`` ``(N, n)`` (variances, state units squared).
    state_names
        State names, the columns of ``x_hat``.
    label
        The filter's label.
    angle
        For each state, whether it is an angle (wrapped when compared).
    nis
        Normalised innovation squared ``nu_k^T S_k^-1 nu_k`` ``(N,)`` of every correction, with the innovation
        ``nu_k = y_k - h(x_k|k-1)`` and ``S_k = H P_k|k-1 H^T + R``: chi-square with ``p`` degrees of freedom
        (``p = len(output_names)``) when the model and ``R`` fit the data (see
        :mod:`driveobs.estimation.consistency`); empty when not computed.
    output_names
        The measured outputs (the innovation's components).
    """

    t: np.ndarray
    x_hat: np.ndarray
    P_diag: np.ndarray
    state_names: tuple[str, ...]
    label: str = "ekf"
    angle: tuple[bool, ...] = field(default=())
    nis: np.ndarray = field(default_factory=lambda: np.empty(0))
    output_names: tuple[str, ...] = field(default=())

    def state(self, name: str) -> np.ndarray:
        """The estimate of one state."""
        try:
            return self.x_hat[:, self.state_names.index(name)]
        except ValueError:
            raise EstimationError(f"estimate {self.label!r} has no state {name!r}") from None

    def error(self, x_true: np.ndarray) -> np.ndarray:
        """``x_hat - x_true`` ``(N, n)`` with angle states wrapped to (-pi, pi]."""
        x_true = np.asarray(x_true, dtype=float)
        if x_true.shape != self.x_hat.shape:
            raise EstimationError(f"true states have shape {x_true.shape}, the estimate {self.x_hat.shape}")
        err = self.x_hat - x_true
        for j, is_angle in enumerate(self.angle):
            if is_angle:
                err[:, j] = wrap_angle(err[:, j])
        return err

    def to_frame(self) -> pd.DataFrame:
        """A DataFrame with ``t``, every state under its name and ``P_<state>`` for its variance."""
        import pandas as pd

        data: dict[str, np.ndarray] = {"t": self.t}
        for j, name in enumerate(self.state_names):
            data[name] = self.x_hat[:, j]
        for j, name in enumerate(self.state_names):
            data[f"P_{name}"] = self.P_diag[:, j]
        return pd.DataFrame(data)


@dataclass(frozen=True, eq=False)
class BatchEstimate:
    """The output of :func:`run_ekf_batch`.

    Attributes
    ----------
    t
        Stored sample times ``(N_s,)`` in s (every ``every``-th sample).
    x_hat, P_diag
        ``(B, N_s, n)``: estimates and variances of each filter; NaN after a filter diverged.
    state_names
        State names.
    diverged_at
        ``(B,)``: the step at which each filter diverged, -1 if it did not.
    nis
        ``(B, N_s)``: normalised innovation squared at the stored samples (see :class:`Estimate`); NaN after a
        filter diverged.
    """

    t: np.ndarray
    x_hat: np.ndarray
    P_diag: np.ndarray
    state_names: tuple[str, ...]
    diverged_at: np.ndarray
    nis: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))


# ---------------------------------------------------------------------------------------------- running
def _kernels(model_or_kernels: Model | Kernels) -> Kernels:
    if isinstance(model_or_kernels, Kernels):
        return model_or_kernels
    if isinstance(model_or_kernels, Model):
        return compile_model(model_or_kernels)
    raise TypeError(f"expected a Model or Kernels, got {type(model_or_kernels).__name__}")


def _signals(
    where: str, k: Kernels, t: Any, u: Any, y: Any, Ts: float, *, batch: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated float arrays ``t (N,)``, ``u (.., N, m)``, ``y (.., N, ny)``; the time step must be ``Ts``."""
    tt = np.ascontiguousarray(t, dtype=float)
    if tt.ndim != 1 or tt.shape[0] < 1:
        raise EstimationError(f"{where}: t must be a non-empty vector, got shape {tt.shape}")
    n_t = tt.shape[0]
    uu = np.ascontiguousarray(u, dtype=float)
    yy = np.ascontiguousarray(y, dtype=float)
    if k.m == 0 and uu.size == 0:
        uu = np.zeros((n_t, 0))
    if k.m == 1 and uu.ndim == 1:
        uu = uu[:, None]
    if k.ny == 1 and yy.ndim == 1:
        yy = yy[:, None]
    for name, arr, width, what in (("u", uu, k.m, "inputs"), ("y", yy, k.ny, "outputs")):
        ok_dims = (2, 3) if batch else (2,)
        if arr.ndim not in ok_dims or arr.shape[-2:] != (n_t, width):
            shape = f"(N, {width})" if not batch else f"(N, {width}) or (B, N, {width})"
            raise EstimationError(
                f"{where}: {name} must have shape {shape} with N = len(t) = {n_t} and {width} {what} "
                f"({', '.join(k.input_names if name == 'u' else k.output_names) or 'none'}), got {arr.shape}"
            )
        if np.isfinite(np.sum(arr)):  # NaN and inf propagate through the sum: all entries are finite
            continue
        bad = ~np.isfinite(arr)
        if bad.any():
            idx = np.argwhere(bad)[0]
            step = int(idx[-2])
            raise EstimationError(f"{where}: {name} is NaN or infinite at step {step} (t = {tt[step]:.6g} s)")
    if not np.all(np.isfinite(tt)):
        raise EstimationError(f"{where}: t has NaN or infinite entries")
    if n_t > 1:
        dev = np.diff(tt)  # |diff - Ts| in place: no extra (N,) temporaries
        np.subtract(dev, Ts, out=dev)
        np.abs(dev, out=dev)
        worst = int(np.argmax(dev))
        if dev[worst] > 1e-6 * Ts:
            raise EstimationError(
                f"{where}: the samples must be Ts = {Ts:.6g} s apart; t[{worst + 1}] - t[{worst}] = "
                f"{tt[worst + 1] - tt[worst]:.6g} s"
            )
    if uu.ndim == 2:
        uu = uu[None]
    if yy.ndim == 2:
        yy = yy[None]
    # numba compiles read-only arrays (e.g. from pandas) as another type: hand it writable ones
    uu = uu if uu.flags.writeable else uu.copy()
    yy = yy if yy.flags.writeable else yy.copy()
    return tt, uu, yy


def _params(where: str, k: Kernels, params: Any, *, batch: bool = False) -> np.ndarray:
    p = np.array(k.params if params is None else params, dtype=float)
    n_p = len(k.parameter_names)
    ok = p.shape == (n_p,) or (batch and p.ndim == 2 and p.shape[1] == n_p)
    if not ok:
        raise EstimationError(
            f"{where}: params must have shape ({n_p},){' or (B, ' + str(n_p) + ')' if batch else ''} "
            f"(in the order {', '.join(k.parameter_names) or 'none'}), got {p.shape}"
        )
    if not np.all(np.isfinite(p)):
        raise EstimationError(f"{where}: params has NaN or infinite entries")
    return np.ascontiguousarray(p.reshape(-1, n_p) if p.ndim == 2 else p, dtype=float)


def _raise_divergence(where: str, status: int, step: int, t: np.ndarray) -> None:
    raise EstimationError(f"{where} diverged at step {step} (t = {t[step]:.6g} s): {_STATUS[status]}")


def run_ekf(
    model_or_kernels: Model | Kernels,
    t: Any,
    u: Any,
    y: Any,
    config: EKFConfig,
    *,
    params: Any = None,
    implementation: Implementation = "auto",
) -> Estimate:
    """Run the EKF of the paper's figure ``ekf`` over recorded signals.

    Parameters
    ----------
    model_or_kernels
        The observer's model (or its compiled kernels).
    t
        Sample times ``(N,)`` in s, ``config.Ts`` apart.
    u
        Inputs ``(N, m)``; ``u[k]`` is held over ``[t[k], t[k+1])`` (zero-order hold).
    y
        Measurements ``(N, ny)``; ``y[k]`` is taken at ``t[k]``.
    config
        Tuning, initial state and discretisation.
    params
        Parameter values of the observer's model ``(np,)`` (default: the model's), e.g. detuned values.
    implementation
        Generated code of the loop, see :func:`ekf_module` (the default is the fast one).

    Returns
    -------
    Estimate
        ``x_k|k`` and ``diag(P_k|k)`` at every sample.

    Raises
    ------
    EstimationError
        On inconsistent shapes, or when the filter diverges (the message names the step and the time).
    """
    k = _kernels(model_or_kernels)
    where = f"EKF {config.label!r}"
    config.check(k)
    tt, uu, yy = _signals(where, k, t, u, y, config.Ts)
    p = _params(where, k, params)
    mod = ekf_module(k, implementation)
    n_t = tt.shape[0]
    x_out = np.empty((n_t, k.n))
    pd_out = np.empty((n_t, k.n))
    nis = np.empty(n_t)
    fn = getattr(mod, f"ekf_filter_{config.method}")
    # writable copies: numba types read-only arrays apart (another compilation)
    status, step = fn(
        uu[0],
        yy[0],
        config.x0.copy(),
        config.P0.copy(),
        config.Q_discrete.copy(),
        config.R.copy(),
        p,
        config.Ts,
        1,
        x_out,
        pd_out,
        nis,
    )
    if status:
        _raise_divergence(where, int(status), int(step), tt)
    return Estimate(
        t=tt,
        x_hat=x_out,
        P_diag=pd_out,
        state_names=k.state_names,
        label=config.label,
        angle=tuple(v.angle for v in k.model.states),
        nis=nis,
        output_names=tuple(k.output_names),
    )


def _stack(where: str, name: str, value: Any, base: np.ndarray, size: int, spd: bool) -> np.ndarray:
    """``value`` (or ``base``) as an array with a leading filter dimension (1 when shared)."""
    if value is None:
        return base[None].copy()
    a = np.array(value, dtype=float)
    if spd:
        if a.ndim == 2:
            return np.ascontiguousarray(_spd_named(where, name, a, size)[None])
        if a.ndim != 3:
            raise EstimationError(f"{where}: {name} must be ({size}, {size}) or (B, {size}, {size}), got {a.shape}")
        mats = [_spd_named(where, f"{name}[{b}]", a[b], size) for b in range(a.shape[0])]
        return np.ascontiguousarray(np.stack(mats))
    if a.ndim == 1 and a.shape[0] == size:
        return np.ascontiguousarray(a[None])
    if a.ndim != 2 or a.shape[1] != size:
        raise EstimationError(f"{where}: {name} must be ({size},) or (B, {size}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise EstimationError(f"{where}: {name} has NaN or infinite entries")
    return np.ascontiguousarray(a)


def _spd_named(where: str, name: str, a: np.ndarray, size: int) -> np.ndarray:
    try:
        return _spd(name, a, size=size)
    except EstimationError as exc:
        raise EstimationError(f"{where}: {exc}") from None


def _batch_arguments(
    where: str, k: Kernels, config: EKFConfig, x0: Any, P0: Any, Q: Any, R: Any, params: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The per-filter ``x0, P0, Q_d, R, params`` of :func:`run_ekf_batch`, each with a leading filter dimension."""
    x0s = _stack(where, "x0", x0, config.x0, k.n, spd=False)
    P0s = _stack(where, "P0", P0, config.P0, k.n, spd=True)
    Qs = _stack(where, "Q", Q, config.Q, k.n, spd=True)
    if config.q_kind == "continuous":
        Qs = Qs * config.Ts
    Rs = _stack(where, "R", R, config.R, k.ny, spd=True)
    ps = _params(where, k, params, batch=True)
    ps = ps[None] if ps.ndim == 1 else ps
    return x0s, P0s, Qs, Rs, ps


def _filter_count(where: str, arrays: dict[str, np.ndarray]) -> int:
    """The number of filters ``B``: the leading dimension of every per-filter array that is not 1 (shared)."""
    sizes = {name: a.shape[0] for name, a in arrays.items()}
    counts = {b for b in sizes.values() if b != 1}
    if len(counts) > 1:
        detail = ", ".join(f"{name}: {b}" for name, b in sizes.items() if b != 1)
        raise EstimationError(f"{where}: the per-filter arguments disagree on the number of filters ({detail})")
    return counts.pop() if counts else 1


def run_ekf_batch(
    model_or_kernels: Model | Kernels,
    t: Any,
    u: Any,
    y: Any,
    config: EKFConfig,
    *,
    x0: Any = None,
    P0: Any = None,
    Q: Any = None,
    R: Any = None,
    params: Any = None,
    every: int = 1,
    parallel: bool = True,
    on_divergence: Literal["raise", "mark"] = "raise",
    implementation: Implementation = "auto",
) -> BatchEstimate:
    """Run many EKFs over the same time grid, e.g. for Monte-Carlo work.

    Every per-filter argument has a leading dimension ``B`` (the number of filters) or is shared; a value
    not given comes from ``config``. ``Q`` follows ``config.q_kind``.

    Parameters
    ----------
    model_or_kernels
        The observer's model (or its kernels).
    t
        Sample times ``(N,)`` in s, ``config.Ts`` apart.
    u, y
        ``(N, m)``/``(N, ny)`` shared by all filters, or ``(B, N, m)``/``(B, N, ny)`` (e.g. one noise
        realisation per filter).
    config
        Defaults for ``x0``, ``P0``, ``Q``, ``R``, and the sample time, ``q_kind`` and ``method``.
    x0
        ``(B, n)`` or ``(n,)``.
    P0, Q
        ``(B, n, n)`` or ``(n, n)``.
    R
        ``(B, ny, ny)`` or ``(ny, ny)``.
    params
        ``(B, np)`` or ``(np,)`` parameter values of the observer's model.
    every
        Store every ``every``-th sample only (memory: ``2 B N n / every`` floats).
    parallel
        Spread the filters over threads (``numba.prange``); otherwise one after the other.
    on_divergence
        ``"raise"``: an :class:`EstimationError` naming the first diverged filter, its step and time;
        ``"mark"``: keep the other filters, report the step in ``diverged_at`` and leave NaN after it.
    implementation
        See :func:`ekf_module`.

    Returns
    -------
    BatchEstimate
    """
    k = _kernels(model_or_kernels)
    where = f"EKF batch {config.label!r}"
    config.check(k)
    if not isinstance(every, int) or every < 1:
        raise EstimationError(f"{where}: every must be a positive integer, got {every!r}")
    if on_divergence not in ("raise", "mark"):
        raise EstimationError(f"{where}: on_divergence must be 'raise' or 'mark', got {on_divergence!r}")
    tt, uu, yy = _signals(where, k, t, u, y, config.Ts, batch=True)
    x0s, P0s, Qs, Rs, ps = _batch_arguments(where, k, config, x0, P0, Q, R, params)
    n_filters = _filter_count(where, {"u": uu, "y": yy, "x0": x0s, "P0": P0s, "Q": Qs, "R": Rs, "params": ps})
    if x0s.shape[0] != n_filters:
        x0s = np.ascontiguousarray(np.broadcast_to(x0s, (n_filters, k.n)))
    n_t = tt.shape[0]
    n_store = (n_t - 1) // every + 1
    x_out = np.empty((n_filters, n_store, k.n))
    pd_out = np.empty((n_filters, n_store, k.n))
    nis = np.empty((n_filters, n_store))
    status = np.zeros(n_filters, dtype=np.int64)
    step = np.zeros(n_filters, dtype=np.int64)
    mod = ekf_module(k, implementation)
    fn = getattr(mod, f"ekf_batch_{'parallel' if parallel else 'serial'}_{config.method}")
    fn(uu, yy, x0s, P0s, Qs, Rs, ps, config.Ts, every, x_out, pd_out, nis, status, step)
    failed = [int(b) for b in np.flatnonzero(status)]
    diverged_at = np.where(status != 0, step, -1)
    if failed and on_divergence == "raise":
        first = failed[0]
        _raise_divergence(f"{where}, filter {first} of {n_filters},", int(status[first]), int(step[first]), tt)
    for b in failed:  # rows from the failed step on were never written
        row = (int(step[b]) + every - 1) // every
        x_out[b, row:] = np.nan
        pd_out[b, row:] = np.nan
        nis[b, row:] = np.nan
    return BatchEstimate(
        t=tt[::every], x_hat=x_out, P_diag=pd_out, state_names=k.state_names, diverged_at=diverged_at, nis=nis
    )


__all__ = [
    "EKF_VERSION",
    "BatchEstimate",
    "EKFConfig",
    "EKFModule",
    "Estimate",
    "EstimationError",
    "ekf_module",
    "run_ekf",
    "run_ekf_batch",
    "wrap_angle",
]
