"""The generated C EKF driven from Python through :mod:`ctypes` (tests and benchmarks, not the controller).

:func:`harness_source` is a small C driver, compiled with the library, that calls ``<p>_ekf_step`` over a
whole recording and stores ``x``, ``P`` and the NIS of every step (one ctypes call per recording: the time
measured is the step's, not Python's). :class:`CompiledEKF` mirrors the config and state structs.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import GeneratedCodeError
from ..model import Model
from .build import Build
from .component import CComponent


def harness_source(component: CComponent) -> str:
    """C source of ``<p>_ekf_run``: ``n_steps`` steps over ``u (N, NU)``, ``y (N, NY)`` (row-major),
    storing ``x (N, N)``, ``P (N, N, N)`` and ``nis (N,)`` of each step; returns the status, ``*where`` the step."""
    p, real = component.prefix, component.precision
    return "\n".join(
        [
            f'#include "{component.header_name}"',
            "",
            f"int {p}_ekf_run(const {p}_ekf_config *cfg, {p}_ekf_state *st, long n_steps, const {real} *u,",
            f"    const {real} *y, {real} *x_out, {real} *P_out, {real} *nis_out, long *where);",
            "",
            f"int {p}_ekf_run(const {p}_ekf_config *cfg, {p}_ekf_state *st, long n_steps, const {real} *u,",
            f"    const {real} *y, {real} *x_out, {real} *P_out, {real} *nis_out, long *where)",
            "{",
            "    long k;",
            "    int i, status;",
            "    for (k = 0; k < n_steps; ++k) {",
            f"        status = {p}_ekf_step(cfg, st, u + (k > 0 ? k - 1 : 0) * {p}_EKF_NU, y + k * {p}_EKF_NY);",
            "        if (status) {",
            "            *where = k;",
            "            return status;",
            "        }",
            f"        for (i = 0; i < {p}_EKF_N; ++i) x_out[k * {p}_EKF_N + i] = st->x[i];",
            f"        for (i = 0; i < {p}_EKF_N * {p}_EKF_N; ++i) P_out[k * {p}_EKF_N * {p}_EKF_N + i] = st->P[i];",
            "        if (nis_out) nis_out[k] = st->nis;",
            "    }",
            "    *where = n_steps;",
            "    return 0;",
            "}",
            "",
        ]
    )


@dataclass(frozen=True, eq=False)
class CRun:
    """The C filter over one recording: ``x (N, n)``, ``P (N, n, n)``, ``nis (N,)``; rows from ``step`` on
    are not written when ``status`` is not 0."""

    x: np.ndarray
    P: np.ndarray
    nis: np.ndarray
    status: int
    step: int


class CompiledEKF:
    """A built C EKF (``component`` and :func:`harness_source` linked in ``build``) for ``model``."""

    def __init__(self, build: Build, component: CComponent, model: Model) -> None:
        if component.name != "ekf":
            raise GeneratedCodeError(f"component {component.name!r} is not an EKF")
        self.lib = build.load()
        self.prefix = component.prefix
        self.n, self.ny, self.nu = model.n, len(model.outputs), len(model.input_names)
        self.np = len(model.parameter_names)
        real = ctypes.c_double if component.precision == "double" else ctypes.c_float
        self.real = real
        self.dtype = np.float64 if component.precision == "double" else np.float32
        n, ny = self.n, self.ny

        class Config(ctypes.Structure):
            _fields_ = [("p", real * max(self.np, 1)), ("Ts", real), ("Q", (real * n) * n), ("R", (real * ny) * ny)]

        class State(ctypes.Structure):
            _fields_ = [
                ("x", real * n),
                ("P", real * (n * n)),
                ("innovation", real * ny),
                ("nis", real),
                ("k", ctypes.c_long),
                ("status", ctypes.c_int),
            ]

        self.Config, self.State = Config, State
        ptr = ctypes.POINTER(real)
        self._init = getattr(self.lib, f"{self.prefix}_ekf_init")
        self._init.argtypes = [ctypes.POINTER(Config), ctypes.POINTER(State), ptr, ptr]
        self._init.restype = ctypes.c_int
        self._step = getattr(self.lib, f"{self.prefix}_ekf_step")
        self._step.argtypes = [ctypes.POINTER(Config), ctypes.POINTER(State), ptr, ptr]
        self._step.restype = ctypes.c_int
        self._run = getattr(self.lib, f"{self.prefix}_ekf_run")
        self._run.argtypes = [
            ctypes.POINTER(Config),
            ctypes.POINTER(State),
            ctypes.c_long,
            ptr,
            ptr,
            ptr,
            ptr,
            ptr,
            ctypes.POINTER(ctypes.c_long),
        ]
        self._run.restype = ctypes.c_int

    def _ptr(self, a: np.ndarray) -> Any:
        return a.ctypes.data_as(ctypes.POINTER(self.real))

    def config(self, params: Any, Ts: float, Qd: Any, R: Any) -> Any:
        """A config struct from SI values (``Qd`` per sample)."""
        cfg = self.Config()
        p = np.asarray(params, dtype=float)
        for i in range(self.np):
            cfg.p[i] = float(p[i])
        cfg.Ts = float(Ts)
        Q, Rm = np.asarray(Qd, dtype=float), np.asarray(R, dtype=float)
        for i in range(self.n):
            for j in range(self.n):
                cfg.Q[i][j] = float(Q[i, j])
        for i in range(self.ny):
            for j in range(self.ny):
                cfg.R[i][j] = float(Rm[i, j])
        return cfg

    def init(self, cfg: Any, x0: Any, P0: Any) -> tuple[Any, int]:
        """A fresh state from ``init``, and init's status."""
        st = self.State()
        x = np.ascontiguousarray(x0, dtype=self.dtype)
        P = np.ascontiguousarray(P0, dtype=self.dtype)
        status = self._init(ctypes.byref(cfg), ctypes.byref(st), self._ptr(x), self._ptr(P))
        return st, int(status)

    def step(self, cfg: Any, st: Any, u_prev: Any, y: Any) -> int:
        """One ``<p>_ekf_step``."""
        u = np.ascontiguousarray(np.reshape(u_prev, -1) if self.nu else np.zeros(1), dtype=self.dtype)
        yy = np.ascontiguousarray(y, dtype=self.dtype)
        return int(self._step(ctypes.byref(cfg), ctypes.byref(st), self._ptr(u), self._ptr(yy)))

    def run(self, cfg: Any, st: Any, u: Any, y: Any, *, store_p: bool = True) -> CRun:
        """Every step over ``u (N, nu)``, ``y (N, ny)`` in one call of the harness."""
        yy = np.ascontiguousarray(y, dtype=self.dtype).reshape(-1, self.ny)
        n_t = yy.shape[0]
        uu = np.ascontiguousarray(u, dtype=self.dtype).reshape(n_t, -1) if self.nu else np.zeros((n_t, 1), self.dtype)
        x_out = np.zeros((n_t, self.n), dtype=self.dtype)
        P_out = np.zeros((n_t, self.n, self.n), dtype=self.dtype)
        nis = np.zeros(n_t, dtype=self.dtype)
        where = ctypes.c_long(0)
        status = self._run(
            ctypes.byref(cfg),
            ctypes.byref(st),
            n_t,
            self._ptr(uu),
            self._ptr(yy),
            self._ptr(x_out),
            self._ptr(P_out),
            self._ptr(nis),
            ctypes.byref(where),
        )
        return CRun(x_out.astype(float), P_out.astype(float), nis.astype(float), int(status), int(where.value))


__all__ = ["CRun", "CompiledEKF", "harness_source"]
