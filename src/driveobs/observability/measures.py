"""Numeric observability measures along a trajectory: the full observability matrix at every sample.

At each sample ``(x_k, u_k, u_k', ..., u_k^(K))`` the rows ``d/dx L_f^j h`` for ``j = 0..K`` (default
``K = n - 1``, the order of the paper's observability rank condition, section 2.2) are evaluated from the
model's straight-line :class:`~driveobs.observability.taylor.Program` by Taylor jets in dual numbers, exactly
as the Python reference :func:`~driveobs.observability.taylor.taylor_jets` does, but by a compiled
interpreter of the program's node arrays (numba, one machine code for every model, cached on disk). No
symbolic Lie derivative of order higher than zero is formed.

Before the singular value decomposition the matrix is scaled as :func:`~driveobs.observability.rank.rank_at`
scales it, so that amps, webers and radians do not mix:

* columns times the states' nominal values (``x_i = nominal_i z_i``: the matrix is ``d/dz``),
* rows divided by their 2-norm (a zero row stays zero).

The singular values of that matrix come from a Householder QR followed by a one-sided Jacobi SVD of the
triangular factor (high relative accuracy for the small singular values that matter here). From them:
the numerical rank (singular values above ``tol * sigma_max``), ``sigma_min``, ``sigma_max``, the condition
number ``sigma_max / sigma_min`` and the least observable direction, the right singular vector of
``sigma_min`` in the scaled coordinates ``z``, named in states by :func:`name_direction`.

Input derivatives come from the signals (:func:`input_derivatives`: a local polynomial fit, Savitzky-Golay,
centred for an offline analysis) or are given exactly (e.g. the rotating phasor of a steady state).

Interpreter notes: the program is first rewritten so that products and quotients by parameter constants
become coefficients of linear combinations (for the induction machine only its six bilinear products
remain); every node is classified once as a parameter constant (evaluated once per call), a function of
time only (inputs: its gradient is zero) or state-dependent (value and gradient); the last order is
evaluated only where the outputs need it. Samples are evaluated in blocks of :data:`BLOCK` lanes, the
arithmetic running across the lanes; each lane walks its own strand of consecutive samples, so that the
Jacobi iteration of a lane starts from the singular vectors of its previous sample (one or two sweeps
along a trajectory or across a map). The chunks of samples run in parallel threads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numba
import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from ..errors import AnalysisError
from ..model import Model
from ..structure import structure_cached
from .matrix import Row, parse_rows
from .rank import _row_selector
from .taylor import Node, Program, program_for

if TYPE_CHECKING:
    from ..estimation.ekf import Estimate
    from ..recording import Recording

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
#: :attr:`ProgramArrays.kernel_arrays`: kind, arg_ptr, args, coef, ival, fval, cls, last, f_nodes, h_nodes, slot
KernelArrays = tuple[
    IntArray, IntArray, IntArray, IntArray, IntArray, FloatArray, IntArray, IntArray, IntArray, IntArray, IntArray
]

__all__ = [
    "ProgramArrays",
    "TrajectoryMeasures",
    "input_derivatives",
    "measures_along",
    "measures_at",
    "name_direction",
    "observability_matrices",
    "program_arrays",
    "rotating_derivatives",
]

# node kinds of the compiled interpreter
_CONST, _STATE, _INPUT, _PARAM, _LIN, _MUL, _DIV, _SIN, _COS, _EXP, _LOG, _RPOW, _ATAN2 = range(13)
_KIND_CODES = {
    "const": _CONST,
    "state": _STATE,
    "input": _INPUT,
    "param": _PARAM,
    "add": _LIN,
    "mul": _MUL,
    "div": _DIV,
    "sin": _SIN,
    "cos": _COS,
    "exp": _EXP,
    "log": _LOG,
    "rpow": _RPOW,
    "atan2": _ATAN2,
}
# node classes: parameter constants, functions of time only (through the inputs), state-dependent
_C_CONST, _C_TIME, _C_STATE = 0, 1, 2


@dataclass(frozen=True, eq=False)
class ProgramArrays:
    """A :class:`~driveobs.observability.taylor.Program` rewritten for the interpreter, as flat arrays.

    The rewriting folds every product and quotient by a parameter constant into a coefficient: a node is a
    linear combination ``sum_q c_q a_q`` (kind ``lin``, coefficients are constant nodes), a product or a
    quotient of two non-constant nodes, a function of one node, ``atan2`` of the three nodes ``(y, x,
    x^2 + y^2)`` of the program (``atan(u)`` is ``atan2(u, 1)``), or a constant/state/input/parameter. So
    the Taylor arithmetic is spent only on the genuinely nonlinear operations.

    Attributes
    ----------
    kind
        Node kind codes ``(nn,)``.
    arg_ptr, args, coef
        Arguments of node ``i`` are ``args[arg_ptr[i]:arg_ptr[i + 1]]``; for ``lin`` nodes ``coef`` holds the
        constant node multiplying each argument (``-1``: 1).
    ival
        State/input/parameter index, or for ``sin``/``cos`` the index of the partner node.
    fval
        Constant value, or the exponent of ``rpow``.
    cls
        ``0`` parameter constant, ``1`` function of time only, ``2`` state-dependent.
    last
        ``1`` for the nodes needed at the highest order (the dependency cone of the outputs).
    f_nodes, h_nodes
        Node of each ``f_i`` and ``h_j``.
    slot, n_slots
        Storage slot of each non-constant node (``-1`` for parameter constants, held as scalars).
    """

    kind: IntArray
    arg_ptr: IntArray
    args: IntArray
    coef: IntArray
    ival: IntArray
    fval: FloatArray
    cls: IntArray
    last: IntArray
    f_nodes: IntArray
    h_nodes: IntArray
    slot: IntArray
    n_slots: int
    n: int
    m: int
    ny: int
    n_params: int

    @property
    def kernel_arrays(self) -> KernelArrays:
        """The arrays as the compiled interpreter takes them (one tuple argument)."""
        return (
            self.kind,
            self.arg_ptr,
            self.args,
            self.coef,
            self.ival,
            self.fval,
            self.cls,
            self.last,
            self.f_nodes,
            self.h_nodes,
            self.slot,
        )


class _Rewriter:
    """Builds the interpreter's node list from a program (see :class:`ProgramArrays`).

    ``rep[i] = (c, b)``: node ``i`` of the program is the constant node ``c`` (``-1``: 1) times the node ``b``
    of the interpreter.
    """

    def __init__(self) -> None:
        self.kind: list[int] = []
        self.args: list[tuple[int, ...]] = []
        self.coef: list[tuple[int, ...]] = []
        self.ival: list[int] = []
        self.fval: list[float] = []
        self.cls: list[int] = []
        self.one = -1
        self.rep: list[tuple[int, int]] = []
        self.mat: dict[int, int] = {}
        self.partner: dict[int, int] = {}

    def emit(
        self,
        kind: int,
        args: tuple[int, ...] = (),
        coef: tuple[int, ...] | None = None,
        ival: int = 0,
        fval: float = 0.0,
        cls: int | None = None,
    ) -> int:
        self.kind.append(kind)
        self.args.append(args)
        self.coef.append(coef if coef is not None else tuple(-1 for _ in args))
        self.ival.append(ival)
        self.fval.append(fval)
        if cls is None:
            cls = max((self.cls[a] for a in args), default=_C_CONST)
        self.cls.append(cls)
        return len(self.kind) - 1

    def const_one(self) -> int:
        if self.one < 0:
            self.one = self.emit(_CONST, fval=1.0, cls=_C_CONST)
        return self.one

    def cmul(self, a: int, b: int) -> int:
        """Constant node ``a * b`` (``-1`` stands for 1)."""
        if a < 0:
            return b
        if b < 0:
            return a
        return self.emit(_MUL, (a, b), cls=_C_CONST)

    def cdiv(self, a: int, b: int) -> int:
        """Constant node ``a / b`` (``-1`` stands for 1)."""
        if b < 0:
            return a
        return self.emit(_DIV, (self.const_one() if a < 0 else a, b), cls=_C_CONST)

    def materialise(self, i: int) -> int:
        """An interpreter node equal to program node ``i`` (its coefficient applied)."""
        c, b = self.rep[i]
        if c < 0:
            return b
        if i not in self.mat:
            self.mat[i] = self.emit(_LIN, (b,), (c,))
        return self.mat[i]

    def rewrite(self, i: int, node: Node) -> tuple[int, int]:
        """``rep[i]`` of program node ``i`` (its arguments rewritten before)."""
        kd = node.kind
        a = node.args
        if kd in ("const", "param", "state", "input"):
            fv = float(node.value) if kd == "const" else 0.0
            iv = int(node.value) if kd != "const" else 0
            cl = {"const": _C_CONST, "param": _C_CONST, "state": _C_STATE, "input": _C_TIME}[kd]
            return -1, self.emit(_KIND_CODES[kd], ival=iv, fval=fv, cls=cl)
        if kd == "abs":  # |a| = (a a)^(1/2), the interpreter's real power
            arg = self.materialise(a[0])
            return -1, self.emit(_RPOW, (self.emit(_MUL, (arg, arg)),), fval=0.5)
        if kd == "cos":
            return -1, self.partner[i]
        if max(self.cls[self.rep[j][1]] for j in a) == _C_CONST and kd != "sin":
            if kd == "add":
                return -1, self.emit(_LIN, tuple(self.rep[j][1] for j in a), cls=_C_CONST)
            fv = float(node.value) if kd == "rpow" else 0.0
            return -1, self.emit(_KIND_CODES[kd], tuple(self.rep[j][1] for j in a), fval=fv, cls=_C_CONST)
        if kd == "mul":
            (ca, ba), (cb, bb) = self.rep[a[0]], self.rep[a[1]]
            if self.cls[ba] == _C_CONST:
                return self.cmul(ba, cb), bb
            if self.cls[bb] == _C_CONST:
                return self.cmul(bb, ca), ba
            return self.cmul(ca, cb), self.emit(_MUL, (ba, bb))
        if kd == "div":
            (ca, ba), (cb, bb) = self.rep[a[0]], self.rep[a[1]]
            if self.cls[bb] == _C_CONST:
                return self.cdiv(ca, bb), ba
            return self.cdiv(ca, cb), self.emit(_DIV, (ba, bb))
        if kd == "add":
            terms = [self.rep[j] for j in a]
            return -1, self.emit(_LIN, tuple(b for _, b in terms), tuple(c for c, _ in terms))
        if kd == "sin":
            arg = self.materialise(a[0])
            cl = self.cls[arg]
            s_id = self.emit(_SIN, (arg,), cls=cl)
            c_id = self.emit(_COS, (arg,), cls=cl)
            self.ival[s_id], self.ival[c_id] = c_id, s_id
            self.partner[int(node.value)] = c_id
            return -1, s_id
        if kd == "atan2":  # arguments (y, x, x^2 + y^2), as the Taylor engine compiles atan2 and atan
            return -1, self.emit(_ATAN2, tuple(self.materialise(j) for j in a))
        # exp, log, rpow
        arg = self.materialise(a[0])
        return -1, self.emit(_KIND_CODES[kd], (arg,), fval=float(node.value) if kd == "rpow" else 0.0)

    def cone(self, h_nodes: list[int]) -> IntArray:
        """``1`` for the nodes the outputs depend on (the only nodes needed at the highest order)."""
        last = np.zeros(len(self.kind), dtype=np.int64)
        stack = list(h_nodes)
        while stack:
            i = stack.pop()
            if last[i]:
                continue
            last[i] = 1
            stack.extend(self.args[i])
            if self.kind[i] in (_SIN, _COS):
                stack.append(self.ival[i])
        return last


def program_arrays(program: Program) -> ProgramArrays:
    """Rewrite and flatten a program for the interpreter (see :class:`ProgramArrays`)."""
    rw = _Rewriter()
    for i, node in enumerate(program.nodes):
        rw.rep.append(rw.rewrite(i, node))
    f_nodes = [rw.materialise(i) for i in program.f]
    h_nodes = [rw.materialise(i) for i in program.h]
    nn = len(rw.kind)
    ptr = np.zeros(nn + 1, dtype=np.int64)
    for i in range(nn):
        ptr[i + 1] = ptr[i] + len(rw.args[i])
    slot = np.full(nn, -1, dtype=np.int64)
    nonconst = [i for i in range(nn) if rw.cls[i] != _C_CONST]
    slot[nonconst] = np.arange(len(nonconst))
    return ProgramArrays(
        kind=np.array(rw.kind, dtype=np.int64),
        arg_ptr=ptr,
        args=np.array([x for t in rw.args for x in t], dtype=np.int64),
        coef=np.array([x for t in rw.coef for x in t], dtype=np.int64),
        ival=np.array(rw.ival, dtype=np.int64),
        fval=np.array(rw.fval, dtype=np.float64),
        cls=np.array(rw.cls, dtype=np.int64),
        last=rw.cone(h_nodes),
        f_nodes=np.array(f_nodes, dtype=np.int64),
        h_nodes=np.array(h_nodes, dtype=np.int64),
        slot=slot,
        n_slots=len(nonconst),
        n=program.n,
        m=program.m,
        ny=len(program.h),
        n_params=program.n_params,
    )


@structure_cached(maxsize=64)
def _arrays_for(model: Model) -> ProgramArrays:
    """The model's program (parameters are its inputs): shared by the parameter variants of a structure."""
    return program_arrays(program_for(model))


