"""The fixed C of the generated observability monitor (:mod:`driveobs.codegen.monitor`): generic numerics
that are the same for every model, with their operation counts.

The derivative filter's exact first-order-hold discretisation (a scaled 4x4 matrix exponential) and the
config's checks (``<p>_monitor_config_prepare``), ``<p>_monitor_init``, the RMS level and hysteresis of the
flag (``driveobs.monitor._flag_step``), the accessors, and the windowed measure's helpers (row scaling, the
Gram matrix, the window's ring, ``lambda_min`` by cyclic Jacobi rotations). The text is formatted with the
prefix and the real type; nothing in it depends on the model's expressions.
"""

from __future__ import annotations

import sympy as sp

from .component import OpCount, count_ops

#: the Jacobi eigenvalue iteration's largest number of sweeps (it converges quadratically: a few suffice)
JACOBI_SWEEPS = 16


_PREPARE = """\
/* exp(a) of a 4x4 matrix (row major) by scaling and squaring of a Taylor polynomial: ||a/2^s||_1 <= 1/2 and
 * 24 terms (truncation below 1e-30), s bounded. Called only by {p}_monitor_config_prepare, in double. */
static void {p}_monitor_expm4(const double a[16], double e[16])
{{
    double b[16], term[16], tmp[16], norm = 0.0, scale = 1.0;
    int i, j, k, s = 0;
    for (j = 0; j < 4; ++j) {{
        double c = 0.0;
        for (i = 0; i < 4; ++i) c += fabs(a[4 * i + j]);
        if (c > norm) norm = c;
    }}
    while (norm * scale > 0.5 && s < 1000) {{
        scale *= 0.5;
        ++s;
    }}
    for (i = 0; i < 16; ++i) {{
        b[i] = a[i] * scale;
        term[i] = (i % 5 == 0) ? 1.0 : 0.0;
        e[i] = term[i];
    }}
    for (k = 1; k <= 24; ++k) {{
        for (i = 0; i < 4; ++i)
            for (j = 0; j < 4; ++j) {{
                double acc = 0.0;
                int l;
                for (l = 0; l < 4; ++l) acc += term[4 * i + l] * b[4 * l + j];
                tmp[4 * i + j] = acc / (double)k;
            }}
        for (i = 0; i < 16; ++i) {{
            term[i] = tmp[i];
            e[i] += tmp[i];
        }}
    }}
    for (k = 0; k < s; ++k) {{
        for (i = 0; i < 4; ++i)
            for (j = 0; j < 4; ++j) {{
                double acc = 0.0;
                int l;
                for (l = 0; l < 4; ++l) acc += e[4 * i + l] * e[4 * l + j];
                tmp[4 * i + j] = acc;
            }}
        for (i = 0; i < 16; ++i) e[i] = tmp[i];
    }}
}}

static int {p}_monitor_positive(double v) {{ return isfinite(v) && v > 0.0; }}

/* The derivative filter's exact first-order-hold discretisation (driveobs.monitor.DerivativeFilter) and the
 * RMS pole, with the checks of MonitorConfig. Time is scaled by Ts (z2' = Ts z2) so that the exponential's
 * matrix has entries of order one. */
int {p}_monitor_config_prepare({p}_monitor_config *cfg)
{{
    const double T = (double)cfg->Ts, w = (double)cfg->omega_c, z = (double)cfg->zeta;
    const double pi = 3.14159265358979323846;
    double a[16] = {{0.0}}, e[16];
    if (!{p}_monitor_positive(T)) return {p}_monitor_bad_Ts;
    if (!{p}_monitor_positive(w)) return {p}_monitor_bad_omega_c;
    if (!{p}_monitor_positive(z)) return {p}_monitor_bad_zeta;
    if (w * T > pi) return {p}_monitor_above_nyquist;
    if (!{p}_monitor_positive((double)cfg->threshold)) return {p}_monitor_bad_threshold;
    if (!isfinite((double)cfg->release) || !((double)cfg->release >= (double)cfg->threshold))
        return {p}_monitor_bad_release;
    if (!{p}_monitor_positive((double)cfg->tau)) return {p}_monitor_bad_tau;
{window_checks}    a[1] = 1.0;
    a[4] = -(w * T) * (w * T);
    a[5] = -2.0 * z * w * T;
    a[6] = (w * T) * (w * T);
    a[11] = 1.0;
    {p}_monitor_expm4(a, e);
    cfg->phi[0] = ({r})e[0];
    cfg->phi[1] = ({r})(e[1] * T);
    cfg->phi[2] = ({r})(e[4] / T);
    cfg->phi[3] = ({r})e[5];
    cfg->gamma0[0] = ({r})(e[2] - e[3]);
    cfg->gamma0[1] = ({r})((e[6] - e[7]) / T);
    cfg->gamma1[0] = ({r})e[3];
    cfg->gamma1[1] = ({r})(e[7] / T);
    cfg->rms_pole = ({r})exp(-T / (double)cfg->tau);
    return {p}_monitor_ok;
}}

void {p}_monitor_init(const {p}_monitor_config *cfg, {p}_monitor_state *st)
{{
    int j;
    (void)cfg;
    for (j = 0; j < {nf1}; ++j) {{
        st->z1[j] = ({r})0;
        st->z2[j] = ({r})0;
        st->prev[j] = ({r})0;
    }}
    for (j = 0; j < {ni}; ++j) st->ind[j] = ({r})NAN;
    st->m = ({r})NAN;
    st->started = 0;
    st->raised = -1;
    st->flag = 2;
{window_init}}}

/* One sample of the flag (driveobs.monitor._flag_step): the RMS level of q and the hysteresis over the
 * defined indicators (q's level, the windowed measure s); 2 (undefined, the state kept) where none is. */
static int {p}_monitor_flag_step(const {p}_monitor_config *cfg, {p}_monitor_state *st, {r} q, {r} s)
{{
    {r} level = ({r})NAN;
    int have_q, have_s, low, high;
    if (isfinite(q)) {{
        if (isnan(st->m))
            st->m = q * q;
        else
            st->m = cfg->rms_pole * st->m + (({r})1 - cfg->rms_pole) * (q * q);
        level = {sqrt}(st->m);
    }}
    st->ind[{p}_monitor_ind_indicator] = level;
    have_q = isfinite(level);
    have_s = isfinite(s);
    if (!have_q && !have_s) {{
        st->flag = 2;
        return 2;
    }}
    low = (!have_q || level < cfg->threshold) && (!have_s || s < {w_threshold});
    high = (have_q && level > cfg->release) || (have_s && s > {w_release});
    if (st->raised < 0)
        st->raised = low ? 1 : 0;
    else if (st->raised > 0) {{
        if (high) st->raised = 0;
    }} else if (low)
        st->raised = 1;
    st->flag = st->raised;
    return st->flag;
}}

{r} {p}_monitor_indicator(const {p}_monitor_state *st, int which)
{{
    return (which >= 0 && which < {ni}) ? st->ind[which] : ({r})NAN;
}}

int {p}_monitor_flag(const {p}_monitor_state *st) {{ return st->flag; }}

unsigned long {p}_monitor_state_bytes(void) {{ return (unsigned long)sizeof({p}_monitor_state); }}

unsigned long {p}_monitor_config_bytes(void) {{ return (unsigned long)sizeof({p}_monitor_config); }}
"""


