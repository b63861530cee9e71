"""The generic Kalman-filter observers of any model: the EKF and the unscented Kalman filter, as per-sample
observer steps (issue "Sensorless in the loop"; the contract is :mod:`driveobs.observers.base`).

* :func:`build_ekf`: the discrete EKF of the paper's figure ``ekf`` (section 2.1). The step is a printing of
  the same plan (:func:`driveobs.estimation.plan.ekf_plan`) with the same printer as the offline filter
  :func:`driveobs.estimation.run_ekf` (and the C99 of :mod:`driveobs.codegen.ekf`): one EKF, three uses.
  Over a recording it gives ``run_ekf``'s ``x_k|k`` and ``P_k|k``.
* :func:`build_ukf`: the unscented Kalman filter of E. A. Wan and R. van der Merwe, "The unscented Kalman
  filter for nonlinear estimation", IEEE AS-SPCC 2000 (Algorithm 3.1), with the scaled sigma points
  (``alpha``, ``beta``, ``kappa``; ``lambda = alpha^2 (n + kappa) - n``). Same model, same ``Q``/``R``
  conventions (:class:`~driveobs.estimation.EKFConfig`: ``q_kind``, ``method``) and the transition of the
  model's compiled step (:mod:`driveobs.kernels`, forward Euler or RK4). The measurement uses sigma points
  redrawn from the prediction ``(x_k|k-1, P_k|k-1)``, so that the gain sees ``Q_d`` (the additive-noise form,
  as filterpy's ``UnscentedKalmanFilter``). A state the model declares an angle is handled on the circle: the
  weighted mean of the sigma points is ``atan2(sum W sin, sum W cos)``, its residuals are wrapped to
  ``[-pi, pi)`` and so is the corrected estimate.

Both follow the EKF's timing: the first call corrects the prior ``(x0, P0)`` with its ``y`` (no prediction);
every further call predicts over the previous sample with ``u_prev`` and corrects with ``y``.

Memory of both (``n`` states): ``mem[0]`` the angle of field orientation, wrapped to ``[-pi, pi)``,
``mem[1]`` the electrical speed, ``mem[2 : 2 + n]`` the state estimate ``x_k|k`` (outputs
``<state>_hat``), then the normalised innovation squared ``nis`` of the last correction and ``status``
(0 while the filter runs, else the code of :data:`driveobs.estimation.plan.STATUS_CODES` of the failed
check: the filter then stops and keeps its last estimate), then the upper triangle of ``P_k|k`` row by row and
the number of corrections done. The angle and speed come from the model's declared roles
(:mod:`driveobs.flux`): the rotor angle state of a synchronous machine, ``atan2`` of the rotor-flux states
of an induction machine.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from ..errors import EstimationError
from ..estimation.ekf import CHOLESKY_SOURCE, EKF_VERSION, EKFConfig, _python_ops
from ..estimation.plan import STATUS_CODES, ekf_plan
from ..flux import InductionRoles, SynchronousFlux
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
from .base import ObserverError, ObserverStep, sample_time, wrap_pi

__all__ = ["KALMAN_VERSION", "UKFConfig", "build_ekf", "build_ukf", "ukf_weights"]

#: bump when the meaning of a generated step changes (the source of this file is part of the key anyway)
KALMAN_VERSION = "driveobs-kalman-1"

EKF_CITATION = (
    "Discrete extended Kalman filter, figure 'ekf' (section 2.1) of 'Observability of sensorless electric "
    "drives'; the step of driveobs.estimation.plan.ekf_plan"
)
UKF_CITATION = (
    "E. A. Wan and R. van der Merwe, 'The unscented Kalman filter for nonlinear estimation', IEEE Adaptive "
    "Systems for Signal Processing, Communications, and Control Symposium (AS-SPCC), 2000"
)

_STATUS_CODES = "".join(f"{name} = {code}\n" for name, code in STATUS_CODES.items())
_MODULES: dict[str, ModuleType] = {}
_LOCK = threading.Lock()


# ---------------------------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class _Layout:
    """Where things are in ``mem`` and how the angle/speed estimates come from the states."""

    n: int
    orientation: str  # "angle": a state is the angle; "flux": atan2 of two rotor-flux states
    angle_states: tuple[int, ...]  # (theta,) or (psi_alpha, psi_beta)
    speed_state: int

    @property
    def x(self) -> int:
        return 2

    @property
    def nis(self) -> int:
        return 2 + self.n

    @property
    def status(self) -> int:
        return 3 + self.n

    @property
    def P(self) -> int:
        return 4 + self.n

    @property
    def count(self) -> int:
        return 4 + self.n + self.n * (self.n + 1) // 2

    @property
    def size(self) -> int:
        return self.count + 1

    def constants(self) -> str:
        """The layout as module-level constants of a generated step (temporaries' names)."""
        a = self.angle_states
        return (
            f"_mem_x = {self.x}\n_mem_nis = {self.nis}\n_mem_status = {self.status}\n_mem_P = {self.P}\n"
            f"_mem_count = {self.count}\n_by_flux = {int(self.orientation == 'flux')}\n"
            f"_angle_a = {a[0]}\n_angle_b = {a[-1]}\n_speed_at = {self.speed_state}\n"
        )


def _layout(model: Model, who: str) -> _Layout:
    """The memory layout of ``model``'s filter; refuses a model without declared roles."""
    roles = model.flux
    names = list(model.state_names)
    if isinstance(roles, SynchronousFlux):
        return _Layout(model.n, "angle", (names.index(roles.angle),), names.index(roles.speed))
    if isinstance(roles, InductionRoles):
        flux = tuple(names.index(s) for s in roles.rotor_flux)
        return _Layout(model.n, "flux", flux, names.index(roles.speed))
    raise ObserverError(
        f"{who}: model {model.name!r} declares no machine roles ([flux] table): the angle of field orientation "
        "and the speed cannot be found among its states"
    )


def _outputs(model: Model) -> tuple[str, ...]:
    """``theta_hat``, ``omega_hat``, then ``<state>_hat`` per state (``<state>_state_hat`` where that would
    repeat one of the first two, e.g. for states called ``theta`` and ``omega``), ``nis`` and ``status``."""
    head = ("theta_hat", "omega_hat")
    states = (f"{s}_hat" if f"{s}_hat" not in head else f"{s}_state_hat" for s in model.state_names)
    return (*head, *states, "nis", "status")


def _upper(n: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(n) for j in range(i, n)]


def _initial_memory(lay: _Layout, cfg: EKFConfig) -> np.ndarray:
    mem = np.zeros(lay.size)
    x0 = np.asarray(cfg.x0, dtype=float)
    mem[lay.x : lay.x + lay.n] = x0
    mem[lay.P : lay.count] = [cfg.P0[i, j] for i, j in _upper(lay.n)]
    a = lay.angle_states
    theta = math.atan2(x0[a[1]], x0[a[0]]) if lay.orientation == "flux" else float(x0[a[0]])
    mem[0] = wrap_pi(theta)
    mem[1] = x0[lay.speed_state]
    return mem


def _checked(who: str, model: Model, config: EKFConfig, Ts: float) -> tuple[Kernels, _Layout]:
    """The kernels and layout of a Kalman observer; the config must fit the model and ``Ts``."""
    if not isinstance(model, Model):
        raise ObserverError(f"{who}: expected a driveobs Model, got {type(model).__name__}")
    if not isinstance(config, EKFConfig):
        raise ObserverError(f"{who}: expected an EKFConfig, got {type(config).__name__}")
    ts = sample_time(Ts, who)
    if abs(config.Ts - ts) > 1e-12 * ts:
        raise ObserverError(f"{who}: the config's Ts = {config.Ts:.6g} s is not the control sample {ts:.6g} s")
    k = compile_model(model)
    try:
        config.check(k)
    except EstimationError as exc:
        raise ObserverError(f"{who}: {exc}") from None
    return k, _layout(k.model, who)


def _module(
    name: str, key_parts: list[str], source: Callable[[], str], policy: Callable[[], SourcePolicy]
) -> ModuleType:
    """Load (generate, check, sign, cache) one generated observer module, memoised in-process; ``source`` and
    ``policy`` are called only when the module is not in the cache."""
    key = hashlib.sha256("\n".join([*key_parts, KALMAN_VERSION, source_digest(__file__)]).encode()).hexdigest()
    with _LOCK:
        module = _MODULES.get(key)
        if module is None:
            doc = module_doc(f"Kalman observer step ({name})", KALMAN_VERSION, key)
            head = f'"""{doc}"""\nimport math\n\nimport numba\nimport numpy as np\n'

            def rules() -> SourcePolicy:
                base = policy()
                return SourcePolicy(base.names, base.strings | {doc}, base.modules)

            module = load_generated_module(
                f"driveobs_obs_{name}_{key[:20]}", lambda: head + source(), key=key, policy=rules
            )
            _MODULES[key] = module
        return module


# ---------------------------------------------------------------------------------------------- the EKF
_EKF_STEP = '''

@numba.njit(cache=True, error_model="numpy")
def ekf_observer_step(mem, par, Ts, y, u_prev):
    """One EKF step (figure ekf of the paper) on mem; see driveobs/observers/kalman.py."""
    if mem[_mem_status] != 0.0:
        return
    status, k = ekf_core(mem, par, Ts, y, u_prev)
    if status != OK:
        mem[_mem_status] = status
        return
    mem[_mem_count] = k + 1
    if _by_flux:
        theta = math.atan2(mem[_mem_x + _angle_b], mem[_mem_x + _angle_a])
    else:
        theta = mem[_mem_x + _angle_a]
    mem[0] = (theta + math.pi) % (2.0 * math.pi) - math.pi
    mem[1] = mem[_mem_x + _speed_at]
'''


#: the fixed lines of the generated ``ekf_core`` (its header, the sample count and the return)
_CORE_TEMPLATE = '''

@numba.njit(cache=True, error_model="numpy")
def ekf_core(_a_mem, _a_par, _dt, _a_y, _a_u):
    """The EKF step of driveobs.estimation.plan.ekf_plan on the observer memory."""
    _k = np.int64(_a_mem[0])
    return OK, _k
'''


def _ekf_core(model: Model, method: str, lay: _Layout) -> tuple[str, list[str]]:
    """Source of ``ekf_core(mem, par, Ts, y, u_prev) -> (status, k)``: the plan's step on ``mem``, and the
    model's identifiers it uses."""
    plan = ekf_plan(model, method)
    m = plan.model
    pr, names = code_printer(m)
    ny, upper = plan.ny, plan.upper
    n_p = len(m.parameter_names)
    head, count, tail = _CORE_TEMPLATE.rstrip("\n").rsplit("\n", 2)
    lines = [head]
    lines += [f"    {names[v]} = _a_par[{i}]" for i, v in enumerate(m.parameter_names)]
    lines += [f"    _Q{i}_{j} = _a_par[{n_p + c}]" for c, (i, j) in enumerate(upper)]
    n_q = len(upper)
    lines += [f"    _R{i}_{j} = _a_par[{n_p + n_q + c}]" for c, (i, j) in enumerate(_upper(ny))]
    lines += [f"    {line}" for line in _python_ops(pr, plan.pre)]
    lines += [f"    {names[v]} = _a_mem[{lay.x + i}]" for i, v in enumerate(m.state_names)]
    lines += [f"    _P{i}_{j} = _a_mem[{lay.P + c}]" for c, (i, j) in enumerate(upper)]
    lines += [count.replace("[0]", f"[{lay.count}]"), "    if _k == 0:"]
    lines += [f"        _xp{i} = {names[v]}" for i, v in enumerate(m.state_names)]
    lines += [f"        _Pp{i}_{j} = _P{i}_{j}" for i, j in upper]
    lines += ["    else:"]
    lines += [f"        {names[v]} = _a_u[{i}]" for i, v in enumerate(m.input_names)]
    lines += [f"        {line}" for line in _python_ops(pr, plan.predict)]
    lines += [f"    {line}" for line in _python_ops(pr, [plan.predicted_finite])]
    lines += [f"    _y{r} = _a_y[{r}]" for r in range(ny)]
    lines += [f"    {line}" for line in _python_ops(pr, plan.correct)]
    lines += [f"    _a_mem[{lay.x + i}] = {names[v]}" for i, v in enumerate(m.state_names)]
    lines += [f"    _a_mem[{lay.P + c}] = _P{i}_{j}" for c, (i, j) in enumerate(upper)]
    lines += [f"    _a_mem[{lay.nis}] = _nis", tail]
    return "\n".join(lines) + "\n", list(names.values())


def build_ekf(model: Model, config: EKFConfig, Ts: float) -> ObserverStep:
    """The EKF of the paper's figure ``ekf`` as an observer step on ``model`` (any model with roles).

    Parameters
    ----------
    model
        The observer's model (its parameter values are the observer's: a detuned model is a mismatch).
    config
        The EKF's tuning (:class:`~driveobs.estimation.EKFConfig`; ``config.Ts`` must be ``Ts``).
    Ts
        The control sample time, s.

    Returns
    -------
    ObserverStep
        ``par`` = the model's parameters, then the upper triangles of ``Q_d`` and ``R``; the memory is
        described in the module docstring.

    Raises
    ------
    ObserverError
        If the model has no declared roles or the config does not fit the model or ``Ts``.
    """
    who = f"EKF observer {config.label!r}" if isinstance(config, EKFConfig) else "EKF observer"
    k, lay = _checked(who, model, config, Ts)
    method = config.method

    def source() -> str:
        core, _ = _ekf_core(k.model, method, lay)
        return _STATUS_CODES + lay.constants() + core + _EKF_STEP

    def policy() -> SourcePolicy:
        _, names = code_printer(k.model.expand_derived())
        return source_policy([_EKF_STEP, _STATUS_CODES, _CORE_TEMPLATE], identifiers=names.values())

    module = _module(
        f"ekf_{method}",
        [k.key, EKF_VERSION, source_digest(_python_ops.__code__.co_filename), method, lay.constants()],
        source,
        policy,
    )
    Qd = config.Q_discrete
    par = np.concatenate([k.params, [Qd[i, j] for i, j in _upper(k.n)], [config.R[i, j] for i, j in _upper(k.ny)]])
    return ObserverStep(
        name=config.label,
        step=module.ekf_observer_step,
        par=par,
        mem0=_initial_memory(lay, config),
        outputs=_outputs(k.model),
        citation=EKF_CITATION,
        inputs=k.model.input_names,
    )


# ---------------------------------------------------------------------------------------------- the UKF
def _scaling(where: str, alpha: object, beta: object, kappa: object) -> tuple[float, float, float]:
    """``(alpha, beta, kappa)`` as floats after the range checks of Wan and van der Merwe (errors name them)."""
    out: list[float] = []
    for name, value in (("alpha", alpha), ("beta", beta), ("kappa", kappa)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ObserverError(f"{where}: {name} must be a number, got {type(value).__name__}")
        number = float(value)
        if not math.isfinite(number):
            raise ObserverError(f"{where}: {name} must be finite, got {value!r}")
        out.append(number)
    a, b, k = out
    if not 0.0 < a <= 1.0:
        raise ObserverError(f"{where}: alpha must be in (0, 1], got {alpha!r}")
    if b < 0.0:
        raise ObserverError(f"{where}: beta must be >= 0, got {beta!r}")
    return a, b, k


@dataclass(frozen=True)
class UKFConfig:
    """Tuning of the unscented Kalman filter (Wan and van der Merwe 2000, scaled sigma points).

    Attributes
    ----------
    kalman
        ``Q``, ``R``, ``P0``, ``x0``, ``Ts``, ``q_kind``, ``method`` and ``label`` with the same meaning and
        checks as for the EKF (:class:`~driveobs.estimation.EKFConfig`).
    alpha
        Spread of the sigma points around the mean, ``0 < alpha <= 1``.
    beta
        Prior knowledge of the distribution (2 is optimal for a Gaussian), ``beta >= 0``.
    kappa
        Secondary scaling; ``n + kappa > 0`` is required for the model's ``n`` states (checked by
        :func:`build_ukf`).
    """

    kalman: EKFConfig
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.kalman, EKFConfig):
            raise ObserverError(f"UKFConfig.kalman must be an EKFConfig, got {type(self.kalman).__name__}")
        a, b, k = _scaling(f"UKF {self.kalman.label!r}", self.alpha, self.beta, self.kappa)
        object.__setattr__(self, "alpha", a)
        object.__setattr__(self, "beta", b)
        object.__setattr__(self, "kappa", k)

    @property
    def label(self) -> str:
        return self.kalman.label


def ukf_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights of the ``2 n + 1`` scaled sigma points (Wan and van der Merwe 2000, section 3).

    With ``lambda = alpha^2 (n + kappa) - n``: ``Wm_0 = lambda / (n + lambda)``,
    ``Wc_0 = Wm_0 + 1 - alpha^2 + beta`` and ``Wm_i = Wc_i = 1 / (2 (n + lambda))`` for ``i = 1..2n``.

    Parameters
    ----------
    n
        Number of states (>= 1).
    alpha, beta, kappa
        The scaling parameters (see :class:`UKFConfig`).

    Returns
    -------
    (Wm, Wc)
        The mean and covariance weights, each of length ``2 n + 1``; ``Wm`` sums to 1.

    Raises
    ------
    ObserverError
        If ``n`` is not a positive integer, a parameter is out of range or ``n + kappa <= 0``.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ObserverError(f"ukf_weights: n must be a positive integer, got {n!r}")
    a, b, k = _scaling("ukf_weights", alpha, beta, kappa)
    if not n + k > 0.0:
        raise ObserverError(f"ukf_weights: kappa must make n + kappa positive (n = {n}), got kappa = {kappa!r}")
    lam = a * a * (n + k) - n
    Wm = np.full(2 * n + 1, 0.5 / (n + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = Wm[0] + 1.0 - a * a + b
    return Wm, Wc


_UKF_IMPORTS = ("N", "NY", "h_into", "step_euler_into", "step_rk4_into")

#: the fixed code of the generated UKF step (it calls the model's kernels, imported by the generator)
_UKF_STEP = '''

@numba.njit(cache=True, error_model="numpy")
def ukf_wrap(a):
    """The angle a wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, error_model="numpy")
def ukf_state_mean(X, Wm0, Wi, par, out):
    """Weighted mean of the sigma points X (2N+1, N); atan2 of the weighted sines and cosines for angles."""
    for i in range(N):
        if par[_par_angle + i] != 0.0:
            s = Wm0 * math.sin(X[0, i])
            c = Wm0 * math.cos(X[0, i])
            for j in range(1, X.shape[0]):
                s += Wi * math.sin(X[j, i])
                c += Wi * math.cos(X[j, i])
            out[i] = math.atan2(s, c)
        else:
            m = Wm0 * X[0, i]
            for j in range(1, X.shape[0]):
                m += Wi * X[j, i]
            out[i] = m


@numba.njit(cache=True, error_model="numpy")
def ukf_state_residuals(X, mean, par, D):
    """D[j] = X[j] - mean, the differences of the angle states wrapped to [-pi, pi)."""
    for j in range(X.shape[0]):
        for i in range(N):
            d = X[j, i] - mean[i]
            if par[_par_angle + i] != 0.0:
                d = ukf_wrap(d)
            D[j, i] = d


@numba.njit(cache=True, error_model="numpy")
def ukf_weighted_cov(A, B, Wc0, Wi, out, sym):
    """out[r, q] += sum_j W_j A[j, r] B[j, q] (W_0 = Wc0, W_j = Wi); only q >= r, mirrored, if sym."""
    for r in range(A.shape[1]):
        q0 = r if sym else 0
        for q in range(q0, B.shape[1]):
            acc = out[r, q] + Wc0 * A[0, r] * B[0, q]
            for j in range(1, A.shape[0]):
                acc += Wi * A[j, r] * B[j, q]
            out[r, q] = acc
            if sym:
                out[q, r] = acc


@numba.njit(cache=True, error_model="numpy")
def ukf_sigma_points(x, P, gamma, X, L):
    """X = [x, x + gamma L_j, x - gamma L_j] with L the Cholesky factor of P; False if P is not PD."""
    if not chol_ok(P, L, N):
        return False
    for i in range(N):
        X[0, i] = x[i]
        for j in range(N):
            d = gamma * L[i, j] if j <= i else 0.0  # L is lower triangular (its upper part is not written)
            X[1 + j, i] = x[i] + d
            X[1 + N + j, i] = x[i] - d
    return True


@numba.njit(cache=True, error_model="numpy")
def ukf_predict(X, x, P, D, par, Ts, u_prev, Wm0, Wc0, Wi, xs, wv):
    """Propagate the sigma points over one sample; x, P = their unscented mean and covariance + Q_d."""
    for j in range(X.shape[0]):
        if _rk4:
            step_rk4_into(X[j], u_prev, par, Ts, xs, wv)
        else:
            step_euler_into(X[j], u_prev, par, Ts, xs)
        for i in range(N):
            X[j, i] = xs[i]
    ukf_state_mean(X, Wm0, Wi, par, x)
    ukf_state_residuals(X, x, par, D)
    c = 0
    for i in range(N):
        for j in range(i, N):
            P[i, j] = par[_par_Q + c]
            P[j, i] = P[i, j]
            c += 1
    ukf_weighted_cov(D, D, Wc0, Wi, P, True)


@numba.njit(cache=True, error_model="numpy")
def ukf_correct(X, D, x, P, par, y, Wm0, Wc0, Wi, Z, E, S, Ls, Pxz, K, z):
    """Correct x, P with y through the sigma points X (residuals D); returns (status, nis)."""
    for j in range(X.shape[0]):
        h_into(X[j], par, Z[j])
    for r in range(NY):
        m = Wm0 * Z[0, r]
        for j in range(1, X.shape[0]):
            m += Wi * Z[j, r]
        for j in range(X.shape[0]):
            E[j, r] = Z[j, r] - m
        z[r] = m
    c = 0
    for r in range(NY):
        for q in range(r, NY):
            S[r, q] = par[_par_R + c]
            S[q, r] = S[r, q]
            c += 1
        for i in range(N):
            Pxz[i, r] = 0.0
    ukf_weighted_cov(E, E, Wc0, Wi, S, True)
    ukf_weighted_cov(D, E, Wc0, Wi, Pxz, False)
    if not chol_ok(S, Ls, NY):
        return S_NOT_PD, 0.0
    for r in range(NY):
        Z[0, r] = y[r] - z[r]  # the innovation (Z[0] is no longer needed)
    gain_rows(Pxz, Ls, K, z, N, NY)  # K = Pxz S^-1
    nis = 0.0
    for r in range(NY):  # NIS = |Ls^-1 nu|^2
        s = Z[0, r]
        for q in range(r):
            s -= Ls[r, q] * z[q]
        z[r] = s / Ls[r, r]
        nis += z[r] * z[r]
    for i in range(N):
        s = x[i]
        for r in range(NY):
            s += K[i, r] * Z[0, r]
        x[i] = ukf_wrap(s) if par[_par_angle + i] != 0.0 else s
        if not math.isfinite(x[i]):
            return STATE_NOT_FINITE, nis
    for i in range(N):  # P - K S K^T = P - Pxz K^T (K S = Pxz), the upper triangle mirrored
        for j in range(i, N):
            s = P[i, j]
            for r in range(NY):
                s -= Pxz[i, r] * K[j, r]
            P[i, j] = s
            P[j, i] = s
    return OK, nis


@numba.njit(cache=True, error_model="numpy")
def ukf_observer_step(mem, par, Ts, y, u_prev):
    """One step of the unscented Kalman filter (Wan and van der Merwe 2000) on mem; see driveobs/observers."""
    if mem[_mem_status] != 0.0:
        return
    npts = 2 * N + 1
    Wm0 = par[_par_w]
    Wc0 = par[_par_w + 1]
    Wi = par[_par_w + 2]
    x = np.empty(N)
    P = np.empty((N, N))
    L = np.empty((N, N))
    X = np.empty((npts, N))
    D = np.empty((npts, N))
    Z = np.empty((npts, NY))
    E = np.empty((npts, NY))
    c = 0
    for i in range(N):
        x[i] = mem[_mem_x + i]
        for j in range(i, N):
            P[i, j] = mem[_mem_P + c]
            P[j, i] = P[i, j]
            c += 1
    if not ukf_sigma_points(x, P, par[_par_w + 3], X, L):
        mem[_mem_status] = P_NOT_PD
        return
    k = np.int64(mem[_mem_count])
    if k > 0:
        ukf_predict(X, x, P, D, par, Ts, u_prev, Wm0, Wc0, Wi, np.empty(N), np.empty((2, N)))
        for i in range(N):
            if not math.isfinite(x[i]):
                mem[_mem_status] = STATE_NOT_FINITE
                return
        if not ukf_sigma_points(x, P, par[_par_w + 3], X, L):  # redrawn from the prediction (with Q_d)
            mem[_mem_status] = P_NOT_PD
            return
    ukf_state_residuals(X, x, par, D)
    status, nis = ukf_correct(
        X, D, x, P, par, y, Wm0, Wc0, Wi, Z, E, np.empty((NY, NY)), np.empty((NY, NY)), np.empty((N, NY)),
        np.empty((N, NY)), np.empty(NY),
    )
    if status == OK and not chol_ok(P, L, N):
        status = P_NOT_PD
    if status != OK:
        mem[_mem_status] = status
        return
    c = 0
    for i in range(N):
        mem[_mem_x + i] = x[i]
        for j in range(i, N):
            mem[_mem_P + c] = P[i, j]
            c += 1
    mem[_mem_nis] = nis
    mem[_mem_count] = k + 1
    if _by_flux:
        theta = math.atan2(x[_angle_b], x[_angle_a])
    else:
        theta = x[_angle_a]
    mem[0] = ukf_wrap(theta)
    mem[1] = x[_speed_at]
'''


def _ukf_constants(k: Kernels, method: str) -> str:
    """Where the UKF's data are in ``par`` (module constants of the generated step)."""
    n_q = k.n * (k.n + 1) // 2
    n_r = k.ny * (k.ny + 1) // 2
    n_p = len(k.params)
    return (
        f"_par_Q = {n_p}\n_par_R = {n_p + n_q}\n_par_w = {n_p + n_q + n_r}\n_par_angle = {n_p + n_q + n_r + 4}\n"
        f"_rk4 = {int(method == 'rk4')}\n"
    )


def build_ukf(model: Model, config: UKFConfig, Ts: float) -> ObserverStep:
    """The unscented Kalman filter of Wan and van der Merwe (2000) as an observer step on ``model``.

    E. A. Wan and R. van der Merwe, "The unscented Kalman filter for nonlinear estimation", IEEE Adaptive
    Systems for Signal Processing, Communications, and Control Symposium (AS-SPCC), 2000: Algorithm 3.1 in
    its form for additive process and measurement noise (no augmented state). The ``2 n + 1`` scaled sigma
    points of ``(x, P)`` (Cholesky factor of ``P``, spread ``sqrt(n + lambda)``) go through the model's
    compiled one-sample transition (forward Euler or RK4 with the inputs held, :mod:`driveobs.kernels`);
    their weighted mean and covariance plus ``Q_d`` are the prediction; points redrawn from it through ``h``
    give the predicted measurement, its covariance plus ``R`` (``S``) and the cross covariance ``P_xz``;
    ``K = P_xz S^-1`` (Cholesky solve), ``x = x + K (y - z)``, ``P = P - K S K^T``. States the model declares
    angles are averaged on the circle and their residuals wrapped (see the module docstring). The first call
    corrects the prior.

    Parameters
    ----------
    model
        The observer's model, with declared roles (:mod:`driveobs.flux`).
    config
        The filter's tuning (:class:`UKFConfig`; ``config.kalman.Ts`` must be ``Ts``).
    Ts
        The control sample time, s.

    Returns
    -------
    ObserverStep
        ``par`` = the model's parameters, the upper triangles of ``Q_d`` and ``R``, ``(Wm_0, Wc_0, W_i,
        sqrt(n + lambda))``, then one flag per state (1 for an angle); the memory is the EKF's (module
        docstring).

    Raises
    ------
    ObserverError
        If the config is not a :class:`UKFConfig`, does not fit the model or ``Ts``, or the model has no
        declared roles.
    """
    if not isinstance(config, UKFConfig):
        raise ObserverError(f"UKF observer: expected a UKFConfig, got {type(config).__name__}")
    who = f"UKF observer {config.label!r}"
    k, lay = _checked(who, model, config.kalman, Ts)
    try:
        Wm, Wc = ukf_weights(k.n, config.alpha, config.beta, config.kappa)
    except ObserverError as exc:
        raise ObserverError(f"{who} for model {k.model.name!r}: {exc}") from None
    method = config.kalman.method
    constants = lay.constants() + _ukf_constants(k, method)
    imports = f"from {k.module_name} import {', '.join(_UKF_IMPORTS)}\n"

    def source() -> str:
        return imports + _STATUS_CODES + constants + CHOLESKY_SOURCE + _UKF_STEP

    def policy() -> SourcePolicy:
        return source_policy(
            [CHOLESKY_SOURCE, _UKF_STEP, _STATUS_CODES], identifiers=_UKF_IMPORTS, modules=[k.module_name]
        )

    module = _module(f"ukf_{method}", [k.key, "ukf", constants], source, policy)
    Qd = config.kalman.Q_discrete
    R = config.kalman.R
    gamma = math.sqrt(config.alpha**2 * (k.n + config.kappa))
    par = np.concatenate(
        [
            k.params,
            [Qd[i, j] for i, j in _upper(k.n)],
            [R[i, j] for i, j in _upper(k.ny)],
            [Wm[0], Wc[0], Wm[1], gamma],
            [1.0 if v.angle else 0.0 for v in k.model.states],
        ]
    )
    return ObserverStep(
        name=config.label,
        step=module.ukf_observer_step,
        par=par,
        mem0=_initial_memory(lay, config.kalman),
        outputs=_outputs(k.model),
        citation=UKF_CITATION,
        inputs=k.model.input_names,
    )