# ---------------------------------------------------------------------------------------------- interpreter
#: samples evaluated together: the interpreter dispatches once per node and order for a whole block, and
#: the arithmetic runs over the block's lanes (contiguous, vectorised)
BLOCK = 64


@njit(cache=True, error_model="numpy")
def _eval_constants(prog: KernelArrays, params: FloatArray, cv: FloatArray) -> None:  # pragma: no cover - compiled
    """Values of the parameter-constant nodes into ``cv`` (in node order: arguments come first)."""
    kind, aptr, args, coef, ival, fval, cls, _last, _f_nodes, _h_nodes, _slot = prog
    for i in range(kind.shape[0]):
        if cls[i] != _C_CONST:
            continue
        kd = kind[i]
        a0 = args[aptr[i]] if aptr[i + 1] > aptr[i] else -1
        if kd == _CONST:
            v = fval[i]
        elif kd == _PARAM:
            v = params[ival[i]]
        elif kd == _LIN:
            v = 0.0
            for q in range(aptr[i], aptr[i + 1]):
                w = cv[coef[q]] if coef[q] >= 0 else 1.0
                v += w * cv[args[q]]
        elif kd == _MUL:
            v = cv[a0] * cv[args[aptr[i] + 1]]
        elif kd == _DIV:
            v = cv[a0] / cv[args[aptr[i] + 1]]
        elif kd == _SIN:
            v = math.sin(cv[a0])
        elif kd == _COS:
            v = math.cos(cv[a0])
        elif kd == _EXP:
            v = math.exp(cv[a0])
        elif kd == _LOG:
            v = math.log(cv[a0])
        elif kd == _ATAN2:
            v = math.atan2(cv[a0], cv[args[aptr[i] + 1]])
        else:  # _RPOW
            v = cv[a0] ** fval[i]
        cv[i] = v