_WINDOW_CHECKS = """\
    if (cfg->window_samples < 2 || cfg->window_samples > {p}_monitor_window_max) return {p}_monitor_bad_window_samples;
    if (!{p}_monitor_positive((double)cfg->window_threshold)) return {p}_monitor_bad_window_threshold;
    if (!isfinite((double)cfg->window_release) || !((double)cfg->window_release >= (double)cfg->window_threshold))
        return {p}_monitor_bad_window_release;
    {{
        int k;
        for (k = 0; k < {p}_monitor_n_states; ++k)
            if (!isfinite((double)cfg->nominal[k])) return {p}_monitor_bad_nominal;
    }}
"""

_WINDOW_INIT = """\
    for (j = 0; j < {p}_monitor_n_gram; ++j) st->gsum[j] = ({r})0;
    for (j = 0; j < {p}_monitor_window_max; ++j) st->ring_bad[j] = 0;
    st->head = 0;
    st->count = 0;
    st->n_bad = 0;
"""


_WINDOW_C = """\
/* lambda_min of a symmetric matrix given as its packed upper triangle (row major), by cyclic Jacobi rotations
 * (at most {sweeps} sweeps; it stops when the off-diagonal part is below the rounding of the diagonal). NaN if
 * an entry is not finite. */
static {r} {p}_monitor_lambda_min(const {r} g[])
{{
    {r} m[{n}][{n}], lam;
    int i, j, k, sweep;
    for (i = 0, k = 0; i < {n}; ++i)
        for (j = i; j < {n}; ++j, ++k) {{
            if (!isfinite(g[k])) return ({r})NAN;
            m[i][j] = g[k];
            m[j][i] = g[k];
        }}
    for (sweep = 0; sweep < {sweeps}; ++sweep) {{
        {r} off = 0, diag = 0;
        for (i = 0; i < {n}; ++i) {{
            diag += m[i][i] * m[i][i];
            for (j = i + 1; j < {n}; ++j) off += m[i][j] * m[i][j];
        }}
        if (!(off > {tol} * diag)) break;
        for (i = 0; i < {n} - 1; ++i)
            for (j = i + 1; j < {n}; ++j) {{
                const {r} apq = m[i][j];
                {r} theta, t, c, s;
                if (apq == 0) continue;
                theta = (m[j][j] - m[i][i]) / (2 * apq);
                t = (theta >= 0 ? ({r})1 : ({r})-1) / (fabs{f}(theta) + sqrt{f}(theta * theta + 1));
                c = 1 / sqrt{f}(t * t + 1);
                s = t * c;
                for (k = 0; k < {n}; ++k) {{
                    const {r} mki = m[k][i], mkj = m[k][j];
                    m[k][i] = c * mki - s * mkj;
                    m[k][j] = s * mki + c * mkj;
                }}
                for (k = 0; k < {n}; ++k) {{
                    const {r} mik = m[i][k], mjk = m[j][k];
                    m[i][k] = c * mik - s * mjk;
                    m[j][k] = s * mik + c * mjk;
                }}
            }}
    }}
    lam = m[0][0];
    for (i = 1; i < {n}; ++i)
        if (m[i][i] < lam) lam = m[i][i];
    return lam;
}}

static {r} {p}_monitor_root(const {r} lam) {{ return isnan(lam) ? lam : sqrt{f}(lam > 0 ? lam : 0); }}

/* The windowed measure of one sample from its observability matrix a (rows x n, row major): columns times
 * the nominal values, rows of unit norm, C = A^T A; sigma_min = sqrt(lambda_min(C)); C into the ring of the
 * last window_samples samples; sigma_window = sqrt(lambda_min(mean of the ring)), NaN while the ring holds a
 * non-finite matrix. Returns sigma_window. */
static {r} {p}_monitor_window_step(const {p}_monitor_config *cfg, {p}_monitor_state *st, {r} a[])
{{
    {r} c[{p}_monitor_n_gram], g[{p}_monitor_n_gram], s;
    int i, j, k, bad = 0;
    for (i = 0; i < {rows}; ++i) {{
        {r} norm = 0;
        for (j = 0; j < {n}; ++j) {{
            a[{n} * i + j] *= cfg->nominal[j];
            norm += a[{n} * i + j] * a[{n} * i + j];
        }}
        norm = sqrt{f}(norm);
        for (j = 0; j < {n}; ++j) a[{n} * i + j] = norm > 0 ? a[{n} * i + j] / norm : ({r})0;
    }}
    for (i = 0, k = 0; i < {n}; ++i)
        for (j = i; j < {n}; ++j, ++k) {{
            {r} acc = 0;
            int l;
            for (l = 0; l < {rows}; ++l) acc += a[{n} * l + i] * a[{n} * l + j];
            c[k] = acc;
            if (!isfinite(acc)) bad = 1;
        }}
    st->ind[{p}_monitor_ind_sigma_min] = {p}_monitor_root({p}_monitor_lambda_min(c));
    if (st->count >= cfg->window_samples) {{ /* the oldest leaves the window */
        const int old = st->head;
        if (st->ring_bad[old])
            st->n_bad -= 1;
        else
            for (k = 0; k < {p}_monitor_n_gram; ++k) st->gsum[k] -= st->ring[{p}_monitor_n_gram * old + k];
        st->count -= 1;
    }}
    for (k = 0; k < {p}_monitor_n_gram; ++k) st->ring[{p}_monitor_n_gram * st->head + k] = c[k];
    st->ring_bad[st->head] = bad;
    if (bad)
        st->n_bad += 1;
    else
        for (k = 0; k < {p}_monitor_n_gram; ++k) st->gsum[k] += c[k];
    st->head = (st->head + 1) % cfg->window_samples;
    st->count += 1;
    if (st->head == 0) /* once per window: the sum afresh from the ring (no drift of the running sum) */
        for (k = 0; k < {p}_monitor_n_gram; ++k) {{
            {r} acc = 0;
            for (i = 0; i < st->count; ++i)
                if (!st->ring_bad[i]) acc += st->ring[{p}_monitor_n_gram * i + k];
            st->gsum[k] = acc;
        }}
    if (st->n_bad > 0)
        s = ({r})NAN;
    else {{
        for (k = 0; k < {p}_monitor_n_gram; ++k) g[k] = st->gsum[k] / ({r})st->count;
        s = {p}_monitor_root({p}_monitor_lambda_min(g));
    }}
    st->ind[{p}_monitor_ind_sigma_window] = s;
    return s;
}}

"""


