"""A compiled C monitor (:mod:`driveobs.codegen.monitor`) driven from Python through :mod:`ctypes`.

For the tests and the benchmarks: :class:`CMonitor` mirrors the generated structs from the
:class:`~driveobs.codegen.monitor.MonitorLayout`, fills the config, calls ``<p>_monitor_config_prepare`` and
runs ``<p>_monitor_update`` over whole arrays of samples.
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import GeneratedCodeError
from .monitor import _ARRAYS, Field, MonitorLayout, config_fields, state_fields

__all__ = ["CMonitor", "MonitorRun", "python_flag"]

FloatArray = NDArray[np.float64]


def _ctypes_struct(name: str, fields: Sequence[Field], real: Any) -> type[ctypes.Structure]:
    members = []
    for f in fields:
        base = real if f.kind == "real" else ctypes.c_int
        dim = f.count > 1 or f.name in _ARRAYS
        members.append((f.name, base * f.count if dim else base))
    return type(name, (ctypes.Structure,), {"_fields_": members})


def _structs(lay: MonitorLayout) -> tuple[type[ctypes.Structure], type[ctypes.Structure]]:
    real: Any = ctypes.c_double if lay.precision == "double" else ctypes.c_float
    return (
        _ctypes_struct("MonitorConfigStruct", config_fields(lay), real),
        _ctypes_struct("MonitorStateStruct", state_fields(lay), real),
    )


@dataclass(frozen=True, eq=False)
class MonitorRun:
    """The indicators (name -> values, NaN where undefined) and the flag (0, 1, 2 per sample)."""

    indicators: dict[str, FloatArray]
    flag: NDArray[np.int32]


class CMonitor:
    """A generated monitor in a loaded shared library.

    Parameters
    ----------
    lib
        The loaded library (``ctypes.CDLL``).
    layout
        The generated monitor's layout.
    values
        The config's settings (:func:`~driveobs.codegen.monitor.monitor_config_values`).
    """

    def __init__(self, lib: ctypes.CDLL, layout: MonitorLayout, values: Mapping[str, Any]) -> None:
        self.layout = layout
        self.lib = lib
        p = layout.prefix
        self._cfg_type, self._st_type = _structs(layout)
        self._np = np.float64 if layout.precision == "double" else np.float32
        for name, size in (("state", ctypes.sizeof(self._st_type)), ("config", ctypes.sizeof(self._cfg_type))):
            fn = getattr(lib, f"{p}_monitor_{name}_bytes")
            fn.restype = ctypes.c_ulong
            if fn() != size:
                raise GeneratedCodeError(f"codegen: sizeof the C monitor {name} is {fn()}, the layout says {size}")
        self._prepare = getattr(lib, f"{p}_monitor_config_prepare")
        self._prepare.restype = ctypes.c_int
        self._init = getattr(lib, f"{p}_monitor_init")
        self._init.restype = None
        self._update = getattr(lib, f"{p}_monitor_update")
        self._update.restype = ctypes.c_int
        vp = ctypes.c_void_p
        self._update.argtypes = [ctypes.POINTER(self._cfg_type), ctypes.POINTER(self._st_type), vp, vp, vp]
        self.config = self._cfg_type()
        for j, v in enumerate(values["param"]):
            self.config.param[j] = v
        for k in ("Ts", "omega_c", "zeta", "threshold", "release", "tau"):
            setattr(self.config, k, values[k])
        if layout.windowed:
            for j, v in enumerate(values["nominal"]):
                self.config.nominal[j] = v
            for k in ("window_threshold", "window_release", "window_samples"):
                setattr(self.config, k, values[k])
        self.status = int(self._prepare(ctypes.byref(self.config)))
        self.state = self._st_type()

    def coefficients(self) -> dict[str, FloatArray]:
        """The derived config fields ``phi`` (2x2), ``gamma0``, ``gamma1`` and ``rms_pole``."""
        c = self.config
        return {
            "phi": np.array(c.phi[:], dtype=float).reshape(2, 2),
            "gamma0": np.array(c.gamma0[:], dtype=float),
            "gamma1": np.array(c.gamma1[:], dtype=float),
            "rms_pole": np.array(c.rms_pole, dtype=float),
        }

    def run(self, X: Any, Y: Any, U: Any) -> MonitorRun:
        """``<p>_monitor_init`` then ``<p>_monitor_update`` for every row of ``X (N, n)``, ``Y (N, ny)``,
        ``U (N, nu)``."""
        if self.status != 0:
            raise GeneratedCodeError(f"codegen: {self.layout.prefix}_monitor_config_prepare returned {self.status}")
        lay = self.layout
        N = np.shape(X)[0]
        arrays = []
        for a, k in ((X, len(lay.states)), (Y, len(lay.outputs)), (U, len(lay.inputs))):
            b = np.ascontiguousarray(np.asarray(a, dtype=self._np).reshape(N, k) if k else np.zeros((N, 1)), self._np)
            arrays.append(b)
        ni = len(lay.indicators)
        out = np.empty((N, ni))
        flag = np.empty(N, dtype=np.int32)
        cfg, st = ctypes.byref(self.config), ctypes.byref(self.state)
        self._init(cfg, st)
        (x0, sx), (y0, sy), (u0, su) = ((a.ctypes.data, a.strides[0]) for a in arrays)
        upd = self._update
        for k in range(N):
            flag[k] = upd(cfg, st, x0 + k * sx, y0 + k * sy, u0 + k * su)
            out[k] = self.state.ind[:]
        return MonitorRun({n: out[:, j].copy() for j, n in enumerate(lay.indicators)}, flag)


def python_flag(flag: Any) -> NDArray[np.int32]:
    """The Python monitor's flag (1, 0, NaN) in the C monitor's codes (1, 0, 2)."""
    f = np.asarray(flag, dtype=float)
    return np.where(np.isnan(f), 2, np.where(f > 0.5, 1, 0)).astype(np.int32)