@njit(cache=True, error_model="numpy", inline="always")
def _bconv_term(
    T: FloatArray, sa: int, ca: int, sb: int, cb: int, k: int, j: int, w: float, Gi: int, out: FloatArray
) -> None:  # pragma: no cover - compiled
    """``out[g, :] += w (T[sa, j] (x) T[sb, k-j])[g, :]`` in dual numbers, lane by lane (the gradient parts
    of a node that is not state-dependent are zero and skipped); ``Gi = 1`` computes the values only."""
    B = T.shape[3]
    for b in range(B):
        out[0, b] += w * T[sa, j, 0, b] * T[sb, k - j, 0, b]
    if Gi > 1:
        if cb == _C_STATE:
            for g in range(1, Gi):
                for b in range(B):
                    out[g, b] += w * T[sa, j, 0, b] * T[sb, k - j, g, b]
        if ca == _C_STATE:
            for g in range(1, Gi):
                for b in range(B):
                    out[g, b] += w * T[sa, j, g, b] * T[sb, k - j, 0, b]


@njit(cache=True, error_model="numpy", inline="always")
def _bconv(
    T: FloatArray,
    sa: int,
    ca: int,
    sb: int,
    cb: int,
    k: int,
    j0: int,
    j1: int,
    weighted: bool,
    sign: float,
    Gi: int,
    out: FloatArray,
) -> None:  # pragma: no cover - compiled
    """``out[g, :] = sign sum_{j=j0..j1} w_j (T[sa, j] (x) T[sb, k-j])[g, :]`` in dual numbers, lane by lane
    (``w_j = j`` if weighted, else 1; ``sign`` is 1 or -1); ``Gi = 1`` computes the values only. An empty
    range (``j1 < j0``) gives zeros."""
    B = T.shape[3]
    for g in range(Gi):
        for b in range(B):
            out[g, b] = 0.0
    for j in range(j0, j1 + 1):
        _bconv_term(T, sa, ca, sb, cb, k, j, sign * (float(j) if weighted else 1.0), Gi, out)


@njit(cache=True, error_model="numpy", inline="always")
def _bconv_add(
    T: FloatArray, sa: int, ca: int, sb: int, cb: int, k: int, sign: float, Gi: int, out: FloatArray
) -> None:  # pragma: no cover - compiled
    """``out[g, :] += sign sum_{j=1..k} j (T[sa, j] (x) T[sb, k-j])[g, :]`` in dual numbers, lane by lane
    (:func:`_bconv` weighted, accumulated)."""
    for j in range(1, k + 1):
        _bconv_term(T, sa, ca, sb, cb, k, j, sign * j, Gi, out)


@njit(cache=True, error_model="numpy", inline="always")
def _bdiv_lead(T: FloatArray, si: int, k: int, sd: int, Gi: int, tmp: FloatArray) -> None:  # pragma: no cover
    """Order ``k`` of node ``si`` as the dual quotient ``tmp / d_0`` (``d`` the node in slot ``sd``, state-
    dependent or a function of time): ``v = tmp_0 / d_0``, ``grad = (grad tmp - v grad d_0) / d_0``."""
    B = T.shape[3]
    for b in range(B):
        T[si, k, 0, b] = tmp[0, b] / T[sd, 0, 0, b]
    for g in range(1, Gi):
        for b in range(B):
            T[si, k, g, b] = (tmp[g, b] - T[si, k, 0, b] * T[sd, 0, g, b]) / T[sd, 0, 0, b]