def _window_functions(prefix: str, precision: str, n: int, rows: int) -> str:
    """The windowed measure's generic numerics (driveobs.monitor._scaled_gram, _sqrt_lambda_min, the window)
    for ``n`` states and ``rows`` rows of the observability matrix."""
    return _WINDOW_C.format(
        p=prefix,
        r=f"{prefix}_monitor_real",
        f="f" if precision == "float" else "",
        tol="1e-14f" if precision == "float" else "1e-32",
        n=n,
        rows=rows,
        sweeps=JACOBI_SWEEPS,
    )


def _jacobi_ops(n: int) -> OpCount:
    """Worst case of ``<p>_monitor_lambda_min`` for an ``n x n`` matrix: every sweep, every rotation."""
    pairs = n * (n - 1) // 2
    check = OpCount(additions=pairs + n, multiplications=pairs + n + 1, comparisons=1)
    rotation = OpCount(additions=3 + 4 * n, multiplications=4 + 8 * n, divisions=3, sqrt=2, calls=1, comparisons=2)
    total = OpCount(comparisons=n)
    for _ in range(JACOBI_SWEEPS):
        total = total + check
        for _ in range(pairs):
            total = total + rotation
    return total


def _window_ops(rows: int, n: int) -> OpCount:
    """The windowed measure's fixed numerics, counted from its C loops (worst case)."""
    ng = n * (n + 1) // 2
    scale = OpCount(multiplications=2 * rows * n, additions=rows * n, sqrt=rows, divisions=rows * n)
    gram = OpCount(multiplications=ng * rows, additions=ng * rows)
    ring = OpCount(additions=3 * ng, divisions=ng)  # add, remove, and the re-sum once per window (amortised)
    jacobi = _jacobi_ops(n)
    return scale + gram + ring + jacobi + jacobi + OpCount(sqrt=2)


def _filter_ops(channels: int) -> OpCount:
    """The filter recursion of ``channels`` channels, counted as printed."""
    z1, z2, up, uk = sp.symbols("z1 z2 up uk")
    c = sp.symbols("c0:8")
    n1 = (c[0] * z1 + c[1] * z2) + (c[4] * up + c[6] * uk)
    n2 = (c[2] * z1 + c[3] * z2) + (c[5] * up + c[7] * uk)
    ops = OpCount()
    for _ in range(channels):
        ops = ops + count_ops(n1) + count_ops(n2)
    return ops


def _rms_ops() -> OpCount:
    """The RMS level of the flag step (``m = a m + (1 - a) q^2``, ``sqrt(m)``) and its two comparisons."""
    a, m, q = sp.symbols("a m q")
    return count_ops(sp.sqrt(a * m + (1 - a) * (q * q))) + OpCount(comparisons=2)