# a numba kernel, exempt from the ~100-line limit of functions: one compiled loop over the lanes, whose parts
# are inlined helpers where they repeat (a call per node and order would cost more than the arithmetic)
@njit(cache=True, error_model="numpy")
def _jets_block(
    prog: KernelArrays,
    cv: FloatArray,
    Xb: FloatArray,
    Ub: FloatArray,
    K: int,
    T: FloatArray,
    tmp: FloatArray,
) -> None:  # pragma: no cover - compiled
    """Taylor coefficients (value and gradient with respect to ``x``) of every node up to order ``K``, for a
    block of samples.

    ``T[slot[i], k, 0, b]`` is the k-th Taylor coefficient of node i in lane b, ``T[slot[i], k, 1 + j, b]``
    its derivative with respect to ``x_j`` (parameter constants are scalars ``cv[i]``, their slot is -1).
    ``Xb (n, B)`` holds the states, ``Ub (m, K+1, B)`` the input series ``u_j^(k) / k!``. ``tmp`` is
    ``(G, B)`` work.
    """
    kind, aptr, args, coef, ival, fval, cls, last, f_nodes, _h_nodes, slot = prog
    nn = kind.shape[0]
    G = T.shape[2]
    B = T.shape[3]
    for k in range(K + 1):
        final = k == K
        for i in range(nn):
            c = cls[i]
            if c == _C_CONST or (final and last[i] == 0):
                continue
            kd = kind[i]
            si = slot[i]
            Gi = G if c == _C_STATE else 1
            if kd == _STATE:
                j = ival[i]
                if k == 0:
                    for g in range(G):
                        for b in range(B):
                            T[si, 0, g, b] = 0.0
                    for b in range(B):
                        T[si, 0, 0, b] = Xb[j, b]
                        T[si, 0, 1 + j, b] = 1.0
                else:
                    fi = f_nodes[j]
                    inv = 1.0 / k
                    cf = cls[fi]
                    if cf == _C_STATE:
                        sf = slot[fi]
                        for g in range(G):
                            for b in range(B):
                                T[si, k, g, b] = T[sf, k - 1, g, b] * inv
                    else:
                        for g in range(G):
                            for b in range(B):
                                T[si, k, g, b] = 0.0
                        if cf == _C_TIME:
                            sf = slot[fi]
                            for b in range(B):
                                T[si, k, 0, b] = T[sf, k - 1, 0, b] * inv
                        elif k == 1:
                            for b in range(B):
                                T[si, 1, 0, b] = cv[fi]
            elif kd == _INPUT:
                j = ival[i]
                for b in range(B):
                    T[si, k, 0, b] = Ub[j, k, b]
            elif kd == _LIN:
                for g in range(Gi):
                    for b in range(B):
                        T[si, k, g, b] = 0.0
                for q in range(aptr[i], aptr[i + 1]):
                    a = args[q]
                    ca = cls[a]
                    w = cv[coef[q]] if coef[q] >= 0 else 1.0
                    if ca == _C_STATE:
                        sa = slot[a]
                        for g in range(G):
                            for b in range(B):
                                T[si, k, g, b] += w * T[sa, k, g, b]
                    elif ca == _C_TIME:
                        sa = slot[a]
                        for b in range(B):
                            T[si, k, 0, b] += w * T[sa, k, 0, b]
                    elif k == 0:
                        wc = w * cv[a]
                        for b in range(B):
                            T[si, 0, 0, b] += wc
            elif kd == _MUL:
                a = args[aptr[i]]
                bb = args[aptr[i] + 1]
                _bconv(T, slot[a], cls[a], slot[bb], cls[bb], k, 0, k, False, 1.0, Gi, tmp)
                for g in range(Gi):
                    for b in range(B):
                        T[si, k, g, b] = tmp[g, b]
            elif kd == _DIV:
                # out_k = (a_k - sum_{j=1..k} d_j (x) out_{k-j}) / d_0, d the (non-constant) denominator
                a = args[aptr[i]]
                d = args[aptr[i] + 1]
                sd = slot[d]
                _bconv(T, sd, cls[d], si, c, k, 1, k, False, -1.0, Gi, tmp)
                ca = cls[a]
                if ca == _C_STATE:
                    sa = slot[a]
                    for g in range(G):
                        for b in range(B):
                            tmp[g, b] += T[sa, k, g, b]
                elif ca == _C_TIME:
                    sa = slot[a]
                    for b in range(B):
                        tmp[0, b] += T[sa, k, 0, b]
                elif k == 0:
                    for b in range(B):
                        tmp[0, b] += cv[a]
                _bdiv_lead(T, si, k, sd, Gi, tmp)
            elif kd == _SIN:
                a = args[aptr[i]]
                sa = slot[a]
                ca = cls[a]
                sc = slot[ival[i]]
                if k == 0:
                    for b in range(B):
                        sv = math.sin(T[sa, 0, 0, b])
                        cs = math.cos(T[sa, 0, 0, b])
                        T[si, 0, 0, b] = sv
                        T[sc, 0, 0, b] = cs
                        for g in range(1, Gi):
                            T[si, 0, g, b] = T[sa, 0, g, b] * cs
                            T[sc, 0, g, b] = -T[sa, 0, g, b] * sv
                else:
                    inv = 1.0 / k
                    _bconv(T, sa, ca, sc, c, k, 1, k, True, 1.0, Gi, tmp)
                    for g in range(Gi):
                        for b in range(B):
                            T[si, k, g, b] = tmp[g, b] * inv
                    _bconv(T, sa, ca, si, c, k, 1, k, True, 1.0, Gi, tmp)
                    for g in range(Gi):
                        for b in range(B):
                            T[sc, k, g, b] = -tmp[g, b] * inv
            elif kd == _COS:
                continue  # computed with its sine partner
            elif kd == _EXP:
                a = args[aptr[i]]
                sa = slot[a]
                if k == 0:
                    for b in range(B):
                        ev = math.exp(T[sa, 0, 0, b])
                        T[si, 0, 0, b] = ev
                        for g in range(1, Gi):
                            T[si, 0, g, b] = T[sa, 0, g, b] * ev
                else:
                    _bconv(T, sa, cls[a], si, c, k, 1, k, True, 1.0, Gi, tmp)
                    inv = 1.0 / k
                    for g in range(Gi):
                        for b in range(B):
                            T[si, k, g, b] = tmp[g, b] * inv
            elif kd == _LOG:
                # l_k = (a_k - (1/k) sum_{j=1..k-1} j l_j (x) a_{k-j}) / a_0
                a = args[aptr[i]]
                sa = slot[a]
                if k == 0:
                    for b in range(B):
                        a0 = T[sa, 0, 0, b]
                        T[si, 0, 0, b] = math.log(a0)
                        for g in range(1, Gi):
                            T[si, 0, g, b] = T[sa, 0, g, b] / a0
                else:
                    _bconv(T, si, c, sa, cls[a], k, 1, k - 1, True, -1.0, Gi, tmp)
                    inv = 1.0 / k
                    for g in range(Gi):
                        for b in range(B):
                            tmp[g, b] = tmp[g, b] * inv + T[sa, k, g, b]
                    _bdiv_lead(T, si, k, sa, Gi, tmp)
            elif kd == _ATAN2:
                # w = atan2(y, x), r = x^2 + y^2: r w' = x y' - y x', whose coefficient of t^(k-1) gives
                # k r_0 w_k = sum_{j=1..k} j (y_j x_{k-j} - x_j y_{k-j}) - sum_{j=1..k-1} j w_j r_{k-j}
                # (a constant x or y: only its order 0, ``cv``; x and y are never both constant here)
                yn = args[aptr[i]]
                xn = args[aptr[i] + 1]
                rn_ = args[aptr[i] + 2]
                cy = cls[yn]
                cx = cls[xn]
                sy = slot[yn]
                sx = slot[xn]
                sr = slot[rn_]
                if k == 0:
                    for g in range(1, Gi):
                        for b in range(B):
                            tmp[g, b] = 0.0
                    if cx == _C_CONST:
                        x0 = cv[xn]
                        for b in range(B):
                            T[si, 0, 0, b] = math.atan2(T[sy, 0, 0, b], x0)
                        for g in range(1, Gi):
                            for b in range(B):
                                tmp[g, b] = x0 * T[sy, 0, g, b]
                    elif cy == _C_CONST:
                        y0 = cv[yn]
                        for b in range(B):
                            T[si, 0, 0, b] = math.atan2(y0, T[sx, 0, 0, b])
                        for g in range(1, Gi):
                            for b in range(B):
                                tmp[g, b] = -y0 * T[sx, 0, g, b]
                    else:
                        for b in range(B):
                            T[si, 0, 0, b] = math.atan2(T[sy, 0, 0, b], T[sx, 0, 0, b])
                        if cy == _C_STATE:
                            for g in range(1, Gi):
                                for b in range(B):
                                    tmp[g, b] += T[sx, 0, 0, b] * T[sy, 0, g, b]
                        if cx == _C_STATE:
                            for g in range(1, Gi):
                                for b in range(B):
                                    tmp[g, b] -= T[sy, 0, 0, b] * T[sx, 0, g, b]
                    for g in range(1, Gi):
                        for b in range(B):
                            T[si, 0, g, b] = tmp[g, b] / T[sr, 0, 0, b]
                else:
                    _bconv(T, si, c, sr, cls[rn_], k, 1, k - 1, True, -1.0, Gi, tmp)
                    if cx == _C_CONST:  # sum_j j y_j x_{k-j} = k x_0 y_k, and x_j = 0 for j >= 1
                        wx = k * cv[xn]
                        for b in range(B):
                            tmp[0, b] += wx * T[sy, k, 0, b]
                        if cy == _C_STATE:
                            for g in range(1, Gi):
                                for b in range(B):
                                    tmp[g, b] += wx * T[sy, k, g, b]
                    elif cy == _C_CONST:
                        wy = k * cv[yn]
                        for b in range(B):
                            tmp[0, b] -= wy * T[sx, k, 0, b]
                        if cx == _C_STATE:
                            for g in range(1, Gi):
                                for b in range(B):
                                    tmp[g, b] -= wy * T[sx, k, g, b]
                    else:
                        _bconv_add(T, sy, cy, sx, cx, k, 1.0, Gi, tmp)
                        _bconv_add(T, sx, cx, sy, cy, k, -1.0, Gi, tmp)
                    for b in range(B):
                        den = T[sr, 0, 0, b] * k
                        v = tmp[0, b] / den
                        T[si, k, 0, b] = v
                        for g in range(1, Gi):
                            T[si, k, g, b] = (tmp[g, b] - v * k * T[sr, 0, g, b]) / den
            else:  # _RPOW: y = a^q, k a_0 y_k = sum_{j=1..k} (q j - (k - j)) a_j y_{k-j}
                a = args[aptr[i]]
                sa = slot[a]
                q_ = fval[i]
                if k == 0:
                    for b in range(B):
                        a0 = T[sa, 0, 0, b]
                        T[si, 0, 0, b] = a0**q_
                        dq = q_ * a0 ** (q_ - 1.0)
                        for g in range(1, Gi):
                            T[si, 0, g, b] = dq * T[sa, 0, g, b]
                else:
                    for g in range(Gi):
                        for b in range(B):
                            tmp[g, b] = 0.0
                    for j in range(1, k + 1):
                        w = q_ * j - (k - j)
                        for b in range(B):
                            av = w * T[sa, j, 0, b]
                            yv = T[si, k - j, 0, b]
                            tmp[0, b] += av * yv
                            for g in range(1, Gi):
                                tmp[g, b] += av * T[si, k - j, g, b] + w * T[sa, j, g, b] * yv
                    for b in range(B):
                        den = T[sa, 0, 0, b] * k
                        v = tmp[0, b] / den
                        T[si, k, 0, b] = v
                        for g in range(1, Gi):
                            T[si, k, g, b] = (tmp[g, b] - v * k * T[sa, 0, g, b]) / den


@njit(cache=True, error_model="numpy", inline="always")
def _rotate(
    M: FloatArray, rows: int, jp: int, jq: int, cs: FloatArray, sn: FloatArray, tp: FloatArray, tq: FloatArray
) -> None:  # pragma: no cover - compiled
    """Rotate the columns ``jp``, ``jq`` of the first ``rows`` rows of ``M (rows, n, B)`` lane by lane:
    ``(m_p, m_q) <- (c m_p - s m_q, s m_p + c m_q)``; ``tp``, ``tq`` are ``(B,)`` work."""
    B = M.shape[2]
    for i in range(rows):
        for b in range(B):
            tp[b] = M[i, jp, b]
            tq[b] = M[i, jq, b]
        for b in range(B):
            M[i, jp, b] = cs[b] * tp[b] - sn[b] * tq[b]
        for b in range(B):
            M[i, jq, b] = sn[b] * tp[b] + cs[b] * tq[b]


# a numba kernel, exempt from the ~100-line limit of functions: one compiled loop over the lanes, whose parts
# are inlined helpers where they repeat (a call per node and order would cost more than the arithmetic)
@njit(cache=True, error_model="numpy")
def _svd_block(
    A: FloatArray, m: int, n: int, W: FloatArray, V: FloatArray, sv: FloatArray, hv: FloatArray, warm: bool
) -> None:  # pragma: no cover - compiled
    """Singular values (``sv (n, B)``, unsorted) and right singular vectors (``V (n, n, B)``, columns) of the
    block of matrices ``A (m, n, B)``, lane by lane.

    Householder QR (when ``m > n``) reduces each matrix to its triangular factor ``R`` (same singular values
    and right vectors); a one-sided Jacobi iteration (Hestenes, cyclic sweeps) orthogonalises the columns
    of ``R V0``; their norms are the singular values (high relative accuracy: the small singular values
    are exact to rounding relative to themselves, not only to ``sigma_max``). ``V0`` is the identity, or
    with ``warm`` the (orthogonal) ``V`` on entry: the previous sample's vectors, after which one or two
    sweeps suffice along a smooth trajectory. ``A`` is overwritten; ``W (>= min(m, n), n, B)`` and
    ``hv (m, B)`` are work.
    """
    B = A.shape[2]
    # a pair is rotated while |w_p . w_q| > 1e-9 |w_p| |w_q|: the singular values are then exact to about
    # (1e-9)^2 relative (their error is quadratic in the remaining off-diagonal part), the vectors to 1e-9
    thr2 = 1e-18
    # separate small arrays (not views of one buffer), so that the compiler can vectorise across the lanes
    nrm = np.empty(B)
    vn = np.empty(B)
    al = np.empty(B)
    be = np.empty(B)
    ga = np.empty(B)
    cs = np.empty(B)
    sn = np.empty(B)
    tp = np.empty(B)
    tq = np.empty(B)
    p = m
    if m > n:
        for j in range(n):
            for b in range(B):
                nrm[b] = 0.0
            for i in range(j, m):
                for b in range(B):
                    nrm[b] += A[i, j, b] * A[i, j, b]
            for i in range(j, m):
                for b in range(B):
                    hv[i, b] = A[i, j, b]
            for b in range(B):
                s = math.sqrt(nrm[b])
                alpha = -s if A[j, j, b] >= 0.0 else s
                hv[j, b] -= alpha
                vn[b] = 0.0
            for i in range(j, m):
                for b in range(B):
                    vn[b] += hv[i, b] * hv[i, b]
            for b in range(B):
                vn[b] = 2.0 / vn[b] if vn[b] > 0.0 else 0.0
            for col in range(j, n):
                for b in range(B):
                    al[b] = 0.0
                for i in range(j, m):
                    for b in range(B):
                        al[b] += hv[i, b] * A[i, col, b]
                for b in range(B):
                    al[b] *= vn[b]
                for i in range(j, m):
                    for b in range(B):
                        A[i, col, b] -= al[b] * hv[i, b]
        p = n
    if warm:
        for i in range(p):
            q0 = i if m > n else 0
            for j in range(n):
                for b in range(B):
                    nrm[b] = 0.0
                for q in range(q0, n):
                    for b in range(B):
                        nrm[b] += A[i, q, b] * V[q, j, b]
                for b in range(B):
                    W[i, j, b] = nrm[b]
    else:
        for i in range(p):
            for j in range(n):
                keep = m <= n or j >= i
                for b in range(B):
                    W[i, j, b] = A[i, j, b] if keep else 0.0
        for i in range(n):
            for j in range(n):
                for b in range(B):
                    V[i, j, b] = 1.0 if i == j else 0.0
    for _sweep in range(60):
        # the sweep is the last when no pair of any lane had a relative off-diagonal part
        # |w_p . w_q| / (|w_p| |w_q|) above 1e-4: one-sided Jacobi converges quadratically in that relative
        # measure (Demmel and Veselic, 1992), which is then about 1e-8 (over the relative gap of the singular
        # values) after the sweep's rotations; the singular values are exact to its square, relative to
        # themselves (also the tiny ones), the vectors to about 1e-8
        rotated = 0
        for jp in range(n - 1):
            for jq in range(jp + 1, n):
                for b in range(B):
                    al[b] = 0.0
                    be[b] = 0.0
                    ga[b] = 0.0
                for i in range(p):
                    for b in range(B):
                        wp = W[i, jp, b]
                        wq = W[i, jq, b]
                        al[b] += wp * wp
                        be[b] += wq * wq
                        ga[b] += wp * wq
                for b in range(B):
                    g = ga[b]
                    r_ = g * g > thr2 * al[b] * be[b]
                    gs = g + (0.0 if r_ else 1.0)
                    zeta = (be[b] - al[b]) / (2.0 * gs)
                    t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                    t = t if r_ else 0.0
                    c_ = 1.0 / math.sqrt(1.0 + t * t)
                    cs[b] = c_
                    sn[b] = c_ * t
                for b in range(B):
                    rotated += ga[b] * ga[b] > 1e-8 * al[b] * be[b]
                _rotate(W, p, jp, jq, cs, sn, tp, tq)
                _rotate(V, n, jp, jq, cs, sn, tp, tq)
        if rotated == 0:
            break
    for j in range(n):
        for b in range(B):
            sv[j, b] = 0.0
        for i in range(p):
            for b in range(B):
                sv[j, b] += W[i, j, b] * W[i, j, b]
        for b in range(B):
            sv[j, b] = math.sqrt(sv[j, b])


# a numba kernel, exempt from the ~100-line limit of functions: one compiled loop over the lanes, whose parts
# are inlined helpers where they repeat (a call per node and order would cost more than the arithmetic)
@njit(cache=True, error_model="numpy", parallel=True)
def _measures_kernel(
    prog: KernelArrays,
    n_slots: int,
    params: FloatArray,
    X: FloatArray,
    UD: FloatArray,
    K: int,
    rowsel: IntArray,
    scale: FloatArray,
    n_chunks: int,
    want_svd: bool,
    block: int,
    out_O: FloatArray,
    out_sv: FloatArray,
    out_dir: FloatArray,
) -> None:  # pragma: no cover - compiled
    """The observability matrix and its scaled SVD at every sample, in ``n_chunks`` parallel chunks of
    blocks of ``block`` samples.

    ``X (N, n)`` states, ``UD (N, m, K+1)`` input derivatives, ``rowsel`` the selected rows of the stacked
    matrix (order by order, outputs in model order), ``scale (n,)`` the column scale. Writes the unscaled
    matrices to ``out_O (N, r, n)`` when it is not empty; with ``want_svd`` the singular values of the
    scaled matrix to ``out_sv (N, n)`` (descending, padded with zeros) and the least observable direction
    to ``out_dir (N, n)``.
    """
    kind, _aptr, _args, _coef, _ival, _fval, cls, _last, _f_nodes, h_nodes, slot = prog
    N = X.shape[0]
    n = X.shape[1]
    nn = kind.shape[0]
    G = n + 1
    m = UD.shape[1]
    ny = h_nodes.shape[0]
    R = rowsel.shape[0]
    B = block
    store = out_O.shape[0] > 0
    fact = np.empty(K + 1)
    fact[0] = 1.0
    for k in range(1, K + 1):
        fact[k] = fact[k - 1] * k
    ifact = 1.0 / fact
    chunk = (N + n_chunks - 1) // n_chunks
    for c in prange(n_chunks):
        lo = c * chunk
        hi = min(N, lo + chunk)
        if lo >= hi:
            continue
        cv = np.zeros(nn)
        _eval_constants(prog, params, cv)
        T = np.zeros((max(n_slots, 1), K + 1, G, B))
        tmp = np.zeros((G, B))
        Xb = np.zeros((n, B))
        Ub = np.zeros((max(m, 1), K + 1, B))
        A = np.zeros((max(R, 1), n, B))
        W = np.zeros((max(R, n), n, B))
        V = np.zeros((n, n, B))
        sv = np.zeros((n, B))
        hv = np.zeros((max(R, 1), B))
        rn = np.zeros(B)
        order = np.zeros(n, dtype=np.int64)
        sidx = np.zeros(B, dtype=np.int64)
        valid = np.zeros(B, dtype=np.bool_)
        # lane b walks its own strand of consecutive samples lo + b L + t (t = 0..L-1): in block t every
        # lane's previous sample is its neighbour, whose singular vectors warm-start the Jacobi iteration
        L = (hi - lo + B - 1) // B
        for t in range(L):
            for b in range(B):
                s = lo + b * L + t
                valid[b] = s < hi and t < L
                sidx[b] = s if valid[b] else min(lo + b * L, hi - 1)
            for b in range(B):
                s = sidx[b]
                for j in range(n):
                    Xb[j, b] = X[s, j]
                for j in range(m):
                    for k in range(K + 1):
                        Ub[j, k, b] = UD[s, j, k] * ifact[k]
            _jets_block(prog, cv, Xb, Ub, K, T, tmp)
            for q in range(R):
                row = rowsel[q]
                k = row // ny
                node = h_nodes[row - k * ny]
                if cls[node] != _C_STATE:
                    for j in range(n):
                        for b in range(B):
                            A[q, j, b] = 0.0
                    if store:
                        for b in range(B):
                            if valid[b]:
                                for j in range(n):
                                    out_O[sidx[b], q, j] = 0.0
                    continue
                sh = slot[node]
                for b in range(B):
                    rn[b] = 0.0
                for j in range(n):
                    f = fact[k] * scale[j]
                    for b in range(B):
                        v = T[sh, k, 1 + j, b] * f
                        A[q, j, b] = v
                        rn[b] += v * v
                if store:
                    for b in range(B):
                        if valid[b]:
                            for j in range(n):
                                out_O[sidx[b], q, j] = T[sh, k, 1 + j, b] * fact[k]
                for b in range(B):
                    rn[b] = 1.0 / math.sqrt(rn[b]) if rn[b] > 0.0 else 0.0
                for j in range(n):
                    for b in range(B):
                        A[q, j, b] *= rn[b]
            if not want_svd:
                continue
            # warm start from the strand's previous sample; a cold start every 64 samples bounds the drift of
            # V from orthogonality (rounding) to about 64 eps
            _svd_block(A, R, n, W, V, sv, hv, t % 64 != 0)
            kmax = min(R, n)
            for b in range(B):
                if not valid[b]:
                    continue
                s = sidx[b]
                # sort the lane's singular values (descending) by selection, then its direction of sigma_min
                for j in range(n):
                    order[j] = j
                for j in range(n - 1):
                    best = j
                    for q in range(j + 1, n):
                        if sv[order[q], b] > sv[order[best], b]:
                            best = q
                    tmp_i = order[j]
                    order[j] = order[best]
                    order[best] = tmp_i
                for j in range(n):
                    out_sv[s, j] = sv[order[j], b] if j < kmax else 0.0
                jcol = order[n - 1]
                big = 0
                for j in range(n):
                    if abs(V[j, jcol, b]) > abs(V[big, jcol, b]):
                        big = j
                sgn = 1.0 if V[big, jcol, b] >= 0.0 else -1.0
                for j in range(n):
                    out_dir[s, j] = sgn * V[j, jcol, b]


# ---------------------------------------------------------------------------------------------- results
def name_direction(v: Sequence[float] | FloatArray, names: Sequence[str], share: float = 0.8) -> str:
    """Name a direction of the state space by the states that carry it.

    The squared entries of the unit vector ``v`` are its shares; the states with the largest shares are
    taken until they hold ``share`` of it. One state: ``"mostly theta"``; two: ``"omega_e and T_r together"``
    with ``" (same sign)"`` or ``" (opposite signs)"``; more: ``"psi_ra, psi_rb and omega_e together"``.

    Parameters
    ----------
    v
        Direction (any norm; in scaled coordinates ``z = x / nominal`` for the measures of this module).
    names
        State names.
    share
        Fraction of ``|v|^2`` the named states must hold.
    """
    a = np.asarray(v, dtype=float)
    tot = float(a @ a)
    if not math.isfinite(tot) or tot == 0.0:
        return "undefined"
    w = a * a / tot
    order = np.argsort(-w, kind="stable")
    chosen: list[int] = []
    acc = 0.0
    for j in order:
        chosen.append(int(j))
        acc += float(w[j])
        if acc >= share:
            break
    if len(chosen) == 1:
        return f"mostly {names[chosen[0]]}"
    if len(chosen) == 2:
        same = a[chosen[0]] * a[chosen[1]] > 0
        return f"{names[chosen[0]]} and {names[chosen[1]]} together ({'same sign' if same else 'opposite signs'})"
    return ", ".join(names[j] for j in chosen[:-1]) + f" and {names[chosen[-1]]} together"


@dataclass(frozen=True, eq=False)
class TrajectoryMeasures:
    """Numeric observability measures at every sample of a trajectory.

    Attributes
    ----------
    singular_values
        ``(N, n)``, descending, of the scaled matrix (columns times ``column_scale``, rows of unit 2-norm);
        padded with zeros when fewer rows than states are selected.
    direction
        ``(N, n)``: the least observable direction, the unit right singular vector of ``sigma_min`` in the
        scaled coordinates ``z_i = x_i / column_scale_i`` (sign: largest entry positive).
    state_names
        The columns of ``direction``.
    order
        Highest Lie-derivative order ``K`` of the rows.
    rows
        The rows used (``output:order``).
    tolerance
        Relative tolerance of the numerical rank.
    column_scale
        The states' nominal values multiplying the columns.
    row_scaling
        ``"unit 2-norm"``.
    t
        Sample times (s) when the measures come from a recording, else ``None``.
    """

    singular_values: FloatArray
    direction: FloatArray
    state_names: tuple[str, ...]
    order: int
    rows: tuple[str, ...]
    tolerance: float
    column_scale: tuple[float, ...]
    row_scaling: str = "unit 2-norm"
    t: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.singular_values.shape[0])

    @property
    def n(self) -> int:
        return len(self.state_names)

    @property
    def sigma_min(self) -> FloatArray:
        """Smallest singular value of the scaled matrix (dimensionless)."""
        return self.singular_values[:, -1]

    @property
    def sigma_max(self) -> FloatArray:
        return self.singular_values[:, 0]

    @property
    def condition_number(self) -> FloatArray:
        """``sigma_max / sigma_min`` (``inf`` where ``sigma_min = 0``)."""
        smin = self.sigma_min
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(smin > 0, self.sigma_max / np.where(smin > 0, smin, 1.0), np.inf)

    @property
    def rank(self) -> IntArray:
        """Numerical rank: singular values above ``tolerance * sigma_max``."""
        return np.sum(self.singular_values > self.tolerance * self.sigma_max[:, None], axis=1).astype(np.int64)

    def direction_name(self, k: int, share: float = 0.8) -> str:
        """The least observable direction at sample ``k`` in words (see :func:`name_direction`)."""
        return name_direction(self.direction[k], self.state_names, share)

    @property
    def scaling(self) -> dict[str, Any]:
        """The scaling, for reports: column scale by state and the row scaling."""
        return {"columns": dict(zip(self.state_names, self.column_scale)), "rows": self.row_scaling}

    def channels(self, prefix: str = "obs_") -> tuple[dict[str, FloatArray], dict[str, str]]:
        """Channels for a :class:`~driveobs.recording.Recording` and their units: ``sigma_min``,
        ``sigma_max``, ``condition`` (finite: ``inf`` is written as ``1e300``), ``rank``."""
        cond = np.minimum(self.condition_number, 1e300)
        ch = {
            f"{prefix}sigma_min": self.sigma_min.copy(),
            f"{prefix}sigma_max": self.sigma_max.copy(),
            f"{prefix}condition": cond,
            f"{prefix}rank": self.rank.astype(float),
        }
        return ch, {k: "1" for k in ch}


# ---------------------------------------------------------------------------------------------- API
def _max_threads() -> int:
    return int(getattr(numba.config, "NUMBA_NUM_THREADS", 1))


def _threads(threads: int | None) -> int:
    avail = _max_threads()
    if threads is None:
        return int(numba.get_num_threads())
    if not (isinstance(threads, int) and threads >= 1):
        raise AnalysisError(f"threads must be a positive integer, got {threads!r}")
    return min(threads, avail)


def _prepare(
    model: Model,
    x: Any,
    ud: Any,
    order: int | None,
    rows: Sequence[Row] | str | None,
    params: Any,
) -> tuple[ProgramArrays, FloatArray, FloatArray, int, IntArray, tuple[Row, ...] | None, FloatArray]:
    arr = _arrays_for(model)
    n, m = arr.n, arr.m
    sel = parse_rows(rows, model) if isinstance(rows, str) else (tuple(rows) if rows is not None else None)
    K = max(n - 1, order or 0) if sel is None else max(r.order for r in sel)
    X = np.ascontiguousarray(np.asarray(x, dtype=float))
    if X.ndim == 1:
        X = X[None, :]
        if ud is not None and np.ndim(ud) == 2:
            ud = np.asarray(ud, dtype=float)[None]  # one point: (m, K+1)
    if X.ndim != 2 or X.shape[1] != n:
        raise AnalysisError(f"x must have shape (N, {n}) (states {', '.join(model.state_names)}), got {X.shape}")
    N = X.shape[0]
    UD = np.asarray(ud, dtype=float) if ud is not None else np.zeros((N, m, 1))
    if UD.ndim == 2 and m:
        UD = UD[:, :, None]
    if m == 0:
        UD = np.zeros((N, 0, K + 1))
    if UD.ndim != 3 or UD.shape[0] != N or UD.shape[1] != m:
        raise AnalysisError(
            f"input derivatives must have shape (N, {m}, K+1) = ({N}, {m}, {K + 1}) "
            f"(inputs {', '.join(model.input_names) or 'none'}), got {UD.shape}"
        )
    if UD.shape[2] < K + 1:  # missing higher derivatives are zero
        UD = np.concatenate([UD, np.zeros((N, m, K + 1 - UD.shape[2]))], axis=2)
    UD = np.ascontiguousarray(UD[:, :, : K + 1])
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(UD))):
        raise AnalysisError("the states and input derivatives must be finite")
    p = model.parameter_array() if params is None else np.asarray(params, dtype=float)  # expanding keeps them
    if p.shape != (arr.n_params,):
        raise AnalysisError(f"params must have shape ({arr.n_params},) (order of model.parameters), got {p.shape}")
    rowsel = _row_selector(model, sel, K).astype(np.int64)
    return arr, X, UD, K, rowsel, sel, p.astype(float)


def _run(
    arr: ProgramArrays,
    X: FloatArray,
    UD: FloatArray,
    K: int,
    rowsel: IntArray,
    scale: FloatArray,
    p: FloatArray,
    threads: int,
    store: bool,
    svd: bool,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    N, n = X.shape
    out_O = np.zeros((N, rowsel.shape[0], n)) if store else np.zeros((0, 1, 1))
    out_sv = np.zeros((N, n)) if svd else np.zeros((0, n))
    out_dir = np.zeros((N, n)) if svd else np.zeros((0, n))
    n_chunks = max(1, min(threads, N // (4 * BLOCK) or 1))
    prev = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, _max_threads())))
    try:
        with np.errstate(all="ignore"):
            _measures_kernel(
                arr.kernel_arrays,
                arr.n_slots,
                p,
                X,
                UD,
                int(K),
                rowsel,
                scale,
                int(n_chunks),
                bool(svd),
                int(BLOCK),
                out_O,
                out_sv,
                out_dir,
            )
    finally:
        numba.set_num_threads(prev)
    return out_O, out_sv, out_dir


def observability_matrices(
    model: Model,
    x: Any,
    ud: Any = None,
    *,
    order: int | None = None,
    rows: Sequence[Row] | str | None = None,
    params: Any = None,
    threads: int | None = None,
) -> FloatArray:
    """The (unscaled) observability matrix ``d/dx [h, L_f h, ..., L_f^K h]`` at every sample.

    Parameters
    ----------
    model
        The model (derived quantities are expanded; its parameter values are used unless ``params``).
    x
        States ``(N, n)`` (or one state ``(n,)``).
    ud
        Input derivatives ``(N, m, K+1)``: ``ud[s, j, k]`` is the k-th time derivative of input j at sample s
        (``k = 0``: the value); missing higher orders are zero; ``None``: all inputs zero.
    order
        Highest order ``K`` (at least ``n - 1``, the default).
    rows
        A row selection (e.g. ``"i_sa:0 i_sb:0 i_sa:1 i_sb:1"``) instead of the full matrix.
    params
        Parameter values in the order of ``model.parameters``.

    Returns
    -------
    numpy.ndarray
        ``(N, r, n)``, rows order by order (outputs in model order), as the stacked matrix of
        :meth:`~driveobs.observability.taylor.Jets.matrix`.
    """
    arr, X, UD, K, rowsel, _sel, p = _prepare(model, x, ud, order, rows, params)
    scale = np.ones(arr.n)
    O, _, _ = _run(arr, X, UD, K, rowsel, scale, p, _threads(threads), store=True, svd=False)
    return O


def measures_at(
    model: Model,
    x: Any,
    ud: Any = None,
    *,
    order: int | None = None,
    rows: Sequence[Row] | str | None = None,
    tol: float = 1e-9,
    params: Any = None,
    threads: int | None = None,
    t: Any = None,
) -> TrajectoryMeasures:
    """Rank, singular values, condition number and least observable direction at every sample.

    The matrix (orders ``0..K``, ``K >= n - 1``) is scaled before the SVD exactly as
    :func:`~driveobs.observability.rank.rank_at` scales it (columns times the states' nominal values, rows
    to unit 2-norm), so that both give the same singular values at the same point.

    Parameters
    ----------
    model, x, ud, order, rows, params
        As for :func:`observability_matrices`.
    tol
        Relative tolerance of the numerical rank.
    threads
        Worker threads (default: numba's current number); the samples are split into chunks.
    t
        Sample times to keep with the result (optional).
    """
    if not (isinstance(tol, (int, float)) and 0 < tol < 1):
        raise AnalysisError(f"tol must be a relative tolerance in (0, 1), got {tol!r}")
    arr, X, UD, K, rowsel, sel, p = _prepare(model, x, ud, order, rows, params)
    scale = np.array([v.nominal for v in model.states], dtype=float)
    _, sv, direction = _run(arr, X, UD, K, rowsel, scale, p, _threads(threads), store=False, svd=True)
    ny = len(model.outputs)
    used = sel if sel is not None else tuple(Row(model.output_names[j % ny], j // ny) for j in rowsel)
    return TrajectoryMeasures(
        singular_values=sv,
        direction=direction,
        state_names=model.state_names,
        order=K,
        rows=tuple(str(r) for r in used),
        tolerance=float(tol),
        column_scale=tuple(float(s) for s in scale),
        t=None if t is None else np.asarray(t, dtype=float),
    )


# ---------------------------------------------------------------------------------------------- inputs
DerivativeMethod = Literal["savgol", "zero"]


def input_derivatives(
    t: Any,
    u: Any,
    order: int,
    *,
    method: DerivativeMethod = "savgol",
    window: int | None = None,
    polyorder: int | None = None,
) -> FloatArray:
    """Time derivatives of sampled inputs up to ``order``, ``(N, m, order+1)`` (``[..., 0]`` the values).

    Parameters
    ----------
    t
        Sample times ``(N,)``, uniform.
    u
        Inputs ``(N, m)`` (or ``(N,)``).
    order
        Highest derivative.
    method
        ``"savgol"``: a centred local polynomial fit (Savitzky-Golay, degree ``polyorder``, ``window``
        samples; exact for polynomials of that degree, a low-pass of about ``(polyorder + 1) / (window Ts)``
        rad/s, non-causal: for offline analysis); ``"zero"``: derivatives zero (piecewise-constant inputs).
    window
        Odd number of samples of the fit (default ``2 polyorder + 3``).
    polyorder
        Degree of the fit (default ``order + 2``; at least ``order``).
    """
    from scipy.signal import savgol_filter

    tt = np.asarray(t, dtype=float)
    U = np.asarray(u, dtype=float)
    if U.ndim == 1:
        U = U[:, None]
    if tt.ndim != 1 or U.ndim != 2 or U.shape[0] != tt.shape[0]:
        raise AnalysisError(f"input derivatives: t (N,) and u (N, m) must have the same N, got {tt.shape}, {U.shape}")
    if not (isinstance(order, (int, np.integer)) and order >= 0):
        raise AnalysisError(f"input derivatives: order must be a non-negative integer, got {order!r}")
    N, m = U.shape
    out = np.zeros((N, m, order + 1))
    out[:, :, 0] = U
    if method == "zero" or order == 0 or m == 0:
        return out
    if method != "savgol":
        raise AnalysisError(f"input derivatives: method must be 'savgol' or 'zero', got {method!r}")
    po = order + 2 if polyorder is None else int(polyorder)
    if po < order:
        raise AnalysisError(f"input derivatives: polyorder {po} is below the derivative order {order}")
    win = 2 * po + 3 if window is None else int(window)
    if win % 2 == 0 or win <= po:
        raise AnalysisError(f"input derivatives: window must be odd and larger than polyorder {po}, got {win}")
    if win > N:
        raise AnalysisError(f"input derivatives: {N} samples, fewer than the window of {win}")
    dt = float(np.mean(np.diff(tt))) if N > 1 else 1.0
    for k in range(1, order + 1):
        out[:, :, k] = savgol_filter(U, win, po, deriv=k, delta=dt, axis=0, mode="interp")
    return out


def rotating_derivatives(v_a: Any, v_b: Any, omega: Any, order: int) -> tuple[FloatArray, FloatArray]:
    """Derivatives of a phasor rotating at ``omega``: ``d^k/dt^k [v_a, v_b] = omega^k J_2^k [v_a, v_b]``.

    The input derivatives of a sinusoidal steady state (``J_2`` the rotation by pi/2 of the paper); returns
    two arrays ``(..., order+1)``.
    """
    va, vb, w = np.broadcast_arrays(
        np.asarray(v_a, dtype=float), np.asarray(v_b, dtype=float), np.asarray(omega, dtype=float)
    )
    da = np.empty((order + 1, *va.shape))
    db = np.empty((order + 1, *va.shape))
    a, b = va, vb
    wk = np.ones(va.shape)
    for k in range(order + 1):
        np.multiply(wk, a, out=da[k, ...])
        np.multiply(wk, b, out=db[k, ...])
        a, b = -b, a  # J_2 [a, b] = [-b, a]
        if k < order:
            wk = wk * w
    return np.moveaxis(da, 0, -1), np.moveaxis(db, 0, -1)


def measures_along(
    recording: Recording,
    model: Model,
    *,
    estimate: Estimate | None = None,
    order: int | None = None,
    rows: Sequence[Row] | str | None = None,
    tol: float = 1e-9,
    derivatives: DerivativeMethod = "savgol",
    window: int | None = None,
    states: Mapping[str, str] | None = None,
    threads: int | None = None,
) -> TrajectoryMeasures:
    """The numeric measures along a recording, at the true states or at an estimate.

    Parameters
    ----------
    recording
        Holds every input of ``model`` (and its states, unless ``estimate`` is given) as channels.
    model
        The model whose observability matrix is evaluated.
    estimate
        An EKF estimate of the same model: its states are used instead of the recording's.
    derivatives, window
        How the input derivatives are taken from the input channels (see :func:`input_derivatives`).
    states
        Channel name of a state, where it is not the state's own name.
    """
    chan = dict(states or {})
    if estimate is not None:
        if tuple(estimate.state_names) != model.state_names:
            raise AnalysisError(f"the estimate's states {estimate.state_names} are not those of {model.name!r}")
        X = np.asarray(estimate.x_hat, dtype=float)
        if X.shape[0] != len(recording):
            raise AnalysisError("the estimate and the recording have different numbers of samples")
    else:
        X = np.stack([recording.channel(chan.get(s, s)) for s in model.state_names], axis=1)
    sel = parse_rows(rows, model) if isinstance(rows, str) else rows
    K = max(model.n - 1, order or 0) if sel is None else max(r.order for r in sel)
    if model.input_names:
        U = np.stack([recording.channel(nm) for nm in model.input_names], axis=1)
        UD = input_derivatives(recording.t, U, K, method=derivatives, window=window)
    else:
        UD = None
    return measures_at(model, X, UD, order=K, rows=sel, tol=tol, threads=threads, t=recording.t)
